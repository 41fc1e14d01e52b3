"""Pair datasets over in-memory and lazily read pair stores (training/pair_dataset.py).

The stores are written here directly in the ``pairs`` layout (random volumes, a frame without a
subject, a gap in the frame indices), so every sample is known.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest
import torch

from semvol_cli.io.stores import create_store
from semvol_cli.training.pair_dataset import PairDataset, SequenceDataset, load_pairs
from semvol_cli.training.pairs import PAIRS_STAGE

G, C, T = 8, 2, 9
FRAMES = np.array([0, 1, 2, 3, 5, 6, 7, 8, 9])  # a gap after frame 3
ABSENT = 6  # position without a subject


def write_pairs(path: Path, seed: int, cams=(2, 4)) -> Path:
    rng = np.random.default_rng(seed)
    v = len(cams)
    present = np.ones(T, dtype=bool)
    present[ABSENT] = False
    joints = rng.uniform(-0.8, 0.8, (T, 26, 3)).astype(np.float32)
    joints[~present] = np.nan
    origin = rng.uniform(-1, 1, (T, 3))
    origin[~present] = np.nan
    attrs = {"variants": [{"cams": c, "start": "cam_01", "views": []} for c in cams], "voxel_size_m": 0.25,
             "grid_size_m": 2.0, "grid_shape": [G] * 3, "channel_names": ["occupancy", "label"], "split": "train"}
    with create_store(path, stage=PAIRS_STAGE, overwrite=False, attrs=attrs) as g:
        g.create_array("inputs", shape=(v, T, C, G, G, G), chunks=(1, 1, C, G, G, G), dtype="uint8",
                       fill_value=0)[:] = rng.integers(0, 256, (v, T, C, G, G, G), dtype=np.uint8)
        g.create_array("target", shape=(T, C, G, G, G), chunks=(1, C, G, G, G), dtype="uint8",
                       fill_value=0)[:] = rng.integers(0, 256, (T, C, G, G, G), dtype=np.uint8)
        for name, data in (("joints", joints), ("origin", origin), ("present", present), ("frame_index", FRAMES)):
            g.create_array(name, shape=data.shape, chunks=data.shape, dtype=data.dtype)[:] = data
    return path


@pytest.fixture(scope="module")
def stores(tmp_path_factory) -> list[Path]:
    root = tmp_path_factory.mktemp("pairs")
    return [write_pairs(root / "a.zarr", 1), write_pairs(root / "b.zarr", 2, cams=(2,))]


def test_lazy_and_in_memory_stores_give_identical_batches(stores):
    eager, lazy = load_pairs(stores, lazy=False), load_pairs(stores, lazy=True)
    assert [s.lazy for s in eager] == [False, False] and [s.lazy for s in lazy] == [True, True]
    assert isinstance(eager[0].inputs, np.ndarray) and not isinstance(lazy[0].inputs, np.ndarray)
    for kw in ({}, {"cams": (2,)}, {"frames": [(0, 1), (0, 2), (1, 8), (1, ABSENT)]}):
        a, b = PairDataset(eager, **kw), PairDataset(lazy, **kw)
        assert a.index == b.index and len(a) > 0
        items = list(range(len(a)))[::-1]
        for x, y in zip(a.batch(items), b.batch(items), strict=True):
            assert x.dtype == torch.float32 and torch.equal(x, y)
    for kw in ({"window": 3}, {"window": 2, "cams": (4,)}):
        a, b = SequenceDataset(eager, **kw), SequenceDataset(lazy, **kw)
        assert a.index == b.index and len(a) > 0
        for x, y in zip(a.batch(range(len(a))), b.batch(range(len(b))), strict=True):
            assert torch.equal(x, y)


def test_samples_are_the_stored_volumes_and_skip_what_they_must(stores):
    lazy = load_pairs(stores, lazy=True)
    ds = PairDataset(lazy)
    assert (0, 0, ABSENT) not in ds.index and len(ds) == (2 + 1) * (T - 1)
    si, vi, t = ds.index[5]
    x, y, j = ds[5]
    raw = np.asarray(lazy[si].inputs[vi, t])
    np.testing.assert_array_equal(x.numpy(), raw.astype(np.float32) / 255)
    np.testing.assert_array_equal(y.numpy() * 255, np.asarray(lazy[si].target[t]).astype(np.float32))
    # windows span neither the absent frame (position 6) nor the gap in the frame indices (3 -> 5)
    seq = SequenceDataset(lazy, window=3)
    assert sorted({t0 for s, _, t0 in seq.index if s == 0}) == [0, 1]
    assert sorted({t0 for s, _, t0 in SequenceDataset(lazy, window=2).index if s == 0}) == [0, 1, 2, 4, 7]
    _, _, off = seq[0]
    g = lazy[0]
    centre = g.origin[:3] + g.voxel_size_m * (G - 1) / 2
    np.testing.assert_allclose(off.numpy(), centre / (g.grid_size_m / 2), rtol=1e-6)


def test_the_reading_mode_follows_the_memory_budget(stores, caplog):
    size = 3 * T * C * G**3 + 2 * T * C * G**3  # two stores: (2 + 1) input variants and two targets
    with caplog.at_level(logging.INFO, logger="semvol_cli.training.pair_dataset"):
        small = load_pairs(stores, memory_budget=size - 1)
        big = load_pairs(stores, memory_budget=size)
    assert all(s.lazy for s in small) and not any(s.lazy for s in big)
    text = caplog.text
    assert "exceed" in text and "lazy" in text and "read into memory" in text
    assert not any(s.lazy for s in load_pairs(stores))  # a small set by default: in memory
