"""Two people in a rendered take (semvol_cli.synth.crowd, ``synth capture --people 2``): the second
person is drawn where its ground truth says, in depth order with the subject, the subject unchanged,
and the keypoint files triangulate back to both people."""

from __future__ import annotations

import filecmp
import tomllib
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import ConfigError
from semvol_cli.io.calibration import read_calibration
from semvol_cli.io.joints2d_csv import read_joints2d_csv
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.keypoints import read_openpose_json
from semvol_cli.pipeline.synth import write_synth_capture
from semvol_cli.pipeline.triangulate_people import triangulate_people_files
from semvol_cli.synth.config import SynthConfig
from semvol_cli.synth.crowd import SEPARATION_M
from semvol_cli.synth.scene import build_scene

cv2 = pytest.importorskip("cv2")

TWO = {"seed": 5, "rig": "ring4", "size": (160, 90), "start": 40, "max_frames": 6, "grid_resolution": 16}


@pytest.fixture(scope="module")
def two(tmp_path_factory) -> Path:
    return write_synth_capture(SynthConfig(people=2, **TWO),
                               tmp_path_factory.mktemp("two") / "cap").path


def test_people_must_be_one_or_two():
    for bad in (0, 3, True):
        with pytest.raises(ConfigError, match="people"):
            SynthConfig(people=bad)
    assert "people" not in SynthConfig(people=1).to_dict() and SynthConfig(people=2).to_dict()["people"] == 2


def test_one_person_is_the_capture_of_before(tmp_path):
    cfg = {**TWO, "max_frames": 1}
    one = write_synth_capture(SynthConfig(people=1, **cfg), tmp_path / "one").path
    plain = write_synth_capture(SynthConfig(**cfg), tmp_path / "plain").path
    files = sorted(p.relative_to(one).as_posix() for p in one.rglob("*") if p.is_file())
    assert not (one / "joints3d_P2.csv").exists() and not (one / "ground_truth" / "keypoints").exists()
    _, mismatch, errors = filecmp.cmpfiles(one, plain, files, shallow=False)
    assert mismatch == [] and errors == []
    assert "people" not in tomllib.loads((one / "capture.toml").read_text(encoding="utf-8"))["synth"]


def test_the_second_person_is_drawn_where_its_ground_truth_says(two):
    rig = read_calibration(two / "calibration.toml")
    _, p2 = read_joints_csv(two / "joints3d_P2.csv")
    _, p1 = read_joints_csv(two / "joints3d.csv")
    hips = np.linalg.norm(p1[:, 0, :2] - p2[:, 0, :2], axis=-1)
    assert 0.5 * SEPARATION_M < hips.min() < 1.5 * SEPARATION_M  # they pass each other
    drawn = 0
    for cam in rig:
        _, uv, vis = read_joints2d_csv(two / "ground_truth" / "joints2d_P2" / f"{cam.name}.csv")
        proj, depth = cam.project(p2.reshape(-1, 3))
        err = np.linalg.norm(proj.reshape(uv.shape) - uv, axis=-1)
        assert np.nanmax(err[(depth > 0).reshape(vis.shape)]) < 0.01  # the files round
        plate = cv2.imread(str(two / "background" / f"{cam.name}.png")).astype(int)
        for t in range(uv.shape[0]):
            image = cv2.imread(str(two / "images" / cam.name / f"{t:04d}.jpg")).astype(int)
            x, y = np.rint(uv[t][vis[t]]).astype(int).T
            drawn += int((np.abs(image[y, x] - plate[y, x]).sum(axis=-1) > 40).sum())
            mask = cv2.imread(str(two / "ground_truth" / "masks" / cam.name / f"{t:04d}.png"), cv2.IMREAD_UNCHANGED)
            assert mask[y, x].mean() < 128  # the subject's mask is the subject's alone
    assert drawn > 0.8 * sum(read_joints2d_csv(two / "ground_truth" / "joints2d_P2" / f"{c}.csv")[2].sum()
                             for c in rig.names)


def test_the_subject_is_the_same_and_the_second_person_covers_it_somewhere():
    alone = build_scene(SynthConfig(**TWO))
    both = build_scene(SynthConfig(people=2, **TWO))
    np.testing.assert_array_equal(alone.joints3d, both.joints3d)
    hidden = 0
    for i in (2, 3):  # where they pass
        a, b = alone.frame(i, occupancy=False), both.frame(i, occupancy=False)
        assert not (b.visible & ~a.visible & (b.depth > 0)).any()  # a second person hides, never reveals
        hidden += int((a.visible & ~b.visible).sum())
        np.testing.assert_array_equal(np.stack(a.masks), np.stack(b.masks))
        assert b.others[0].joints3d.shape == (26, 3) and b.others[0].visible.shape == a.visible.shape
    assert hidden > 0  # they occlude each other in some view


def test_the_keypoint_files_triangulate_back_to_both_people(two, tmp_path):
    rig = read_calibration(two / "calibration.toml")
    counts = [len(read_openpose_json(p)) for p in sorted((two / "ground_truth" / "keypoints").rglob("*.json"))]
    assert len(counts) == 4 * 6 and set(counts) <= {1, 2} and 2 in counts
    results = triangulate_people_files(rig, two / "ground_truth" / "keypoints", tmp_path / "j.csv", people="all")
    truth = [read_joints_csv(two / name)[1] for name in ("joints3d.csv", "joints3d_P2.csv")]
    assert len(results) == 2  # (tracking keeps people seen in 5 frames or more)
    for result in results:
        _, joints = read_joints_csv(result.path)
        err = [np.nanmedian(np.linalg.norm(joints - t, axis=-1)) for t in truth]
        assert min(err) < 0.005 and max(err) > 0.3  # one person's joints, never a blend
