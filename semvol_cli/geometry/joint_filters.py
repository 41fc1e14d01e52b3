"""Temporal clean-up of joint trajectories: gap filling, low-pass filters and jitter (pure numpy/scipy).

Every function takes a ``(T, J, 3)`` array of joint positions (metres; NaN where a joint is
missing in a frame) and works on each coordinate's track on its own:

* :func:`fill_gaps` interpolates the missing frames of a track between its known ones, only across
  gaps of at most ``max_gap`` frames (Pose2Sim's ``interp_if_gap_smaller_than``), linearly or with
  a cubic spline through all the known frames;
* :func:`butterworth` is the zero-phase Butterworth low-pass of Pose2Sim (``scipy.signal.filtfilt``
  of a design of half the order, so that the forward and backward passes together have the order
  asked for and no lag), applied to each run of known frames separately;
* :func:`one_euro` is the one-euro filter (Casiez, Roussel & Vogel, CHI 2012): a first-order
  low-pass whose cut-off rises with the speed, so slow motion is smoothed and fast motion lags
  little; causal, restarted after each gap;
* :func:`jitter` is the median second difference of the tracks, the figure quoted for both.
"""

from __future__ import annotations

import numpy as np

from semvol_cli.errors import ParameterError, check_shape

__all__ = ["INTERPOLATIONS", "butterworth", "fill_gaps", "jitter", "one_euro", "runs"]

#: ``method`` choices of :func:`fill_gaps`
INTERPOLATIONS = ("linear", "cubic")


def runs(present: np.ndarray) -> list[tuple[int, int]]:
    """``[start, stop)`` of each run of True in a ``(T,)`` boolean array."""
    p = np.concatenate([[False], np.asarray(present, dtype=bool), [False]])
    edges = np.flatnonzero(p[1:] != p[:-1])
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _tracks(joints: np.ndarray) -> np.ndarray:
    joints = np.asarray(joints, dtype=np.float64)
    check_shape("joints", joints, (None, None, 3))
    return joints


