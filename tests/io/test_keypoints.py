"""OpenPose JSON reading."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import KeypointError, SemvolError
from semvol_cli.io.keypoints import list_openpose_frames, read_openpose_json

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
BALANCING = (SHARED / "pose2sim-demo/S00_Demo_Session/S00_P00_SingleParticipant/"
             "S00_P00_T01_BalancingTrial/pose")


def person(values):
    return {"person_id": [-1], "pose_keypoints_2d": values, "face_keypoints_2d": [],
            "hand_left_keypoints_2d": [1.0, 2.0, 0.5]}


def write(path: Path, people) -> Path:
    path.write_text(json.dumps({"version": 1.3, "people": people}))
    return path


def test_reads_people_and_missing_points(tmp_path):
    path = write(tmp_path / "f.json", [person([10.0, 20.0, 0.9, 0, 0, 0, 30.5, 40.5, 0.2]),
                                       person([]),
                                       person([1.0, 2.0, 0.5, 3.0, 4.0, 0.6, 5.0, 6.0, 0.7])])
    kp = read_openpose_json(path)
    assert kp.shape == (3, 3, 3)
    np.testing.assert_array_equal(kp[0, 0], [10.0, 20.0, 0.9])
    np.testing.assert_array_equal(kp[0, 2], [30.5, 40.5, 0.2])
    assert np.all(np.isnan(kp[0, 1, :2])) and kp[0, 1, 2] == 0.0
    assert np.all(np.isnan(kp[1, :, :2])) and np.all(kp[1, :, 2] == 0.0)
    np.testing.assert_array_equal(kp[2, :, 2], [0.5, 0.6, 0.7])
    hands = read_openpose_json(path, key="hand_left_keypoints_2d")
    assert hands.shape == (3, 1, 3)


def test_no_people(tmp_path):
    path = write(tmp_path / "e.json", [])
    assert read_openpose_json(path).shape == (0, 0, 3)
    assert read_openpose_json(path, keypoints=25).shape == (0, 25, 3)


@pytest.mark.parametrize(
    ("text", "needle"),
    [
        ('{"version": 1.3, "people": [', "not valid JSON"),
        ('{"version": 1.3}', "no 'people' list"),
        ("[1, 2]", "no 'people' list"),
        ('{"people": [{"pose_keypoints_2d": [1, 2]}]}', "2 values"),
        ('{"people": [{"pose_keypoints_2d": [1, 2, "a"]}]}', "non-numbers"),
        ('{"people": [{"pose_keypoints_2d": [1, 2, 3]}, '
         '{"pose_keypoints_2d": [1, 2, 3, 4, 5, 6]}]}', "mixes skeletons"),
        ('{"people": [{"pose_keypoints_2d": 5}]}', "no 'pose_keypoints_2d' list"),
    ],
)
def test_bad_files(tmp_path, text, needle):
    path = tmp_path / "broken.json"
    path.write_text(text)
    with pytest.raises(KeypointError) as info:
        read_openpose_json(path)
    assert isinstance(info.value, SemvolError) and isinstance(info.value, ValueError)
    msg = str(info.value)
    assert "broken.json" in msg and needle in msg and "\n" not in msg


def test_expected_keypoint_count(tmp_path):
    path = write(tmp_path / "f.json", [person([1.0, 2.0, 0.5] * 3)])
    with pytest.raises(KeypointError, match="3 x 25"):
        read_openpose_json(path, keypoints=25)


def test_list_frames_in_numeric_order(tmp_path):
    for name in ("cam01.0010.json", "cam01.0002.json", "cam01.0001.json", "notes.txt"):
        (tmp_path / name).write_text("{}")
    assert [p.name for p in list_openpose_frames(tmp_path)] == [
        "cam01.0001.json", "cam01.0002.json", "cam01.0010.json"]
    (tmp_path / "x_000000000002_keypoints.json").write_text("{}")
    with pytest.raises(KeypointError, match="both frame 2"):
        list_openpose_frames(tmp_path)
    with pytest.raises(KeypointError, match="no such"):
        list_openpose_frames(tmp_path / "missing")


@pytest.mark.skipif(not BALANCING.is_dir(), reason="shared Pose2Sim demo data not available")
def test_real_openpose_files():
    frames = list_openpose_frames(BALANCING / "cam01_json")
    assert len(frames) == 100 and frames[0].name == "cam01.0000.json"
    kp = read_openpose_json(frames[0])
    assert kp.shape[1:] == (25, 3) and kp.shape[0] >= 1
    seen = kp[..., 2] > 0
    assert np.all(np.isfinite(kp[seen][:, :2])) and np.all(np.isnan(kp[~seen][:, :2]))
    assert np.all((kp[seen][:, 0] >= 0) & (kp[seen][:, 0] < 1088))
