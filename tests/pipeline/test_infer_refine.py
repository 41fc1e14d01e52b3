"""``infer_store`` with the joint refiner: ``joints_refined`` written and recorded, the LSTM's with
``refine=False``; a refiner that reads the crossing of the views' rays (hand-set weights, see
tests/models/test_refiner.py) brings the example's joints nearer the truth; moving one view's
detection of one joint moves that joint."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from semvol_cli.io.capture import load_capture
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.refiner_file import save_refiner
from semvol_cli.io.stores import open_store
from semvol_cli.joints import JOINT_NAMES
from semvol_cli.models.refiner import JointRefiner, RefinerConfig, RefinerStage
from semvol_cli.pipeline.infer import DEFAULT_MODEL, DEFAULT_REFINER, build_capture_pvh, infer_store, load_trained
from semvol_cli.testing import edited_store

EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
FRAMES = 6


def _crossing_refiner() -> JointRefiner:
    """Two stages whose score is 10 x the second-largest view's evidence: the soft-argmax of the two
    views' rays' crossing (no training)."""
    stages = (RefinerStage(points=7, spacing_m=0.05, sigma_m=0.075), RefinerStage(points=7, spacing_m=0.015,
                                                                                sigma_m=0.0225))
    model = JointRefiner(RefinerConfig(stages=stages, channels=1, embed=0, count_channel=False))
    with torch.no_grad():
        for stage in model.stages:
            convs = [m for m in stage.body if isinstance(m, torch.nn.Conv3d)]
            for conv in convs:
                conv.weight.zero_()
                conv.bias.zero_()
            convs[0].weight[0, 1] = 1.0
            for conv in convs[1:3]:
                conv.weight[0, 0, 1, 1, 1] = 1.0
            convs[3].weight[0, 0] = 10.0
    return model


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    if not DEFAULT_MODEL.is_file():
        pytest.skip("no packaged default model")
    loaded = load_trained(None, device="cpu")
    work = tmp_path_factory.mktemp("infer_refine")
    refiner = work / "refiner.pt"
    save_refiner(refiner, _crossing_refiner())
    with load_capture(EXAMPLE, frames=slice(0, FRAMES)) as cap:
        pvh = build_capture_pvh(cap, ["cam_01", "cam_02"], work, loaded=loaded)
        rig = cap.rig
    out = {}
    for name, refine in (("off", False), ("on", refiner)):
        infer_store(pvh, work / f"{name}.zarr", loaded=loaded, rig=rig, labels=work / "labels.zarr", refine=refine)
        out[name] = open_store(work / f"{name}.zarr", stage="result")
    return {"work": work, "pvh": pvh, "rig": rig, "loaded": loaded, "refiner": refiner, **out}


def _truth() -> np.ndarray:
    frames, joints = read_joints_csv(EXAMPLE / "joints3d.csv")
    return joints[:FRAMES]


def _mpjpe(joints: np.ndarray) -> float:
    return float(np.nanmean(np.linalg.norm(joints - _truth(), axis=-1)))


def test_without_the_refiner_the_refined_joints_are_the_lstms(run):
    g = run["off"]
    np.testing.assert_array_equal(np.asarray(g["joints_refined"][:]), np.asarray(g["joints_lstm"][:]))
    assert g.attrs["semvol"]["refiner"]["applied"] is False


def _exact_labels(run, path: Path) -> Path:
    """A copy of the example's labels store whose keypoints are the true joints' projections."""
    shutil.copytree(run["work"] / "labels.zarr", path)
    with edited_store(path) as g:
        kp = np.asarray(g["keypoints"][:])
        for v, name in enumerate(g.attrs["semvol"]["cameras"]):
            pix, _ = run["rig"][name].project(_truth().reshape(-1, 3))
            kp[:, v, :, :2] = pix.reshape(FRAMES, 26, 2)
            kp[:, v, :, 2] = 1.0
        g["keypoints"][:] = kp
    return path


def test_a_refiner_of_the_rays_crossing_brings_the_joints_to_exact_detections(run, tmp_path):
    g = run["on"]
    record = g.attrs["semvol"]["refiner"]
    assert record["applied"] is True and record["views"] == ["cam_01", "cam_02"]
    assert record["sides"]["applied"] and record["sides"]["decided"] == ["arms"]  # the cpm's: as the fusion reads them
    lstm, refined = np.asarray(g["joints_lstm"][:]), np.asarray(g["joints_refined"][:])
    assert np.isfinite(refined).all() and not np.array_equal(refined, lstm)
    np.testing.assert_array_equal(lstm, np.asarray(run["off"]["joints_lstm"][:]))  # the network is unchanged
    np.testing.assert_array_equal(np.asarray(g["joints"][:]), np.asarray(run["off"]["joints"][:]))  # fused from LSTM
    labels = _exact_labels(run, tmp_path / "exact.zarr")
    infer_store(run["pvh"], tmp_path / "exact_result.zarr", loaded=run["loaded"], rig=run["rig"], labels=labels,
                refine=run["refiner"], fusion=None)
    exact = np.asarray(open_store(tmp_path / "exact_result.zarr", stage="result")["joints_refined"][:])
    err = np.linalg.norm(exact - _truth(), axis=-1)
    # the LSTM's joints are 64 mm off; within the first stage's reach (15 cm) the crossing is found
    assert np.median(err) < 0.01 and _mpjpe(exact) < 0.5 * _mpjpe(lstm), (np.median(err), _mpjpe(exact))


def test_moving_one_views_detection_of_a_joint_moves_that_joint(run, tmp_path):
    labels = tmp_path / "labels.zarr"
    shutil.copytree(run["work"] / "labels.zarr", labels)
    j = JOINT_NAMES.index("LeftForeArm")
    with edited_store(labels) as g:
        kp = np.asarray(g["keypoints"][:])
        kp[:, 0, j, 0] += 6.0  # 6 px to the right in cam_01
        g["keypoints"][:] = kp
    infer_store(run["pvh"], tmp_path / "moved.zarr", loaded=run["loaded"], rig=run["rig"], labels=labels,
                refine=run["refiner"], fusion=None)
    moved = np.asarray(open_store(tmp_path / "moved.zarr", stage="result")["joints_refined"][:])
    before = np.asarray(run["on"]["joints_refined"][:])
    shift = np.linalg.norm(moved - before, axis=-1)  # (T, 26)
    assert shift[:, j].min() > 0.01  # the joint follows its ray (6 px: several cm at the example's 4-5 m)
    others = np.delete(shift, j, axis=1)
    assert others.max() < 1e-6


def test_the_packaged_refiner_brings_the_example_to_exact_detections_and_beats_the_lstm_on_the_cpms(run, tmp_path):
    if not DEFAULT_REFINER.is_file():
        pytest.skip("no packaged refiner")
    labels = _exact_labels(run, tmp_path / "exact_labels.zarr")
    for name, lab in (("exact", labels), ("cpm", run["work"] / "labels.zarr")):
        infer_store(run["pvh"], tmp_path / f"{name}_result.zarr", loaded=run["loaded"], rig=run["rig"], labels=lab,
                    fusion=None)
    exact = np.asarray(open_store(tmp_path / "exact_result.zarr", stage="result")["joints_refined"][:])
    cpm = open_store(tmp_path / "cpm_result.zarr", stage="result")
    lstm = np.asarray(cpm["joints_lstm"][:])
    # measured 2026-12-24 on these 6 frames: LSTM 64 mm; the packaged refiner (see docs/model.md)
    assert _mpjpe(exact) < 0.4 * _mpjpe(lstm), (_mpjpe(exact), _mpjpe(lstm))
    assert _mpjpe(np.asarray(cpm["joints_refined"][:])) < _mpjpe(lstm)