def fill_gaps(joints: np.ndarray, max_gap: int | None = None, *, method: str = "linear",
              hold_edges: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Interpolate the missing frames of every coordinate track.

    Parameters
    ----------
    joints : (T, J, 3) ndarray
        Positions; NaN where missing.
    max_gap : int, optional
        Fill only gaps of at most this many consecutive frames (all gaps when None).
    method : {"linear", "cubic"}
        Straight lines between the gap's two neighbours, or the cubic spline through every known
        frame of the track (a track with fewer than 4 known frames is filled linearly).
    hold_edges : bool
        Also fill the frames before the first and after the last known one with those values
        (subject to ``max_gap``); by default only gaps between two known frames are filled.

    Returns
    -------
    filled : (T, J, 3) ndarray
    was_filled : (T, J) bool ndarray
        The joint-frames filled (all three coordinates of a joint go missing together).
    """
    joints = _tracks(joints)
    if method not in INTERPOLATIONS:
        raise ParameterError(f"interpolation {method!r}: choose {' or '.join(INTERPOLATIONS)}")
    if max_gap is not None and max_gap < 0:
        raise ParameterError(f"the largest gap to fill must be >= 0 frames, got {max_gap}")
    out = joints.copy()
    flat = out.reshape(out.shape[0], -1)
    t = np.arange(flat.shape[0])
    for k in range(flat.shape[1]):
        ok = np.isfinite(flat[:, k])
        if not ok.any() or ok.all():
            continue
        fill = np.zeros_like(ok)
        for a, b in runs(~ok):
            inner = a > 0 and b < len(ok)
            if (inner or hold_edges) and (max_gap is None or b - a <= max_gap):
                fill[a:b] = True
        if not fill.any():
            continue
        if method == "cubic" and ok.sum() >= 4:
            from scipy.interpolate import CubicSpline  # scipy.interpolate and .signal take ~0.5 s each to import

            values = CubicSpline(t[ok], flat[ok, k])(t[fill])
            edge = (t[fill] < t[ok][0]) | (t[fill] > t[ok][-1])  # no extrapolation: edges are held
            values[edge] = np.interp(t[fill][edge], t[ok], flat[ok, k])
        else:
            values = np.interp(t[fill], t[ok], flat[ok, k])
        flat[fill, k] = values
    was_filled = np.isfinite(out).all(-1) & ~np.isfinite(joints).all(-1)
    return out, was_filled


def _check_rate(fps: float, cutoff_hz: float, what: str) -> None:
    if not (np.isfinite(fps) and fps > 0):
        raise ParameterError(f"{what}: the frame rate must be a positive number of frames per second, got {fps}")
    if not (np.isfinite(cutoff_hz) and 0 < cutoff_hz < fps / 2):
        raise ParameterError(f"{what}: the cut-off {cutoff_hz:g} Hz must lie between 0 and half the frame rate "
                             f"({fps / 2:g} Hz)")


def butterworth(joints: np.ndarray, *, fps: float, cutoff_hz: float, order: int = 4) -> tuple[np.ndarray, int]:
    """Zero-phase Butterworth low-pass of every coordinate track, run by run of known frames.

    Parameters
    ----------
    joints : (T, J, 3) ndarray
        Positions; NaN where missing (fill short gaps first with :func:`fill_gaps`).
    fps : float
        Frame rate, frames per second.
    cutoff_hz : float
        Cut-off frequency, Hz (below ``fps / 2``).
    order : int
        Order of the forward-backward filter, even (a design of ``order / 2`` run both ways, as
        Pose2Sim does; Pose2Sim's default is 4).

    Returns
    -------
    filtered : (T, J, 3) ndarray
    short : int
        Runs of known frames too short to filter (``<= 3 (order/2 + 1)`` frames), left as they were.
    """
    from scipy.signal import butter, filtfilt

    joints = _tracks(joints)
    _check_rate(fps, cutoff_hz, "butterworth")
    if order < 2 or order % 2:
        raise ParameterError(f"butterworth: the order must be an even number >= 2, got {order}")
    b, a = butter(order // 2, cutoff_hz / (fps / 2), btype="low")
    pad = 3 * max(len(a), len(b))
    out = joints.copy()
    flat = out.reshape(out.shape[0], -1)
    short = 0
    for k in range(flat.shape[1]):
        for s0, s1 in runs(np.isfinite(flat[:, k])):
            if s1 - s0 <= pad:
                short += 1
                continue
            flat[s0:s1, k] = filtfilt(b, a, flat[s0:s1, k])
    return out, short


def _alpha(cutoff: np.ndarray | float, fps: float) -> np.ndarray:
    tau = 1.0 / (2 * np.pi * np.asarray(cutoff))
    return 1.0 / (1.0 + tau * fps)


def one_euro(joints: np.ndarray, *, fps: float, min_cutoff_hz: float = 1.0, beta: float = 0.5,
             d_cutoff_hz: float = 1.0) -> np.ndarray:
    """One-euro filter of every coordinate track (causal; restarted after each missing frame).

    Parameters
    ----------
    joints : (T, J, 3) ndarray
        Positions in metres; NaN where missing.
    fps : float
        Frame rate, frames per second.
    min_cutoff_hz : float
        Cut-off at rest, Hz (lower: smoother, more lag).
    beta : float
        Growth of the cut-off with speed, Hz per (m/s) (higher: less lag in fast motion).
    d_cutoff_hz : float
        Cut-off of the speed estimate, Hz.

    Returns
    -------
    (T, J, 3) ndarray
    """
    joints = _tracks(joints)
    _check_rate(fps, min_cutoff_hz, "one-euro")
    _check_rate(fps, d_cutoff_hz, "one-euro speed")
    if not (np.isfinite(beta) and beta >= 0):
        raise ParameterError(f"one-euro: beta must be >= 0, got {beta}")
    out = np.full_like(joints, np.nan)
    prev = np.full(joints.shape[1:], np.nan)
    speed = np.zeros(joints.shape[1:])
    a_d = _alpha(d_cutoff_hz, fps)
    for t, x in enumerate(joints):
        known = np.isfinite(x) & np.isfinite(prev)
        new = np.isfinite(x) & ~np.isfinite(prev)
        dx = np.where(known, (x - np.where(known, prev, 0.0)) * fps, 0.0)
        speed = np.where(known, a_d * dx + (1 - a_d) * speed, 0.0)
        a = _alpha(min_cutoff_hz + beta * np.abs(speed), fps)
        out[t] = np.where(known, a * x + (1 - a) * np.where(known, prev, 0.0), np.where(new, x, np.nan))
        prev = out[t]
    return out


def jitter(joints: np.ndarray) -> float:
    """Median over joints and frames of ``|x[t+1] - 2 x[t] + x[t-1]|`` (metres), NaN if none."""
    joints = _tracks(joints)
    if joints.shape[0] < 3:
        return float("nan")
    d2 = np.linalg.norm(joints[2:] - 2 * joints[1:-1] + joints[:-2], axis=-1)
    d2 = d2[np.isfinite(d2)]
    return float(np.median(d2)) if d2.size else float("nan")
