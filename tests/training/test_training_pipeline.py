"""Training pairs, the trainer (schedule, checkpoints, resume), inference and joint export.

Everything runs on two tiny synthetic captures (4 cameras, 160x90, 6 frames) and a 16³ model
(fixtures in ``conftest.py``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from semvol_cli.cli import app
from semvol_cli.errors import ConfigError
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.models import (
    build_model,
    denormalize_joints,
    encoder_pretrain_step,
    make_optimizers,
    train_step,
)
from semvol_cli.training.pair_dataset import PairDataset, SequenceDataset, load_pairs, rotate_batch
from semvol_cli.training.pairs import build_pairs
from semvol_cli.training.train import TrainOptions, train

pytest.importorskip("cv2")
runner = CliRunner()
EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
#: the 21 joints that lie inside the body (not the five end joints)
INNER = [i for i in range(26) if i not in (5, 10, 15, 20, 25)]


def run(*args):
    return runner.invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def run_dir(pairs, tiny_model_config, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "run"
    train(pairs, out, config=tiny_model_config, options=TrainOptions(epochs=(1, 1, 1), cams=(2,), seed=0))
    return out


def test_pair_stores_hold_aligned_inputs_targets_and_joints(pairs, captures, pairs_config):
    stores = load_pairs(pairs)
    s = stores[0]
    assert s.inputs.shape == (2, 6, 1, 16, 16, 16) and s.target.shape == (6, 1, 16, 16, 16)
    assert s.cams == (2, 2) and s.present.sum() >= 4
    _, world = read_joints_csv(captures[0] / "joints3d.csv")
    ok = s.present
    back = denormalize_joints(torch.from_numpy(s.joints[ok].astype(np.float64)), torch.from_numpy(s.origin[ok]),
                              s.voxel_size_m, 16).numpy()
    np.testing.assert_allclose(back, world[ok], atol=1e-5)
    # the 2-view input hull contains the target hull (same grid, fewer views carve less)
    assert (s.inputs[:, ok].astype(int) >= s.target[ok][None].astype(int) - 2).mean() > 0.99
    again = build_pairs(captures, pairs[0].parent, config=pairs_config)
    assert (again.built, again.reused) == (0, 2)


def test_pair_stores_built_in_two_processes_equal_those_of_one(pairs, captures, pairs_config, tmp_path):
    done = []
    two = build_pairs(captures, tmp_path / "two", config=pairs_config, workers=2, advance=done.append)
    assert (two.built, two.reused, len(done)) == (2, 0, 2)
    for one, other in zip(load_pairs(pairs), load_pairs(list(two.stores)), strict=True):
        np.testing.assert_array_equal(one.inputs, other.inputs)
        np.testing.assert_array_equal(one.target, other.target)
        np.testing.assert_array_equal(one.joints, other.joints)
    with pytest.raises(ConfigError, match="--workers"):
        build_pairs(captures, tmp_path / "none", config=pairs_config, workers=0)


def test_rotation_keeps_the_true_joints_inside_the_rotated_target(pairs):
    ds = PairDataset(load_pairs(pairs))
    x, y, j = ds.batch(range(len(ds)))
    g = torch.Generator().manual_seed(3)
    angles = torch.rand(len(ds), generator=g, dtype=torch.float64) * 2 * math.pi
    xr, yr, jr = rotate_batch(angles, x, y, j)

    def occupancy_at(vol, pts):
        grid = pts[:, :, None, None, :].to(vol.dtype)
        return torch.nn.functional.grid_sample(vol, grid, align_corners=False).reshape(len(vol), -1)

    before = occupancy_at(y, j)[:, INNER]
    after = occupancy_at(yr, jr)[:, INNER]
    inside = before > 0.3  # (a capture whose trousers match the floor loses its hips from the hull)
    assert inside.float().mean() > 0.4
    assert (after[inside] > 0.2).float().mean() > 0.95
    assert (after - before).abs().mean() < 0.05
    assert torch.allclose(jr[..., 2], j[..., 2]) and not torch.allclose(jr, j)


def test_sequence_windows_skip_frames_without_a_subject(pairs):
    stores = load_pairs(pairs)
    seq = SequenceDataset(stores, window=3)
    for si, _vi, t0 in seq.index:
        assert stores[si].present[t0:t0 + 3].all()
    x, j, off = seq.batch([0])
    assert x.shape == (1, 3, 1, 16, 16, 16) and j.shape == (1, 3, 26, 3) and off.shape == (1, 3, 3)


def test_a_tiny_model_overfits_a_tiny_pair_set(pairs, tiny_model_config):
    ds = PairDataset(load_pairs(pairs))
    x, y, j = ds.batch(range(4))
    model = build_model(tiny_model_config, seed=0)
    opts = make_optimizers(model)
    model.train()
    first = train_step(model, opts, x, y, j, adversarial=False)
    for _ in range(24):
        last = train_step(model, opts, x, y, j, adversarial=False)
    assert last["loss"] < first["loss"] / 10 and last["joints"] < first["joints"] / 10
    assert last["volume"] < first["volume"]
    model.eval()
    before = encoder_pretrain_step(model, opts.generator, x, j)  # phase 1 also fits
    assert math.isfinite(before)


def test_resume_after_an_interrupted_run_gives_the_same_result(pairs, tiny_model_config, tmp_path):
    tiny = tiny_model_config
    opts = TrainOptions(epochs=(2, 2, 0), cams=(2,), seed=1, batch_size=4, phases=("encoder", "gan"))
    whole = train(pairs, tmp_path / "whole", config=tiny, options=opts)
    with pytest.raises(KeyboardInterrupt):
        train(pairs, tmp_path / "cut", config=tiny, options=opts, stop_after_steps=7)  # mid gan epoch 1
    assert (tmp_path / "cut" / "checkpoint.pt").is_file()
    resumed = train(pairs, tmp_path / "cut", config=tiny, options=opts, resume=True)
    assert resumed.resumed_from is not None and resumed.resumed_from[0] == "encoder"
    assert [r["phase"] for r in resumed.history] == ["encoder", "encoder", "gan", "gan"]
    assert resumed.final_mpjpe_mm == pytest.approx(whole.final_mpjpe_mm, rel=1e-3)
    head = (tmp_path / "cut" / "history.csv").read_text().splitlines()
    assert head[0].startswith("phase,epoch,steps,train_loss") and len(head) == 5
    assert (tmp_path / "cut" / "curves.png").stat().st_size > 1000
    with pytest.raises(Exception, match="--resume"):
        train(pairs, tmp_path / "cut", config=tiny, options=opts)


def test_infer_on_the_example_and_export(run_dir, tmp_path):
    res = run("infer", EXAMPLE, "-o", tmp_path / "result.zarr", "--model", run_dir, "--cams", "2")
    assert res.exit_code == 0, res.output
    res = run("export-joints", tmp_path / "result.zarr", "-o", tmp_path / "joints.csv")
    assert res.exit_code == 0, res.output
    frames, joints = read_joints_csv(tmp_path / "joints.csv")
    assert joints.shape == (30, 26, 3) and np.isfinite(joints).all()
    res = run("export-joints", tmp_path / "result.zarr", "-o", tmp_path / "raw.trc", "--raw", "-f", "trc")
    assert res.exit_code == 0, res.output
    lines = (tmp_path / "raw.trc").read_text().splitlines()
    assert lines[0].split("\t")[:3] == ["PathFileType", "4", "(X/Y/Z)"] and len(lines) == 5 + 30
    import zarr

    g = zarr.open_group(str(tmp_path / "result.zarr"))
    raw = g["joints_raw"][0, 0]
    # an occupancy-only model: infer labels the views with the default detector for the fusion alone
    assert g.attrs["semvol"]["fusion"]["applied"] is True and g.attrs["semvol"]["fusion"]["detector"] == "cpm"
    assert [float(v) for v in lines[5].split("\t")[2:5]] == pytest.approx([raw[1], raw[2], raw[0]], abs=1e-6)
    res = run("export-mesh", tmp_path / "result.zarr", "-o", tmp_path / "meshes", "--level", "0.05")
    assert res.exit_code == 0, res.output
    assert (tmp_path / "meshes" / "export-mesh.json").is_file()


def test_bad_inputs_exit_1_with_one_line(run_dir, pairs, tmp_path, monkeypatch):
    import semvol_cli.pipeline.infer as infer_stage

    # an install without the packaged model: no --model is refused, saying how to get one
    monkeypatch.setattr(infer_stage, "DEFAULT_MODEL", tmp_path / "missing.pt")
    res = run("infer", EXAMPLE, "-o", tmp_path / "r.zarr")
    assert res.exit_code == 1 and "semvol train" in res.output and len(res.output.strip().splitlines()) == 1
    monkeypatch.undo()
    res = run("infer", pairs[0], "-o", tmp_path / "r.zarr", "--model", run_dir)
    assert res.exit_code == 1 and "'pairs' store" in res.output
    res = run("infer", EXAMPLE, "-o", tmp_path / "r.zarr", "--model", tmp_path / "nothing")
    assert res.exit_code == 1 and "does not exist" in res.output
    res = run("export-joints", pairs[0], "-o", tmp_path / "j.csv")
    assert res.exit_code == 1 and "'result' store" in res.output
    res = run("train", pairs[0].parent, "-o", run_dir, "--preset", "nope")
    assert res.exit_code == 1 and "preset" in res.output


def test_infer_warns_when_the_view_count_differs_from_training(run_dir, caplog):
    from semvol_cli.io.schema import PVHMeta
    from semvol_cli.pipeline.infer import _warn_other_camera_count, load_trained

    def pvh(cameras):
        return PVHMeta(cameras=cameras, voxel_size_m=0.1, grid_shape=(16,) * 3, grid_size_m=1.6)

    loaded = load_trained(run_dir, device="cpu")
    assert loaded.cams == (2,)  # the run's pairs had 2-camera inputs only
    with caplog.at_level("WARNING", logger="semvol_cli.pipeline.infer"):
        _warn_other_camera_count(pvh(("a", "b")), Path("p.zarr"), loaded)
        assert caplog.text == ""
        _warn_other_camera_count(pvh(("a", "b", "c", "d")), Path("p.zarr"), loaded)
    assert "4 views" in caplog.text and "2-camera inputs only" in caplog.text


def test_infer_on_a_pvh_store_fuses_with_the_given_labels_only(run_dir, captures, tmp_path):
    """An occupancy PVH records no labels: its joints are the LSTM's unless ``--labels`` is given;
    with the ground-truth 2D joints as detections the fused joints are far closer to the truth."""
    import zarr

    from semvol_cli.imaging.mattes import MatteConfig
    from semvol_cli.io.capture import load_capture
    from semvol_cli.io.stores import semvol_attrs
    from semvol_cli.pipeline.label import write_label_store
    from semvol_cli.pipeline.labellers import GroundTruthDetector
    from semvol_cli.pipeline.mattes import write_mattes_store
    from semvol_cli.pipeline.pvh import PVHStoreConfig, build_pvh_store
    from semvol_cli.testing import truth_joints
    from semvol_cli.volume.grid import GridConfig

    capture, views = captures[0], ["cam_01", "cam_02"]
    with load_capture(capture) as cap:
        write_mattes_store(cap, tmp_path / "mattes.zarr", config=MatteConfig(), cameras=views)
        write_label_store(cap, tmp_path / "mattes.zarr", tmp_path / "labels.zarr",
                          backend=GroundTruthDetector(capture_root=capture), cameras=views)
        rig = cap.rig
    build_pvh_store(rig, tmp_path / "mattes.zarr", tmp_path / "pvh.zarr",
                    PVHStoreConfig(views=views, grid_config=GridConfig(size_m=2.2, resolution=16)),
                    capture_path=str(capture))
    res = run("infer", tmp_path / "pvh.zarr", "-o", tmp_path / "plain.zarr", "--model", run_dir)
    assert res.exit_code == 0, res.output
    g = zarr.open_group(str(tmp_path / "plain.zarr"), mode="r")
    assert semvol_attrs(g)["fusion"] == {"applied": False, "reason": "no labels store"}
    np.testing.assert_array_equal(g["joints"][:], g["joints_lstm"][:])

    res = run("infer", tmp_path / "pvh.zarr", "-o", tmp_path / "fused.zarr", "--model", run_dir,
              "--labels", tmp_path / "labels.zarr", "--smooth-s", "0")
    assert res.exit_code == 0, res.output
    h = zarr.open_group(str(tmp_path / "fused.zarr"), mode="r")
    rec = semvol_attrs(h)["fusion"]
    assert rec["applied"] is True and rec["views"] == views and rec["sigma_frames"] == 0
    present = np.asarray(h["present"][:])
    truth = truth_joints(capture, np.asarray(h["frame_index"][:]))[present]
    err = {k: 1000 * np.linalg.norm(np.asarray(h[k][:])[present] - truth, axis=-1) for k in ("joints", "joints_lstm")}
    # exact 2D joints seen by both views: the fused joints are their triangulation, up to the
    # network's pull (lam = 0.1) and the views' occlusions of the truth labeller (kept at confidence 1)
    assert np.median(err["joints"]) < 30.0 and np.median(err["joints"]) < 0.2 * np.median(err["joints_lstm"])
    np.testing.assert_allclose(h["joints_lstm"][:], g["joints_lstm"][:], atol=1e-9)

    # a store of another stage as --labels: one line, exit 1, nothing written
    res = run("infer", tmp_path / "pvh.zarr", "-o", tmp_path / "x.zarr", "--model", run_dir,
              "--labels", tmp_path / "mattes.zarr")
    assert res.exit_code == 1 and "'labels' store" in res.output and len(res.output.strip().splitlines()) == 1
    assert not (tmp_path / "x.zarr").exists()
