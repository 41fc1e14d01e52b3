"""Several people in detection files (semvol_cli.pipeline.triangulate_people): two known skeletons that
pass each other, written as OpenPose JSON per camera (shuffled per view, dropped, hidden, false
detections); every person's joints against the truth and against the same person filmed alone."""

import json
import logging
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import NoSubjectError
from semvol_cli.geometry.people_tracking import PeopleTracks
from semvol_cli.io.calibration import write_calibration
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.joints import N_JOINTS
from semvol_cli.pipeline.triangulate_files import triangulate_keypoint_files
from semvol_cli.pipeline.triangulate_people import (
    find_people,
    person_keypoints,
    person_path,
    triangulate_people_files,
)
from semvol_cli.synth.people import crossing_walk, detect_people
from semvol_cli.synth.rigs import ring_rig
from semvol_cli.testing import write_openpose_take

T = 30
RIG = ring_rig(4, radius=4.0, size=(640, 480))


def _mpjpe(a, b):
    return float(np.nanmean(np.linalg.norm(a - b, axis=-1)))


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    root = tmp_path_factory.mktemp("people_take")
    truth = crossing_walk(T, separation_m=0.4)
    drop = [(t, 2, 0) for t in range(5, 10)]
    both = detect_people(RIG, truth, seed=7, drop=drop, extra=[(3, 1), (12, 0)])
    write_openpose_take(root / "pose", RIG.names, both.detections)
    for n in range(2):  # each person filmed alone: the same noise, nobody in front
        alone = detect_people(RIG, truth[:, [n]], seed=7, drop=[(t, v, 0) for t, v, p in drop if p == n])
        write_openpose_take(root / f"alone{n}", RIG.names, alone.detections)
    write_calibration(RIG, root / "calibration.toml")
    return root, truth


def test_every_person_is_written_with_the_accuracy_of_the_person_alone(take, tmp_path):
    root, truth = take
    results = triangulate_people_files(RIG, root / "pose", tmp_path / "j.csv", people="all")
    assert [r.path.name for r in results] == ["j_P1.csv", "j_P2.csv"]
    for n, result in enumerate(results):  # ID 1 is the larger person, 0
        frames, joints = read_joints_csv(result.path)
        np.testing.assert_array_equal(frames, np.arange(T))
        err = np.linalg.norm(joints - truth[:, n], axis=-1)
        assert np.nanmax(np.nanmedian(err, axis=1)) < 0.02  # never the other person (0.4 m away)
        alone = triangulate_keypoint_files(RIG, root / f"alone{n}", tmp_path / f"alone{n}.csv")
        _, joints_alone = read_joints_csv(alone.path)
        assert _mpjpe(joints, truth[:, n]) <= 1.3 * _mpjpe(joints_alone, truth[:, n])
        person = json.loads(result.summary_path.read_text())["person"]
        assert person["id"] == n + 1 and person["people"] == [1, 2] and person["frames_seen"] == T
        assert person["ambiguous_frames"] == []


@pytest.mark.parametrize("rule, person", [("largest", 0), ("2", 1), ("1", 0)])
def test_the_subject_is_one_person_in_every_frame(take, tmp_path, rule, person):
    root, truth = take
    (result,) = triangulate_people_files(RIG, root / "pose", tmp_path / "s.csv", subject=rule)
    assert result.path == tmp_path / "s.csv"
    _, joints = read_joints_csv(result.path)
    errs = [np.nanmedian(np.linalg.norm(joints - truth[:, n], axis=-1), axis=1) for n in range(2)]
    who = {int(np.argmin([e[t] for e in errs])) for t in range(T)}
    assert who == {person} and errs[person].max() < 0.02
    assert json.loads(result.summary_path.read_text())["person"]["subject"] == rule


def test_a_subject_that_cannot_be_told_apart_is_refused(take, tmp_path):
    root, _ = take  # the two walk symmetrically about the rig's centre
    with pytest.raises(NoSubjectError, match=r"as near the centre .*subject=1 or 2"):
        triangulate_people_files(RIG, root / "pose", tmp_path / "c.csv", subject="centre")
    assert not (tmp_path / "c.csv").exists()


def test_the_default_picks_per_view_and_warns_about_several_people(take, tmp_path, caplog):
    root, _ = take
    with caplog.at_level(logging.WARNING):
        triangulate_keypoint_files(RIG, root / "pose", tmp_path / "d.csv")
    assert "2 or more people in 2 or more views" in caplog.text and "--people all" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        triangulate_keypoint_files(RIG, root / "alone0", tmp_path / "a.csv")
    assert "2 or more people" not in caplog.text


def test_person_paths_and_keypoints():
    assert person_path(Path("out/joints.csv"), 2).as_posix() == "out/joints_P2.csv"
    truth = crossing_walk(3)
    d = detect_people(RIG, truth, seed=1, shuffle=False, occlude=False)
    members = np.array([[[0, 0, -1, 0]] * 1] * 3)
    tracks = PeopleTracks(ids=(1,), members=members, joints=np.zeros((3, 1, N_JOINTS, 3)),
                          ambiguous=np.zeros((3, 1), bool), sizes=np.ones((3, 1)))
    kp = person_keypoints(d.detections, tracks, 0)
    assert kp.shape == (3, 4, N_JOINTS, 3)
    np.testing.assert_array_equal(kp[:, 0], np.stack([d.detections[t][0][0] for t in range(3)]))
    assert np.isnan(kp[:, 2, :, :2]).all() and (kp[:, 2, :, 2] == 0).all()


def test_each_person_has_its_sides_resolved_on_its_own(tmp_path):
    truth = crossing_walk(T, separation_m=0.4)
    rng = np.random.default_rng(9)
    swap = [(t, v, n) for t in range(T) for v in range(4) for n in range(2) if rng.random() < 0.3]
    write_openpose_take(tmp_path / "pose", RIG.names, detect_people(RIG, truth, seed=9, swap=swap).detections)
    results = triangulate_people_files(RIG, tmp_path / "pose", tmp_path / "j.csv", people="all", resolve_sides=True)
    for n, result in enumerate(results):
        assert _mpjpe(read_joints_csv(result.path)[1], truth[:, n]) < 0.012  # 30 % of the detections swapped


def test_find_people_pairs_two_views_as_the_frames_around_them(caplog):
    """Two people of one height, two cameras 90 degrees apart at their mid-height (crossed pairs meet as
    well as true ones in many frames): exactly the two people, each track one person's detections."""
    full = ring_rig(4, radius=4.0, size=(320, 180), height=1.0)
    rig = full.subset(full.names[:2])
    take = detect_people(rig, crossing_walk(40, separation_m=0.7, length_m=2.4, scale=1.0), seed=1, noise_px=3.0)
    with caplog.at_level(logging.INFO, logger="semvol_cli.pipeline.triangulate_people"):
        tracks = find_people(rig, take.detections)
    assert len(tracks.ids) == 2 and tracks.present.sum(axis=0).min() >= 38  # each frame's first pairing: 4 tracks
    for i in range(2):
        who = {int(take.identity[t][v][d]) for t in range(40) for v, d in enumerate(tracks.members[t, i]) if d >= 0}
        assert len(who) == 1
    assert "paired as the frames around them" in caplog.text
