"""``semvol check``: every chunk compared with the CRC-32 its stage recorded; a flipped byte is found."""

from __future__ import annotations

import shutil
import zlib
from pathlib import Path

import numpy as np
import zarr

from semvol_cli.io.manifest import verify_checksums
from semvol_cli.io.stores import create_store, open_store
from semvol_cli.pipeline.check import check_store
from semvol_cli.testing import one_line_error
from semvol_cli.testing import run_cli as run


def _write(path: Path) -> Path:
    """A 'pvh' store of 3 frames whose pvh array has one chunk file per frame (random bytes: incompressible)."""
    with create_store(path, stage="pvh", overwrite=False, attrs={}) as g:
        g.create_array("frame_index", shape=(3,), dtype="int64", fill_value=-1)[:] = np.arange(3)
        g.create_array("origin", shape=(3, 3), dtype="float64", fill_value=0.0)[:] = 1.0
        g.create_array("present", shape=(3,), dtype="bool", fill_value=False)[:] = True
        g.create_array("pvh", shape=(3, 64), chunks=(1, 64), dtype="float32",
                       fill_value=0.0)[:] = np.random.default_rng(0).random((3, 64))
    return path


def _flip_a_byte(store: Path) -> Path:
    """Flip one byte in the middle of the pvh array's second chunk file (its size unchanged); returns the file."""
    chunk = store / "pvh" / "c" / "1" / "0"
    data = bytearray(chunk.read_bytes())
    data[len(data) // 2] ^= 0x40
    chunk.write_bytes(bytes(data))
    return chunk


def test_the_manifest_records_each_chunk_files_size_and_crc32(tmp_path):
    store = _write(tmp_path / "s.zarr")
    files = open_store(store, stage="pvh").attrs["semvol"]["manifest"]["pvh"]["files"]
    assert sorted(files) == ["c/0/0", "c/1/0", "c/2/0"]
    data = (store / "pvh" / "c" / "1" / "0").read_bytes()
    assert files["c/1/0"] == [len(data), f"{zlib.crc32(data):08x}"]


def test_a_flipped_byte_is_found_by_check_but_not_by_the_cheap_open(tmp_path):
    store = _write(tmp_path / "s.zarr")
    assert verify_checksums(store, open_store(store, stage="pvh").attrs["semvol"]["manifest"]) == (None, 6)
    _flip_a_byte(store)
    open_store(store, stage="pvh")  # sizes unchanged: opening stays cheap and reads no chunk
    found = check_store(store)
    assert not found.ok and found.stage == "pvh"
    assert found.problem.startswith(f"{store} is damaged: chunk c/1/0 of array 'pvh' is changed (CRC-32 ")
    assert found.problem.endswith("; rerun the stage that made it (`semvol build-pvh`)")


def test_a_truncated_chunk_is_refused_when_the_store_is_opened(tmp_path):
    store = _write(tmp_path / "s.zarr")
    chunk = store / "pvh" / "c" / "2" / "0"
    chunk.write_bytes(chunk.read_bytes()[:-5])
    found = check_store(store)
    assert not found.ok and "chunk c/2/0 of array 'pvh' is of " in found.problem
    assert "(truncated or replaced); rerun the stage that made it (`semvol build-pvh`)" in found.problem


def test_check_prints_ok_per_store_and_one_error_line_for_a_damaged_one(tmp_path):
    good, bad = _write(tmp_path / "good.zarr"), _write(tmp_path / "bad.zarr")
    result = run("check", good)
    assert result.exit_code == 0 and f"{good}: OK (pvh store, 6 chunk file(s) verified)" in result.stdout
    _flip_a_byte(bad)
    result = run("check", good, bad)
    msg = one_line_error(result)
    assert f"{good}: OK" in result.stdout and f"{bad}: DAMAGED" in result.stdout
    assert "bad.zarr is damaged: chunk c/1/0 of array 'pvh' is changed" in msg
    assert "rerun the stage that made it (`semvol build-pvh`)" in msg
    assert "is not a zarr store" in one_line_error(run("check", good, tmp_path))


def test_a_store_without_checksums_is_verified_by_its_counts_with_a_warning(tmp_path, caplog):
    store = _write(tmp_path / "old.zarr")
    g = zarr.open_group(str(store), mode="r+")  # as a semvol before checksums wrote it
    block = dict(g.attrs["semvol"])
    block["manifest"] = {k: {"chunks": v["chunks"], "bytes": v["bytes"]} for k, v in block["manifest"].items()}
    g.attrs["semvol"] = block
    _flip_a_byte(store)
    with caplog.at_level("WARNING", logger="semvol_cli.pipeline.check"):
        found = check_store(store)
    assert found.ok and not found.checksums and found.verified == 0
    assert "records no checksums" in caplog.text and "verified its chunk counts only" in caplog.text
    copy = tmp_path / "copy.zarr"
    shutil.copytree(store, copy)
    (copy / "pvh" / "c" / "0" / "0").unlink()
    assert "copy.zarr is incomplete: 1 chunk file(s) of array 'pvh' are missing" in check_store(copy).problem
