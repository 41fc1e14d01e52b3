"""Skeleton rotations fitted to joint positions (semvol_cli.geometry.skeleton_fit)."""

import numpy as np
import pytest

from semvol_cli.errors import NoSubjectError
from semvol_cli.geometry.skeleton_fit import fit_skeleton, forward_kinematics
from semvol_cli.synth.body import BodyModel
from semvol_cli.testing import articulated_joints as articulated


def test_the_fitted_skeleton_reaches_the_joints():
    truth = articulated()
    motion = fit_skeleton(truth, BodyModel.default().rest_joints26)
    np.testing.assert_allclose(forward_kinematics(motion)[:, :26], truth, atol=1e-6)
    rot = motion.local.reshape(-1, 3, 3)
    np.testing.assert_allclose(rot @ rot.transpose(0, 2, 1), np.broadcast_to(np.eye(3), rot.shape), atol=1e-9)


def test_a_missing_joint_keeps_the_previous_rotation():
    truth = articulated()
    x = truth.copy()
    x[5, 19] = np.nan  # LeftHand
    motion = fit_skeleton(x, BodyModel.default().rest_joints26)
    np.testing.assert_allclose(motion.local[5, 18], motion.local[4, 18])  # LeftForeArm: its child is missing
    assert np.linalg.norm(forward_kinematics(motion)[6, :26] - truth[6], axis=-1).max() < 1e-6


def test_a_take_without_the_root_joint_is_no_subject():
    x = articulated()
    x[:, 0] = np.nan  # no frame has the Hips: nothing to hang the skeleton on
    with pytest.raises(NoSubjectError, match="no frame has the root joint Hips"):
        fit_skeleton(x, BodyModel.default().rest_joints26)
