"""Scores without 3D ground truth: reprojection error against 2D detections, agreement in 3D.

A real take has no true joints, but it has the detections of every camera. Two figures can be
measured on it (pure numpy; cameras from :mod:`semvol_cli.geometry.camera`):

* the **reprojection error** (pixels) of 3D joints against the confident 2D detections of each
  camera — most telling in cameras the estimate did not see (held-out views), since an estimate
  can fit the views it was made from and still be wrong in depth;
* the **agreement** (millimetres) of 3D joints with a reference of the same take, normally the
  triangulation of the detections of all cameras.

Conventions: joints are ``(T, 26, 3)`` world metres with NaN where missing; keypoints are
``(T, C, 26, 3)`` (``x, y`` pixels and a confidence); a detection is scored where its confidence
is above ``min_conf`` and the joint exists; a joint behind a camera has an infinite error.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from semvol_cli.errors import ParameterError, check_shape
from semvol_cli.geometry.triangulation import reprojection_errors
from semvol_cli.joints import JOINT_NAMES, N_JOINTS
from semvol_cli.metrics.pose import joint_errors_mm, mpjpe, pa_mpjpe

__all__ = ["DEFAULT_WITHIN_PX", "agreement_mm", "pixel_summary", "reprojection_errors_px"]

#: the share of the errors within this many pixels is reported (the triangulation's RANSAC threshold)
DEFAULT_WITHIN_PX = 15.0


def reprojection_errors_px(cameras: Sequence[Any], joints3d: np.ndarray, keypoints: np.ndarray, *,
                           min_conf: float = 0.3) -> np.ndarray:
    """Pixel distance between projected 3D joints and the 2D detections of each camera.

    Parameters
    ----------
    cameras : sequence of Camera
        ``C`` cameras (with lens distortion), in the order of the keypoints' camera axis.
    joints3d : (T, 26, 3) ndarray
        World metres; NaN where missing.
    keypoints : (T, C, 26, 3) ndarray
        Detections: ``x, y`` in pixels and confidence; NaN where missing.
    min_conf : float
        Detections with a confidence at or below this are not scored.

    Returns
    -------
    (T, C, 26) ndarray
        Errors in pixels; NaN where not scored, ``inf`` where the joint lies behind the camera.
    """
    pts = np.asarray(joints3d, dtype=np.float64)
    kp = np.asarray(keypoints, dtype=np.float64)
    check_shape("joints3d", pts, (None, N_JOINTS, 3))
    check_shape("keypoints", kp, (pts.shape[0], len(cameras), N_JOINTS, 3))
    if not 0 <= min_conf < 1:
        raise ParameterError(f"min_conf {min_conf}: give a confidence in [0, 1)")
    t, c = pts.shape[0], len(cameras)
    if t == 0:
        return np.zeros((0, c, N_JOINTS))
    pixels = kp[..., :2].transpose(1, 0, 2, 3).reshape(c, t * N_JOINTS, 2)
    err = reprojection_errors(list(cameras), pts.reshape(t * N_JOINTS, 3), pixels)
    err = err.reshape(c, t, N_JOINTS).transpose(1, 0, 2)
    with np.errstate(invalid="ignore"):
        return np.where(kp[..., 2] > min_conf, err, np.nan)


def pixel_summary(errors: np.ndarray, *, within_px: float = DEFAULT_WITHIN_PX) -> dict[str, Any]:
    """Mean, median, 90th percentile and the share within ``within_px`` of some pixel errors.

    Parameters
    ----------
    errors : ndarray
        Any shape; NaN entries are not counted, ``inf`` ones count as beyond every threshold.
    within_px : float

    Returns
    -------
    dict
        ``n`` (errors counted), ``mean_px``, ``median_px``, ``p90_px`` and ``within`` (0-1); None
        for the figures when ``n`` is 0, and for any that an infinite error makes infinite.
    """
    v = np.asarray(errors, dtype=np.float64).ravel()
    v = v[~np.isnan(v)]
    if v.size == 0:
        return {"n": 0, "mean_px": None, "median_px": None, "p90_px": None, "within": None}
    def px(x: float) -> float | None:
        return round(float(x), 2) if math.isfinite(x) else None

    with np.errstate(invalid="ignore"):  # inf - inf between infinite errors
        median, p90 = float(np.median(v)), float(np.percentile(v, 90))
    return {"n": int(v.size), "mean_px": px(v.mean()) if np.isfinite(v).all() else None,
            "median_px": px(median), "p90_px": px(p90), "within": round(float((v <= within_px).mean()), 3)}


def _mm(v: float) -> float | None:
    return None if not math.isfinite(v) else round(float(v), 1)


def agreement_mm(ours: np.ndarray, reference: np.ndarray, *, joints: Sequence[int] | None = None) -> dict[str, Any]:
    """How far 3D joints are from reference joints of the same frames, in millimetres.

    Parameters
    ----------
    ours, reference : (T, 26, 3) ndarray
        World metres; NaN where missing (pairs with a missing side are not counted).
    joints : sequence of int, optional
        The joints of the headline figures (all 26 by default; every joint is given per joint).

    Returns
    -------
    dict
        ``pairs`` (joint-frames compared), ``frames`` (with at least one pair), ``mpjpe_mm``,
        ``median_mm``, ``p90_mm``, ``pa_mpjpe_mm`` (per-frame similarity alignment) and
        ``offset_mm`` (mean of ours - reference, x y z) over ``joints``; ``per_joint_mm`` (the
        MPJPE of each of the 26, by name). None where nothing is compared.
    """
    a = np.asarray(ours, dtype=np.float64)
    b = np.asarray(reference, dtype=np.float64)
    check_shape("ours", a, (None, N_JOINTS, 3))
    check_shape("reference", b, a.shape)
    idx = list(range(N_JOINTS)) if joints is None else [int(j) for j in joints]
    if not idx or not all(0 <= j < N_JOINTS for j in idx):
        raise ParameterError(f"joints {joints}: give indices of the 26 joints")
    err = joint_errors_mm(a[:, idx], b[:, idx])
    ok = np.isfinite(err)
    diff = (a[:, idx] - b[:, idx])[ok] * 1000.0
    per_joint = mpjpe(a, b, axis="joint") if len(a) else np.full(N_JOINTS, np.nan)
    return {
        "pairs": int(ok.sum()),
        "frames": int(ok.any(axis=1).sum()),
        "mpjpe_mm": _mm(mpjpe(a[:, idx], b[:, idx])) if ok.any() else None,
        "median_mm": _mm(float(np.median(err[ok]))) if ok.any() else None,
        "p90_mm": _mm(float(np.percentile(err[ok], 90))) if ok.any() else None,
        "pa_mpjpe_mm": _mm(pa_mpjpe(a[:, idx], b[:, idx])) if ok.any() else None,
        "offset_mm": [_mm(v) for v in diff.mean(axis=0)] if len(diff) else None,
        "per_joint_mm": {name: _mm(v) for name, v in zip(JOINT_NAMES, per_joint, strict=True)},
    }
