"""The body model's surface posed by joints: exact where the pose is observable from joints, close on mocap."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import NoSubjectError, ShapeError
from semvol_cli.geometry.skeleton_fit import SKELETON_NAMES
from semvol_cli.io.body import BONE_NAMES
from semvol_cli.synth.body import BodyModel, joints26, rotation_about
from semvol_cli.synth.motion import load_motion
from semvol_cli.synth.retarget import retarget
from semvol_cli.volume.skinned_body import bone_carriers, performer_body, skinned_vertices

CLIP = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "motion" / "02_01.bvh"


@pytest.fixture(scope="module")
def body():
    return BodyModel.default()


def test_each_bone_turns_with_the_joint_that_carries_it(body):
    carriers = dict(zip(BONE_NAMES, (SKELETON_NAMES[c] for c in bone_carriers(body.parents)), strict=True))
    assert carriers["LeftUpLeg"] == "LeftUpLeg" and carriers["LeftLeg"] == "LeftLeg"  # thigh with the hip joint
    assert carriers["LHipJoint"] == "LeftUpLegRoot" and carriers["RHipJoint"] == "RightUpLegRoot"
    assert carriers["Spine"] == "LowerBack" and carriers["Neck1"] == "Neck"  # no joint of their own
    assert carriers["LThumb"] == carriers["LeftFingerBase"] == "LeftHand"


def test_the_rest_pose_and_a_turned_moved_body_are_the_rigs_own_skin(body):
    rest = skinned_vertices(body.rest_joints26[None], body)
    np.testing.assert_allclose(rest[0], body.vertices, atol=1e-9)
    # every bone turned 70 degrees about the vertical and the body moved: what a joint-only fit can see
    g = np.broadcast_to(rotation_about(np.array([0.0, 0.0, 1.0]), np.radians(70)), (len(BONE_NAMES), 3, 3))
    heads, tails = body.fk(g[None], np.array([[0.4, -1.2, 0.05]]))
    posed = skinned_vertices(joints26(heads, tails), body)
    np.testing.assert_allclose(posed, body.skin(g[None], heads), atol=1e-9)


def test_a_mocap_clips_bodies_from_their_joints_alone_lie_within_a_few_centimetres(body):
    """The twist about each limb is not in the joints; the rest of the pose is: measured 2026-12-24 on
    every 20th frame of the bundled walk, mean vertex distance 19.6 mm, 99th percentile 56 mm."""
    seq = retarget(body, load_motion(CLIP))
    frames = np.arange(0, len(seq), 20)
    posed = skinned_vertices(seq.joints26[frames], body)
    truth = seq.body.skin(seq.rotations[frames], seq.heads[frames])
    d = np.linalg.norm(posed - truth, axis=-1)
    assert d.mean() < 0.025 and np.percentile(d, 99) < 0.07, (d.mean(), np.percentile(d, 99))
    # a frame without joints keeps the last rotations and root: its body is the previous frame's
    gap = seq.joints26[frames[:3]].copy()
    gap[1] = np.nan
    held = skinned_vertices(gap, body)
    np.testing.assert_allclose(held[1], held[0], atol=1e-9)


def test_bad_joints_are_refused(body):
    with pytest.raises(ShapeError):
        skinned_vertices(np.zeros((2, 25, 3)), body)
    with pytest.raises(NoSubjectError):
        skinned_vertices(np.full((2, 26, 3), np.nan), body)
    assert skinned_vertices(np.zeros((0, 26, 3)), body).shape == (0, body.n_body, 3)


def test_the_performers_body_is_the_body_model_at_the_skeletons_size(body):
    shaped, scale = performer_body(body, 1.2 * (body.rest_joints26 - body.rest_joints26[0])[None])
    assert scale == pytest.approx(1.2, rel=1e-6) and shaped.height == pytest.approx(1.2 * body.height, rel=1e-6)
