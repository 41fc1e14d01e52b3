"""OpenSim TRC marker files, laid out as Pose2Sim writes them (tab-separated, metres, Y up).

Header (five lines)::

    PathFileType  4  (X/Y/Z)  <file name>
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
    <fps>  <fps>  <N>  <M>  m  <fps>  <first frame>  <N>
    Frame#  Time  <marker 1>  ''  ''  <marker 2> ...
    ''  ''  X1  Y1  Z1  X2 ...

then one row per frame: ``Frame#`` (the take's frame index + 1), ``Time`` (``Frame# / fps``, as in
Pose2Sim's files) and X, Y, Z per marker. OpenSim is Y up; semvol's world is Z up, so a world point
``(x, y, z)`` is written as ``(y, z, x)`` (Pose2Sim's convention). Missing values are ``NaN`` (a marker
with an inf coordinate too, with a warning).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from semvol_cli.errors import KeypointError, ParameterError, check_shape
from semvol_cli.io.atomic import write_text
from semvol_cli.io.joints_csv import blank_nonfinite

__all__ = ["read_trc", "write_trc", "zup_to_trc"]


def zup_to_trc(points: np.ndarray) -> np.ndarray:
    """World ``(..., 3)`` Z-up ``(x, y, z)`` -> TRC Y-up ``(y, z, x)``."""
    p = np.asarray(points)
    return p[..., [1, 2, 0]]


def write_trc(path: Path, frames: np.ndarray, points: np.ndarray, names: Sequence[str], *, fps: float,
              precision: int = 6) -> None:
    """Write markers to a TRC file, atomically.

    Parameters
    ----------
    path : Path
    frames : (T,) int array_like
        Frame index of each row (from 0).
    points : (T, M, 3) ndarray
        World (x, y, z) metres, Z up; NaN where unknown.
    names : sequence of str
        The M marker names.
    fps : float
        Frames per second (``DataRate``).
    """
    frames = np.asarray(frames, dtype=np.int64)
    pts = np.asarray(points, dtype=np.float64)
    check_shape("markers", pts, (len(frames), len(names), 3))
    if not (math.isfinite(fps) and fps > 0):
        raise ParameterError(f"TRC: frame rate must be positive, got {fps}; pass --fps")
    path = Path(path)
    pts = zup_to_trc(blank_nonfinite(pts, where=path))
    n, m = len(frames), len(names)
    rate = f"{fps:g}"
    lines = [
        "\t".join(["PathFileType", "4", "(X/Y/Z)", path.name]),
        "\t".join(["DataRate", "CameraRate", "NumFrames", "NumMarkers", "Units", "OrigDataRate",
                   "OrigDataStartFrame", "OrigNumFrames"]),
        "\t".join([rate, rate, str(n), str(m), "m", rate, str(int(frames[0]) if n else 0), str(n)]),
        "\t".join(["Frame#", "Time"] + [f"{nm}\t\t" for nm in names]),
        "\t".join(["", ""] + [f"{a}{i + 1}" for i in range(m) for a in "XYZ"]),
    ]
    for f, row in zip(frames, pts.reshape(n, -1), strict=True):
        k = int(f) + 1
        vals = ["NaN" if math.isnan(v) else f"{v:.{precision}f}" for v in row]
        lines.append("\t".join([str(k), repr(k / fps)] + vals))
    write_text(path, "\n".join(lines) + "\n")


def read_trc(path: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Read a TRC file written by Pose2Sim or :func:`write_trc`.

    Returns
    -------
    names : list of str
        The M marker names.
    frames : (T,) int ndarray
        Each row's frame index from 0 (``Frame#`` - 1).
    points : (T, M, 3) ndarray
        World (x, y, z) metres, Z up (the file's Y-up ``(X, Y, Z)`` is ``(y, z, x)``); NaN where unknown.

    Raises
    ------
    KeypointError
        If the file is not a TRC of that layout.
    """
    path = Path(path)
    lines = path.read_text().splitlines()
    if len(lines) < 5 or not lines[0].startswith("PathFileType"):
        raise KeypointError(f"{path}: not a TRC file (no PathFileType header); is it a marker file?")
    names = [n for n in lines[3].split("\t")[2:] if n.strip()]
    rows = [ln.split("\t") for ln in lines[5:] if ln.strip()]
    try:
        data = np.array([[float(v) for v in r[:2 + 3 * len(names)]] for r in rows], dtype=np.float64)
    except ValueError as exc:
        raise KeypointError(f"{path}: a row holds a value that is not a number ({exc})") from exc
    if data.size and data.shape[1] != 2 + 3 * len(names):
        raise KeypointError(f"{path}: rows of {data.shape[1]} values for {len(names)} markers")
    points = data[:, 2:].reshape(len(rows), len(names), 3)[:, :, [2, 0, 1]]
    return names, data[:, 0].astype(np.int64) - 1, points
