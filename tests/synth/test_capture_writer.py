"""`write_synth_capture`: the folder against CONTRACT §1-3, the readers, and its ground truth."""

from __future__ import annotations

import filecmp
import tomllib
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import OutputExistsError
from semvol_cli.joints import JOINT_NAMES
from semvol_cli.pipeline.synth import write_synth_capture
from semvol_cli.synth.appearance import Appearance
from semvol_cli.synth.config import SynthConfig
from semvol_cli.synth.scene import TakeLighting, build_scene

cv2 = pytest.importorskip("cv2")

CFG = SynthConfig(seed=11, rig="ring4", size=(160, 90), max_frames=3, grid_resolution=32)


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    return write_synth_capture(CFG, tmp_path_factory.mktemp("synth") / "cap").path


def _files(root: Path) -> list[str]:
    return sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.is_file())


def test_layout_is_the_contract_plus_ground_truth(capture):
    names = [f"cam_{i:02d}" for i in range(1, 5)]
    assert sorted(p.name for p in capture.iterdir()) == [
        "background", "calibration.toml", "capture.toml", "ground_truth", "images", "joints3d.csv"]
    assert sorted(p.name for p in (capture / "images").iterdir()) == names
    assert sorted(p.name for p in (capture / "background").iterdir()) == [f"{n}.png" for n in names]
    for n in names:
        assert sorted(p.name for p in (capture / "images" / n).iterdir()) == ["0000.jpg", "0001.jpg", "0002.jpg"]
        assert sorted(p.name for p in (capture / "ground_truth" / "masks" / n).iterdir()) == [
            "0000.png", "0001.png", "0002.png"]
    gt = sorted(p.name for p in (capture / "ground_truth").iterdir())
    assert gt == ["joints2d", "lighting.csv", "masks", "occupancy.zarr"]
    assert sorted(p.name for p in (capture / "ground_truth" / "joints2d").iterdir()) == [f"{n}.csv" for n in names]
    assert not list(capture.parent.glob(".*partial"))


def test_capture_loads_through_the_readers(capture):
    from semvol_cli.io.capture import load_capture
    from semvol_cli.io.joints_csv import read_joints_csv

    with load_capture(capture) as cap:
        assert cap.rig.names == ("cam_01", "cam_02", "cam_03", "cam_04")
        assert cap.frame_count == 3 and cap.fps == 30.0
        assert all(cap.has_clean_plate(n) for n in cap.names)
        img = cap.read("cam_02", 2)
        assert img.shape == (90, 160, 3)
        plate = cap.clean_plate("cam_02")
        assert plate.shape == (90, 160, 3)
    frames, joints = read_joints_csv(capture / "joints3d.csv")
    assert frames.tolist() == [0, 1, 2] and joints.shape == (3, 26, 3) and np.isfinite(joints).all()
    assert (joints[..., 2] > -0.01).all() and 1.0 < joints[:, 5, 2].max() < 2.1  # Z up, head top above


def test_calibration_reprojects_the_3d_joints_onto_the_2d_ground_truth(capture):
    from semvol_cli.io.calibration import read_calibration
    from semvol_cli.io.joints2d_csv import read_joints2d_csv
    from semvol_cli.io.joints_csv import read_joints_csv

    rig = read_calibration(capture / "calibration.toml")
    _, joints = read_joints_csv(capture / "joints3d.csv")
    seen = 0
    for cam in rig:
        frames, uv, vis = read_joints2d_csv(capture / "ground_truth" / "joints2d" / f"{cam.name}.csv")
        assert frames.tolist() == [0, 1, 2]
        proj, depth = cam.project(joints.reshape(-1, 3))
        front = (depth > 0).reshape(3, 26)
        err = np.linalg.norm(proj.reshape(3, 26, 2) - uv, axis=-1)
        assert np.nanmax(err[front]) < 0.5
        assert not vis[~front].any()
        seen += int(vis.sum())
    assert seen > 0.6 * 4 * 3 * 26


def test_masks_and_occupancy_store(capture):
    from semvol_cli.io.joints_csv import read_joints_csv
    from semvol_cli.io.stores import open_store, semvol_attrs

    g = open_store(capture / "ground_truth" / "occupancy.zarr", stage="occupancy")
    a = semvol_attrs(g)
    occ = g["occupancy"]
    assert occ.shape == (3, 32, 32, 32) and occ.dtype == np.uint8
    assert tuple(occ.metadata.dimension_names) == ("t", "z", "y", "x")
    assert a["grid_shape"] == [32, 32, 32] and a["voxel_size_m"] == pytest.approx(2.2 / 32)
    origin = g["origin"][:]
    assert g["frame_index"][:].tolist() == [0, 1, 2] and g["present"][:].all() and not g["clipped"][:].any()
    _, joints = read_joints_csv(capture / "joints3d.csv")
    for t in range(3):
        vol = occ[t]
        idx = np.rint((joints[t] - origin[t]) / a["voxel_size_m"]).astype(int)
        near = [vol[k - 1:k + 2, j - 1:j + 2, i - 1:i + 2].max() for i, j, k in idx]
        assert min(near) > 0  # the true volume holds every joint (within a voxel, see test_scene)
    for name in ("cam_01", "cam_03"):
        m = cv2.imread(str(capture / "ground_truth" / "masks" / name / "0001.png"), cv2.IMREAD_UNCHANGED)
        assert m.shape == (90, 160) and set(np.unique(m)) == {0, 255}


