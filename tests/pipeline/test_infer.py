"""``semvol infer`` from compact stores (PVH and result volumes as uint8 255 p) against the older
float32 stores, on 6 frames of the bundled example: the joints 0.3 mm apart on average (at most
3 mm; measured 2026-12-23), the refined volume within 0.013 per voxel."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from semvol_cli.api import infer
from semvol_cli.io.capture import load_capture
from semvol_cli.io.codecs import UNIT_MAX_ERROR
from semvol_cli.io.stores import open_store
from semvol_cli.pipeline import infer as infer_mod
from semvol_cli.pipeline import pvh as pvh_mod
from semvol_cli.pipeline.infer import DEFAULT_MODEL, build_capture_pvh, infer_store, load_trained

EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
#: how far the joints of the two paths may be apart (metres), on average and at most: the PVH's
#: values differ by at most 0.5/255, and the network's joints move by 0.3 mm on average for that
#: (the issue's bound on the MPJPE of a faster path is 1 mm)
JOINT_MEAN_TOLERANCE_M = 0.001
JOINT_MAX_TOLERANCE_M = 0.008  # 6.1 mm measured 2026-12-24 with the cpm's flip test


def _float32_volume(group, name, *, shape, chunks, dimension_names):
    """The layout of the stores before compact stores: float32, zarr's default codec."""
    return group.create_array(name, shape=shape, chunks=chunks, dtype="float32", fill_value=0.0,
                              dimension_names=dimension_names)


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    if not DEFAULT_MODEL.is_file():
        pytest.skip("no packaged default model")
    loaded = load_trained(None, device="cpu")
    root = tmp_path_factory.mktemp("infer_compact")
    out = {"dirs": {}}
    with pytest.MonkeyPatch.context() as mp, load_capture(EXAMPLE, frames=slice(0, 6)) as cap:
        for name in ("old", "new"):
            if name == "old":
                mp.setattr(pvh_mod, "create_unit_volume", _float32_volume)
                mp.setattr(infer_mod, "create_unit_volume", _float32_volume)
            else:
                mp.undo()
            work = root / name
            work.mkdir()
            out["dirs"][name] = work
            pvh = build_capture_pvh(cap, ["cam_01", "cam_02"], work, loaded=loaded)
            infer_store(pvh, work / "result.zarr", loaded=loaded, rig=cap.rig, labels=work / "labels.zarr")
            out[name] = (open_store(pvh, stage="pvh", arrays=("pvh",)), open_store(work / "result.zarr",
                                                                                  stage="result"))
    return out


def test_the_stores_are_compact_and_read_as_float32(both):
    for name, want in (("old", "float32"), ("new", "uint8")):
        pvh, res = both[name]
        assert pvh["pvh"]._array.dtype == want and res["volume"]._array.dtype == want  # as stored
        assert pvh["pvh"].dtype == np.float32 and np.asarray(res["volume"][:]).dtype == np.float32
    old, new = (np.asarray(both[k][0]["pvh"][:]) for k in ("old", "new"))
    assert old.max() > 0.5 and np.abs(new - old).max() <= UNIT_MAX_ERROR + 1e-6


def test_joints_and_volume_equal_the_float32_path_within_tolerance(both):
    (_, old), (_, new) = both["old"], both["new"]
    np.testing.assert_array_equal(old["present"][:], new["present"][:])
    for key in ("joints_raw", "joints_lstm", "joints"):
        a, b = np.asarray(old[key][:]), np.asarray(new[key][:])
        assert np.array_equal(np.isnan(a), np.isnan(b))
        d = np.linalg.norm(a - b, axis=-1)
        assert np.nanmean(d) < JOINT_MEAN_TOLERANCE_M, f"{key}: {np.nanmean(d) * 1000:.2f} mm apart on average"
        assert np.nanmax(d) < JOINT_MAX_TOLERANCE_M, f"{key}: {np.nanmax(d) * 1000:.2f} mm apart at most"
    va, vb = np.asarray(old["volume"][:]), np.asarray(new["volume"][:])
    assert np.abs(va - vb).max() < 0.03 and np.abs(va - vb).mean() < 0.002
    inside_a, inside_b = va >= 0.5, vb >= 0.5
    assert (inside_a & inside_b).sum() / (inside_a | inside_b).sum() > 0.99  # IoU of the meshed level


