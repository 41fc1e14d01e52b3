"""Whole-take 2D pose files of animal/lab pose trackers (DeepLabCut CSV, SLEAP analysis HDF5) and
semvol's own per-camera 2D joints CSV.

* **DeepLabCut CSV** (``<video>DLC_<network>...csv``, what ``analyze_videos(..., save_as_csv=True)``
  writes): three header rows ``scorer`` / ``bodyparts`` / ``coords`` (a multi-animal project adds an
  ``individuals`` row after ``scorer``), then a row per frame: the frame index (or an image path,
  whose last number is the frame) and ``x, y, likelihood`` per body part (and individual).
* **SLEAP analysis HDF5** (``<video>.analysis.h5``: *File > Export Analysis HDF5*, or
  ``sleap-convert --format analysis``): ``tracks`` of shape ``(tracks, 2, nodes, frames)`` as SLEAP
  writes it (or ``(frames, nodes, 2, tracks)`` untransposed), ``node_names``, and optionally
  ``point_scores`` ``(tracks, nodes, frames)``; NaN where a node was not found. A ``.slp`` project
  file is refused with how to export its analysis file. Needs ``h5py`` (``pip install semvol[sleap]``).

* **semvol's 2D joints CSV** (``ground_truth/joints2d/<cam>.csv`` of a synthetic capture,
  :mod:`semvol_cli.io.joints2d_csv`): the 26 joints, confidence 1 where visible; an occluded joint
  (or one outside the frame) counts as missing, as a detector would miss it.

The body-part names are mapped onto a joint set by
:func:`~semvol_cli.imaging.bodypart_names.map_bodyparts`; every reader returns ``{frame: (P, K,
3)}`` in that set's keypoint order and the set's name.
"""

from __future__ import annotations

import csv
import logging
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from semvol_cli.errors import KeypointError
from semvol_cli.imaging.bodypart_names import map_bodyparts
from semvol_cli.imaging.joint_sets import JOINT_SETS
from semvol_cli.io.joints2d_csv import read_joints2d_csv

__all__ = ["POSE_TABLE_SUFFIXES", "read_dlc_csv", "read_joints2d_table", "read_pose_table",
           "read_sleap_analysis"]

#: file suffixes of whole-take pose tables
POSE_TABLE_SUFFIXES = (".csv", ".h5", ".slp")
_DIGITS = re.compile(r"\d+")

log = logging.getLogger(__name__)


def _people(values: np.ndarray, names: Sequence[str], path: Path) -> tuple[dict[int, np.ndarray], str]:
    """``values`` (T, P, N, 3) over the file's N body parts -> ({frame: (P, K, 3)}, joint set)."""
    target, index, unmapped = map_bodyparts(list(names), where=str(path))
    k = JOINT_SETS[target].count
    out = np.full(values.shape[:2] + (k, 3), np.nan)
    out[..., 2] = 0.0
    keep = index >= 0
    out[:, :, index[keep]] = values[:, :, keep]
    bad = ~(out[..., 2] > 0) | ~np.isfinite(out).all(-1)
    out[bad] = (np.nan, np.nan, 0.0)
    out[..., 2] = np.clip(out[..., 2], 0.0, 1.0)
    if unmapped:
        log.info("%s: body parts left out (no human joint): %s", path, ", ".join(unmapped))
    return {t: out[t] for t in range(out.shape[0])}, target


def _frame_of(cell: str, path: Path, row: int) -> int:
    found = _DIGITS.findall(Path(cell).stem) if cell else []
    if not found:
        raise KeypointError(f"{path}: row {row} has no frame number ({cell!r}); is this a DeepLabCut CSV?")
    return int(found[-1])


