"""What ``semvol triangulate`` does to its joints after the triangulation, in order (all optional
but the first two, which only remove joints that cannot be right):

1. a joint behind a camera it was triangulated from, or (``--max-error-px``) reprojected further
   than a bound in one of those views, is rejected;
2. a joint outside the capture volume (``--volume``: by default a box around the cameras and where
   they look, :func:`~semvol_cli.geometry.joint_bounds.capture_volume`) is rejected;
3. (``--bone-factor``) a joint that makes a bone longer or shorter than the bone's median over the
   take by more than the factor is rejected;
4. (``--fill-gaps N``) gaps of at most N frames are interpolated;
5. (``--filter``) the tracks are low-passed: the zero-phase Butterworth of Pose2Sim or the one-euro
   filter; a joint the filter moves out of the volume is rejected again.

Every step's count is returned (and logged by the caller) so a user sees what was changed.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from semvol_cli.errors import ConfigError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.joint_bounds import (
    CaptureVolume,
    capture_volume,
    parse_volume,
    reject_bones,
    reject_outside,
    reject_reprojection,
)
from semvol_cli.geometry.joint_filters import INTERPOLATIONS, butterworth, fill_gaps, jitter, one_euro
from semvol_cli.joints import BONES26

__all__ = ["FILTERS", "CleanupConfig", "clean_joints"]

log = logging.getLogger(__name__)

#: ``--filter`` choices
FILTERS = ("none", "butterworth", "one-euro")


@dataclass(frozen=True, kw_only=True)
class CleanupConfig:
    """The clean-up of triangulated joints (module notes); the defaults change nothing a
    triangulation could have got right.

    Attributes
    ----------
    max_error_px : float, optional
        Largest reprojection error of a joint in any view it was triangulated from, pixels.
    volume : str
        ``"auto"`` (from the cameras), ``"none"`` or ``"XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX"`` metres.
    volume_margin_m : float
        Margin of the ``auto`` volume, metres.
    bone_factor : float, optional
        Factor (> 1) by which a bone may differ from its median length over the take.
    fill_gaps : int
        Largest gap to interpolate, frames (0: none).
    interpolation : {"linear", "cubic"}
    filter : {"none", "butterworth", "one-euro"}
    cutoff_hz : float
        Butterworth cut-off, Hz (Pose2Sim's default: 6).
    order : int
        Butterworth order of the forward-backward pass (Pose2Sim's default: 4).
    min_cutoff_hz, beta : float
        One-euro cut-off at rest (Hz) and its growth with speed (Hz per m/s).
    fps : float, optional
        Frame rate; needed by the filters.
    """

    max_error_px: float | None = None
    volume: str = "auto"
    volume_margin_m: float = 0.5
    bone_factor: float | None = None
    fill_gaps: int = 0
    interpolation: str = "linear"
    filter: str = "none"
    cutoff_hz: float = 6.0
    order: int = 4
    min_cutoff_hz: float = 1.0
    beta: float = 0.5
    fps: float | None = None

    def __post_init__(self) -> None:
        if self.filter not in FILTERS:
            raise ConfigError(f"--filter {self.filter!r}: choose {', '.join(FILTERS)}")
        if self.interpolation not in INTERPOLATIONS:
            raise ConfigError(f"--interpolation {self.interpolation!r}: choose {' or '.join(INTERPOLATIONS)}")
        if self.fill_gaps < 0:
            raise ConfigError(f"--fill-gaps {self.fill_gaps}: give a number of frames >= 0")
        if self.max_error_px is not None and not (math.isfinite(self.max_error_px) and self.max_error_px > 0):
            raise ConfigError(f"--max-error-px {self.max_error_px}: give a reprojection error in pixels > 0")
        if self.bone_factor is not None and not (math.isfinite(self.bone_factor) and self.bone_factor > 1):
            raise ConfigError(f"--bone-factor {self.bone_factor}: give a factor > 1 (e.g. 1.5)")
        if not (math.isfinite(self.volume_margin_m) and self.volume_margin_m >= 0):
            raise ConfigError(f"--volume-margin {self.volume_margin_m}: give metres >= 0")
        if self.volume not in ("auto", "none"):
            parse_volume(self.volume)
        if self.filter != "none" and not (self.fps is not None and math.isfinite(self.fps) and self.fps > 0):
            raise ConfigError(f"--filter {self.filter} needs the take's frame rate: pass --fps (the capture "
                              "records none)")

    def room(self, cameras: Sequence[Camera]) -> CaptureVolume | None:
        """The capture volume this config asks for, for ``cameras`` (None: no bound; also for ``auto``
        when the cameras' axes do not meet, :func:`~semvol_cli.geometry.joint_bounds.capture_volume`)."""
        if self.volume == "none":
            return None
        if self.volume == "auto":
            return capture_volume(cameras, margin_m=self.volume_margin_m)
        return parse_volume(self.volume)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _filtered(joints: np.ndarray, config: CleanupConfig) -> tuple[np.ndarray, int]:
    fps = float(config.fps or 0)
    if config.filter == "butterworth":
        return butterworth(joints, fps=fps, cutoff_hz=config.cutoff_hz, order=config.order)
    if config.filter == "one-euro":
        return one_euro(joints, fps=fps, min_cutoff_hz=config.min_cutoff_hz, beta=config.beta), 0
    return joints, 0


def _mm(metres: float) -> float | None:
    return round(1000 * metres, 3) if math.isfinite(metres) else None


def clean_joints(joints: np.ndarray, errors: np.ndarray, cameras: Sequence[Camera], config: CleanupConfig,
                 ) -> tuple[np.ndarray, dict[str, Any]]:
    """Apply the clean-up steps (module notes) to triangulated joints.

    Parameters
    ----------
    joints : (T, 26, 3) ndarray
        Triangulated joints, metres; NaN where missing.
    errors : (T, C, 26) ndarray
        Reprojection errors of the views used, pixels (NaN: view not used).
    cameras : sequence of Camera
        The ``C`` cameras.
    config : CleanupConfig

    Returns
    -------
    joints : (T, 26, 3) ndarray
    report : dict
        Joint-frames rejected by each bound, filled, and the jitter before and after (mm).
    """
    room = config.room(cameras)
    if room is None and config.volume == "auto":
        log.warning("the cameras' optical axes do not meet in front of them: no capture-volume bound; pass "
                    "--volume XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX to set one")
    before = float(np.isfinite(joints).all(-1).sum())
    out, reproj = reject_reprojection(joints, errors, config.max_error_px)
    report: dict[str, Any] = {"joint_frames_in": int(before), "rejected_reprojection": int(reproj.sum()),
                              "volume": None if room is None else {"low": room.low, "high": room.high}}
    outside = np.zeros(out.shape[:2], dtype=bool)
    if room is not None:
        out, outside = reject_outside(out, room)
    report["rejected_outside_volume"] = int(outside.sum())
    if outside.any():
        log.warning("%d joint-frame(s) outside the capture volume (%s) rejected; if the subject is there, pass "
                    "--volume none or a larger box", int(outside.sum()), room.describe())
    bones = np.zeros(out.shape[:2], dtype=bool)
    if config.bone_factor is not None:
        out, bones = reject_bones(out, BONES26, config.bone_factor)
    report["rejected_bone_length"] = int(bones.sum())
    filled = np.zeros(out.shape[:2], dtype=bool)
    if config.fill_gaps:
        out, filled = fill_gaps(out, config.fill_gaps, method=config.interpolation)
    report["filled"] = int(filled.sum())
    report["jitter_before_mm"] = _mm(jitter(out))
    out, short = _filtered(out, config)
    report["filter"] = config.filter
    report["unfiltered_short_runs"] = short
    late = np.zeros(out.shape[:2], dtype=bool)
    if room is not None and config.filter != "none":
        out, late = reject_outside(out, room)
    report["rejected_outside_after_filter"] = int(late.sum())
    report["jitter_mm"] = _mm(jitter(out))
    report["joint_frames_out"] = int(np.isfinite(out).all(-1).sum())
    return out, report
