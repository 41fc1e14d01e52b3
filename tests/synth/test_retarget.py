"""Retargeting motion onto the body: rest alignment, facing, root scaling, feet on the floor.

Synthetic clips are built from the body's own skeleton (T-posed, scaled, yawed) with a generic
FK, so the expected result is known.  Real CMU clips (``shared/mocap``, through
``semvol_cli.synth.motion``) are checked at the end, skipped where either is absent.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import MotionError, ParameterError, ShapeError
from semvol_cli.synth.body import BONE_NAMES, JOINT_NAMES, BodyModel, rotation_about, rotation_between
from semvol_cli.synth.retarget import FOOT_BONES, PosedSequence, _floor_offsets, rest_alignment, retarget

B = len(BONE_NAMES)
UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Clip:
    """Duck-typed MotionClip."""

    fps: float
    bone_names: tuple[str, ...]
    rest_heads: np.ndarray
    rest_tails: np.ndarray
    heads: np.ndarray
    tails: np.ndarray
    rotations: np.ndarray


@pytest.fixture(scope="module")
def body():
    return BodyModel.default()


def _fk(parents, rest_heads, rest_tails, rot, root):
    heads = np.empty(rot.shape[:-2] + (3,))
    heads[..., 0, :] = root
    for b in range(1, len(parents)):
        p = parents[b]
        heads[..., b, :] = heads[..., p, :] + rot[..., p, :, :] @ (rest_heads[b] - rest_heads[p])
    return heads, heads + np.einsum("...bij,bj->...bi", rot, rest_tails - rest_heads)


def _tpose_rest(body, scale=1.0, yaw=0.0):
    """The body's skeleton with straight horizontal arms, scaled about the origin, yawed."""
    g = np.broadcast_to(np.eye(3), (B, 3, 3)).copy()
    for side, x in (("Left", 1.0), ("Right", -1.0)):
        arm = body.bone_index(f"{side}Arm")
        fore = body.bone_index(f"{side}ForeArm")
        d = body.rest_tails - body.rest_heads
        g[body.descendants(f"{side}Arm")] = rotation_between(d[arm], [x, 0, 0])
        g[body.descendants(f"{side}ForeArm")] = rotation_between(d[fore], [x, 0, 0])
    heads, tails = _fk(body.parents, body.rest_heads, body.rest_tails, g, body.rest_heads[0])
    r = rotation_about(UP, yaw)
    return scale * heads @ r.T, scale * tails @ r.T


def _clip(body, rest_heads, rest_tails, rot, root, fps=60.0, names=BONE_NAMES):
    heads, tails = _fk(body.parents, rest_heads, rest_tails, rot, root)
    return Clip(fps=fps, bone_names=tuple(names), rest_heads=rest_heads, rest_tails=rest_tails,
                heads=heads, tails=tails, rotations=rot)  # fmt: skip


def _still(t):
    return np.broadcast_to(np.eye(3), (t, B, 3, 3)).copy()


def _foot_min(seq):
    return np.minimum(seq.foot_vertices("left")[..., 2].min(-1), seq.foot_vertices("right")[..., 2].min(-1))


def _directions(heads, tails):
    d = tails - heads
    return d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-12)


