"""Sanity bounds on triangulated joints: reprojection error, the capture volume and bone lengths
(pure numpy).

Each ``reject_*`` function takes joints ``(T, J, 3)`` (metres, NaN where missing) and returns the
joints with the rejected joint-frames set to NaN and a ``(T, J)`` mask of those it rejected, so a
caller can count them and fill them again (:func:`~semvol_cli.geometry.joint_filters.fill_gaps`).

* :func:`reject_reprojection`: a joint whose reprojection error exceeds a bound in one of the views
  it was triangulated from, or that lies behind one of them;
* :func:`capture_volume` / :func:`reject_outside`: the room, as an axis-aligned box around the
  cameras and where they look (:func:`~semvol_cli.geometry.sanity.rig_target`), or given;
* :func:`reject_bones`: every bone's length is compared with its median over the take, and in a
  frame where a bone is longer or shorter than the median by more than a factor, the joint of the
  bone that is shared with most other bad bones goes (a wrong wrist makes the forearm and the hand
  bad, so the wrist is rejected, not the elbow).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from semvol_cli.errors import ParameterError, check_shape
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.sanity import axis_crossings, rig_target

__all__ = ["CaptureVolume", "bone_lengths", "capture_volume", "parse_volume", "reject_bones", "reject_outside",
           "reject_reprojection"]

#: how far around the place the cameras look at a person may reach, metres (arms up: about 2.3 m)
REACH_M = 1.5


@dataclass(frozen=True, kw_only=True)
class CaptureVolume:
    """An axis-aligned box of the world frame, metres.

    Attributes
    ----------
    low, high : (3,) tuple of float
        The smallest and largest x, y, z inside.
    """

    low: tuple[float, float, float]
    high: tuple[float, float, float]

    def __post_init__(self) -> None:
        if len(self.low) != 3 or len(self.high) != 3 or not all(
                np.isfinite(a) and np.isfinite(b) and a < b for a, b in zip(self.low, self.high, strict=True)):
            raise ParameterError(f"capture volume {self.low}..{self.high}: give finite bounds with low < high on "
                                 "each axis")

    def contains(self, points: np.ndarray) -> np.ndarray:
        """``(...,)`` bool: which of the ``(..., 3)`` points lie inside (NaN: False)."""
        p = np.asarray(points, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            return np.all((p >= np.asarray(self.low)) & (p <= np.asarray(self.high)), axis=-1)

    def describe(self) -> str:
        return ", ".join(f"{ax} {a:.2f}..{b:.2f}" for ax, a, b in zip("xyz", self.low, self.high, strict=True)) + " m"


def capture_volume(cameras: Sequence[Camera], *, margin_m: float = 0.5) -> CaptureVolume | None:
    """The room of a rig: the box holding every camera centre and the points within
    :data:`REACH_M` of where the cameras look together, grown by ``margin_m`` on every side.

    Parameters
    ----------
    cameras : sequence of Camera
        At least two.
    margin_m : float
        Metres added on every side.

    Returns
    -------
    CaptureVolume or None
        None when no two optical axes meet in front of their cameras (a stereo pair looking the same
        way): where the subject stands along them is then not known from the calibration.
    """
    cams = list(cameras)
    if len(cams) < 2 or not margin_m >= 0:
        raise ParameterError(f"capture volume: need 2 cameras and a margin >= 0 m (got {len(cams)}, {margin_m})")
    if not axis_crossings(cams):
        return None
    target = rig_target(cams)
    points = np.stack([c.center for c in cams] + [target - REACH_M, target + REACH_M])
    low, high = points.min(axis=0) - margin_m, points.max(axis=0) + margin_m
    return CaptureVolume(low=tuple(map(float, low)), high=tuple(map(float, high)))


def parse_volume(text: str) -> CaptureVolume:
    """``"XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX"`` (metres) -> CaptureVolume."""
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 6:
        raise ParameterError(f"volume={text!r}: give auto, none or XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX in metres", "volume")
    return CaptureVolume(low=(v[0], v[2], v[4]), high=(v[1], v[3], v[5]))


def _joints(joints: np.ndarray) -> np.ndarray:
    joints = np.asarray(joints, dtype=np.float64)
    check_shape("joints", joints, (None, None, 3))
    return joints


def _drop(joints: np.ndarray, bad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    bad = bad & np.isfinite(joints).all(-1)
    return np.where(bad[..., None], np.nan, joints), bad


def reject_reprojection(joints: np.ndarray, errors: np.ndarray, max_px: float | None = None,
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Reject joints behind a camera they were seen from, or reprojected beyond ``max_px``.

    Parameters
    ----------
    joints : (T, J, 3) ndarray
    errors : (T, C, J) ndarray
        Reprojection error in each view a joint was triangulated from, pixels (NaN: view not used;
        ``inf``: the point is behind that camera).
    max_px : float, optional
        Largest error allowed in any of those views; None: only points behind a camera go.
    """
    joints = _joints(joints)
    errors = np.asarray(errors, dtype=np.float64)
    check_shape("errors", errors, (joints.shape[0], None, joints.shape[1]))
    if max_px is not None and not max_px > 0:
        raise ParameterError(f"max_px={max_px}: give a reprojection error in pixels > 0", "max_px")
    worst = np.max(np.where(np.isnan(errors), -1.0, errors), axis=1)
    return _drop(joints, np.isinf(worst) | (worst > (np.inf if max_px is None else max_px)))


