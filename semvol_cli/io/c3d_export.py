"""C3D export of markers with the maintained ``c3d`` library (pure Python on numpy).

Points are written in millimetres (the C3D convention; ``POINT:UNITS = "mm"``) in semvol's Z-up world
frame, with a residual of 0 for a measured point and -1 for a missing one (the C3D convention for an
invalid sample); the marker names go to ``POINT:LABELS``.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import c3d
import numpy as np

from semvol_cli.errors import ParameterError, check_shape
from semvol_cli.io.atomic import atomic_file

__all__ = ["write_c3d"]


def write_c3d(path: Path, points: np.ndarray, names: Sequence[str], *, fps: float, first_frame: int = 0) -> None:
    """Write markers to a C3D file (atomically).

    Parameters
    ----------
    path : Path
    points : (T, M, 3) ndarray
        World metres, Z up; NaN where unknown.
    names : sequence of str
        The M marker names.
    fps : float
        Frames per second.
    first_frame : int
        The take's index of the first row (C3D counts frames from 1: it is written ``first_frame + 1``).
    """
    pts = np.asarray(points, dtype=np.float64)
    check_shape("markers", pts, (None, len(names), 3))
    if not (np.isfinite(fps) and fps > 0):
        raise ParameterError(f"C3D: frame rate must be positive, got {fps}; pass --fps")
    writer = c3d.Writer(point_rate=float(fps), point_units="mm")
    writer.set_point_labels(list(names))
    writer.set_start_frame(int(first_frame) + 1)
    missing = ~np.isfinite(pts).all(axis=-1)
    frames = []
    for t in range(pts.shape[0]):
        block = np.zeros((len(names), 5), dtype=np.float32)
        block[:, :3] = np.where(missing[t, :, None], 0.0, 1000.0 * pts[t])
        block[:, 3] = np.where(missing[t], -1.0, 0.0)
        frames.append((block, np.zeros((0, 0), dtype=np.float32)))
    writer.add_frames(frames)
    with atomic_file(Path(path)) as tmp, open(tmp, "wb") as handle, warnings.catch_warnings():
        warnings.filterwarnings("ignore", "No analog data", UserWarning)  # markers only, by design
        writer.write(handle)
