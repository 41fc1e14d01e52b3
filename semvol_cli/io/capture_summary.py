"""What a capture folder holds, for ``semvol inspect``: cameras, sizes, frames, fps, baselines, the
ring of neighbouring views and the calibration check (read once; the command prints it)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from semvol_cli.geometry.sanity import RigCheck, check_rig
from semvol_cli.io.capture import load_capture

__all__ = ["CameraSummary", "CaptureSummary", "summarize_capture"]


@dataclass(frozen=True, kw_only=True)
class CameraSummary:
    """One camera of a capture.

    Attributes
    ----------
    name, source : str
        Camera name and the file name of its video or image folder.
    size : (int, int)
        ``(W, H)`` pixels.
    frames : int
    fps : float or None
    focal_px : float
        ``K[0, 0]``.
    distortion : str
        ``fisheye``, ``yes`` or ``no``.
    centre : (3,) ndarray
        Camera centre, metres.
    plate : str
        The clean plate's file name, or ``estimated``.
    """

    name: str
    source: str
    size: tuple[int, int]
    frames: int
    fps: float | None
    focal_px: float
    distortion: str
    centre: np.ndarray
    plate: str


@dataclass(frozen=True, kw_only=True)
class CaptureSummary:
    """A capture folder at a glance (:func:`summarize_capture`).

    Attributes
    ----------
    baselines : (N, N) ndarray
        Distances between the camera centres, metres.
    ring : tuple of str
        The cameras in ring order (neighbouring views for ``--cams``).
    angles_deg : tuple of float
        Angles between neighbouring optical axes along the ring.
    check : RigCheck
        The calibration check (:func:`~semvol_cli.geometry.sanity.check_rig`).
    """

    root: Path
    calibration: Path | None
    frame_count: int
    fps: float | None
    up_axis: str
    subject: str | None
    sequence: str | None
    cameras: tuple[CameraSummary, ...]
    names: tuple[str, ...]
    baselines: np.ndarray
    ring: tuple[str, ...]
    angles_deg: tuple[float, ...]
    check: RigCheck


def summarize_capture(capture: Path, *, calibration: Path | None = None) -> CaptureSummary:
    """Read a capture folder (the calibration is checked here, not refused on load)."""
    with load_capture(capture, calibration=calibration, frames=slice(0, None), check_calibration=False) as cap:
        rig, meta = cap.rig, cap.capture_meta
        cameras = tuple(CameraSummary(
            name=cam.name, source=cap.sources[cam.name].path.name, size=(cam.width, cam.height),
            frames=cap.sources[cam.name].frame_count, fps=cap.sources[cam.name].fps, focal_px=float(cam.matrix[0, 0]),
            distortion="fisheye" if cam.fisheye else ("yes" if cam.has_distortion else "no"), centre=cam.center,
            plate=cap.backgrounds[cam.name].name if cam.name in cap.backgrounds else "estimated") for cam in rig)
        return CaptureSummary(
            root=cap.root, calibration=cap.calibration, frame_count=cap.frame_count, fps=cap.fps,
            up_axis=meta.up_axis, subject=meta.subject, sequence=meta.sequence, cameras=cameras, names=rig.names,
            baselines=rig.baselines(), ring=tuple(rig.names[i] for i in rig.ring_order()),
            angles_deg=tuple(rig.ring_angles_deg()), check=check_rig(rig, up_axis=meta.up_axis))