def test_capture_toml_records_every_seeded_choice(capture):
    meta = tomllib.loads((capture / "capture.toml").read_text(encoding="utf-8"))
    assert meta["fps"] == 30.0 and meta["up_axis"] == "z" and meta["subject"] and meta["notes"]
    rec = meta["synth"]
    assert SynthConfig.from_dict(rec["config"]) == CFG
    scene = build_scene(CFG)
    assert rec["body"] == scene.posed.body.shape
    assert Appearance.from_dict(rec["appearance"]) == scene.appearance
    assert TakeLighting.from_dict(rec["lighting"]) == scene.lighting
    assert rec["noise"]["sigma"] == list(scene.noise_sigma) and rec["room"]["seed"] == scene.room_seed
    assert rec["motion"]["file"] == "02_01.bvh" and rec["motion"]["frames"] == 3
    assert rec["rig"]["kind"] == "ring4" and rec["visibility"]["tolerance_m"] == 0.12
    assert set(rec["placement"]) >= {"heading_deg", "offset_m"}
    lighting = np.loadtxt(capture / "ground_truth" / "lighting.csv", delimiter=",", skiprows=1)
    assert lighting.shape == (3, 8)
    np.testing.assert_allclose(lighting[1, 1], scene.lighting.at(1 / 30).exposure, rtol=1e-5)


def test_the_recorded_config_regenerates_the_capture_bit_for_bit(capture, tmp_path):
    rec = tomllib.loads((capture / "capture.toml").read_text(encoding="utf-8"))["synth"]["config"]
    again = write_synth_capture(SynthConfig.from_dict(rec), tmp_path / "again").path
    assert _files(again) == _files(capture)
    _, mismatch, errors = filecmp.cmpfiles(capture, again, _files(capture), shallow=False)
    assert mismatch == [] and errors == []


def test_workers_give_the_same_capture(tmp_path):
    cfg = SynthConfig(seed=2, rig="ring4", size=(96, 54), max_frames=2, grid_resolution=16, masks=False)
    one = write_synth_capture(cfg, tmp_path / "one").path
    two = write_synth_capture(cfg, tmp_path / "two", workers=2).path
    _, mismatch, errors = filecmp.cmpfiles(one, two, _files(one), shallow=False)
    assert mismatch == [] and errors == []


def test_png_frames_and_no_masks(tmp_path):
    cfg = SynthConfig(seed=1, rig="h36m4", size=(64, 36), max_frames=1, grid_resolution=16, jpeg_quality=None,
                      masks=False)
    root = write_synth_capture(cfg, tmp_path / "png").path
    assert [p.name for p in (root / "images" / "cam_01").iterdir()] == ["0000.png"]
    assert not (root / "ground_truth" / "masks").exists()
    meta = tomllib.loads((root / "capture.toml").read_text(encoding="utf-8"))
    assert SynthConfig.from_dict(meta["synth"]["config"]).jpeg_quality is None


def test_outputs_are_never_clobbered_or_left_half_written(tmp_path, monkeypatch):
    cfg = SynthConfig(seed=1, rig="ring4", size=(64, 36), max_frames=1, grid_resolution=16, masks=False)
    dest = write_synth_capture(cfg, tmp_path / "cap").path
    with pytest.raises(OutputExistsError, match="--overwrite"):
        write_synth_capture(cfg, dest)
    other = tmp_path / "mine"
    other.mkdir()
    (other / "thesis.tex").write_text("precious")
    with pytest.raises(OutputExistsError, match="not a capture folder"):
        write_synth_capture(cfg, other, overwrite=True)
    assert (other / "thesis.tex").read_text() == "precious"

    import semvol_cli.pipeline.synth as writer

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(writer, "write_joints_csv", boom)  # the name the writer calls
    with pytest.raises(RuntimeError):
        write_synth_capture(cfg, tmp_path / "broken")
    with pytest.raises(RuntimeError):
        write_synth_capture(cfg, dest, overwrite=True)
    assert not (tmp_path / "broken").exists() and not list(tmp_path.glob(".*partial"))
    assert (dest / "capture.toml").is_file()  # the old capture is still whole
    monkeypatch.undo()
    write_synth_capture(SynthConfig(seed=2, rig="ring4", size=(64, 36), max_frames=2, grid_resolution=16,
                                    masks=False), dest, overwrite=True)
    assert len(list((dest / "images" / "cam_01").iterdir())) == 2


def test_every_joint_name_is_in_the_2d_header(capture):
    head = (capture / "ground_truth" / "joints2d" / "cam_01.csv").read_text().splitlines()[0].split(",")
    assert head[0] == "frame" and len(head) == 1 + 3 * 26
    assert head[1:4] == ["Hips_u", "Hips_v", "Hips_visible"] and head[-1] == f"{JOINT_NAMES[-1]}_visible"
