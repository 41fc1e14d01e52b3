"""The triangulation clean-up on synthetic ground truth: a known trajectory seen by a ring of cameras,
with pixel noise, wrong detections and dropped frames (semvol_cli.pipeline.joint_cleanup)."""

import numpy as np
import pytest

from semvol_cli.errors import ConfigError
from semvol_cli.geometry.joint_filters import jitter
from semvol_cli.joints import N_JOINTS
from semvol_cli.pipeline.joint_cleanup import CleanupConfig, clean_joints
from semvol_cli.pipeline.triangulate import triangulate_keypoints
from semvol_cli.synth.body import BodyModel
from semvol_cli.synth.rigs import ring_rig

FPS = 60.0
T = 120


def _take(seed: int = 0):
    """The body model's rest joints swaying 0.2 m at 0.5 Hz, seen by 2 cameras with 1.5 px noise; a few
    detections are thrown far off and some joint-frames are missing in one view."""
    rng = np.random.default_rng(seed)
    rest = BodyModel.default().rest_joints26
    t = np.arange(T) / FPS
    truth = rest[None] + np.stack([0.2 * np.sin(2 * np.pi * 0.5 * t), 0.1 * np.cos(2 * np.pi * 0.5 * t),
                                   0 * t], -1)[:, None]
    rig = ring_rig(4, radius=3.5, size=(640, 480))
    cams = list(rig)[:2]
    kp = np.zeros((T, 2, N_JOINTS, 3))
    for c, cam in enumerate(cams):
        uv, _ = cam.project(truth.reshape(-1, 3))
        kp[:, c, :, :2] = uv.reshape(T, N_JOINTS, 2) + rng.normal(0, 1.5, (T, N_JOINTS, 2))
        kp[:, c, :, 2] = 0.9
    outliers = [(10, 19), (40, 8), (70, 24), (90, 4)]
    for f, j in outliers:
        kp[f, 1, j, :2] += [120.0, -80.0]  # a wrong detection in one of the 2 views: no RANSAC to catch it
    kp[30:34, 0, 12, :] = [np.nan, np.nan, 0]  # 4 frames without the right knee
    return rig.subset([c.name for c in cams]), kp, truth, outliers


def _err(a, b):
    return float(np.nanmean(np.linalg.norm(a - b, axis=-1)))


def test_cleanup_removes_outliers_fills_gaps_and_filters():
    rig, kp, truth, outliers = _take()
    raw, errors, _ = triangulate_keypoints(rig, kp)
    assert max(np.linalg.norm(raw[f, j] - truth[f, j]) for f, j in outliers) > 0.1  # the outliers are there
    config = CleanupConfig(max_error_px=10.0, bone_factor=1.3, fill_gaps=10, filter="butterworth",
                           cutoff_hz=6.0, fps=FPS)
    got, report = clean_joints(raw, errors, list(rig), config)
    assert report["rejected_reprojection"] + report["rejected_bone_length"] >= len(outliers)
    assert all(np.linalg.norm(got[f, j] - truth[f, j]) < 0.03 for f, j in outliers)  # removed, then filled
    assert np.isfinite(got).all() and report["filled"] >= 4
    assert np.linalg.norm(got[30:34, 12] - truth[30:34, 12], axis=-1).max() < 0.02
    assert _err(got, truth) < 0.7 * _err(raw, truth)
    assert jitter(got) < 0.3 * jitter(raw) and report["jitter_mm"] < report["jitter_before_mm"]
    room = config.room(list(rig))
    assert room.contains(got).all()


def test_default_cleanup_keeps_good_joints_and_drops_one_outside_the_room():
    rig, kp, truth, _ = _take()
    raw, errors, _ = triangulate_keypoints(rig, kp)
    raw[5, 3] = [-990.75, -218.21, 36.29]  # the Neck of issue 21
    got, report = clean_joints(raw, errors, list(rig), CleanupConfig())
    assert report["rejected_outside_volume"] == 1 and np.isnan(got[5, 3]).all()
    assert report["joint_frames_out"] == report["joint_frames_in"] - 1


def test_filters_need_a_frame_rate():
    with pytest.raises(ConfigError, match="--fps"):
        CleanupConfig(filter="butterworth")
    with pytest.raises(ConfigError):
        CleanupConfig(filter="kalman", fps=30.0)
