"""3D pose metrics: MPJPE, PA-MPJPE and PCK (pure numpy).

Conventions, shared by every function here:

* poses are ``(T, J, 3)`` arrays of world positions (metres by default; ``unit_m`` is the size of
  one input unit in metres), errors are returned in **millimetres**;
* a joint is *missing* where any of its three coordinates is not finite (NaN);
* MPJPE and PA-MPJPE average the Euclidean errors of the (frame, joint) pairs where both the
  prediction and the truth exist, and are NaN where no pair exists (never a warning);
* PCK counts the joints whose truth exists; a missing prediction of such a joint counts as
  incorrect; a joint is correct when its error is at most the threshold (``<=``).

PA-MPJPE aligns each predicted frame to its truth with the similarity transform (rotation,
translation and one isotropic scale; reflections excluded) that minimises the squared error over
the joints present in both (Umeyama 1991), then measures MPJPE. A frame with fewer than three
such joints, or whose predicted joints coincide, has no alignment and gives NaN.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from semvol_cli.errors import ParameterError, ShapeError, check_shape

__all__ = [
    "DEFAULT_PCK_MM",
    "PoseSummary",
    "joint_errors_mm",
    "mpjpe",
    "pa_joint_errors_mm",
    "pa_mpjpe",
    "pck",
    "procrustes_align",
    "summarize_pose",
]

#: PCK thresholds (mm) reported by default
DEFAULT_PCK_MM: tuple[float, ...] = (50.0, 100.0, 150.0)

Axis = Literal["frame", "joint"] | None
_AXES = {None: None, "frame": 1, "joint": 0}


def _pair(pred: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(pred, dtype=np.float64)
    t = np.asarray(truth, dtype=np.float64)
    check_shape("pred", p, (None, None, 3))
    check_shape("truth", t, p.shape)
    return p, t


def _axis(axis: Axis) -> int | None:
    if axis not in _AXES:
        raise ParameterError(f"axis {axis!r}: choose None, 'frame' or 'joint'")
    return _AXES[axis]


def _present(x: np.ndarray) -> np.ndarray:
    """``(T, J)`` True where all three coordinates are finite."""
    return np.isfinite(x).all(axis=-1)


def _nanmean(values: np.ndarray, axis: int | None) -> np.ndarray | float:
    """Mean of the finite entries along ``axis`` (NaN where there are none), without warnings."""
    ok = np.isfinite(values)
    total = np.where(ok, values, 0.0).sum(axis=axis)
    count = ok.sum(axis=axis)
    out = np.divide(total, count, out=np.full(np.shape(total), np.nan), where=count > 0)
    return float(out) if axis is None else out


def joint_errors_mm(pred: np.ndarray, truth: np.ndarray, *, unit_m: float = 1.0) -> np.ndarray:
    """Euclidean error of every joint of every frame.

    Parameters
    ----------
    pred, truth : (T, J, 3) ndarray
        Predicted and true joint positions, in units of ``unit_m`` metres (metres by default).
    unit_m : float
        Size of one input unit in metres (0.001 for millimetre inputs).

    Returns
    -------
    (T, J) float64 ndarray
        Errors in millimetres; NaN where the prediction or the truth is missing.
    """
    p, t = _pair(pred, truth)
    err = np.linalg.norm(p - t, axis=-1) * (unit_m * 1000.0)
    err[~(_present(p) & _present(t))] = np.nan
    return err


def mpjpe(pred: np.ndarray, truth: np.ndarray, *, axis: Axis = None, unit_m: float = 1.0) -> np.ndarray | float:
    """Mean per-joint position error (MPJPE), millimetres.

    Parameters
    ----------
    pred, truth : (T, J, 3) ndarray
        Joint positions in units of ``unit_m`` metres.
    axis : None, "frame" or "joint"
        ``None``: one number over every (frame, joint) pair present in both; ``"frame"``: a
        ``(T,)`` array, the mean over the joints of each frame; ``"joint"``: a ``(J,)`` array, the
        mean over the frames of each joint.
    unit_m : float

    Returns
    -------
    float or ndarray
        NaN where no pair is present.
    """
    return _nanmean(joint_errors_mm(pred, truth, unit_m=unit_m), _axis(axis))


def procrustes_align(pred: np.ndarray, truth: np.ndarray, *, scale: bool = True) -> np.ndarray:
    """Align every predicted frame to its truth by a similarity transform.

    For each frame, the rotation ``R`` (``det R = +1``: no reflection), translation ``c`` and scale
    ``s`` (1 when ``scale`` is False) minimising ``sum_j |s R p_j + c - t_j|^2`` over the joints
    present in both are found in closed form (Umeyama 1991) and applied to all the predicted
    joints of the frame.

    Parameters
    ----------
    pred, truth : (T, J, 3) ndarray
        Joint positions in any one unit.
    scale : bool
        Fit the scale as well (PA-MPJPE does).

    Returns
    -------
    (T, J, 3) float64 ndarray
        The aligned prediction, in the unit of the inputs; a frame with fewer than three joints
        present in both, or with coincident predicted joints, is all NaN.
    """
    p, t = _pair(pred, truth)
    w = (_present(p) & _present(t)).astype(np.float64)[..., None]  # (T, J, 1)
    n = w.sum(axis=1)  # (T, 1)
    safe_n = np.maximum(n, 1.0)
    p0 = np.where(w > 0, p, 0.0)
    t0 = np.where(w > 0, t, 0.0)
    mu_p = p0.sum(axis=1) / safe_n  # (T, 3)
    mu_t = t0.sum(axis=1) / safe_n
    x = (p0 - mu_p[:, None]) * w
    y = (t0 - mu_t[:, None]) * w
    h = np.einsum("tji,tjk->tik", x, y)  # (T, 3, 3) = X^T Y
    u, sv, vt = np.linalg.svd(h)
    v = np.swapaxes(vt, 1, 2)
    ut = np.swapaxes(u, 1, 2)
    d = np.sign(np.linalg.det(v @ ut))
    d[d == 0] = 1.0
    dmat = np.zeros_like(h)
    dmat[:, 0, 0] = 1.0
    dmat[:, 1, 1] = 1.0
    dmat[:, 2, 2] = d
    rot = v @ dmat @ ut  # maps centred pred onto centred truth
    var_p = (x**2).sum(axis=(1, 2))
    # coincident predicted joints: no rotation or scale can be fitted (tolerance relative to the positions)
    ok = (n[:, 0] >= 3) & (var_p > 1e-20 * np.maximum(1.0, n[:, 0] * (mu_p**2).sum(axis=1)))
    if scale:
        s = np.divide((sv * np.diagonal(dmat, axis1=1, axis2=2)).sum(axis=1), var_p,
                      out=np.ones_like(var_p), where=var_p > 0)
    else:
        s = np.ones_like(var_p)
    aligned = s[:, None, None] * np.einsum("tik,tjk->tji", rot, p - mu_p[:, None]) + mu_t[:, None]
    aligned[~ok] = np.nan
    return aligned


def pa_joint_errors_mm(pred: np.ndarray, truth: np.ndarray, *, unit_m: float = 1.0) -> np.ndarray:
    """Per-joint errors after per-frame similarity alignment (:func:`procrustes_align`).

    Returns
    -------
    (T, J) float64 ndarray
        Millimetres; NaN where a joint is missing or its frame has no alignment.
    """
    p, t = _pair(pred, truth)
    return joint_errors_mm(procrustes_align(p, t), t, unit_m=unit_m)


def pa_mpjpe(pred: np.ndarray, truth: np.ndarray, *, axis: Axis = None, unit_m: float = 1.0) -> np.ndarray | float:
    """Procrustes-aligned MPJPE (PA-MPJPE), millimetres; ``axis`` as :func:`mpjpe`."""
    return _nanmean(pa_joint_errors_mm(pred, truth, unit_m=unit_m), _axis(axis))


def _thresholds(thresholds_mm: Sequence[float]) -> np.ndarray:
    th = np.asarray(list(thresholds_mm), dtype=np.float64).reshape(-1)
    if th.size == 0 or not np.all(np.isfinite(th)) or np.any(th <= 0):
        raise ParameterError(f"PCK thresholds must be positive millimetres, got {list(thresholds_mm)}")
    return th


def _pck_from_errors(errors: np.ndarray, counted: np.ndarray, th: np.ndarray, axis: int | None) -> np.ndarray:
    correct = counted[None] & (np.nan_to_num(errors, nan=np.inf)[None] <= th.reshape(-1, 1, 1))  # (K, T, J)
    ax = None if axis is None else axis + 1
    num = correct.sum(axis=(1, 2) if ax is None else ax)
    den = counted.sum(axis=axis)
    den = np.broadcast_to(den, num.shape)
    return np.divide(num, den, out=np.full(num.shape, np.nan), where=den > 0)


def pck(pred: np.ndarray, truth: np.ndarray, *, thresholds_mm: Sequence[float] = DEFAULT_PCK_MM, axis: Axis = None,
        unit_m: float = 1.0) -> np.ndarray:
    """Percentage of correct keypoints at fixed distances.

    Parameters
    ----------
    pred, truth : (T, J, 3) ndarray
        Joint positions in units of ``unit_m`` metres.
    thresholds_mm : sequence of float
        Distances in millimetres (50, 100, 150 by default).
    axis : None, "frame" or "joint"
        As :func:`mpjpe`.
    unit_m : float

    Returns
    -------
    (K,), (K, T) or (K, J) float64 ndarray
        Fraction (0-1) of the joints with a known truth whose prediction lies within each
        threshold (a missing prediction is incorrect); NaN where no truth is known.
    """
    p, t = _pair(pred, truth)
    errors = joint_errors_mm(p, t, unit_m=unit_m)
    return _pck_from_errors(errors, _present(t), _thresholds(thresholds_mm), _axis(axis))


@dataclass(frozen=True, kw_only=True)
class PoseSummary:
    """Errors of a prediction against its truth, with every aggregate derived from them.

    Attributes
    ----------
    thresholds_mm : tuple of float
        PCK thresholds, millimetres.
    errors_mm : (T, J) ndarray
        :func:`joint_errors_mm`.
    pa_errors_mm : (T, J) ndarray
        :func:`pa_joint_errors_mm`.
    counted : (T, J) bool ndarray
        Joints whose truth is known (the PCK denominator).
    """

    thresholds_mm: tuple[float, ...]
    errors_mm: np.ndarray
    pa_errors_mm: np.ndarray
    counted: np.ndarray

    def __post_init__(self) -> None:
        check_shape("pa_errors_mm", self.pa_errors_mm, self.errors_mm.shape)
        check_shape("counted", self.counted, self.errors_mm.shape)

    @property
    def frames(self) -> int:
        return int(self.errors_mm.shape[0])

    def mpjpe(self, axis: Axis = None) -> np.ndarray | float:
        """MPJPE in mm (``axis`` as :func:`mpjpe`)."""
        return _nanmean(self.errors_mm, _axis(axis))

    def pa_mpjpe(self, axis: Axis = None) -> np.ndarray | float:
        """PA-MPJPE in mm."""
        return _nanmean(self.pa_errors_mm, _axis(axis))

    def pck(self, axis: Axis = None) -> np.ndarray:
        """PCK fractions, ``(K,)``, ``(K, T)`` or ``(K, J)``."""
        return _pck_from_errors(self.errors_mm, self.counted, np.asarray(self.thresholds_mm), _axis(axis))

    def to_dict(self, joint_names: Sequence[str]) -> dict[str, Any]:
        """Overall, per-joint and per-frame aggregates as plain Python (NaN stays NaN).

        ``pck`` values are fractions keyed by the threshold in mm (``"50"``).
        """
        if len(joint_names) != self.errors_mm.shape[1]:
            raise ShapeError(f"joint_names: expected {self.errors_mm.shape[1]} names, got {len(joint_names)}")
        keys = [f"{t:g}" for t in self.thresholds_mm]
        pk, pkj, pkf = self.pck(), self.pck("joint"), self.pck("frame")
        mj, pj = self.mpjpe("joint"), self.pa_mpjpe("joint")
        return {
            "frames": self.frames,
            "joints_scored": int(np.isfinite(self.errors_mm).sum()),
            "joints_with_truth": int(self.counted.sum()),
            "mpjpe_mm": self.mpjpe(),
            "pa_mpjpe_mm": self.pa_mpjpe(),
            "pck": {k: float(v) for k, v in zip(keys, pk, strict=True)},
            "per_joint": {name: {"mpjpe_mm": float(mj[j]), "pa_mpjpe_mm": float(pj[j]),
                                 "pck": {k: float(pkj[i, j]) for i, k in enumerate(keys)}}
                          for j, name in enumerate(joint_names)},
            "per_frame": {"mpjpe_mm": [float(v) for v in self.mpjpe("frame")],
                          "pa_mpjpe_mm": [float(v) for v in self.pa_mpjpe("frame")],
                          "pck": {k: [float(v) for v in pkf[i]] for i, k in enumerate(keys)}},
        }

    @classmethod
    def concatenate(cls, parts: Sequence[PoseSummary]) -> PoseSummary:
        """The summary of all the frames of several summaries pooled (same thresholds)."""
        if not parts:
            raise ParameterError("concatenate needs at least one pose summary")
        th = parts[0].thresholds_mm
        if any(p.thresholds_mm != th for p in parts):
            raise ParameterError("pose summaries with different PCK thresholds cannot be pooled")
        return cls(thresholds_mm=th, errors_mm=np.concatenate([p.errors_mm for p in parts]),
                   pa_errors_mm=np.concatenate([p.pa_errors_mm for p in parts]),
                   counted=np.concatenate([p.counted for p in parts]))


def summarize_pose(pred: np.ndarray, truth: np.ndarray, *, thresholds_mm: Sequence[float] = DEFAULT_PCK_MM,
                   unit_m: float = 1.0) -> PoseSummary:
    """Per-joint errors, aligned errors and PCK counts of a sequence (:class:`PoseSummary`).

    Parameters
    ----------
    pred, truth : (T, J, 3) ndarray
        Joint positions in units of ``unit_m`` metres; pass only the frames to be scored.
    thresholds_mm : sequence of float
    unit_m : float
    """
    p, t = _pair(pred, truth)
    th = _thresholds(thresholds_mm)
    return PoseSummary(thresholds_mm=tuple(float(x) for x in th), errors_mm=joint_errors_mm(p, t, unit_m=unit_m),
                       pa_errors_mm=pa_joint_errors_mm(p, t, unit_m=unit_m), counted=_present(t))
