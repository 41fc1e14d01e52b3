"""``semvol export-joints`` to every format, from a result store of known joints (semvol_cli.pipeline.export_joints)."""

from __future__ import annotations

import warnings
from pathlib import Path

import c3d
import numpy as np
import pytest

from semvol_cli.errors import ConfigError
from semvol_cli.io.bvh import read_bvh
from semvol_cli.joints import JOINT_NAMES
from semvol_cli.pipeline.export_joints import export_joints, joint_format
from semvol_cli.testing import result_store_from_truth, truth_joints

EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
FRAMES = [0, 1, 2, 3]


@pytest.fixture(scope="module")
def store(tmp_path_factory) -> Path:
    return result_store_from_truth(tmp_path_factory.mktemp("res") / "r.zarr", EXAMPLE, FRAMES,
                                   resolution=16)


def test_c3d_with_pose2sim_marker_names(store, tmp_path):
    out = export_joints(store, tmp_path / "j.c3d", markers="halpe26", fps=30.0)
    truth = truth_joints(EXAMPLE, FRAMES)
    with open(out, "rb") as handle, warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        reader = c3d.Reader(handle)
        labels = [s.strip() for s in reader.point_labels]
        points = np.stack([p[:, :3] for _, p, _ in reader.read_frames()]) / 1000.0
    assert labels[0] == "Hip" and "LKnee" in labels
    np.testing.assert_allclose(points[:, labels.index("LKnee")], truth[:, JOINT_NAMES.index("LeftLeg")], atol=1e-5)


def test_bvh_from_a_result_store(store, tmp_path):
    out = export_joints(store, tmp_path / "j.bvh", fps=30.0)
    bvh = read_bvh(out)
    assert bvh.n_frames == len(FRAMES) and bvh.names[0] == "Hips"


def test_format_and_suffix_must_agree(tmp_path):
    assert joint_format(tmp_path / "x.bvh", None) == "bvh" and joint_format(tmp_path / "x.dat", None) == "csv"
    with pytest.raises(ConfigError, match="named .trc"):
        joint_format(tmp_path / "x.trc", "c3d")
    with pytest.raises(ConfigError, match="choose"):
        joint_format(tmp_path / "x.out", "fbx")
