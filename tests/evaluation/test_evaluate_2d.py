"""`semvol evaluate-2d` on the bundled example against its exact 2D truth: known answers."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import zarr

from semvol_cli.errors import ConfigError, StoreError
from semvol_cli.evaluation.evaluate_2d import Evaluate2DOptions, evaluate_2d, scored_joints
from semvol_cli.io.stores import record_manifest
from semvol_cli.testing import one_line_error, run_cli, truth_joints

EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
FRAMES = range(0, 8)


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    """Exact labels (the capture's 2D truth) of 8 frames of the 8 cameras, and a 2-camera result fused with them."""
    from semvol_cli.io.capture import load_capture
    from semvol_cli.pipeline.label import write_label_store
    from semvol_cli.pipeline.labellers import GroundTruthDetector

    root = tmp_path_factory.mktemp("evaluate_2d")
    labels = root / "truth_labels.zarr"
    with load_capture(EXAMPLE) as cap:
        write_label_store(cap, None, labels, backend=GroundTruthDetector(capture_root=EXAMPLE), frames=FRAMES)
    result = root / "result.zarr"
    r = run_cli("infer", EXAMPLE, "--cams", "2", "--frames", f"{FRAMES.start}:{FRAMES.stop}", "--labels", labels,
                "-o", result)
    assert r.exit_code == 0, r.output
    return root, labels, result


def _copy_with_joints(result: Path, dest: Path, joints: np.ndarray) -> Path:
    shutil.copytree(result, dest)
    zarr.open_group(str(dest), mode="r+")["joints"][:] = joints.astype(np.float32)
    record_manifest(dest)  # its chunks were rewritten: not a damaged copy
    return dest


def test_true_joints_reproject_onto_exact_labels_and_a_shift_is_measured_in_mm(take, tmp_path):
    root, labels, result = take
    truth = truth_joints(EXAMPLE, FRAMES)
    exact = _copy_with_joints(result, tmp_path / "exact.zarr", truth)
    shifted = _copy_with_joints(result, tmp_path / "shifted.zarr", truth + np.array([0.0, 0.06, 0.0]))
    res = evaluate_2d([exact, shifted, result], tmp_path / "out", labels=labels)
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics == json.loads(json.dumps(res.metrics))
    ex, sh, ours = metrics["stores"]
    assert ex["input_views"] == ["cam_01", "cam_02"] and len(ex["held_out_views"]) == 6
    assert len(ex["scored_joints"]) == 26 and ex["frames"] == len(FRAMES)
    rep = ex["estimates"]["joints"]["reprojection"]
    assert rep["held_out"]["median_px"] < 0.01 and rep["held_out"]["n"] > 0.9 * 6 * 26 * len(FRAMES)
    # the reference (8 exact views) and the baseline (2 exact views) are the truth itself
    assert ex["estimates"]["joints"]["agreement"]["mpjpe_mm"] < 0.5
    assert ex["estimates"]["baseline"]["agreement"]["mpjpe_mm"] < 0.5
    assert ex["reference"]["reprojection"]["all"]["median_px"] < 0.01
    a = sh["estimates"]["joints"]["agreement"]
    assert a["mpjpe_mm"] == pytest.approx(60.0, abs=0.5) and a["offset_mm"][1] == pytest.approx(60.0, abs=0.5)
    assert a["pa_mpjpe_mm"] < 0.5
    assert sh["estimates"]["joints"]["reprojection"]["held_out"]["median_px"] > 3.0
    # the real result: its network is worse than the exact triangulation, the fusion in between
    est = ours["estimates"]
    assert set(est) == {"joints", "network", "raw", "baseline"}
    assert est["baseline"]["agreement"]["mpjpe_mm"] < est["joints"]["agreement"]["mpjpe_mm"] < \
        est["network"]["agreement"]["mpjpe_mm"]
    files = {p.name for p in (tmp_path / "out" / "exact").iterdir()}
    assert {"overlay_cam_01.png", "overlay_cam_08.png", "overlay_montage.png", "held_out_per_joint.png"} <= files
    text = (tmp_path / "out" / "summary.md").read_text()
    assert "## shifted" in text and "held-out median" in text


def test_the_labels_recorded_by_the_fusion_are_the_default_and_missing_ones_are_named(take, tmp_path):
    root, labels, result = take
    res = evaluate_2d([result], tmp_path / "a", options=Evaluate2DOptions(plots=False))
    assert res.metrics["stores"][0]["labels"] == str(labels) and res.metrics["stores"][0]["plots"] == []
    bare = tmp_path / "bare.zarr"
    shutil.copytree(result, bare)
    g = zarr.open_group(str(bare), mode="r+")
    block = dict(g.attrs["semvol"])
    block.pop("fusion", None)
    block.pop("semantic", None)
    g.attrs["semvol"] = block
    with pytest.raises(StoreError, match="pass --labels"):
        evaluate_2d([bare], tmp_path / "b")
    assert not (tmp_path / "b").exists() and not (tmp_path / ".b.partial").exists()


def test_labels_without_the_results_frames_and_bad_options_are_refused(take, tmp_path):
    from semvol_cli.io.capture import load_capture
    from semvol_cli.pipeline.label import write_label_store
    from semvol_cli.pipeline.labellers import GroundTruthDetector

    root, labels, result = take
    few = tmp_path / "few.zarr"
    with load_capture(EXAMPLE) as cap:
        write_label_store(cap, None, few, backend=GroundTruthDetector(capture_root=EXAMPLE), frames=range(0, 4),
                          cameras=["cam_01", "cam_02", "cam_03"])
    with pytest.raises(StoreError, match="no labels of frame.*4"):
        evaluate_2d([result], tmp_path / "c", labels=few)
    with pytest.raises(ConfigError, match="--overlay-frame 99"):
        evaluate_2d([result], tmp_path / "d", labels=labels, options=Evaluate2DOptions(overlay_frame=99))
    for kwargs, message in (({"min_conf": 1.0}, "--min-conf"), ({"threshold_px": 0.0}, "--threshold-px"),
                            ({"within_px": float("nan")}, "--within-px")):
        with pytest.raises(ConfigError, match=message):
            Evaluate2DOptions(**kwargs)
    out = one_line_error(run_cli("evaluate-2d", result, "-o", tmp_path / "e", "--min-conf", "2"))
    assert "--min-conf 2.0" in out
    (tmp_path / "f").mkdir()
    (tmp_path / "f" / "keep.txt").write_text("mine")
    out = one_line_error(run_cli("evaluate-2d", result, "-o", tmp_path / "f"))
    assert "--overwrite" in out and (tmp_path / "f" / "keep.txt").read_text() == "mine"


def test_the_cli_reports_the_held_out_error_and_the_baseline(take, tmp_path):
    root, labels, result = take
    r = run_cli("evaluate-2d", result, "-o", tmp_path / "cli", "--labels", labels, "--no-plots")
    assert r.exit_code == 0, r.output
    text = " ".join(r.output.split())
    assert "median reprojection error" in text and "held-out views" in text and "triangulating the input" in text
    assert (tmp_path / "cli" / "summary.md").is_file()


def test_scored_joints_leave_out_what_a_keypoint_format_derives():
    assert scored_joints({"name": "cpm"}) == list(range(26))
    body25 = scored_joints({"name": "keypoints", "keypoint_format": "body25b"})
    assert 10 < len(body25) < 26
    assert scored_joints({"keypoint_format": "body25b"}, all_joints=True) == list(range(26))


def test_labels_and_capture_of_other_takes_and_missing_views_are_said(take, tmp_path):
    from semvol_cli.io.capture import load_capture
    from semvol_cli.pipeline.label import write_label_store
    from semvol_cli.pipeline.labellers import GroundTruthDetector

    root, labels, result = take
    # labels of the 2 input views only: no held-out view and no reference, and the report says so
    two = tmp_path / "two.zarr"
    with load_capture(EXAMPLE) as cap:
        write_label_store(cap, None, two, backend=GroundTruthDetector(capture_root=EXAMPLE), frames=FRAMES,
                          cameras=["cam_01", "cam_02"])
    res = evaluate_2d([result], tmp_path / "a", labels=two)
    s = res.metrics["stores"][0]
    assert s["held_out_views"] == [] and "no_held_out" in s and "no_reference" in s
    text = (tmp_path / "a" / "summary.md").read_text()
    assert "every labelled camera is an input view" in text and "only 2 labelled cameras" in text
    assert (tmp_path / "a" / "result" / "input_views_per_joint.png").is_file()
    # labels made on frames of another size than the capture's calibration
    g = zarr.open_group(str(two), mode="r+")
    block = dict(g.attrs["semvol"])
    g.attrs["semvol"] = block | {"image_sizes": [[640, 360]] * 2}
    with pytest.raises(StoreError, match="different takes"):
        evaluate_2d([result], tmp_path / "b", labels=two)
    with pytest.raises(ConfigError, match="given twice"):
        evaluate_2d([result, result], tmp_path / "c", labels=labels)
    from semvol_cli.errors import CaptureError

    with pytest.raises(CaptureError, match="--capture .*nowhere: no such capture folder"):
        evaluate_2d([result], tmp_path / "d", labels=labels, capture=tmp_path / "nowhere")


def test_overwrite_never_deletes_a_recorded_labels_store_inside_the_report(take, tmp_path):
    root, labels, result = take
    report = tmp_path / "report"
    evaluate_2d([result], report, labels=labels, options=Evaluate2DOptions(plots=False))
    inner = report / "labels.zarr"
    shutil.copytree(labels, inner)
    mine = tmp_path / "mine.zarr"
    shutil.copytree(result, mine)
    g = zarr.open_group(str(mine), mode="r+")
    block = dict(g.attrs["semvol"])
    g.attrs["semvol"] = block | {"fusion": dict(block.get("fusion") or {}) | {"labels": str(inner)}}
    from semvol_cli.errors import OutputPathError

    with pytest.raises(OutputPathError, match="holds the input"):
        evaluate_2d([mine], report, overwrite=True)
    assert (inner / "zarr.json").is_file()


def test_stores_record_absolute_paths_so_another_folder_finds_them(tmp_path, monkeypatch):
    import os

    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    rel = os.path.relpath(EXAMPLE, work)
    assert run_cli("label", rel, "-o", "labels.zarr", "--frames", "0:3").exit_code == 0
    r = run_cli("infer", rel, "--cams", "2", "--frames", "0:3", "--labels", "labels.zarr", "-o", "result.zarr")
    assert r.exit_code == 0, r.output
    block = dict(zarr.open_group("result.zarr", mode="r").attrs["semvol"])
    assert Path(block["capture"]).is_absolute() and Path(block["fusion"]["labels"]).is_absolute()
    monkeypatch.chdir(tmp_path)
    res = evaluate_2d([work / "result.zarr"], tmp_path / "out", options=Evaluate2DOptions(plots=False))
    assert res.metrics["stores"][0]["held_out_views"]