def _reduced(tmp_path: Path, side: int):
    loaded = load_trained(None, device="cpu")
    with load_capture(EXAMPLE, frames=slice(0, 6)) as cap:
        pvh = build_capture_pvh(cap, ["cam_01", "cam_02"], tmp_path, loaded=loaded, matte_side=side)
        infer_store(pvh, tmp_path / "result.zarr", loaded=loaded, rig=cap.rig, labels=tmp_path / "labels.zarr")
    return open_store(pvh, stage="pvh", arrays=("pvh",)), open_store(tmp_path / "result.zarr", stage="result")


def test_mattes_at_a_side_the_images_do_not_exceed_change_nothing(both, tmp_path):
    pvh, res = _reduced(tmp_path, 640)  # the example is 320 x 180: computed at full resolution
    np.testing.assert_array_equal(np.asarray(pvh["pvh"][:]), np.asarray(both["new"][0]["pvh"][:]))
    np.testing.assert_array_equal(np.asarray(res["joints"][:]), np.asarray(both["new"][1]["joints"][:]))


#: mattes computed at half the example's resolution (160 x 90, where a 69 mm voxel spans 2-3 px): how
#: far the joints may move (metres, mean over joints and frames). Measured 2026-12-23: 27 mm for the
#: network's joints; too coarse for this small example, which `--matte-side auto` leaves at full resolution
#: (docs/performance.md has the 1080 x 1920 take at 640 px)
HALF_RES_JOINT_MEAN_M = 0.05


def test_mattes_at_half_resolution_move_the_joints_little(both, tmp_path):
    pvh, res = _reduced(tmp_path, 160)
    ref = both["new"][1]
    mattes = open_store(tmp_path / "mattes.zarr", stage="mattes")
    assert mattes.attrs["semvol"]["computed_at"] == {"max_side": 160, "scale": {"cam_01": 0.5, "cam_02": 0.5}}
    # kept at that size, never enlarged back: the PVH samples them with the cameras scaled to them
    assert mattes["matte"].shape == (6, 2, 90, 160) and mattes.attrs["semvol"]["stored_sizes"] == [[160, 90]] * 2
    for key in ("joints_raw", "joints"):
        d = np.linalg.norm(np.asarray(res[key][:]) - np.asarray(ref[key][:]), axis=-1)
        assert np.nanmean(d) < HALF_RES_JOINT_MEAN_M, (key, np.nanmean(d))


def test_infer_chooses_full_resolution_mattes_for_the_example_by_default(both, tmp_path, caplog):
    """``semvol infer``'s default ``--matte-side auto`` keeps the bundled example (a voxel spans 4-5 px)
    at full resolution: the network's joints are those of ``--matte-side 0`` exactly."""
    caplog.set_level("INFO", logger="semvol_cli.pipeline.infer_request")
    infer(EXAMPLE, tmp_path / "result.zarr", views="cam_01,cam_02", frames="0:6", device="cpu")
    assert "--matte-side auto: mattes at full resolution" in caplog.text
    res, ref = open_store(tmp_path / "result.zarr", stage="result"), both["new"][1]
    for key in ("joints_raw", "joints_lstm"):  # `joints` is smoothed over the take's fps, which `both` lacks
        np.testing.assert_array_equal(np.asarray(res[key][:]), np.asarray(ref[key][:]))


def test_the_frames_the_network_takes_at_once_change_nothing(both, tmp_path, monkeypatch):
    """:data:`~semvol_cli.pipeline.infer.CHUNK` (32 frames at once) is a speed setting only: the same
    PVH run 2 frames at a time gives the same joints but for float rounding (measured: 2e-7 m at most)
    and the same stored volume but where rounding crosses a 1/255 step."""
    loaded = load_trained(None, device="cpu")
    assert infer_mod.CHUNK == 32
    monkeypatch.setattr(infer_mod, "CHUNK", 2)
    infer_store(both["dirs"]["new"] / "pvh.zarr", tmp_path / "r.zarr", loaded=loaded, fusion=None)
    res, ref = open_store(tmp_path / "r.zarr", stage="result"), both["new"][1]
    for key in ("joints_raw", "joints_lstm"):
        np.testing.assert_allclose(np.asarray(res[key][:]), np.asarray(ref[key][:]), rtol=0, atol=1e-6)
    va, vb = np.asarray(res["volume"][:]), np.asarray(ref["volume"][:])
    assert np.abs(va - vb).max() <= 1 / 255 + 1e-6 and (va != vb).mean() < 1e-3


