"""Torch datasets over ``pairs`` stores (:mod:`semvol_cli.training.pairs`).

* :class:`PairDataset` -- one sample per (store, input variant, frame with a subject):
  ``(input (C, G, G, G), target (C, G, G, G), joints (26, 3))``, float32, volumes in [0, 1],
  joints in normalised grid coordinates.
* :class:`SequenceDataset` -- one sample per window of ``T`` consecutive frames with a subject:
  ``(inputs (T, C, G, G, G), joints (T, 26, 3), offsets (T, 3))``, where ``offsets`` are the
  frames' grid centres in units of half the cube edge (:func:`~semvol_cli.models.shift_to_reference`).

:func:`load_pairs` reads the volumes (uint8, 32 KiB per volume and channel at 32³) into memory
when they fit :data:`MEMORY_BUDGET`, else opens them *lazily*: the volumes stay in the zarr arrays
(one frame per chunk) and each sample reads its own chunks, so a large pair set needs no RAM for
its volumes; the small per-frame arrays (joints, origins, flags) are always in memory. Both modes
give the same samples. The rotation augmentation is applied by the training loop on whole batches
(:func:`rotate_batch`), not here.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from semvol_cli.errors import ConfigError, StoreError
from semvol_cli.io.stores import open_typed
from semvol_cli.models.augment import rotate_joints, rotate_volume
from semvol_cli.training.pairs import PAIRS_STAGE

__all__ = ["MEMORY_BUDGET", "PairDataset", "SequenceDataset", "StoreData", "load_pairs", "rotate_batch"]

log = logging.getLogger(__name__)

#: volumes (uint8 bytes, all stores together) up to this are read into memory, larger sets lazily
MEMORY_BUDGET = 4 << 30


@dataclass(frozen=True, kw_only=True)
class StoreData:
    """One pair store: the volumes in memory, or (``lazy``) the store's zarr arrays, read on indexing."""

    path: Path
    split: str
    inputs: Any  # (V, T, C, G, G, G) uint8: ndarray, or zarr array when lazy
    target: Any  # (T, C, G, G, G) uint8: ndarray, or zarr array when lazy
    joints: np.ndarray  # (T, 26, 3) float32
    origin: np.ndarray  # (T, 3) float64
    present: np.ndarray  # (T,) bool
    frame_index: np.ndarray  # (T,) int64
    cams: tuple[int, ...]  # (V,) camera count of each variant
    voxel_size_m: float
    grid_size_m: float
    channel_names: tuple[str, ...]
    lazy: bool = False

    @property
    def offsets(self) -> np.ndarray:
        """(T, 3) grid centres / (size / 2)."""
        g = self.target.shape[-1]
        centre = self.origin + self.voxel_size_m * (g - 1) / 2.0
        return centre / (self.grid_size_m / 2.0)


def _volume_bytes(group) -> int:
    return sum(int(np.prod(group[k].shape)) * np.dtype(group[k].dtype).itemsize for k in ("inputs", "target"))


def load_pairs(paths: Sequence[Path], *, lazy: bool | None = None,
               memory_budget: int = MEMORY_BUDGET) -> list[StoreData]:
    """Open pair stores; they must share one grid and channel list.

    Parameters
    ----------
    paths : sequence of Path
        ``pairs`` stores.
    lazy : bool, optional
        True: leave the volumes in the stores and read them per sample; False: read them into
        memory; None (default): lazily when their total size exceeds ``memory_budget``.
    memory_budget : int
        Bytes (uint8 volumes of all stores together) for the automatic choice.

    Returns
    -------
    list of StoreData
    """
    groups = [(Path(p), open_typed(Path(p), PAIRS_STAGE)[0]) for p in paths]
    total = sum(_volume_bytes(g) for _, g in groups)
    if lazy is None:
        lazy = total > memory_budget
        log.info("pairs: %.2f GiB of volumes in %d store(s) %s the %.2f GiB budget: %s", total / 2**30, len(groups),
                 "exceed" if lazy else "fit", memory_budget / 2**30,
                 "read from the stores per batch (lazy)" if lazy else "read into memory")
    else:
        log.info("pairs: %.2f GiB of volumes in %d store(s): %s", total / 2**30, len(groups),
                 "read from the stores per batch (lazy)" if lazy else "read into memory")
    out = []
    for p, g in groups:
        b = g.meta
        inputs, target = (g["inputs"], g["target"]) if lazy else (np.asarray(g["inputs"][:]),
                                                                 np.asarray(g["target"][:]))
        out.append(StoreData(path=p, split=b.split or "train", inputs=inputs, target=target,
                             joints=np.asarray(g["joints"][:]), origin=np.asarray(g["origin"][:]),
                             present=np.asarray(g["present"][:]), frame_index=np.asarray(g["frame_index"][:]),
                             cams=tuple(int(v["cams"]) for v in b.variants), voxel_size_m=b.voxel_size_m,
                             grid_size_m=b.grid_size_m, channel_names=b.channel_names, lazy=bool(lazy)))
    if out:
        ref = out[0]
        for s in out[1:]:
            if s.target.shape[1:] != ref.target.shape[1:] or abs(s.grid_size_m - ref.grid_size_m) > 1e-9 \
                    or s.channel_names != ref.channel_names:
                raise StoreError(f"{s.path} has another grid or channels than {ref.path}; build all pairs "
                                 "with the same options")
    return out


