"""Reprojection error against detections and agreement in mm, against analytic ground truth."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.metrics.reprojection import agreement_mm, pixel_summary, reprojection_errors_px
from semvol_cli.testing import camera_ring


def _joints(t: int = 4, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.array([0.0, 0.0, 1.0]) + rng.uniform(-0.4, 0.4, size=(t, 26, 3))


def _detections(cams, joints: np.ndarray, conf: float = 0.9) -> np.ndarray:
    kp = np.empty((joints.shape[0], len(cams), 26, 3))
    for c, cam in enumerate(cams):
        uv, _ = cam.project(joints.reshape(-1, 3))
        kp[:, c, :, :2] = uv.reshape(joints.shape[0], 26, 2)
    kp[..., 2] = conf
    return kp


def test_exact_detections_reproject_to_zero_and_known_offsets_to_their_length():
    cams = camera_ring(3)
    joints = _joints()
    kp = _detections(cams, joints)
    err = reprojection_errors_px(cams, joints, kp)
    assert err.shape == (4, 3, 26) and np.nanmax(err) < 1e-6
    moved = kp.copy()
    moved[:, 1, :, 0] += 3.0
    moved[:, 1, :, 1] -= 4.0  # 5 px in camera 2 only
    err = reprojection_errors_px(cams, joints, moved)
    np.testing.assert_allclose(err[:, 1], 5.0, atol=1e-6)
    assert np.nanmax(err[:, [0, 2]]) < 1e-6


def test_unconfident_missing_and_behind_camera_detections():
    cams = camera_ring(2)
    joints = _joints(2)
    kp = _detections(cams, joints)
    kp[0, 0, 3, 2] = 0.3  # at the threshold: not scored
    kp[0, 1, 4, :2] = np.nan
    joints[1, 5] = np.nan
    behind = cams[0].center + 1.0 * (cams[0].center - np.array([0.0, 0.0, 1.0]))
    joints[1, 6] = behind
    kp[1, :, 6, :2] = 10.0
    err = reprojection_errors_px(cams, joints, kp, min_conf=0.3)
    assert np.isnan(err[0, 0, 3]) and np.isnan(err[0, 1, 4]) and np.isnan(err[1, :, 5]).all()
    assert np.isinf(err[1, 0, 6])
    with pytest.raises(ShapeError):
        reprojection_errors_px(cams, joints, kp[:, :1])
    with pytest.raises(ParameterError, match="min_conf"):
        reprojection_errors_px(cams, joints, kp, min_conf=1.0)


def test_pixel_summary():
    s = pixel_summary(np.array([1.0, 2.0, 3.0, 4.0, 100.0, np.nan]), within_px=3.0)
    assert s == {"n": 5, "mean_px": 22.0, "median_px": 3.0, "p90_px": pytest.approx(61.6), "within": 0.6}
    s = pixel_summary(np.array([1.0, np.inf, np.inf]))
    assert s["mean_px"] is None and s["median_px"] is None and s["within"] == pytest.approx(1 / 3, abs=1e-3)
    assert pixel_summary(np.array([np.nan]))["n"] == 0


def test_agreement_of_a_shifted_copy_is_the_shift_and_procrustes_removes_it():
    ref = _joints(5)
    ours = ref + np.array([0.03, 0.0, -0.04])  # 50 mm
    ours[2, 7] = np.nan
    a = agreement_mm(ours, ref)
    assert a["mpjpe_mm"] == pytest.approx(50.0, abs=0.05) and a["median_mm"] == pytest.approx(50.0, abs=0.05)
    assert a["offset_mm"] == pytest.approx([30.0, 0.0, -40.0], abs=0.05)
    assert a["pa_mpjpe_mm"] == pytest.approx(0.0, abs=0.05)
    assert a["pairs"] == 5 * 26 - 1 and a["frames"] == 5
    assert a["per_joint_mm"]["Head"] == pytest.approx(50.0, abs=0.05)
    two = agreement_mm(ours, ref, joints=[0, 1])
    assert two["pairs"] == 10
    none = agreement_mm(np.full_like(ref, np.nan), ref)
    assert none["mpjpe_mm"] is None and none["pairs"] == 0 and none["offset_mm"] is None
    with pytest.raises(ParameterError, match="joints"):
        agreement_mm(ours, ref, joints=[26])
    with pytest.raises(ShapeError):
        agreement_mm(ours[:, :3], ref)