def reject_outside(joints: np.ndarray, volume: CaptureVolume) -> tuple[np.ndarray, np.ndarray]:
    """Reject the joints outside ``volume``."""
    joints = _joints(joints)
    return _drop(joints, ~volume.contains(joints))


def bone_lengths(joints: np.ndarray, bones: Sequence[tuple[int, int]]) -> np.ndarray:
    """``(T, B)`` length of each (parent, child) bone in each frame, metres (NaN where one end is)."""
    joints = _joints(joints)
    b = np.asarray(bones, dtype=np.int64).reshape(-1, 2)
    return np.linalg.norm(joints[:, b[:, 1]] - joints[:, b[:, 0]], axis=-1)


def reject_bones(joints: np.ndarray, bones: Sequence[tuple[int, int]], factor: float,
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Reject joints that make a bone longer or shorter than its median over the take by more than
    ``factor`` (module notes).

    Parameters
    ----------
    joints : (T, J, 3) ndarray
    bones : sequence of (parent, child) joint indices
    factor : float
        > 1: a bone of length ``L`` is bad where ``L > factor * median`` or ``L < median / factor``.
    """
    joints = _joints(joints)
    if not (np.isfinite(factor) and factor > 1):
        raise ParameterError(f"factor={factor}: give a factor > 1 (e.g. 1.5)", "factor")
    b = np.asarray(bones, dtype=np.int64).reshape(-1, 2)
    lengths = bone_lengths(joints, b)
    known = np.isfinite(lengths)
    median = np.array([np.median(lengths[known[:, i], i]) if known[:, i].any() else np.nan for i in range(len(b))])
    out = joints.copy()
    rejected = np.zeros(joints.shape[:2], dtype=bool)
    for _ in range(joints.shape[1]):
        lengths = bone_lengths(out, b)
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = lengths / median
            bad = (ratio > factor) | (ratio < 1.0 / factor)
        if not bad.any():
            break
        votes = np.zeros(joints.shape[:2])
        for end in (0, 1):
            frame_of, bone_of = np.nonzero(bad)
            np.add.at(votes, (frame_of, b[bone_of, end]), 1.0 + 0.5 * end)  # a lone bad bone: its child
        worst = np.argmax(votes, axis=1)
        frames = np.flatnonzero(votes.max(axis=1) > 0)
        out[frames, worst[frames]] = np.nan
        rejected[frames, worst[frames]] = True
    return out, rejected
