"""The packaged default volumetric model: `semvol infer` with no --model on the bundled example."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.joints import N_JOINTS
from semvol_cli.stages.infer import DEFAULT_MODEL
from semvol_cli.testing import run_cli as run

EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"

pytestmark = pytest.mark.skipif(not DEFAULT_MODEL.is_file(), reason="no packaged default model")

#: the shipped model measures 101 mm on the example (docs/results.md; the earlier occupancy-only
#: model 214 mm); an untrained one ~570 mm
MPJPE_BOUND_MM = 150.0


def test_infer_without_model_writes_26_joints_near_the_truth(tmp_path):
    r = run("infer", EXAMPLE, "-o", tmp_path / "result.zarr", "--cams", "2")
    assert r.exit_code == 0, r.output
    r = run("export-joints", tmp_path / "result.zarr", "-o", tmp_path / "joints.csv")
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
