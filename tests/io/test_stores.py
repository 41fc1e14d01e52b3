"""Atomic, versioned zarr stores."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import OutputExistsError, StoreError, StoreNotFoundError
from semvol_cli.io.stores import STORE_FORMAT, create_store, open_store


def _write(path, value=1.0, overwrite=False, fail=False):
    with create_store(path, stage="pvh", overwrite=overwrite, attrs={"note": "x"}) as g:
        for name, shape, dtype in (("frame_index", (2,), "int64"), ("origin", (2, 3), "float64"),
                                   ("present", (2,), "bool")):
            g.create_array(name, shape=shape, dtype=dtype, fill_value=0)
        a = g.create_array("pvh", shape=(2, 3), chunks=(1, 3), dtype="float32", fill_value=0.0,
                           dimension_names=("t", "x"))
        a[0] = value
        if fail:
            raise RuntimeError("killed half-way")
        a[1] = value


def test_round_trip_and_attrs(tmp_path):
    p = tmp_path / "s.zarr"
    _write(p)
    g = open_store(p, stage="pvh")
    block = g.attrs["semvol"]
    assert block["complete"] is True and block["format"] == STORE_FORMAT and block["note"] == "x"
    np.testing.assert_array_equal(g["pvh"][:], np.ones((2, 3)))


def test_failure_leaves_nothing_that_looks_finished(tmp_path):
    p = tmp_path / "s.zarr"
    with pytest.raises(RuntimeError):
        _write(p, fail=True)
    assert not p.exists()
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(StoreNotFoundError):
        open_store(p, stage="pvh")


def test_failed_overwrite_keeps_the_old_store(tmp_path):
    p = tmp_path / "s.zarr"
    _write(p, value=1.0)
    with pytest.raises(OutputExistsError, match="--overwrite"):
        _write(p, value=2.0)
    with pytest.raises(RuntimeError):
        _write(p, value=3.0, overwrite=True, fail=True)
    assert open_store(p, stage="pvh")["pvh"][0, 0] == 1.0
    _write(p, value=4.0, overwrite=True)
    assert open_store(p, stage="pvh")["pvh"][1, 0] == 4.0
    assert sorted(x.name for x in tmp_path.iterdir()) == ["s.zarr"]


def test_partial_store_of_a_killed_run_is_reported(tmp_path):
    p = tmp_path / "s.zarr"
    (tmp_path / ".s.zarr.partial").mkdir()
    with pytest.raises(StoreNotFoundError, match="interrupted"):
        open_store(p, stage="pvh")
    _write(p)  # the stale partial is replaced
    assert open_store(p, stage="pvh")


def test_wrong_stage_and_foreign_stores(tmp_path):
    import zarr

    p = tmp_path / "s.zarr"
    _write(p)
    with pytest.raises(StoreError, match="'pvh' store.*semvol mattes"):
        open_store(p, stage="mattes")
    zarr.open_group(str(tmp_path / "plain.zarr"), mode="w")
    with pytest.raises(StoreError, match="not one written by semvol"):
        open_store(tmp_path / "plain.zarr", stage="pvh")
    (tmp_path / "junk").mkdir()
    with pytest.raises(StoreError):
        open_store(tmp_path / "junk", stage="pvh")


def test_outputs_that_cannot_be_written_are_refused_before_any_work(tmp_path):
    from semvol_cli.errors import OutputPathError
    from semvol_cli.io.stores import check_output_path

    (tmp_path / "afile").write_text("x")
    with pytest.raises(OutputPathError, match="afile is a file, not a folder"):
        check_output_path(tmp_path / "afile" / "deeper" / "out.zarr", overwrite=True)
    with pytest.raises(OutputPathError, match="writes a folder there"):
        check_output_path(tmp_path / "afile", overwrite=True, folder=True)
    (tmp_path / "adir").mkdir()
    with pytest.raises(OutputPathError, match="writes a file there"):
        check_output_path(tmp_path / "adir", overwrite=True, folder=False)
    with pytest.raises(OutputExistsError):
        check_output_path(tmp_path / "adir", overwrite=False, folder=True)
    check_output_path(tmp_path / "adir", overwrite=True, folder=True)
    check_output_path(tmp_path / "new" / "x.zarr", overwrite=False, folder=True)  # a missing folder is made later


def test_a_store_without_one_of_its_stages_arrays_is_damaged(tmp_path):
    import shutil

    p = tmp_path / "m.zarr"
    with create_store(p, stage="mattes", overwrite=False, attrs={}) as g:
        g.create_array("frame_index", shape=(2,), dtype="int64", fill_value=0)[:] = [0, 1]
        g.create_array("matte", shape=(2, 1, 4, 4), dtype="uint8", fill_value=0)
    assert open_store(p, stage="mattes") is not None
    shutil.rmtree(p / "matte")
    with pytest.raises(StoreError, match="damaged 'mattes' store: it has no matte array; make it again with "
                                         "`semvol mattes`"):
        open_store(p, stage="mattes")


def test_per_frame_arrays_that_disagree_with_the_frames_are_a_damaged_store(tmp_path):
    import numpy as np

    from semvol_cli.io.stores import create_store, open_store

    def make(name, **arrays):
        with create_store(tmp_path / name, stage="result", overwrite=False, attrs={"cameras": ["a", "b"]}) as g:
            base = {"frame_index": np.arange(4), "joints": np.zeros((4, 26, 3), np.float32),
                    "volume": np.zeros((4, 1, 2, 2, 2), np.float32), "origin": np.zeros((4, 3)),
                    "present": np.ones(4, bool)} | arrays
            for k, v in base.items():
                g.create_array(k, data=v)
        return tmp_path / name

    open_store(make("good.zarr"), stage="result")
    cases = (("few.zarr", {"frame_index": np.arange(2)}, "present has shape (4,), expected 2 frames"),
             ("ten.zarr", {"joints": np.zeros((4, 10, 3), np.float32)}, "expected (frames, 26, 3)"),
             ("raw.zarr", {"joints_raw": np.zeros((3, 26, 3), np.float32)}, "joints_raw"))
    for name, arrays, message in cases:
        with pytest.raises(StoreError, match="damaged 'result' store") as info:
            open_store(make(name, **arrays), stage="result")
        assert message in str(info.value) and "semvol infer" in str(info.value)


def test_capture_fingerprint_follows_the_calibration_and_the_frame_count():
    from semvol_cli.geometry.camera import Camera
    from semvol_cli.io.stores import capture_fingerprint
    from semvol_cli.testing import camera_ring

    cams = camera_ring(3)
    fp = capture_fingerprint(cams, 10)
    assert fp.startswith("sha256:") and len(fp) == 7 + 64
    assert capture_fingerprint(camera_ring(3), 10) == fp  # deterministic
    assert capture_fingerprint(cams, 11) != fp
    c = cams[1]

    def moved(dt):
        return [cams[0], Camera(name=c.name, size=c.size, matrix=c.matrix, distortions=c.distortions,
                                rotation=c.rotation, translation=c.translation + dt), cams[2]]

    assert capture_fingerprint(moved([1e-3, 0, 0]), 10) != fp
    assert capture_fingerprint(moved([1e-9, 0, 0]), 10) == fp  # rounded: a round trip through a file agrees
    assert capture_fingerprint([cams[0], c.renamed("other"), cams[2]], 10) != fp


def test_a_store_of_another_capture_is_refused_and_one_without_a_fingerprint_read(tmp_path, caplog):
    from semvol_cli.io.stores import Provenance

    p = tmp_path / "s.zarr"
    _write(p)
    here = Provenance(capture="/caps/here", fingerprint="sha256:" + "a" * 64)
    with caplog.at_level("WARNING"):
        open_store(p, stage="pvh", made_from=here)
        open_store(p, stage="pvh", made_from=here)
    assert caplog.text.count("records no capture fingerprint") == 1
    with create_store(tmp_path / "t.zarr", stage="pvh", overwrite=False,
                      attrs={"capture": "/caps/there", "capture_fingerprint": "sha256:" + "b" * 64}) as g:
        for name, shape, dtype in (("frame_index", (2,), "int64"), ("origin", (2, 3), "float64"),
                                   ("present", (2,), "bool")):
            g.create_array(name, shape=shape, dtype=dtype, fill_value=0)
    with pytest.raises(StoreError, match=r"t.zarr was made from another capture or calibration \(/caps/there, "
                                         r"sha256:bbbbbbbbbbbb\) than /caps/here \(sha256:aaaaaaaaaaaa\)"):
        open_store(tmp_path / "t.zarr", stage="pvh", made_from=here)
    assert open_store(tmp_path / "t.zarr", stage="pvh", made_from=Provenance(
        capture="/caps/there", fingerprint="sha256:" + "b" * 64)) is not None


def test_a_store_records_its_chunk_files_and_refuses_a_partial_copy(tmp_path):
    import shutil

    import zarr

    p = tmp_path / "s.zarr"
    _write(p)
    manifest = open_store(p, stage="pvh").attrs["semvol"]["manifest"]
    # two chunks of pvh written; the other arrays hold only fill values, so zarr wrote no chunk file
    assert manifest["pvh"]["chunks"] == 2 and manifest["pvh"]["bytes"] > 0
    assert manifest["origin"] == {"chunks": 0, "bytes": 0, "files": {}}
    copy = tmp_path / "copy.zarr"
    shutil.copytree(p, copy)
    (copy / "pvh" / "c" / "1" / "0").unlink()
    with pytest.raises(StoreError, match=r"copy.zarr is incomplete: 1 chunk file\(s\) of array 'pvh' are missing "
                                         r".*rerun `semvol build-pvh`"):
        open_store(copy, stage="pvh")
    g = zarr.open_group(str(copy), mode="r+")  # a store of an older semvol: no manifest, read as before
    g.attrs["semvol"] = {k: v for k, v in g.attrs["semvol"].items() if k != "manifest"}
    assert open_store(copy, stage="pvh")["pvh"][1].tolist() == [0.0, 0.0, 0.0]


def test_a_truncated_array_metadata_file_is_one_line(tmp_path):
    p = tmp_path / "s.zarr"
    _write(p)
    meta = p / "origin" / "zarr.json"
    meta.write_bytes(meta.read_bytes()[:40])
    with pytest.raises(StoreError, match=r"s.zarr: the metadata of its 'origin' array \(origin/zarr.json\) is "
                                         r"damaged \(JSONDecodeError\); make the store again with `semvol build-pvh`"):
        open_store(p, stage="pvh")