#: the generator folded for inference (``LoadedModel.inference``, what ``infer_store`` runs on the CPU)
#: against the plain generator on the example's PVH: how far the joints (metres) and the volume
#: (probability per voxel) may be apart. Measured 2026-12-24: 0.0007 mm and 2e-6 at most (float rounding)
FAST_JOINT_TOLERANCE_M = 5e-5
FAST_VOLUME_TOLERANCE = 1e-4


def test_the_folded_network_gives_the_plain_generators_joints_and_volume(both, tmp_path):
    fast, plain = load_trained(None, device="cpu"), load_trained(None, device="cpu", fast=False)
    assert fast.inference is not None and fast.network is fast.inference
    assert plain.inference is None and plain.network is plain.model.generator
    x = torch.from_numpy(np.asarray(both["new"][0]["pvh"][:], dtype=np.float32)[:, :fast.model.config.in_channels])
    with torch.no_grad():
        got, want = fast.network(x), plain.model.generator(x)
    metres = fast.grid["size_m"] / 2  # normalised grid coordinates -> metres
    assert float(torch.linalg.norm(got.joints - want.joints, dim=-1).max()) * metres < FAST_JOINT_TOLERANCE_M
    assert float((got.volume - want.volume).abs().max()) < FAST_VOLUME_TOLERANCE
    assert float(want.volume.max()) > 0.5  # a body, not an empty volume both agree on
    # end to end: the result store of the plain path against the fast one's (`both`, the default)
    infer_store(both["dirs"]["new"] / "pvh.zarr", tmp_path / "plain.zarr", loaded=plain, fusion=None)
    res, ref = open_store(tmp_path / "plain.zarr", stage="result"), both["new"][1]
    for key in ("joints_raw", "joints_lstm"):
        d = np.linalg.norm(np.asarray(res[key][:]) - np.asarray(ref[key][:]), axis=-1)
        assert np.nanmax(d) < FAST_JOINT_TOLERANCE_M, (key, np.nanmax(d))
    va, vb = np.asarray(res["volume"][:]), np.asarray(ref["volume"][:])
    assert np.abs(va - vb).max() <= 1 / 255 + 1e-6 and (va != vb).mean() < 1e-3  # a 1/255 step crossed at most


def test_a_pvh_store_of_one_chunk_a_channel_gives_the_same_joints(both, tmp_path, monkeypatch):
    """PVH stores keep a frame's channels in one chunk file (docs/performance.md, "Fast path, fifth
    step"); one of the older layout, a chunk file per frame and channel, gives the same PVH and joints."""
    made = pvh_mod.create_unit_volume

    def one_a_channel(group, name, *, shape, chunks, dimension_names):
        return made(group, name, shape=shape, chunks=(1, 1, *chunks[2:]), dimension_names=dimension_names)

    new_pvh = open_store(both["dirs"]["new"] / "pvh.zarr", stage="pvh", arrays=("pvh",))
    assert new_pvh["pvh"]._array.chunks == (1, *new_pvh["pvh"].shape[1:])
    monkeypatch.setattr(pvh_mod, "create_unit_volume", one_a_channel)
    loaded = load_trained(None, device="cpu")
    with load_capture(EXAMPLE, frames=slice(0, 6)) as cap:
        pvh = build_capture_pvh(cap, ["cam_01", "cam_02"], tmp_path, loaded=loaded)
        infer_store(pvh, tmp_path / "result.zarr", loaded=loaded, rig=cap.rig, labels=tmp_path / "labels.zarr")
    old_pvh = open_store(pvh, stage="pvh", arrays=("pvh",))
    assert old_pvh["pvh"]._array.chunks == (1, 1, *new_pvh["pvh"].shape[2:])
    np.testing.assert_array_equal(np.asarray(old_pvh["pvh"][:]), np.asarray(new_pvh["pvh"][:]))
    res, ref = open_store(tmp_path / "result.zarr", stage="result"), both["new"][1]
    for key in ("joints_raw", "joints_lstm", "joints", "volume"):
        np.testing.assert_allclose(np.asarray(res[key][:]), np.asarray(ref[key][:]), rtol=0, atol=1e-6)
