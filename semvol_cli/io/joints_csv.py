"""Joints CSV (CONTRACT §3): one row per frame, ``frame`` then x, y, z of the 26 joints in metres.

A joint that could not be estimated is written as three empty fields and read back as NaN.
"""

from __future__ import annotations

import csv
import logging
import math
from pathlib import Path

import numpy as np

from semvol_cli.errors import CaptureError, check_shape
from semvol_cli.io.atomic import atomic_file
from semvol_cli.joints import JOINT_NAMES, N_JOINTS

__all__ = ["blank_nonfinite", "data_rows", "joints_header", "read_joints_csv", "write_joints_csv"]

log = logging.getLogger(__name__)


def joints_header() -> list[str]:
    """The CONTRACT §3 header: ``frame, Hips_x, Hips_y, Hips_z, ...``."""
    return ["frame"] + [f"{j}_{a}" for j in JOINT_NAMES for a in "xyz"]


def blank_nonfinite(points: np.ndarray, *, where: Path) -> np.ndarray:
    """``points`` with every point that has a non-finite coordinate (inf, or NaN beside numbers) made
    all NaN, as an unestimated joint is written (CONTRACT §3: empty fields); one warning says how many.

    Parameters
    ----------
    points : (..., 3) ndarray
    where : Path
        The file being written (for the warning).
    """
    pts = np.array(points, dtype=np.float64)
    bad = ~np.isfinite(pts).all(axis=-1) & ~np.isnan(pts).all(axis=-1)
    if bad.any():
        frames = int(bad.reshape(len(pts), -1).any(axis=1).sum()) if pts.ndim > 2 else 1
        log.warning("%s: %d joint(s) in %d frame(s) are not finite (inf or a NaN coordinate); written as "
                    "unestimated (empty)", where, int(bad.sum()), frames)
        pts[bad] = np.nan
    return pts


def write_joints_csv(path: Path, frames: np.ndarray, joints: np.ndarray, *, precision: int = 6) -> None:
    """Write joints, atomically (temporary name, then rename).

    Parameters
    ----------
    path : Path
    frames : (T,) int array_like
        Frame index of each row (from 0).
    joints : (T, 26, 3) ndarray
        World positions in metres; NaN where unknown. A joint with an inf or NaN coordinate is
        written as three empty fields, with one warning (:func:`blank_nonfinite`).
    precision : int
        Decimals (6 = micrometres).
    """
    frames = np.asarray(frames)
    check_shape("joints", np.asarray(joints), (len(frames), N_JOINTS, 3))
    joints = blank_nonfinite(joints, where=Path(path))
    with atomic_file(Path(path)) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(joints_header())
        for f, row in zip(frames, joints.reshape(len(frames), -1), strict=True):
            w.writerow([int(f)] + ["" if math.isnan(v) else f"{v:.{precision}f}" for v in row])


def data_rows(path: Path, header: list[str], *, what: str, header_hint: str) -> list[tuple[int, list[str]]]:
    """The data rows of a per-frame joints CSV, with their line numbers, after checking the header.

    Raises
    ------
    CaptureError
        If the file cannot be read, the header differs from ``header`` or a row has the wrong
        number of fields, naming the file (and line).
    """
    path = Path(path)
    try:
        with open(path, newline="") as fh:
            rows = list(csv.reader(fh))
    except OSError as exc:
        raise CaptureError(f"{path}: cannot read the {what} ({exc.strerror})") from None
    if not rows or [c.strip() for c in rows[0]] != header:
        raise CaptureError(f"{path}: header must be '{header_hint}' with the 26 joints of CONTRACT §4 in order")
    out = []
    for n, row in enumerate(rows[1:], start=2):
        if not row:
            continue
        if len(row) != len(header):
            raise CaptureError(f"{path}:{n}: {len(row)} fields, expected {len(header)}")
        out.append((n, row))
    return out


def read_joints_csv(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a joints CSV.

    Returns
    -------
    frames : (T,) int64 ndarray
    joints : (T, 26, 3) float64 ndarray
        NaN where a joint is missing.

    Raises
    ------
    CaptureError
        On a wrong header, a short row or a non-number, naming the file and line.
    """
    frames, values = [], []
    for n, row in data_rows(path, joints_header(), what="joints CSV",
                            header_hint="frame,Hips_x,Hips_y,Hips_z,..."):
        try:
            frames.append(int(row[0]))
            values.append([float(v) if v.strip() else math.nan for v in row[1:]])
        except ValueError:
            raise CaptureError(f"{path}:{n}: not a number; fields are a frame index and metres") from None
    j = np.array(values, dtype=np.float64).reshape(-1, N_JOINTS, 3)
    return np.array(frames, dtype=np.int64), j
