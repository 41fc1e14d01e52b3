"""The packaged default volumetric model: `semvol infer` with no --model on the bundled example."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.joints import N_JOINTS
from semvol_cli.pipeline.infer import DEFAULT_MODEL
from semvol_cli.testing import run_cli as run

EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"

pytestmark = pytest.mark.skipif(not DEFAULT_MODEL.is_file(), reason="no packaged default model")

#: the shipped model's network measures 103 mm on the example (docs/results.md; the earlier
#: occupancy-only model 214 mm), fused with the cpm detections 57.9 mm; an untrained one ~570 mm
MPJPE_BOUND_MM = 150.0
FUSED_BOUND_MM = 80.0


@pytest.fixture(scope="module")
def default_result(tmp_path_factory) -> Path:
    """``semvol infer`` of the example with every option at its default (2 views, fused, sides from
    the network), made once and read by the tests below (read only)."""
    out = tmp_path_factory.mktemp("default_infer") / "result.zarr"
    r = run("infer", EXAMPLE, "-o", out)
    assert r.exit_code == 0, r.output
    return out


def test_infer_without_model_writes_26_joints_near_the_truth(default_result, tmp_path):
    r = run("export-joints", default_result, "-o", tmp_path / "joints.csv")
    assert r.exit_code == 0, r.output
    frames, joints = read_joints_csv(tmp_path / "joints.csv")
    true_frames, truth = read_joints_csv(EXAMPLE / "joints3d.csv")
    assert joints.shape == (len(true_frames), N_JOINTS, 3)
    np.testing.assert_array_equal(frames, true_frames)
    assert np.isfinite(joints).all()
    # a known answer: the bundled example is synthetic, its joints3d.csv is the truth
    err_mm = 1000 * np.linalg.norm(joints - truth, axis=-1)
    mpjpe = float(err_mm.mean())
    assert mpjpe < MPJPE_BOUND_MM, f"MPJPE {mpjpe:.1f} mm"
    # the pelvis (the cube's anchor) is found much better than the extremities
    assert float(err_mm[:, 0].mean()) < mpjpe


def _mpjpe_mm(joints: np.ndarray, truth: np.ndarray) -> float:
    return float(1000 * np.linalg.norm(joints - truth, axis=-1).mean())


def test_the_fusion_with_the_detections_lowers_the_error_and_can_be_switched_off(default_result, tmp_path):
    import zarr

    from semvol_cli.io.stores import semvol_attrs

    _, truth = read_joints_csv(EXAMPLE / "joints3d.csv")
    g = zarr.open_group(str(default_result), mode="r")
    record = semvol_attrs(g)["fusion"]
    assert record["applied"] is True and record["views"] == ["cam_01", "cam_02"] and record["detector"] == "cpm"
    assert record["low_agreement"] is False  # the cpm suits these (synthetic) frames: no warning
    assert record["fps_assumed"] is False and record["sigma_frames"] == pytest.approx(0.067 * 30, rel=0.01)
    # the weight was estimated from the take (auto, the default): rays far tighter than the network
    est = record["prior_weight_estimate"]
    assert record["config"]["prior_weight"] == "auto" and est["fallback"] is False and est["samples"] > 100
    assert 0 < est["sigma_ray_m"] < est["sigma_net_m"] and record["prior_weight"] == pytest.approx(est["weight"])
    fused, net = _mpjpe_mm(g["joints"][:], truth), _mpjpe_mm(g["joints_lstm"][:], truth)
    assert fused < FUSED_BOUND_MM and fused < 0.8 * net, (fused, net)
    # the gap fill re-fused a few joint-frames (59.0 against 62.5 mm without it with the 2026-12-20 model,
    # docs/model.md; 54.8 against 55.5 mm with the 2026-12-23 streamed one, whose own joints are closer;
    # 53.4 against 53.7 mm with the 2026-12-24 one: the better the network, the less there is to fill)
    gap = record["gap_fill"]
    assert gap["applied"] is True and 0 < gap["lone_ray_share"] <= gap["filled_share"] < 0.2, gap
    r = run("infer", EXAMPLE, "-o", tmp_path / "nofill.zarr", "--gap-fill-s", "0")
    assert r.exit_code == 0, r.output
    k = zarr.open_group(str(tmp_path / "nofill.zarr"), mode="r")
    assert semvol_attrs(k)["fusion"]["gap_fill"] == {"applied": False}
    assert fused < _mpjpe_mm(k["joints"][:], truth) - 0.1
    r = run("export-joints", default_result, "-o", tmp_path / "lstm.csv", "--joints", "lstm")
    assert r.exit_code == 0, r.output
    np.testing.assert_allclose(read_joints_csv(tmp_path / "lstm.csv")[1], g["joints_lstm"][:], atol=1e-6)

    r = run("infer", EXAMPLE, "-o", tmp_path / "net.zarr", "--no-fuse")
    assert r.exit_code == 0, r.output
    h = zarr.open_group(str(tmp_path / "net.zarr"), mode="r")
    assert semvol_attrs(h)["fusion"]["applied"] is False
    np.testing.assert_array_equal(h["joints"][:], h["joints_lstm"][:])
    np.testing.assert_allclose(h["joints_lstm"][:], g["joints_lstm"][:], atol=1e-9)  # the fusion leaves them
    r = run("export-joints", tmp_path / "net.zarr", "-o", tmp_path / "x.csv", "--joints", "best")
    assert r.exit_code == 1 and "--joints 'best'" in r.output
    for bad in ("often", "0", "-1"):
        r = run("infer", EXAMPLE, "-o", tmp_path / "bad.zarr", "--fuse-weight", bad)
        assert r.exit_code == 1 and f"--fuse-weight {bad!r}" in r.output and "auto" in r.output, r.output
        assert not (tmp_path / "bad.zarr").exists()
    for bad in ("0", "5"):
        r = run("infer", EXAMPLE, "-o", tmp_path / "bad.zarr", "--tta", bad)
        assert r.exit_code == 1 and f"--tta {bad}" in r.output and "1 to 4" in r.output, r.output
        assert not (tmp_path / "bad.zarr").exists()


def test_quarter_turn_tta_averages_the_network(tmp_path):
    import zarr

    from semvol_cli.io.stores import semvol_attrs

    _, truth = read_joints_csv(EXAMPLE / "joints3d.csv")
    r = run("infer", EXAMPLE, "-o", tmp_path / "tta.zarr", "--tta", "4")
    assert r.exit_code == 0, r.output
    g = zarr.open_group(str(tmp_path / "tta.zarr"), mode="r")
    assert semvol_attrs(g)["model"]["quarter_turns"] == 4
    # the network alone: 104.2 mm without, 97.0 with 4 turns (docs/model.md, "Test-time augmentation")
    assert _mpjpe_mm(g["joints_lstm"][:], truth) < 102.0
    r = run("infer", EXAMPLE, "-o", tmp_path / "bad.zarr", "--fuse-sides", "mirror")
    assert r.exit_code == 1 and "--fuse-sides 'mirror'" in r.output and not (tmp_path / "bad.zarr").exists()


def test_the_network_decides_which_limb_is_which_where_two_views_cannot(default_result, tmp_path):
    """The default (``--fuse-sides prior``) lets the network's joints choose each chain's sides where
    the 2 views cannot (docs/model.md), and is never worse than the labels' own sides. The pairs
    model of 2026-12-20 exchanged some of the example's arm frames and landed nearer the truth; the
    streamed model of 2026-12-23 agrees with the labels' sides on every frame of this example. With
    the cpm's flip test (2026-12-24) it exchanges a few arm frames again: 55.37 against 55.45 mm."""
    import zarr

    from semvol_cli.io.stores import semvol_attrs

    _, truth = read_joints_csv(EXAMPLE / "joints3d.csv")
    r = run("infer", EXAMPLE, "-o", tmp_path / "labels.zarr", "--fuse-sides", "labels")
    assert r.exit_code == 0, r.output
    errors = {}
    for sides, store in (("prior", default_result), ("labels", tmp_path / "labels.zarr")):  # prior: the default
        g = zarr.open_group(str(store), mode="r")
        record = semvol_attrs(g)["fusion"]["sides"]
        assert record["mode"] == sides and record["applied"] is (sides == "prior")
        errors[sides] = _mpjpe_mm(g["joints"][:], truth)
    prior = semvol_attrs(zarr.open_group(str(default_result), mode="r"))["fusion"]["sides"]
    assert prior["chains"] == ["legs", "arms"] and prior["frames_changed"][0] == 0
    if prior["frames_changed"][1]:
        assert errors["prior"] < errors["labels"], errors
    else:
        assert errors["prior"] == pytest.approx(errors["labels"], abs=1e-6), errors


