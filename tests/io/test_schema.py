"""Typed store blocks (semvol_cli.io.schema): round trips, refusals, older blocks, check_same_rig."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import StoreError
from semvol_cli.io.schema import (
    SCHEMAS,
    STORE_FORMAT,
    LabelsMeta,
    MattesMeta,
    MissingKeyError,
    PVHMeta,
    ResultMeta,
    check_same_rig,
    meta_from_attrs,
)
from semvol_cli.io.stores import create_store, open_store, open_typed

HEADER = {"format": STORE_FORMAT, "complete": True, "software": "semvol 0.1.0", "capture": "/data/take",
          "capture_fingerprint": "sha256:ab", "fps": 30.0, "manifest": {"frame_index": {"chunks": 1}}}
PVH = {"channel_names": ["occupancy"], "voxel_size_m": 0.05, "grid_shape": [44, 44, 44], "grid_size_m": 2.2,
       "cameras": ["cam_01", "cam_02"], "pvh": {"combine": "product"}, "semantic": {"form": "none"},
       "mattes": "/data/m.zarr", "axes": "z, y, x"}
#: full blocks as the current writers make them (with keys the schema keeps in ``extra``)
BLOCKS = {
    "mattes": {"cameras": ["cam_01", "cam_02"], "image_sizes": [[64, 48], [32, 24]], "matte": {"threshold": 0.5},
               "calibration": "/data/c.toml", "clean_plates": {"cam_01": "estimated"}, "encoding": "uint8"},
    "labels": {"cameras": ["cam_01"], "image_sizes": [[64, 48]], "joint_names": ["Hips"], "detector": {"name": "cpm"},
               "belief_scale": 0.25, "mattes": "/data/m.zarr", "calibration": "/data/c.toml",
               "sides": {"detector": "image"}},
    "pvh": PVH,
    "result": PVH | {"model": {"path": "model.pt"}, "source_pvh": "/data/p.zarr", "fusion": {"applied": True}},
    "pairs": {"variants": [{"cams": 2, "start": 0, "views": ["cam_01", "cam_02"]}], "cameras": ["cam_01", "cam_02"],
              "channel_names": ["occupancy"], "voxel_size_m": 0.05, "grid_size_m": 2.2, "grid_shape": [44, 44, 44],
              "pairs": {"cams": [2]}, "pvh": {"combine": "product"}, "split": "train", "subject": "s1"},
}


@pytest.mark.parametrize("kind", sorted(SCHEMAS))
def test_round_trip(kind):
    block = {"stage": kind} | HEADER | BLOCKS[kind]
    meta = meta_from_attrs(block, path="x.zarr")
    assert type(meta) is SCHEMAS[kind] and meta.KIND == kind
    assert meta.to_attrs() == block
    assert type(meta).from_attrs(meta.to_attrs(), path="x.zarr") == meta
    assert "format" not in meta.stage_attrs() and "manifest" not in meta.stage_attrs()


def test_typed_values():
    meta = meta_from_attrs({"stage": "mattes"} | HEADER | BLOCKS["mattes"], path="m.zarr")
    assert meta.cameras == ("cam_01", "cam_02") and meta.image_sizes == ((64, 48), (32, 24))
    assert meta.get("clean_plates") == {"cam_01": "estimated"} and meta.fps == 30.0
    pvh = meta_from_attrs({"stage": "result"} | BLOCKS["result"], path="r.zarr")
    assert isinstance(pvh, ResultMeta) and pvh.grid_shape == (44, 44, 44) and pvh.voxel_size_m == 0.05


def test_missing_key_names_store_and_command():
    block = {"stage": "pvh"} | {k: v for k, v in PVH.items() if k != "voxel_size_m"}
    with pytest.raises(MissingKeyError, match=r"^p\.zarr records no 'voxel_size_m' .*`semvol build-pvh`$"):
        PVHMeta.from_attrs(block, path="p.zarr")


@pytest.mark.parametrize(("key", "value"), [("cameras", "cam_01"), ("image_sizes", [[64]]), ("fps", "thirty"),
                                            ("capture", 3), ("matte", [1])])
def test_mistyped_key_names_store_and_key(key, value):
    block = {"stage": "mattes"} | BLOCKS["mattes"] | {key: value}
    with pytest.raises(StoreError, match=rf"^m\.zarr: the '{key}' of its semvol block is .* `semvol mattes`$"):
        MattesMeta.from_attrs(block, path="m.zarr")


def test_sizes_of_other_cameras_refused():
    block = BLOCKS["labels"] | {"cameras": ["cam_01", "cam_02"]}
    with pytest.raises(StoreError, match="1 image size.* for 2 camera"):
        LabelsMeta.from_attrs(block, path="l.zarr")


def test_mattes_held_reduced_say_so_and_older_stores_hold_the_frames_size():
    old = MattesMeta.from_attrs(BLOCKS["mattes"], path="m.zarr")
    assert old.stored_sizes == () and old.held_size("cam_02") == (32, 24)
    new = MattesMeta.from_attrs(BLOCKS["mattes"] | {"stored_sizes": [[32, 24], [16, 12]]}, path="m.zarr")
    assert new.held_size("cam_01") == (32, 24) and new.held_size("cam_02") == (16, 12)
    assert new.image_sizes == ((64, 48), (32, 24))
    with pytest.raises(StoreError, match="1 stored size.* for 2 camera"):
        MattesMeta.from_attrs(BLOCKS["mattes"] | {"stored_sizes": [[32, 24]]}, path="m.zarr")


def test_newer_format_refused():
    with pytest.raises(StoreError, match=rf"format {STORE_FORMAT + 1}, written by a newer semvol .*upgrade semvol"):
        meta_from_attrs({"stage": "pvh", "format": STORE_FORMAT + 1} | PVH, path="p.zarr")


def test_older_blocks_read():
    """A block of a semvol before format versions, fingerprints, manifests and the labels' sizes."""
    old = {"stage": "labels", "complete": True, "software": "semvol 0.0.9", "cameras": ["cam_01"],
           "detector": {"name": "openpose"}}
    meta = meta_from_attrs(old, path="l.zarr")
    assert meta.format == 0 and meta.image_sizes == () and meta.capture_fingerprint is None and meta.fps is None
    assert check_same_rig({"cam_01": (64, 48)}, meta, path="l.zarr", against="c") == ["cam_01"]  # sizes unrecorded


