"""Pose2Sim marker sets from the 26 joints (semvol_cli.markers)."""

import numpy as np
import pytest

from semvol_cli.errors import ConfigError
from semvol_cli.joints import JOINT_NAMES, N_JOINTS
from semvol_cli.markers import MARKER_SETS, markers_from_joints


def test_markers_are_the_joints_they_name():
    j = np.random.default_rng(0).normal(size=(3, N_JOINTS, 3))
    names, m = markers_from_joints(j, "halpe26")
    idx = {n: i for i, n in enumerate(names)}
    np.testing.assert_allclose(m[:, idx["LKnee"]], j[:, JOINT_NAMES.index("LeftLeg")])
    np.testing.assert_allclose(m[:, idx["Hip"]], 0.5 * (j[:, 6] + j[:, 11]))
    names, m = markers_from_joints(j, "body25b")
    assert names.count("Neck") == 1 and "RBigToe" not in names and "Nose" not in names
    np.testing.assert_allclose(m[:, names.index("Neck")], j[:, JOINT_NAMES.index("Head")])  # BODY_25B UpperNeck
    names, m = markers_from_joints(j, "semvol26")
    np.testing.assert_array_equal(m, j)


def test_every_set_names_each_marker_once_and_knows_its_joints():
    for name, markers in MARKER_SETS.items():
        names = [n for n, _ in markers]
        assert len(set(names)) == len(names), name
        for _, terms in markers:
            assert all(j in JOINT_NAMES for j, _ in terms) and sum(w for _, w in terms) == pytest.approx(1.0)
    assert len(MARKER_SETS["coco17"]) == 12


def test_unknown_set_is_refused():
    with pytest.raises(ConfigError, match="body25b"):
        markers_from_joints(np.zeros((1, N_JOINTS, 3)), "mediapipe")
