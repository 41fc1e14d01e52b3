"""The capsule body of a skeleton: radii from the body model, a size scale, one watertight mesh."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.imaging.joint_sets import BONES26
from semvol_cli.joints import JOINT_NAMES
from semvol_cli.synth.body import BodyModel
from semvol_cli.volume.body_shape import BodyShapeConfig, body_occupancy, bone_radii, capsule_distance, size_scale
from semvol_cli.volume.mesh import extract_mesh


@pytest.fixture(scope="module")
def body():
    return BodyModel.default()


def test_a_capsule_is_its_analytic_distance_and_a_leaf_bone_stops_at_its_joint():
    joints = np.full((26, 3), np.nan)
    head, end = JOINT_NAMES.index("Head"), JOINT_NAMES.index("HeadEnd")
    joints[head], joints[end] = [0, 0, 1.5], [0, 0, 1.7]
    radii = np.full(len(BONES26), 0.1)
    pts = np.array([[0.3, 0, 1.55], [0, 0, 1.7], [0, 0, 1.5 - 0.25]])
    # beside the axis: 0.3 - 0.1; the head's capsule ends at HeadEnd (segment shortened by the radius);
    # below the bone's start: 0.25 - 0.1
    np.testing.assert_allclose(capsule_distance(pts, joints, radii), [0.2, 0.0, 0.15], atol=1e-12)
    assert np.isinf(capsule_distance(pts, np.full((26, 3), np.nan), radii)).all()


def test_the_body_models_own_skeleton_gives_its_size_and_surface(body):
    radii = bone_radii(body.rest_joints26, body.vertices)
    assert radii.shape == (len(BONES26),) and np.all((radii > 0.015) & (radii < 0.2))
    thigh = BONES26.index((JOINT_NAMES.index("LeftUpLeg"), JOINT_NAMES.index("LeftLeg")))
    shin = BONES26.index((JOINT_NAMES.index("LeftLeg"), JOINT_NAMES.index("LeftFoot")))
    assert radii[thigh] > radii[shin]  # girths follow the body
    volume, grid = body_occupancy(body.rest_joints26, radii)
    mesh = extract_mesh(volume, grid)
    assert mesh.is_watertight and len(mesh.split(only_watertight=False)) == 1
    true = body.vertices
    assert abs(mesh.extents[2] - np.ptp(true[:, 2])) < 0.03  # its height within 3 cm of the body's
    a, b = mesh.sample(3000, seed=1), true
    surface = 0.5 * (cKDTree(b).query(a)[0].mean() + cKDTree(a).query(b)[0].mean())
    assert surface < 0.04


def test_the_size_scale_follows_a_scaled_skeleton_and_ignores_the_pose(body):
    rest = body.rest_joints26
    moved = 1.2 * (rest - rest[0]) + np.array([3.0, -1.0, 0.0])
    assert size_scale(moved, rest) == pytest.approx(1.2, rel=1e-6)
    bent = rest.copy()
    knee, foot = JOINT_NAMES.index("LeftLeg"), JOINT_NAMES.index("LeftFoot")
    shin = rest[foot] - rest[knee]
    bent[foot] = rest[knee] + np.array([0.0, np.linalg.norm(shin), 0.0])  # the shin turned forward
    assert size_scale(np.stack([bent, rest]), rest) == pytest.approx(1.0, abs=1e-3)
    assert size_scale(np.full((2, 26, 3), np.nan), rest) == 1.0
    assert size_scale(10 * rest, rest) == 1.6  # clipped


def test_missing_joints_and_bad_options(body):
    radii = bone_radii(body.rest_joints26, body.vertices)
    assert body_occupancy(np.full((26, 3), np.nan), radii) is None
    with pytest.raises(ShapeError):
        body_occupancy(np.zeros((25, 3)), radii)
    for bad in ({"voxel_m": 0.0}, {"voxel_m": 0.5}, {"softness": 0.0}, {"margin_m": -1.0}):
        with pytest.raises(ParameterError):
            BodyShapeConfig(**bad)


def test_the_occupancy_is_the_logistic_of_the_capsules_distance_at_every_voxel(body):
    """body_occupancy's per-box distances (broadcast, separable) against capsule_distance of the grid's
    points: the same occupancy to float32 rounding within the margin of the capsules (beyond it each
    capsule's box ends, and the occupancy is below 0.04 either way)."""
    radii = bone_radii(body.rest_joints26, body.vertices)
    joints = body.rest_joints26 + np.array([0.3, -1.0, 0.2])
    joints[JOINT_NAMES.index("LeftForeArm")] += [0.1, 0.25, 0.3]  # a bent elbow: a bone off the axes
    config = BodyShapeConfig(voxel_m=0.03)
    volume, grid = body_occupancy(joints, radii, config)
    dist = capsule_distance(grid.points().reshape(-1, 3), joints, radii).reshape(grid.shape)
    ref = 1.0 / (1.0 + np.exp(np.clip(dist / (config.softness * config.voxel_m), -50, 50)))
    near = dist <= config.margin_m
    np.testing.assert_allclose(volume[near], ref[near], atol=2e-7)
    assert volume[~near].max() < 0.04 and ref[~near].max() < 0.04
    assert 0.01 < (volume > 0.5).mean() < 0.5  # a body, not an empty or a full box