def read_dlc_csv(path: Path) -> tuple[dict[int, np.ndarray], str]:
    """Read a DeepLabCut CSV (module notes): ``({frame: (P, K, 3)}, joint set name)``."""
    path = Path(path)
    try:
        rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    except (OSError, UnicodeDecodeError) as exc:
        raise KeypointError(f"{path}: cannot read the DeepLabCut CSV ({exc})") from exc
    heads = {r[0].strip().lower(): r[1:] for r in rows[:4] if r}
    if "bodyparts" not in heads or "coords" not in heads:
        raise KeypointError(f"{path}: not a DeepLabCut CSV (no 'bodyparts' and 'coords' header rows)")
    n_head = 4 if "individuals" in heads else 3
    parts, coords = heads["bodyparts"], [c.strip().lower() for c in heads["coords"]]
    people = heads.get("individuals", ["single"] * len(parts))
    if coords[:3] != ["x", "y", "likelihood"] or len(coords) % 3:
        raise KeypointError(f"{path}: coords must repeat x, y, likelihood (got {', '.join(coords[:6])}...)")
    ids = list(dict.fromkeys(people[::3]))
    names = list(dict.fromkeys(parts[::3]))
    frames, values = [], []
    for i, r in enumerate(rows[n_head:], start=n_head + 1):
        if not r:
            continue
        frames.append(_frame_of(r[0], path, i))
        v = np.full((len(ids), len(names), 3), np.nan)
        for c in range(0, len(coords), 3):
            cells = r[1 + c:4 + c]
            if len(cells) == 3 and all(s.strip() for s in cells):
                v[ids.index(people[c]), names.index(parts[c])] = [float(s) for s in cells]
        values.append(v)
    table, target = _people(np.stack(values) if values else np.zeros((0, len(ids), len(names), 3)), names, path)
    return {f: table[t] for t, f in enumerate(frames)}, target


def read_sleap_analysis(path: Path) -> tuple[dict[int, np.ndarray], str]:
    """Read a SLEAP analysis HDF5 file (module notes): ``({frame: (P, K, 3)}, joint set name)``."""
    path = Path(path)
    try:
        import h5py
    except ImportError as exc:
        raise KeypointError(f"{path}: reading SLEAP files needs h5py: pip install 'semvol[sleap]'") from exc
    try:
        with h5py.File(path, "r") as f:
            if "tracks" not in f or "node_names" not in f:
                raise KeypointError(f"{path}: not a SLEAP analysis file (no 'tracks' and 'node_names'): export one "
                                    "with File > Export Analysis HDF5 (SLEAP), or a CSV (DeepLabCut: "
                                    "save_as_csv=True)")
            tracks = np.asarray(f["tracks"][:], dtype=np.float64)
            names = [n.decode() if isinstance(n, bytes) else str(n) for n in f["node_names"][:]]
            scores = np.asarray(f["point_scores"][:], dtype=np.float64) if "point_scores" in f else None
    except OSError as exc:
        raise KeypointError(f"{path}: cannot read the HDF5 file ({exc})") from exc
    n = len(names)
    if tracks.ndim == 4 and tracks.shape[1] == 2 and tracks.shape[2] == n:  # as SLEAP writes: (P, 2, N, T)
        xy = tracks.transpose(3, 0, 2, 1)
        conf = None if scores is None else scores.transpose(2, 0, 1)
    elif tracks.ndim == 4 and tracks.shape[2] == 2 and tracks.shape[1] == n:  # untransposed: (T, N, 2, P)
        xy = tracks.transpose(0, 3, 1, 2)
        conf = None if scores is None else scores.transpose(0, 2, 1)
    else:
        raise KeypointError(f"{path}: 'tracks' has shape {tracks.shape}, expected (tracks, 2, {n}, frames)")
    if conf is None or conf.shape != xy.shape[:3]:
        conf = np.ones(xy.shape[:3])
    values = np.concatenate([xy, np.where(np.isfinite(xy).all(-1), conf, 0.0)[..., None]], axis=-1)
    return _people(values, names, path)


def read_joints2d_table(path: Path) -> tuple[dict[int, np.ndarray], str]:
    """Read semvol's 2D joints CSV (module notes): ``({frame: (1, 26, 3)}, "semvol26")``."""
    frames, uv, visible = read_joints2d_csv(path)
    seen = visible & np.isfinite(uv).all(-1)
    kp = np.concatenate([np.where(seen[..., None], uv, np.nan), seen[..., None].astype(np.float64)], axis=-1)
    return {int(f): kp[t][None] for t, f in enumerate(frames)}, "semvol26"


def read_pose_table(path: Path) -> tuple[dict[int, np.ndarray], str]:
    """Read a DeepLabCut CSV, semvol 2D joints CSV or SLEAP analysis HDF5 file by its suffix (and header)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        try:
            with open(path, encoding="utf-8") as handle:
                first = handle.readline()
        except (OSError, UnicodeDecodeError) as exc:
            raise KeypointError(f"{path}: cannot read it ({exc})") from exc
        return read_joints2d_table(path) if first.startswith("frame,") else read_dlc_csv(path)
    if suffix == ".h5":
        return read_sleap_analysis(path)
    raise KeypointError(f"{path}: a SLEAP project file; export its analysis HDF5 (File > Export Analysis HDF5, or "
                        "`sleap-convert --format analysis`) and pass that")
