"""Compact stores: zstd chunks in one folder per array, volumes as uint8 255 p read back as float32
within 0.5 / 255, and stores of the older layout (float32, nested chunk folders) read as before."""

from __future__ import annotations

import json

import numpy as np
import pytest
import zarr

from semvol_cli.errors import StoreError
from semvol_cli.io.codecs import (
    ENCODING_KEY,
    UNIT_MAX_ERROR,
    array_options,
    create_unit_volume,
    quantize_unit,
)
from semvol_cli.io.stores import create_store, open_store


def _smooth_volume(rng, shape=(6, 2, 16, 16, 16)) -> np.ndarray:
    """Probabilities in [0, 1] with the whole range present (a blurred blob plus noise)."""
    z, y, x = np.meshgrid(*(np.linspace(-1, 1, s) for s in shape[2:]), indexing="ij")
    blob = np.exp(-3 * (x**2 + y**2 + z**2))
    vol = blob * rng.uniform(0.5, 1.0, shape[:2] + (1, 1, 1)) + rng.uniform(0, 0.02, shape)
    return np.clip(vol, 0, 1).astype(np.float32)


def test_a_unit_volume_reads_back_within_half_a_step(tmp_path):
    rng = np.random.default_rng(0)
    vol = _smooth_volume(rng)
    vol[0, 0, 0, 0, :4] = [0.0, 1.0, 0.5 / 255, 254.5 / 255]  # the ends and the rounding points
    with create_store(tmp_path / "v.zarr", stage="pvh", overwrite=False, attrs={}) as g:
        arr = create_unit_volume(g, "pvh", shape=vol.shape, chunks=(1, 1, 16, 16, 16),
                                 dimension_names=("t", "c", "z", "y", "x"))
        arr[:3] = vol[:3]
        arr[3:] = vol[3:]
        for name in ("frame_index", "origin", "present"):
            g.create_array(name, data=np.zeros((6, 3) if name == "origin" else 6,
                                               dtype=bool if name == "present" else np.int64), **array_options())
    got = open_store(tmp_path / "v.zarr", stage="pvh")["pvh"]
    assert got.dtype == np.float32
    back = np.asarray(got[:])
    assert back.dtype == np.float32 and back.shape == vol.shape
    assert np.abs(back - vol).max() <= UNIT_MAX_ERROR + 1e-7
    assert back[0, 0, 0, 0, 0] == 0.0 and back[0, 0, 0, 0, 1] == 1.0
    # the values are the multiples of 1/255 nearest the input
    np.testing.assert_array_equal(np.rint(back * 255), np.rint(vol * 255))
    meta = json.loads((tmp_path / "v.zarr" / "pvh" / "zarr.json").read_text())
    assert meta["data_type"] == "uint8" and meta["attributes"][ENCODING_KEY]["scale"] == 255
    assert [c["name"] for c in meta["codecs"]] == ["bytes", "zstd"]
    # every chunk file in the array's own folder, none in per-index sub-folders
    folder = tmp_path / "v.zarr" / "pvh"
    assert not [p for p in folder.iterdir() if p.is_dir()]
    assert len([p for p in folder.iterdir() if p.name.startswith("c.")]) == 12


def test_quantize_clips_to_the_unit_interval():
    np.testing.assert_array_equal(quantize_unit(np.array([-0.3, 0.0, 0.2, 1.0, 1.7])), [0, 0, 51, 255, 255])


def test_a_quantised_array_is_not_edited_in_place(tmp_path):
    with create_store(tmp_path / "v.zarr", stage="pvh", overwrite=False, attrs={}) as g:
        create_unit_volume(g, "pvh", shape=(1, 1, 4, 4, 4), chunks=(1, 1, 4, 4, 4),
                           dimension_names=("t", "c", "z", "y", "x"))[:] = np.full((1, 1, 4, 4, 4), 0.5)
        for name in ("frame_index", "origin", "present"):
            g.create_array(name, data=np.zeros((1, 3) if name == "origin" else 1), **array_options())
    arr = open_store(tmp_path / "v.zarr", stage="pvh", mode="r+")["pvh"]
    with pytest.raises(StoreError, match="stored quantised"):
        arr[0] = 0.25


def test_an_older_float32_store_reads_as_it_did(tmp_path):
    vol = _smooth_volume(np.random.default_rng(1), (3, 1, 8, 8, 8))
    with create_store(tmp_path / "old.zarr", stage="pvh", overwrite=False, attrs={}) as g:
        # the layout of an older semvol: float32, zarr's default codec and nested chunk folders
        g.create_array("pvh", data=vol, chunks=(1, 1, 8, 8, 8))
        for name in ("frame_index", "origin", "present"):
            g.create_array(name, data=np.zeros((3, 3) if name == "origin" else 3))
    assert (tmp_path / "old.zarr" / "pvh" / "c").is_dir()
    got = open_store(tmp_path / "old.zarr", stage="pvh")["pvh"]
    assert got.dtype == np.float32
    np.testing.assert_array_equal(np.asarray(got[:]), vol)  # bit for bit


def test_a_compact_volume_is_several_times_smaller(tmp_path):
    vol = _smooth_volume(np.random.default_rng(2), (20, 1, 32, 32, 32))
    sizes = {}
    for name, compact in (("old", False), ("new", True)):
        g = zarr.open_group(str(tmp_path / f"{name}.zarr"), mode="w", zarr_format=3)
        if compact:
            create_unit_volume(g, "v", shape=vol.shape, chunks=(1, 1, 32, 32, 32),
                               dimension_names=("t", "c", "z", "y", "x"))[:] = vol
        else:
            g.create_array("v", data=vol, chunks=(1, 1, 32, 32, 32))
        sizes[name] = sum(f.stat().st_size for f in (tmp_path / f"{name}.zarr").rglob("*") if f.is_file())
    assert sizes["new"] * 3 < sizes["old"]
