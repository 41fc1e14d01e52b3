"""Per-camera 2D joints CSV: the 2D ground truth of synthetic captures.

One file per camera (``ground_truth/joints2d/<cam>.csv``), one row per frame, a header row::

    frame,Hips_u,Hips_v,Hips_visible,LowerBack_u,LowerBack_v,LowerBack_visible,...

the 26 joints of CONTRACT §4 in order.  ``u, v`` are pixel coordinates in the convention of
:class:`~semvol_cli.geometry.camera.Camera` (pixel (0, 0) is the centre of the top-left pixel,
``u`` to the right, ``v`` down, lens distortion included): exactly what ``camera.project`` of the
joints of ``joints3d.csv`` gives.  ``visible`` is 1 or 0.  A joint behind the camera has empty
``u, v`` (read back as NaN) and ``visible = 0``.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np

from semvol_cli.errors import CaptureError, check_shape
from semvol_cli.io.atomic import atomic_file
from semvol_cli.io.joints_csv import data_rows
from semvol_cli.joints import JOINT_NAMES, N_JOINTS

__all__ = ["joints2d_header", "read_joints2d_csv", "write_joints2d_csv"]


def joints2d_header() -> list[str]:
    """``frame, Hips_u, Hips_v, Hips_visible, ...``."""
    return ["frame"] + [f"{j}_{a}" for j in JOINT_NAMES for a in ("u", "v", "visible")]


def write_joints2d_csv(path: Path, frames: np.ndarray, uv: np.ndarray, visible: np.ndarray, *,
                       precision: int = 4) -> None:
    """Write one camera's 2D joints, atomically (temporary name, then rename).

    Parameters
    ----------
    path : Path
    frames : (T,) int array_like
        Frame indices.
    uv : (T, 26, 2) ndarray
        Pixel coordinates; NaN where the joint is behind the camera.
    visible : (T, 26) bool ndarray
    precision : int
        Decimals of the pixel coordinates.
    """
    frames = np.asarray(frames)
    uv = np.asarray(uv, dtype=np.float64)
    vis = np.asarray(visible, dtype=bool)
    check_shape("uv", uv, (len(frames), N_JOINTS, 2))
    check_shape("visible", vis, (len(frames), N_JOINTS))
    with atomic_file(Path(path)) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(joints2d_header())
        for f, row, v in zip(frames, uv, vis, strict=True):
            out: list[object] = [int(f)]
            for (u, vv), seen in zip(row, v, strict=True):
                ok = math.isfinite(u) and math.isfinite(vv)
                out += [f"{u:.{precision}f}" if ok else "", f"{vv:.{precision}f}" if ok else "", int(seen and ok)]
            w.writerow(out)


def read_joints2d_csv(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read one camera's 2D joints.

    Returns
    -------
    frames : (T,) int64 ndarray
    uv : (T, 26, 2) float64 ndarray
        NaN where empty.
    visible : (T, 26) bool ndarray

    Raises
    ------
    CaptureError
        On a wrong header, a short row or a non-number, naming the file and line.
    """
    frames, uv, vis = [], [], []
    for n, row in data_rows(path, joints2d_header(), what="2D joints CSV",
                            header_hint="frame,Hips_u,Hips_v,Hips_visible,..."):
        try:
            frames.append(int(row[0]))
            vals = row[1:]
            uv.append([float(x) if x.strip() else math.nan for k, x in enumerate(vals) if k % 3 != 2])
            vis.append([int(x) != 0 for k, x in enumerate(vals) if k % 3 == 2])
        except ValueError:
            raise CaptureError(f"{path}:{n}: not a number; fields are a frame index, pixels and 0/1") from None
    return (np.array(frames, dtype=np.int64), np.array(uv, dtype=np.float64).reshape(-1, N_JOINTS, 2),
            np.array(vis, dtype=bool).reshape(-1, N_JOINTS))