def test_infer_fuses_with_a_given_labels_store_of_the_capture(tmp_path):
    """``--labels`` from a capture: the exact 2D joints of the synthetic example as detections
    bring the joints close to the truth (the network ~100 mm off pulls them by lam / (lam + 1))."""
    import zarr

    from semvol_cli.io.capture import load_capture
    from semvol_cli.io.stores import semvol_attrs
    from semvol_cli.pipeline.label import write_label_store
    from semvol_cli.pipeline.labellers import GroundTruthDetector

    with load_capture(EXAMPLE) as cap:
        write_label_store(cap, None, tmp_path / "truth.zarr", backend=GroundTruthDetector(capture_root=EXAMPLE),
                          cameras=["cam_01", "cam_02"])
    r = run("infer", EXAMPLE, "-o", tmp_path / "r.zarr", "--labels", tmp_path / "truth.zarr")
    assert r.exit_code == 0, r.output
    g = zarr.open_group(str(tmp_path / "r.zarr"), mode="r")
    record = semvol_attrs(g)["fusion"]
    assert record["detector"] == "truth" and record["labels"] == str(tmp_path / "truth.zarr")
    _, truth = read_joints_csv(EXAMPLE / "joints3d.csv")
    assert _mpjpe_mm(g["joints"][:], truth) < 30.0 < _mpjpe_mm(g["joints_lstm"][:], truth)
    # a labeller that names the performer's own sides is not second-guessed by the network
    assert record["sides"]["mode"] == "prior" and record["sides"]["applied"] is False
    assert "its own (body)" in record["sides"]["reason"]
    # a labels store without the chosen views: one line, exit 1, nothing written
    with load_capture(EXAMPLE) as cap:
        write_label_store(cap, None, tmp_path / "other.zarr", backend=GroundTruthDetector(capture_root=EXAMPLE),
                          cameras=["cam_05"])
    r = run("infer", EXAMPLE, "-o", tmp_path / "x.zarr", "--labels", tmp_path / "other.zarr")
    assert r.exit_code == 1 and "cam_05" in r.output and not (tmp_path / "x.zarr").exists()
    assert len(r.output.strip().splitlines()) == 1  # refused before any work


def test_infer_on_a_range_of_the_takes_frames(tmp_path):
    """``--frames`` from a capture: only those frames are read, labelled, refined and fused."""
    import zarr

    r = run("infer", EXAMPLE, "-o", tmp_path / "r.zarr", "--frames", "4:20:3")
    assert r.exit_code == 0, r.output
    g = zarr.open_group(str(tmp_path / "r.zarr"), mode="r")
    assert list(g["frame_index"][:]) == [4, 7, 10, 13, 16, 19]
    assert g["joints"].shape == (6, N_JOINTS, 3) and np.isfinite(g["joints"][:]).all()
    f_gt, truth = read_joints_csv(EXAMPLE / "joints3d.csv")
    assert _mpjpe_mm(g["joints"][:], truth[[list(f_gt).index(f) for f in (4, 7, 10, 13, 16, 19)]]) < FUSED_BOUND_MM
    r = run("infer", EXAMPLE, "-o", tmp_path / "x.zarr", "--frames", "40:50")
    assert r.exit_code == 1 and "--frames" in r.output and not (tmp_path / "x.zarr").exists()