def _u8(a) -> torch.Tensor:
    """uint8 volumes (an ndarray, or what indexing a zarr array gives) -> float32 in [0, 1]."""
    return torch.from_numpy(np.asarray(a).astype(np.float32) / np.float32(255.0))


class PairDataset(torch.utils.data.Dataset):
    """Frames of pair stores: ``(input, target, joints)``.

    Parameters
    ----------
    stores : sequence of StoreData
    cams : sequence of int, optional
        Keep only input variants of these camera counts (all by default).
    frames : sequence of (store, t) pairs, optional
        Restrict to these frames (e.g. a held-out part); all frames with a subject by default.
    """

    def __init__(self, stores: Sequence[StoreData], *, cams: Sequence[int] | None = None,
                 frames: Sequence[tuple[int, int]] | None = None) -> None:
        self.stores = list(stores)
        keep = None if frames is None else set(frames)
        self.index: list[tuple[int, int, int]] = []
        for si, s in enumerate(self.stores):
            for vi, c in enumerate(s.cams):
                if cams is not None and c not in cams:
                    continue
                for t in np.flatnonzero(s.present):
                    if (keep is None or (si, int(t)) in keep) and np.isfinite(s.joints[t]).any():
                        self.index.append((si, vi, int(t)))

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        si, vi, t = self.index[i]
        s = self.stores[si]
        return _u8(s.inputs[vi, t]), _u8(s.target[t]), torch.from_numpy(s.joints[t].astype(np.float32))

    def batch(self, items: Sequence[int]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Stacked samples ``(B, C, G, G, G)``, ``(B, C, G, G, G)``, ``(B, 26, 3)``."""
        parts = [self[int(i)] for i in items]
        return tuple(torch.stack(p) for p in zip(*parts, strict=True))  # type: ignore[return-value]


class SequenceDataset(torch.utils.data.Dataset):
    """Windows of ``window`` consecutive frames with a subject: ``(inputs, joints, offsets)``.

    Parameters
    ----------
    stores : sequence of StoreData
    window : int
        ``T``.
    cams : sequence of int, optional
    frames : sequence of (store, t) pairs, optional
        Windows whose frames all lie in this set.
    """

    def __init__(self, stores: Sequence[StoreData], *, window: int, cams: Sequence[int] | None = None,
                 frames: Sequence[tuple[int, int]] | None = None) -> None:
        if window < 1:
            raise ConfigError(f"sequence window must be >= 1, got {window}")
        self.stores = list(stores)
        self.window = int(window)
        keep = None if frames is None else set(frames)
        self.index: list[tuple[int, int, int]] = []
        for si, s in enumerate(self.stores):
            ok = s.present & np.isfinite(s.joints).any(axis=(1, 2))
            if keep is not None:
                ok = ok & np.array([(si, t) in keep for t in range(len(ok))], dtype=bool)
            step = np.diff(s.frame_index)
            for t0 in range(len(ok) - self.window + 1):
                sl = slice(t0, t0 + self.window)
                if ok[sl].all() and (self.window == 1 or (step[t0:t0 + self.window - 1] == 1).all()):
                    for vi, c in enumerate(s.cams):
                        if cams is None or c in cams:
                            self.index.append((si, vi, t0))

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        si, vi, t0 = self.index[i]
        s = self.stores[si]
        sl = slice(t0, t0 + self.window)
        return (_u8(s.inputs[vi, sl]), torch.from_numpy(s.joints[sl].astype(np.float32)),
                torch.from_numpy(s.offsets[sl].astype(np.float32)))

    def batch(self, items: Sequence[int]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(B, T, C, G, G, G)``, ``(B, T, 26, 3)``, ``(B, T, 3)``."""
        parts = [self[int(i)] for i in items]
        return tuple(torch.stack(p) for p in zip(*parts, strict=True))  # type: ignore[return-value]


def rotate_batch(angles: torch.Tensor, *volumes_and_joints: torch.Tensor | None,
                 offsets: torch.Tensor | None = None) -> list[torch.Tensor | None]:
    """Rotate a batch about the vertical axis: volumes ``(B, C, n, n, n)`` and joints ``(B, J, 3)``
    (told apart by their rank), and optionally world offsets ``(B, ..., 3)``, by ``angles`` (B,) radians.

    Returns the rotated tensors in the order given, then the rotated offsets if given.
    """
    out: list[torch.Tensor | None] = []
    for x in volumes_and_joints:
        if x is None:
            out.append(None)
        elif x.dim() == 5:
            out.append(rotate_volume(x, angles))
        else:
            out.append(rotate_joints(x, angles))
    if offsets is not None:
        shape = offsets.shape
        flat = offsets.reshape(shape[0], -1, 3)
        out.append(rotate_joints(flat, angles).reshape(shape))
    return out


def random_angles(batch: int, generator: torch.Generator) -> torch.Tensor:
    """``batch`` angles uniform in [0, 2π) from ``generator`` (float64)."""
    return torch.rand(batch, generator=generator, dtype=torch.float64) * (2 * math.pi)