def _old_pvh_store(path):
    """A pvh store as the previous semvol wrote it: the current block less the keys added since."""
    block = {k: v for k, v in PVH.items() if k not in ("cameras", "semantic", "mattes", "axes")}
    with create_store(path, stage="pvh", overwrite=False, attrs=block) as g:
        for name, shape, dtype in (("frame_index", (2,), "int64"), ("origin", (2, 3), "float64"),
                                   ("present", (2,), "bool")):
            g.create_array(name, shape=shape, dtype=dtype, fill_value=0)
    return path


def test_store_of_previous_version_opens_typed(tmp_path):
    group, meta = open_typed(_old_pvh_store(tmp_path / "p.zarr"), "pvh")
    assert isinstance(meta, PVHMeta) and meta.cameras == () and meta.semantic == {} and meta.mattes is None
    assert meta.grid_shape == (44, 44, 44) and meta.complete and meta.manifest is not None
    assert group.meta is meta and np.asarray(group["frame_index"][:]).shape == (2,)


def test_store_lacking_a_required_key_opens_but_refuses_typed(tmp_path):
    path = tmp_path / "p.zarr"
    with create_store(path, stage="pvh", overwrite=False, attrs={}) as g:
        for name, shape, dtype in (("frame_index", (1,), "int64"), ("origin", (1, 3), "float64"),
                                   ("present", (1,), "bool")):
            g.create_array(name, shape=shape, dtype=dtype, fill_value=0)
    assert "frame_index" in open_store(path, stage="pvh")  # a reader of arrays alone
    with pytest.raises(MissingKeyError, match=rf"^{path} records no 'voxel_size_m', 'grid_shape'"):
        open_typed(path, "pvh")


def test_check_same_rig_messages():
    meta = MattesMeta.from_attrs(BLOCKS["mattes"], path="m.zarr")
    sizes = {"cam_01": (64, 48), "cam_02": (32, 24)}
    assert check_same_rig(sizes, meta, path="m.zarr", against="the calibration of take") == ["cam_01", "cam_02"]
    with pytest.raises(StoreError, match=r"^m\.zarr has no mattes of camera\(s\) cam_03 \(it has cam_01, cam_02\) "
                                         r"for the calibration of take; make it again .*`semvol mattes`$"):
        check_same_rig(sizes | {"cam_03": (8, 8)}, meta, path="m.zarr", against="the calibration of take")
    with pytest.raises(StoreError, match=r"^m\.zarr: the mattes of camera 'cam_02' are 32x24 px, not 30x20 as in "
                                         r"the labels store l\.zarr; label again$"):
        check_same_rig(sizes | {"cam_02": (30, 20)}, meta, path="m.zarr", against="the labels store l.zarr",
                       fix="label again")
    assert check_same_rig({"cam_03": (8, 8), "cam_01": (64, 48)}, meta, path="m.zarr", against="r",
                          any_of=True) == ["cam_01"]
    with pytest.raises(StoreError, match="no mattes of camera.*cam_03"):
        check_same_rig({"cam_03": (8, 8)}, meta, path="m.zarr", against="r", any_of=True)
