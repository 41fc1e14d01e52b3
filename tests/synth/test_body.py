"""The skinned body: rest pose, FK, LBS, Blender bone frames, joints and shape variation."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.io.body import load_body_assets
from semvol_cli.synth.body import (
    BONE_NAMES,
    JOINT_NAMES,
    SHAPE_RANGES,
    BodyModel,
    bone_frames,
    joints26,
    random_shape,
    rotation_about,
    rotation_between,
)

B = len(BONE_NAMES)
EYE = np.broadcast_to(np.eye(3), (B, 3, 3))


@pytest.fixture(scope="module")
def body():
    return BodyModel.default()


def _random_rotations(rng, n, max_angle=1.0):
    axes = rng.normal(size=(n, 3))
    return rotation_about(axes, rng.uniform(-max_angle, max_angle, n))


def _cube_mean(body, assets, cube):
    return body.all_vertices[assets.cubes[cube]].mean(axis=0)


def test_rest_pose_reproduces_rest_mesh(body):
    verts, heads, tails = body.pose(EYE, np.zeros(3))
    np.testing.assert_allclose(verts, body.vertices, atol=1e-12, rtol=0)
    np.testing.assert_allclose(heads, body.rest_heads, atol=1e-12, rtol=0)
    np.testing.assert_allclose(tails, body.rest_tails, atol=1e-12, rtol=0)
    shift = np.array([0.3, -0.2, 0.1])
    verts, heads, _ = body.pose(EYE, shift)
    np.testing.assert_allclose(verts, body.vertices + shift, atol=1e-12)


def test_rest_placement(body):
    assert body.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(body.rest_heads[0, :2], 0.0, atol=1e-12)
    assert body.height == pytest.approx(1.66589, abs=1e-4)
    np.testing.assert_allclose(body.weights.sum(axis=1), 1.0, atol=1e-12)


def test_rest_joints_are_cube_means(body):
    assets = load_body_assets()
    j = dict(zip(JOINT_NAMES, body.rest_joints26, strict=True))
    pairs = [("Hips", "joint-pelvis"), ("LeftLeg", "joint-l-knee"), ("HeadEnd", "joint-head-2"),
             ("Head", "joint-head"), ("RightToeEnd", "joint-r-toe-3-2"), ("LeftHandEnd", "joint-l-finger-2-1"),
             ("Spine1", "joint-spine-1"), ("RightShoulder", "joint-r-clavicle")]  # fmt: skip
    for joint, cube in pairs:
        np.testing.assert_allclose(j[joint], _cube_mean(body, assets, cube), atol=1e-12, err_msg=joint)
    neck1 = body.bone_index("Neck1")
    np.testing.assert_allclose(body.rest_heads[neck1], body.vertices[[246, 8263]].mean(axis=0), atol=1e-12)


def test_forearm_rotation_moves_only_forearm_and_hand(body):
    sub = body.descendants("LeftForeArm")
    assert [BONE_NAMES[b] for b in sub] == ["LeftForeArm", "LeftHand", "LeftFingerBase", "LeftHandFinger1", "LThumb"]
    rot = EYE.copy()
    rot[sub] = rotation_about(np.array([0.0, 0.0, 1.0]), np.pi / 2)
    verts, heads, tails = body.pose(rot, np.zeros(3))
    moved = np.linalg.norm(verts - body.vertices, axis=1) > 1e-9
    on_forearm = body.weights[:, sub].sum(axis=1)
    assert np.all(on_forearm[moved] > 0)  # nothing else moves
    assert np.all(moved[on_forearm > 0.05])
    np.testing.assert_allclose(np.linalg.norm(tails - heads, axis=1), body.bone_lengths, atol=1e-12)
    elbow = body.bone_index("LeftForeArm")
    np.testing.assert_allclose(heads[elbow], body.rest_heads[elbow], atol=1e-12)
    unmoved = [b for b in range(B) if b not in sub]
    np.testing.assert_allclose(heads[unmoved], body.rest_heads[unmoved], atol=1e-12)
    np.testing.assert_allclose(tails[unmoved], body.rest_tails[unmoved], atol=1e-12)
    # vertices only on the forearm subtree turn rigidly about the elbow
    rigid = on_forearm > 1 - 1e-9
    expect = (body.vertices[rigid] - heads[elbow]) @ rot[elbow].T + heads[elbow]
    np.testing.assert_allclose(verts[rigid], expect, atol=1e-12)
    assert rigid.sum() > 1000


def test_fk_keeps_lengths_and_offsets(body):
    rng = np.random.default_rng(0)
    rot = _random_rotations(rng, B)
    heads, tails = body.fk(rot, np.array([1.0, 2.0, 0.5]))
    np.testing.assert_allclose(np.linalg.norm(tails - heads, axis=1), body.bone_lengths, atol=1e-12)
    for b in range(1, B):
        p = body.parents[b]
        np.testing.assert_allclose(heads[b] - heads[p], rot[p] @ (body.rest_heads[b] - body.rest_heads[p]), atol=1e-12)
    np.testing.assert_allclose(heads[0], body.rest_heads[0] + [1.0, 2.0, 0.5], atol=1e-12)


def test_batch_matches_single_frames(body):
    rng = np.random.default_rng(1)
    rots = _random_rotations(rng, 3 * B).reshape(3, B, 3, 3)
    trans = rng.normal(size=(3, 3))
    verts, heads, tails = body.pose_batch(rots, trans)
    assert verts.shape == (3, body.n_body, 3)
    for t in range(3):
        v, h, tl = body.pose(rots[t], trans[t])
        np.testing.assert_allclose(verts[t], v, atol=1e-12)
        np.testing.assert_allclose(heads[t], h, atol=1e-12)
    small = body.skin(rots, heads, vertex_indices=np.array([5, 77]), chunk_bytes=1)
    np.testing.assert_allclose(small, verts[:, [5, 77]], atol=1e-12)
    feet = body.dominant_vertices(("LeftFoot", "RightFoot"))  # blended from their few bones alone
    np.testing.assert_allclose(body.skin(rots, heads, vertex_indices=feet), verts[:, feet], atol=1e-12)
    for c in range(3):  # one coordinate alone (retarget's foot heights): the same floats
        np.testing.assert_array_equal(body.skin(rots, heads, vertex_indices=feet, coordinate=c),
                                      body.skin(rots, heads, vertex_indices=feet)[..., c])
    with pytest.raises(ParameterError, match="coordinate=3"):
        body.skin(rots, heads, coordinate=3)
    j = joints26(heads, tails)
    assert j.shape == (3, 26, 3)
    np.testing.assert_allclose(j[:, JOINT_NAMES.index("HeadEnd")], tails[:, body.bone_index("Head")])


def test_shape_errors(body):
    with pytest.raises(ShapeError):
        body.pose(EYE[:5], np.zeros(3))
    with pytest.raises(ShapeError):
        body.fk(EYE, np.zeros(2))
    with pytest.raises(ShapeError):
        joints26(np.zeros((30, 3)), np.zeros((30, 3)))
    with pytest.raises(ParameterError, match="unknown bone"):
        body.bone_index("Tail")


def test_bone_frames_blender_convention():
    up = bone_frames(np.zeros((2, 3)), np.array([[0, 0, 2.0], [0, 0, 1.0]]), np.array([0.0, np.pi / 2]))
    np.testing.assert_allclose(up[0], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)  # columns x, y, z
    np.testing.assert_allclose(up[1][:, 0], [0, 1, 0], atol=1e-12)  # roll turns x about y
    np.testing.assert_allclose(up[1][:, 1], [0, 0, 1], atol=1e-12)
    rng = np.random.default_rng(2)
    d = rng.normal(size=(50, 3))
    f = bone_frames(np.zeros((50, 3)), d, rng.uniform(-3, 3, 50))
    np.testing.assert_allclose(f @ f.transpose(0, 2, 1), np.broadcast_to(np.eye(3), (50, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(f), 1.0, atol=1e-12)
    np.testing.assert_allclose(f[:, :, 1], d / np.linalg.norm(d, axis=1, keepdims=True), atol=1e-12)


def test_rotation_between_edge_cases():
    a = np.array([[1.0, 0, 0], [0, 1.0, 0], [0.3, -0.2, 0.9]])
    b = np.array([[-1.0, 0, 0], [0, 1.0, 0], [0.0, 0.0, -1.0]])
    r = rotation_between(a, b)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", r, a / np.linalg.norm(a, axis=1, keepdims=True)), b,
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)


def test_body_bone_frames_follow_rig(body):
    y = body.rest_frames[:, :, 1]
    np.testing.assert_allclose(y, (body.rest_tails - body.rest_heads) / body.bone_lengths[:, None], atol=1e-12)
    # the left upper arm points out and down (A-pose): its y axis has x > 0, z < 0
    arm = body.rest_frames[body.bone_index("LeftArm")][:, 1]
    assert arm[0] > 0.5 and arm[2] < -0.5


@pytest.mark.parametrize("height", [1.50, 1.72, 1.95])
def test_shaped_height_exact(body, height):
    shaped = body.shaped(height, proportions={"legs": 1.05, "arms": 0.95}, girth=1.2)
    assert shaped.height == pytest.approx(height, abs=1e-9)
    assert shaped.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-12)
    assert shaped.shape == {"height_m": height, "proportions": {"legs": 1.05, "torso": 1.0, "arms": 0.95},
                            "girth": 1.2}  # fmt: skip
    # rest joints are recomputed from the moved cubes
    assets = load_body_assets()
    np.testing.assert_allclose(shaped.rest_heads[body.bone_index("LeftLeg")],
                               _cube_mean(shaped, assets, "joint-l-knee"), atol=1e-12)  # fmt: skip
    verts, _, _ = shaped.pose(EYE, np.zeros(3))
    np.testing.assert_allclose(verts, shaped.vertices, atol=1e-12)


def test_shape_factors_act_where_they_should(body):
    def leg_frac(b):
        return (b.bone_lengths[b.bone_index("LeftUpLeg")] + b.bone_lengths[b.bone_index("LeftLeg")]) / b.height

    def arm_frac(b):
        return (b.bone_lengths[b.bone_index("LeftArm")] + b.bone_lengths[b.bone_index("LeftForeArm")]) / b.height

    long_legs = body.shaped(1.7, proportions={"legs": 1.07})
    short_legs = body.shaped(1.7, proportions={"legs": 0.93})
    assert leg_frac(long_legs) > leg_frac(body) + 0.01 > leg_frac(short_legs) + 0.02
    assert arm_frac(body.shaped(1.7, proportions={"arms": 1.06})) > arm_frac(body) + 0.01
    # girth: the waist (vertices around the LowerBack head) gets wider, height does not change
    thick = body.shaped(1.7, girth=1.25)
    plain = body.shaped(1.7)
    waist = np.abs(body.vertices[:, 2] - body.rest_heads[body.bone_index("LowerBack"), 2]) < 0.02
    waist &= body.regions[: body.n_body] == 2
    width = lambda b: np.ptp(b.vertices[waist, 0])  # noqa: E731
    assert width(thick) / width(plain) == pytest.approx(1.25, rel=0.05)
    # the head grows more slowly than the stature
    head = lambda b: b.bone_lengths[b.bone_index("Head")]  # noqa: E731
    tall, short = body.shaped(1.95), body.shaped(1.50)
    assert 1.0 < head(tall) / head(short) < (1.95 / 1.50) ** 0.75


def test_random_shape_seeded_and_in_range(body):
    a = random_shape(np.random.default_rng(7))
    assert a == random_shape(np.random.default_rng(7))
    assert a != random_shape(np.random.default_rng(8))
    np.testing.assert_array_equal(body.shaped(**a).all_vertices, body.shaped(**a).all_vertices)
    rng = np.random.default_rng(0)
    draws = [random_shape(rng) for _ in range(200)]
    h = np.array([d["height_m"] for d in draws])
    assert 1.50 <= h.min() < 1.55 and 1.90 < h.max() <= 1.95
    for k in ("legs", "torso", "arms"):
        v = np.array([d["proportions"][k] for d in draws])
        assert SHAPE_RANGES[k][0] <= v.min() and v.max() <= SHAPE_RANGES[k][1]
    shaped = body.shaped(**draws[0])
    assert shaped.height == pytest.approx(draws[0]["height_m"], abs=1e-9)


def test_shaped_rejects_bad_values(body):
    with pytest.raises(ParameterError, match="height"):
        body.shaped(3.0)
    with pytest.raises(ParameterError, match="unknown proportion"):
        body.shaped(1.7, proportions={"neck": 1.1})
    with pytest.raises(ParameterError, match="milder"):
        body.shaped(1.7, girth=3.0)
