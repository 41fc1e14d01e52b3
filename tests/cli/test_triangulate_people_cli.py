"""``semvol triangulate --keypoints DIR --calibration FILE --people all | --subject ...`` on the command
line: two known people in OpenPose files, the files written, and the one-line refusals."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.io.calibration import write_calibration
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.synth.people import crossing_walk, detect_people
from semvol_cli.synth.rigs import ring_rig
from semvol_cli.testing import one_line_error, write_openpose_take
from semvol_cli.testing import run_cli as run

T = 20


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    root = tmp_path_factory.mktemp("people_cli")
    rig = ring_rig(3, radius=4.0, size=(640, 480))
    truth = crossing_walk(T, separation_m=0.5)
    write_openpose_take(root / "pose", rig.names, detect_people(rig, truth, seed=2).detections)
    write_calibration(rig, root / "calibration.toml")
    return root, truth


def _args(root, out, *more):
    return ("triangulate", "--keypoints", root / "pose", "--calibration", root / "calibration.toml", "-o", out, *more)


def _who(joints, truth) -> set[int]:
    """The true person nearest to the joints in each frame."""
    d = [np.nanmedian(np.linalg.norm(joints - truth[:, n], axis=-1), axis=1) for n in range(truth.shape[1])]
    return {int(i) for i in np.argmin(np.stack(d), axis=0)}


def test_people_all_writes_one_csv_per_person(take, tmp_path):
    root, truth = take
    r = run(*_args(root, tmp_path / "j.trc", "--people", "all", "--fps", "30"))
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["j_P1.csv", "j_P1.csv.json", "j_P1.trc", "j_P2.csv",
                                                          "j_P2.csv.json", "j_P2.trc"]
    for n in range(2):
        _, joints = read_joints_csv(tmp_path / f"j_P{n + 1}.csv")
        assert _who(joints, truth) == {n}


def test_subject_by_id_writes_that_person_to_the_output(take, tmp_path):
    root, truth = take
    r = run(*_args(root, tmp_path / "s.csv", "--subject", "2"))
    assert r.exit_code == 0, r.output
    _, joints = read_joints_csv(tmp_path / "s.csv")
    assert _who(joints, truth) == {1}


@pytest.mark.parametrize("more, words", [
    (("--subject", "7"), "the take has people 1, 2"),
    (("--subject", "tallest"), "give largest, centre or a person's ID"),
    (("--people", "all", "--subject", "1"), "give one of the two"),
])
def test_bad_people_options_are_refused_in_one_line(take, tmp_path, more, words):
    root, _ = take
    assert words in one_line_error(run(*_args(root, tmp_path / "x.csv", *more)))
    assert not list(tmp_path.iterdir())


def test_people_need_detection_files(tmp_path):
    msg = one_line_error(run("triangulate", tmp_path, "--labels", tmp_path / "l.zarr", "-o", tmp_path / "x.csv",
                             "--subject", "largest"))
    assert "need --keypoints DIR" in msg


def test_an_existing_person_file_stops_the_run_before_any_is_written(take, tmp_path):
    root, _ = take
    (tmp_path / "j_P2.csv").write_text("frame\n")
    msg = one_line_error(run(*_args(root, tmp_path / "j.csv", "--people", "all")))
    assert "j_P2.csv" in msg and "--overwrite" in msg
    assert sorted(p.name for p in tmp_path.iterdir()) == ["j_P2.csv"]
    r = run(*_args(root, tmp_path / "j.csv", "--people", "all", "--overwrite"))
    assert r.exit_code == 0, r.output


def test_people_beyond_the_frames_are_refused(tmp_path):
    rig = ring_rig(3, radius=4.0, size=(640, 480))
    detections = detect_people(rig, crossing_walk(6), seed=2).detections
    detections[3][1] = detections[3][1].copy()
    detections[3][1][-1, :, :2] += [2000.0, 0.0]  # one person of one file detected on a wider video
    write_openpose_take(tmp_path / "pose", rig.names, detections)
    write_calibration(rig, tmp_path / "calibration.toml")
    msg = one_line_error(run("triangulate", "--keypoints", tmp_path / "pose", "--calibration",
                             tmp_path / "calibration.toml", "-o", tmp_path / "j.csv", "--people", "all"))
    assert "cam_02.0003.json" in msg and "outside the 640x480 frames" in msg
