"""Finding the takes of a session: capture folders at any depth, Pose2Sim's session / participant /
trial layout with the session's calibration folder, trials without frames listed with the reason."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from semvol_cli.errors import CaptureError
from semvol_cli.io.session import discover_takes

EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
S00 = Path(__file__).resolve().parents[3] / "shared" / "pose2sim-demo" / "S00_Demo_Session"


def _frames(folder: Path) -> None:
    (folder / "videos").mkdir(parents=True)
    (folder / "videos" / "cam_01.mp4").write_bytes(b"")


def test_capture_folders_at_any_depth(tmp_path):
    _frames(tmp_path / "day1" / "walk")
    shutil.copy(EXAMPLE / "calibration.toml", tmp_path / "day1" / "walk" / "calibration.toml")
    _frames(tmp_path / "run")
    shutil.copy(EXAMPLE / "calibration.toml", tmp_path / "run" / "calibration.toml")
    (tmp_path / "notes").mkdir()
    _frames(tmp_path / "run" / "nested")  # below a take: not searched
    takes = discover_takes(tmp_path)
    assert [t.name for t in takes] == ["day1/walk", "run"]
    assert all(t.calibration is None and t.problem is None and t.keypoints is None for t in takes)


def test_pose2sim_layout_uses_the_sessions_calibration(tmp_path):
    calib = tmp_path / "S00_Calibration"
    calib.mkdir()
    shutil.copy(EXAMPLE / "calibration.toml", calib / "Calib_scene.toml")
    trial = tmp_path / "S00_P00_Someone" / "S00_P00_T01_Walk"
    _frames(trial)
    (trial / "pose" / "cam_01_json").mkdir(parents=True)
    (tmp_path / "S00_P00_Someone" / "S00_P00_T02_NoVideo" / "pose").mkdir(parents=True)
    walk, novideo = discover_takes(tmp_path)
    assert walk.name == "S00_P00_Someone/S00_P00_T01_Walk" and walk.problem is None
    assert walk.calibration == calib / "Calib_scene.toml" and walk.keypoints == trial / "pose"
    assert novideo.name.endswith("T02_NoVideo") and "no videos/ or images/" in novideo.problem


def test_a_session_that_is_one_capture_is_one_take():
    (take,) = discover_takes(EXAMPLE)
    assert take.name == "example_capture" and take.path == EXAMPLE and take.calibration is None


def test_no_take_is_refused(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(CaptureError, match="no take found"):
        discover_takes(tmp_path)
    with pytest.raises(CaptureError, match="is not a folder"):
        discover_takes(tmp_path / "missing")


@pytest.mark.skipif(not S00.is_dir(), reason="the Pose2Sim demo session is not here")
def test_the_pose2sim_demo_session():
    takes = discover_takes(S00)
    runnable = [t for t in takes if t.problem is None]
    assert [t.name for t in runnable] == ["S00_P00_SingleParticipant/S00_P00_T00_StaticTrial",
                                          "S00_P00_SingleParticipant/S00_P00_T01_BalancingTrial"]
    assert all(t.calibration == S00 / "S00_Calibration" / "Calib.qca.txt" for t in runnable)
    assert len(takes) == 5  # the three multi-participant trials have detections only