def test_own_rest_skeleton_gives_rest_mesh_on_floor(body):
    root = np.tile(body.rest_heads[0] + [2.0, 1.0, 0.3], (4, 1))
    seq = retarget(body, _clip(body, body.rest_heads, body.rest_tails, _still(4), root))
    assert isinstance(seq, PosedSequence) and len(seq) == 4 and seq.scale == pytest.approx(1.0)
    np.testing.assert_allclose(seq.vertices(2), body.vertices + [2.0, 1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(seq.joints26[0], body.rest_joints26 + [2.0, 1.0, 0.0], atol=1e-9)
    assert seq.contact.all()


def test_tpose_rest_is_aligned(body):
    heads, tails = _tpose_rest(body, scale=1.1)
    root = np.tile(heads[0], (2, 1))
    seq = retarget(body, _clip(body, heads, tails, _still(2), root))
    assert seq.scale == pytest.approx(1 / 1.1)
    d = _directions(seq.heads[0], seq.tails[0])
    for side, x in (("Left", 1.0), ("Right", -1.0)):
        for bone in ("Arm", "ForeArm"):
            np.testing.assert_allclose(d[body.bone_index(side + bone)], [x, 0, 0], atol=1e-9)
    # the hand mesh is now level with the shoulder, not below it as in the A-pose
    hand = body.dominant_vertices(("LeftHand", "LeftFingerBase", "LeftHandFinger1"))
    v = seq.vertices(0)
    shoulder = seq.heads[0, body.bone_index("LeftArm")]
    assert abs(v[hand, 2].mean() - shoulder[2]) < 0.08
    assert v[hand, 0].mean() > shoulder[0] + 0.45


def test_rotations_transfer_and_alignment(body):
    rng = np.random.default_rng(3)
    heads, tails = _tpose_rest(body, scale=1.1)
    t = 5
    rot = rotation_about(rng.normal(size=(t * B, 3)), rng.uniform(-0.8, 0.8, t * B)).reshape(t, B, 3, 3)
    clip = _clip(body, heads, tails, rot, heads[0] + rng.normal(scale=0.2, size=(t, 3)))
    seq = retarget(body, clip)
    cos = (_directions(seq.heads, seq.tails) * _directions(clip.heads, clip.tails)).sum(-1)
    skip = [body.bone_index(b) for b in ("Hips", "LHipJoint", "RHipJoint")]
    keep = [b for b in range(B) if b not in skip]
    assert cos[:, keep].min() > 1 - 1e-9
    np.testing.assert_allclose(np.linalg.norm(seq.tails - seq.heads, axis=-1), np.tile(body.bone_lengths, (t, 1)),
                               atol=1e-9)  # fmt: skip
    align = rest_alignment(body, heads, tails)
    np.testing.assert_allclose(seq.rotations, rot @ align, atol=1e-12)
    np.testing.assert_allclose(align[skip], np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-12)


@pytest.mark.parametrize("yaw", [np.pi, np.pi / 3])
def test_body_faces_like_the_performer(body, yaw):
    heads, tails = _tpose_rest(body, yaw=yaw)
    seq = retarget(body, _clip(body, heads, tails, _still(1), heads[None, 0]))
    forward = rotation_about(UP, yaw) @ [0.0, -1.0, 0.0]
    toe = seq.tails[0, body.bone_index("LeftToeBase")] - seq.heads[0, body.bone_index("LeftFoot")]
    toe[2] = 0
    assert toe @ forward / np.linalg.norm(toe) > 0.95
    left = seq.heads[0, body.bone_index("LeftUpLeg")] - seq.heads[0, body.bone_index("RightUpLeg")]
    np.testing.assert_allclose(left / np.linalg.norm(left), rotation_about(UP, yaw) @ [1.0, 0, 0], atol=0.05)


def test_root_path_scaled_and_jump_kept(body):
    heads, tails = _tpose_rest(body, scale=1.2)
    t = 100
    fps = 50.0
    time = np.arange(t) / fps
    root = np.tile(heads[0], (t, 1))
    root[:, 0] += 1.0 * time  # 1 m/s along x
    flight = (time > 0.8) & (time < 1.2)
    root[flight, 2] += 0.3 * (1 - ((time[flight] - 1.0) / 0.2) ** 2)  # a 30 cm jump
    seq = retarget(body, _clip(body, heads, tails, _still(t), root, fps=fps))
    s = seq.scale
    assert s == pytest.approx(1 / 1.2)
    np.testing.assert_allclose(np.diff(seq.heads[:, 0, 0]) * fps, s, atol=1e-9)
    feet = _foot_min(seq)
    np.testing.assert_allclose(feet[~flight], 0.0, atol=1e-9)
    assert feet[np.argmin(np.abs(time - 1.0))] == pytest.approx(0.3 * s, abs=0.02)
    assert feet.min() > -1e-9
    assert not seq.contact[np.abs(time - 1.0) < 0.1].any()


def test_floor_offsets_lift_penetrating_frames():
    # frames 2-3 are in the air for the clip; interpolating the contact offset (-0.1) would put the
    # body's foot of frame 2 at -0.05, so that frame is lifted onto the floor
    clip_min = np.array([0.0, 0.01, 0.2, 0.2, 0.0, 0.0])
    body_min = np.array([0.1, 0.12, 0.05, 0.3, 0.1, 0.1])
    offsets, contact = _floor_offsets(body_min, clip_min, 0.04)
    np.testing.assert_array_equal(contact, [True, True, False, False, True, True])
    np.testing.assert_allclose(offsets, [-0.1, -0.12, -0.05, -0.12 + 0.02 * 2 / 3, -0.1, -0.1])
    assert (body_min + offsets).min() == pytest.approx(0.0)


def test_feet_stay_above_floor_in_the_air(body):
    heads, tails = _tpose_rest(body)
    t = 30
    rot = _still(t)
    root = np.tile(heads[0], (t, 1))
    root[10:20, 2] += 0.5  # the clip's feet leave its floor ...
    knee = rotation_about([1.0, 0, 0], 1.2)
    for side in ("Left", "Right"):  # ... while the legs fold back by 70 degrees
        rot[10:20, body.descendants(f"{side}Leg")] = knee
    seq = retarget(body, _clip(body, heads, tails, rot, root))
    assert _foot_min(seq).min() > -1e-9
    assert not seq.contact[10:20].any()


def test_bone_name_aliases_and_errors(body):
    heads, tails = _tpose_rest(body)
    names = [
        n.replace("LeftHandFinger1", "LFingers").replace("RightHandFinger1", "RightHandIndex1") for n in BONE_NAMES
    ]
    clip = _clip(body, heads, tails, _still(2), np.tile(heads[0], (2, 1)), names=names)
    assert len(retarget(body, clip)) == 2
    with pytest.raises(MotionError, match="no bone 'Neck1'"):
        retarget(body, replace(clip, bone_names=tuple(n if n != "Neck1" else "Neck2" for n in names)))
    with pytest.raises(ShapeError):
        retarget(body, replace(clip, rotations=clip.rotations[:1]))
    with pytest.raises(MotionError, match="Z up"):
        flip = np.diag([1.0, -1.0, -1.0])
        retarget(body, replace(clip, rest_heads=heads @ flip, rest_tails=tails @ flip))
    with pytest.raises(MotionError, match="fps"):
        retarget(body, replace(clip, fps=0.0))


def test_posed_sequence_accessors(body):
    rng = np.random.default_rng(5)
    heads, tails = _tpose_rest(body)
    rot = rotation_about(rng.normal(size=(3 * B, 3)), rng.uniform(-0.5, 0.5, 3 * B)).reshape(3, B, 3, 3)
    seq = retarget(body, _clip(body, heads, tails, rot, np.tile(heads[0], (3, 1))))
    v, h, tl = body.pose(seq.rotations[1], seq.root_translations[1])
    np.testing.assert_allclose(seq.vertices(1), v, atol=1e-12)
    np.testing.assert_allclose(seq.heads[1], h, atol=1e-12)
    np.testing.assert_allclose(seq.vertices_range(0, 3)[1], v, atol=1e-12)
    left = body.dominant_vertices(FOOT_BONES["left"])
    np.testing.assert_allclose(seq.foot_vertices("left", slice(1, 2))[0], v[left], atol=1e-12)
    assert seq.faces is body.faces
    assert seq.joints26.shape == (3, len(JOINT_NAMES), 3)
    with pytest.raises(ParameterError, match="outside"):
        seq.vertices(3)


# --------------------------------------------------------------------------- real CMU clips
SHARED = Path(__file__).resolve().parents[2].parent / "shared"
MOCAP = SHARED / "mocap"
WALK = MOCAP / "cmu_mb" / "02_01.bvh"
#: bones compared by direction with the clip: all but the root (aligned by facing only) and the
#: hip offsets (aligned as the root, see docs/body.md)
_COMPARED = [b for b in BONE_NAMES if b not in ("Hips", "LHipJoint", "RHipJoint")]


def _load(path, **kw):
    motion = pytest.importorskip("semvol_cli.synth.motion")
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    return motion.load_motion(path, **kw)


def _direction_cosines(clip, seq):
    idx = [clip.bone_names.index(b) for b in _COMPARED]
    mine = [BONE_NAMES.index(b) for b in _COMPARED]
    rest_len = np.linalg.norm(clip.rest_tails[idx] - clip.rest_heads[idx], axis=1)
    cos = _directions(clip.heads[:, idx], clip.tails[:, idx]) * _directions(seq.heads[:, mine], seq.tails[:, mine])
    return cos.sum(-1)[:, rest_len > 5e-3]


@pytest.fixture(scope="module")
def walk():
    body = BodyModel.default().shaped(1.80, proportions={"legs": 1.03}, girth=1.1)
    clip = _load(WALK)
    return body, clip, retarget(body, clip)


def test_walk_feet_on_floor_and_little_sliding(walk):
    body, clip, seq = walk
    left, right = seq.foot_vertices("left"), seq.foot_vertices("right")
    zl, zr = left[..., 2].min(-1), right[..., 2].min(-1)
    low = np.minimum(zl, zr)
    assert abs(low.min()) < 0.01 and low.min() > -0.015
    assert np.percentile(low, 95) < 0.01  # walking: a foot is always down
    centre = np.where((zl < zr)[:, None], left[..., :2].mean(1), right[..., :2].mean(1))
    speed_l = np.linalg.norm(np.gradient(left[..., :2].mean(1), axis=0), axis=1) * seq.fps
    speed_r = np.linalg.norm(np.gradient(right[..., :2].mean(1), axis=0), axis=1) * seq.fps
    stance = low < 0.01
    speed = np.where(zl < zr, speed_l, speed_r)[stance]
    assert np.median(speed) < 0.2
    travelled = np.linalg.norm(centre[-1] - centre[0])
    assert travelled > 2.0  # it does walk (about 3.4 m)


def test_walk_resembles_the_mocap(walk):
    body, clip, seq = walk
    cos = _direction_cosines(clip, seq)
    assert cos.min() > 0.95
    # facing: the body walks the way its pelvis faces, like the performer
    forward = np.einsum("tij,j->ti", seq.rotations[:, 0], [0.0, -1.0, 0.0])[:, :2].mean(0)
    path = seq.heads[-1, 0, :2] - seq.heads[0, 0, :2]
    assert forward @ path / np.linalg.norm(forward) / np.linalg.norm(path) > 0.95


def test_walk_joints_inside_posed_mesh(walk):
    body, clip, seq = walk
    for t in range(0, len(seq), 40):
        v = seq.vertices(t)
        j = seq.joints26[t]
        assert np.all(j >= v.min(0)) and np.all(j <= v.max(0)), t
    np.testing.assert_allclose(np.linalg.norm(seq.tails - seq.heads, axis=-1),
                               np.broadcast_to(body.bone_lengths, seq.heads.shape[:2]), atol=1e-9)  # fmt: skip


@pytest.mark.skipif(not MOCAP.is_dir(), reason="shared/mocap is absent")
def test_every_shared_clip_retargets():
    body = BodyModel.default()
    files = sorted(MOCAP.glob("*/*.bvh"))
    assert len(files) >= 20
    for path in files:
        clip = _load(path)
        # the first 300 frames (2.5-5 s) at a third of the rate: the same motion, a third of the retargeting
        short = replace(clip, heads=clip.heads[:300:3], tails=clip.tails[:300:3], rotations=clip.rotations[:300:3],
                        fps=clip.fps / 3)
        seq = retarget(body, short)
        low = np.minimum(seq.foot_vertices("left")[..., 2].min(-1), seq.foot_vertices("right")[..., 2].min(-1))
        assert abs(low.min()) < 0.01 and low.min() > -0.015, path.name
        assert seq.contact.any(), path.name
        cos = _direction_cosines(short, seq)
        assert cos.min() > 0.95, path.name
        assert np.isfinite(seq.joints26).all()
