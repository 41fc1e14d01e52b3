"""Left/right resolution (geometry/sides.py) on exact projections of known 3D bodies: the bundled
walking clip retargeted onto the default body (the joints a synthetic capture records) and a
hand-built standing pose, seen by rings of 2 to 14 cameras (``semvol_cli.testing.camera_ring``).

Chains swapped at random per view and frame must come back exactly, global handedness included."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.geometry.sides import (
    MAX_EXHAUSTIVE,
    apply_swaps,
    handedness,
    prior_swaps,
    resolve_sides,
    view_swaps,
)
from semvol_cli.joints import JOINT_NAMES, MIRROR, N_JOINTS, SIDE_CHAINS
from semvol_cli.testing import camera_ring

J = {n: i for i, n in enumerate(JOINT_NAMES)}
K = len(SIDE_CHAINS)
LEGS, ARMS = SIDE_CHAINS["legs"], SIDE_CHAINS["arms"]


@pytest.fixture(scope="module")
def walk() -> np.ndarray:
    """(12, 26, 3) joints of the bundled walk (120 fps, every 10th frame: 1.2 m of walking along -y),
    moved to the origin, metres, Z up."""
    from semvol_cli.synth.body import BodyModel
    from semvol_cli.synth.config import DEFAULT_MOTION
    from semvol_cli.synth.motion import load_motion
    from semvol_cli.synth.retarget import retarget

    joints = retarget(BodyModel.default(), load_motion(DEFAULT_MOTION)).joints26[100:220:10].copy()
    joints[..., :2] -= joints[:, J["Hips"], :2].mean(axis=0)
    return joints


def standing(knee_bend: float = 0.05, toes: bool = True) -> np.ndarray:
    """(26, 3) a hand-built pose facing +x in a Z-up world, so its left (up x forward) is +y.

    Hips 0.95 m high, hips and knees 0.1 m either side of the midline, knees ``knee_bend``
    ahead of the hip-ankle line, toes pointing +x (NaN without ``toes``), shoulders 0.05 m and
    upper arms 0.18 m to the sides.
    """
    pts = {
        "Hips": (0, 0, 0.95), "LowerBack": (0, 0, 1.05), "Spine1": (0, 0, 1.25), "Neck": (0, 0, 1.5),
        "Head": (0, 0, 1.6), "HeadEnd": (0, 0, 1.75),
        "LeftUpLeg": (0, 0.1, 0.9), "LeftLeg": (knee_bend, 0.1, 0.5), "LeftFoot": (0, 0.1, 0.1),
        "LeftToeBase": (0.14, 0.1, 0.02), "LeftToeEnd": (0.2, 0.1, 0.02),
        "LeftShoulder": (0, 0.05, 1.45), "LeftArm": (0, 0.18, 1.45), "LeftForeArm": (0, 0.22, 1.18),
        "LeftHand": (0.05, 0.24, 0.95), "LeftHandEnd": (0.07, 0.25, 0.85),
    }  # fmt: skip
    out = np.full((N_JOINTS, 3), np.nan)
    for name, p in pts.items():
        out[J[name]] = p
        out[MIRROR[J[name]]] = (p[0], -p[1], p[2])
    if not toes:
        for side in ("Left", "Right"):
            out[[J[side + "ToeBase"], J[side + "ToeEnd"]]] = np.nan
    return out


def project(cameras, joints: np.ndarray) -> np.ndarray:
    """(T, C, 26, 3) exact pixels and confidence 1 (NaN, 0 for NaN joints)."""
    kp = np.zeros((len(joints), len(cameras), N_JOINTS, 3))
    for c, cam in enumerate(cameras):
        px, depth = cam.project(joints)
        known = np.isfinite(joints).all(axis=-1)
        assert (depth[known] > 0).all() and cam.in_image(px[known]).all(), cam.name
        kp[:, c, :, :2] = np.where(known[..., None], px, np.nan)
        kp[:, c, :, 2] = known
    return kp


def rig(n: int) -> list:
    """``n`` ring cameras; for 2, two of a ring of 4 (90 degrees apart, see the test below)."""
    return camera_ring(4)[:2] if n == 2 else camera_ring(n)


def swap_legs_3d(joints: np.ndarray) -> np.ndarray:
    out = joints.copy()
    lo, ro = list(LEGS[0]), list(LEGS[1])
    out[..., lo + ro, :] = joints[..., ro + lo, :]
    return out


# ----------------------------------------------------------------------------- handedness
def test_handedness_of_a_hand_built_pose_is_its_left_offset_in_metres():
    pose = standing()[None]
    # legs: (hips 0.2 + knees 0.2) m to the left; arms: (shoulders 0.1 + upper arms 0.36) m
    np.testing.assert_allclose(handedness(pose), [[0.4, 0.46]], atol=1e-9)
    a = 2.2  # turned and moved: the body's own frame, not the world's
    rot = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    np.testing.assert_allclose(handedness(pose @ rot.T + [1.0, -2.0, 0.1]), [[0.4, 0.46]], atol=1e-9)
    # the knees alone (no toes) or the toes alone (straight legs) give the forward direction
    np.testing.assert_allclose(handedness(standing(toes=False)[None]), [[0.4, 0.46]], atol=1e-9)
    np.testing.assert_allclose(handedness(standing(knee_bend=0.0)[None]), [[0.4, 0.46]], atol=1e-9)


def test_handedness_is_positive_on_the_walk_and_turns_negative_with_the_legs_swapped_in_3d(walk):
    h = handedness(walk)
    assert h.shape == (len(walk), K) and (h > 0.3).all()
    swapped = handedness(swap_legs_3d(walk))
    # forward (feet and knees of both legs together) is unchanged, so the legs' score changes sign exactly
    np.testing.assert_allclose(swapped[:, 0], -h[:, 0], atol=1e-9)
    np.testing.assert_allclose(swapped[:, 1], h[:, 1], atol=1e-9)
    np.testing.assert_allclose(handedness(swap_legs_3d(standing()[None])), [[-0.4, 0.46]], atol=1e-9)


def test_handedness_is_nan_without_neck_or_hips_or_any_facing_direction():
    for joint in ("Neck", "Hips"):
        pose = standing()
        pose[J[joint]] = np.nan
        assert np.isnan(handedness(pose[None])).all(), joint
    # straight legs and no toes: nothing says where the body faces
    assert np.isnan(handedness(standing(knee_bend=0.0, toes=False)[None])).all()
    both = np.stack([standing(), standing(knee_bend=0.0, toes=False)])
    h = handedness(both)
    assert np.isfinite(h[0]).all() and np.isnan(h[1]).all()
    with pytest.raises(ShapeError):
        handedness(standing())


# ----------------------------------------------------------------------------- apply_swaps
def test_apply_swaps_exchanges_the_flagged_chains_only_and_twice_is_the_identity():
    rng = np.random.default_rng(0)
    kp = rng.random((5, 3, N_JOINTS, 3))
    swaps = rng.random((5, 3, K)) < 0.5
    swaps[0, 0] = (True, False)
    once = apply_swaps(kp, swaps)
    assert once is not kp
    np.testing.assert_array_equal(apply_swaps(once, swaps), kp)
    np.testing.assert_array_equal(once[0, 0, list(LEGS[0])], kp[0, 0, list(LEGS[1])])
    np.testing.assert_array_equal(once[0, 0, list(LEGS[1])], kp[0, 0, list(LEGS[0])])
    np.testing.assert_array_equal(once[0, 0, list(ARMS[0]) + list(ARMS[1])], kp[0, 0, list(ARMS[0]) + list(ARMS[1])])
    for t in range(5):
        for c in range(3):
            perm = np.arange(N_JOINTS)
            for bit, (lefts, rights) in zip(swaps[t, c], SIDE_CHAINS.values(), strict=True):
                if bit:
                    perm[list(lefts)], perm[list(rights)] = rights, lefts
            np.testing.assert_array_equal(once[t, c], kp[t, c][perm])
    maps = rng.random((2, 2, N_JOINTS, 4, 5))  # trailing axes of any shape (belief maps)
    bits = np.zeros((2, 2, K), bool)
    bits[1, 0, 1] = True
    out = apply_swaps(maps, bits)
    np.testing.assert_array_equal(out[1, 0, list(ARMS[0])], maps[1, 0, list(ARMS[1])])
    np.testing.assert_array_equal(out[1, 0, list(ARMS[1])], maps[1, 0, list(ARMS[0])])
    np.testing.assert_array_equal(out[1, 0, list(LEGS[0])], maps[1, 0, list(LEGS[0])])
    np.testing.assert_array_equal(out[0], maps[0])
    np.testing.assert_array_equal(out[1, 1], maps[1, 1])
    with pytest.raises(ShapeError):
        apply_swaps(kp, swaps[..., :1])
    with pytest.raises(ShapeError):
        apply_swaps(kp, swaps[:, :2])


def test_wrong_keypoint_shapes_are_errors():
    cams = camera_ring(3)
    with pytest.raises(ShapeError):
        view_swaps(cams, np.zeros((2, 2, N_JOINTS, 3)))
    with pytest.raises(ShapeError):
        resolve_sides(cams, np.zeros((2, 3, N_JOINTS, 2)))
    with pytest.raises(ShapeError):
        resolve_sides(cams, np.zeros((3, N_JOINTS, 3)))


# ----------------------------------------------------------------------------- resolution
def test_two_cameras_on_the_bodys_left_right_axis_cannot_see_a_swap():
    """Why the 2-camera tests use two cameras 90 degrees apart: cameras at the same height on the
    line through the body's left and right see each joint and its mirror in one epipolar plane,
    so the swapped view still triangulates without reprojection error (to the wrong point)."""
    from semvol_cli.geometry.triangulation import reprojection_errors, triangulate_dlt

    pose = standing()  # facing +x: left and right along y
    limbs = [j for chain in SIDE_CHAINS.values() for side in chain for j in side]
    perm = np.arange(N_JOINTS)
    perm[limbs] = [MIRROR[j] for j in limbs]
    ring = camera_ring(4)
    for cams, blind in (([ring[1], ring[3]], True), (rig(2), False)):  # on the y axis; 90 degrees apart
        pix = project(cams, pose[None])[0, :, :, :2]
        pix[1] = pix[1][perm]  # the second view sees left as right
        pts = triangulate_dlt(cams, pix)
        err = reprojection_errors(cams, pts, pix)[:, limbs]
        if blind:  # wrong points (hips 0.1 m off) that reproject exactly
            assert np.linalg.norm(pts - pose, axis=-1)[limbs].min() > 0.05
            assert err.max() < 1e-6
        else:
            assert err.max() > 1.0


@pytest.mark.parametrize("n_cams", [2, 4, 8, MAX_EXHAUSTIVE + 2])
def test_random_per_view_swaps_are_undone_exactly(walk, n_cams):
    """Two cameras: 90 degrees apart.  Two cameras at the same height, both on the line through
    the body's left and right (for this walk along y, the pair of a 2-ring on the x axis), see
    each hip and its mirror in one epipolar plane, so a swap of the hips alone would not move
    them off their epipolar lines (test above); here the baseline is diagonal to the body."""
    cams = rig(n_cams)
    kp = project(cams, walk)
    rng = np.random.default_rng(n_cams)
    swaps = rng.random((len(walk), n_cams, K)) < 0.5
    swaps[0, 0] = True  # the first view is swapped too: only the body says which way round is right
    swaps[1, 0] = False
    assert swaps[..., 0].any() and swaps[..., 1].any() and not swaps.all()
    wrong = apply_swaps(kp, swaps)
    # step 1 alone: the views agree with the first one
    np.testing.assert_array_equal(view_swaps(cams, wrong), swaps ^ swaps[:, :1])
    res = resolve_sides(cams, wrong)
    np.testing.assert_array_equal(res.keypoints, kp)
    np.testing.assert_array_equal(res.swaps, swaps)
    assert res.chains == tuple(SIDE_CHAINS)
    assert res.handedness.shape == (len(walk), K) and (res.handedness > 0.3).all()
    np.testing.assert_allclose(res.handedness, handedness(walk), atol=1e-3)


def test_views_agreeing_already_are_not_swapped(walk):
    cams = camera_ring(4)
    kp = project(cams, walk)
    res = resolve_sides(cams, kp)
    assert not res.swaps.any()
    np.testing.assert_array_equal(res.keypoints, kp)
    assert not view_swaps(cams[:1], kp[:, :1]).any()  # one view: nothing to compare


@pytest.mark.parametrize("temporal", [True, False])
@pytest.mark.parametrize("n_cams", [2, 8])
def test_every_view_swapped_in_every_frame_is_undone_by_the_handedness(walk, n_cams, temporal):
    cams = rig(n_cams)
    kp = project(cams, walk)
    every = np.ones((len(walk), n_cams, K), bool)
    wrong = apply_swaps(kp, every)
    assert not view_swaps(cams, wrong).any()  # consistent across the views, just the wrong way round
    assert (handedness(swap_legs_3d(walk))[:, 0] < 0).all()
    res = resolve_sides(cams, wrong, temporal=temporal)
    np.testing.assert_array_equal(res.keypoints, kp)
    assert res.swaps.all() and (res.handedness > 0.3).all()
    one = resolve_sides(cams, wrong[:1], temporal=temporal)  # a single frame too
    np.testing.assert_array_equal(one.keypoints, kp[:1])


def test_frames_without_a_facing_direction_follow_their_neighbours(walk):
    """Frames 5 and 6 have straight legs and no toes (no forward direction: their handedness is
    unknown) and are swapped in every view; the Viterbi path carries the neighbours' identity
    through them, which the per-frame choice cannot."""
    cams = camera_ring(4)
    joints = walk.copy()
    blind = [5, 6]
    for side in ("Left", "Right"):
        joints[blind, J[side + "Leg"]] = 0.5 * (joints[blind, J[side + "UpLeg"]] + joints[blind, J[side + "Foot"]])
        joints[blind, J[side + "ToeBase"]] = joints[blind, J[side + "ToeEnd"]] = np.nan
    h = handedness(joints)
    assert np.isnan(h[blind]).all() and (h[np.setdiff1d(np.arange(len(walk)), blind)] > 0.3).all()
    kp = project(cams, joints)
    swaps = np.zeros((len(walk), len(cams), K), bool)
    swaps[blind] = True
    swaps[2, 1, 0] = swaps[9, 3, 1] = True  # and two single views elsewhere
    wrong = apply_swaps(kp, swaps)
    res = resolve_sides(cams, wrong)
    np.testing.assert_array_equal(res.keypoints, kp)
    np.testing.assert_array_equal(res.swaps, swaps)
    score = res.handedness
    assert np.isnan(score[blind]).all() and (np.delete(score, blind, axis=0) > 0.3).all()
    # per frame, the blind frames keep their (consistent, wrong) sides: nothing decides them
    per_frame = resolve_sides(cams, wrong, temporal=False)
    np.testing.assert_array_equal(per_frame.keypoints[blind], wrong[blind])
    np.testing.assert_array_equal(np.delete(per_frame.keypoints, blind, axis=0), np.delete(kp, blind, axis=0))


def test_views_and_frames_with_nothing_seen_resolve_without_warnings(walk):
    """A view that sees nobody (all NaN) is ignored quietly, and no deprecated numpy helper runs:
    pytest turns warnings into errors."""
    cams = camera_ring(4)
    kp = project(cams, walk[:4])
    swaps = np.zeros((4, len(cams), K), bool)
    swaps[1, 2] = True
    wrong = apply_swaps(kp, swaps)
    wrong[2, 3] = (np.nan, np.nan, 0.0)  # camera 4 misses the subject in frame 2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = resolve_sides(cams, wrong)
    np.testing.assert_array_equal(res.swaps, swaps)
    np.testing.assert_array_equal(res.keypoints[[0, 1, 3]], kp[[0, 1, 3]])
    np.testing.assert_array_equal(res.keypoints[2, :3], kp[2, :3])


# ----------------------------------------------------------------------------- from a 3D prior
def test_swaps_are_undone_by_a_noisy_3d_prior_even_where_the_views_cannot_tell(walk):
    """Two cameras, random swaps of each view (both: left and right exchanged in 3D), a prior
    3 cm off per axis; 90 degrees apart and on the body's left-right axis, where
    :func:`view_swaps` is blind."""
    rng = np.random.default_rng(7)
    prior = walk + rng.normal(0, 0.03, walk.shape)
    ring = camera_ring(4)
    for cams in (rig(2), [ring[1], ring[3]]):
        kp = project(cams, walk)
        swaps = rng.random((len(walk), 2, K)) < 0.5
        swaps[0] = True
        assert (swaps[..., 0] != swaps[..., 1]).any()
        wrong = apply_swaps(kp, swaps)
        np.testing.assert_array_equal(prior_swaps(cams, wrong, prior), swaps)
        np.testing.assert_array_equal(apply_swaps(wrong, prior_swaps(cams, wrong, prior)), kp)
        assert not prior_swaps(cams, kp, prior).any()


def test_with_more_views_the_prior_decides_left_and_right_in_3d_only(walk):
    cams = camera_ring(4)
    kp = project(cams, walk)
    rng = np.random.default_rng(3)
    prior = walk + rng.normal(0, 0.03, walk.shape)
    flips = rng.random((len(walk), 1, K)) < 0.5
    flips[0] = True
    every = np.broadcast_to(flips, (len(walk), 4, K))
    np.testing.assert_array_equal(prior_swaps(cams, apply_swaps(kp, every), prior), every)
    one = np.zeros((len(walk), 4, K), bool)
    one[:, 2] = True  # a single view's swap is left to resolve_sides
    assert not prior_swaps(cams, apply_swaps(kp, one), prior).any()
    assert prior_swaps(cams, apply_swaps(kp, one), prior, max_views=4).any()


def test_prior_swaps_keeps_the_detections_where_the_prior_cannot_decide(walk):
    cams = rig(2)
    kp = project(cams, walk)
    assert not prior_swaps(cams, kp, np.full_like(walk, np.nan)).any()  # no prior: every hypothesis ties
    assert not prior_swaps(cams[:1], kp[:, :1], walk).any()  # one view: nothing to triangulate
    with pytest.raises(ShapeError, match="prior"):
        prior_swaps(cams, kp, walk[:, :5])
    with pytest.raises(ParameterError, match="clip_m"):
        prior_swaps(cams, kp, walk, clip_m=0)


def test_prior_swaps_decides_the_chains_asked_and_keeps_the_detections_within_the_margin(walk):
    cams = rig(2)
    kp = project(cams, walk)
    prior = walk + np.random.default_rng(5).normal(0, 0.03, walk.shape)
    swaps = np.zeros((len(walk), 2, K), bool)
    swaps[:, 1] = True  # the second view's arms and legs exchanged in every frame
    wrong = apply_swaps(kp, swaps)
    arms = prior_swaps(cams, wrong, prior, chains=("arms",))
    assert not arms[..., 0].any()  # the legs are left as they are
    np.testing.assert_array_equal(arms[..., 1], swaps[..., 1])
    # a wrong view moves the chain's 10 joints by far less than 100 m: within the margin, kept
    assert not prior_swaps(cams, wrong, prior, margin_m=100.0).any()
    with pytest.raises(ParameterError, match="chains"):
        prior_swaps(cams, wrong, prior, chains=("tails",))
    with pytest.raises(ParameterError, match="margin_m"):
        prior_swaps(cams, wrong, prior, margin_m=-1.0)


def noisy_swapped(cams, walk, seed):
    """(36, C, 26, 3) noisy detections of the walk there and back, chains swapped at random, unseen joints
    and the last view missing in frames 5-8."""
    rng = np.random.default_rng(seed)
    kp = project(cams, np.concatenate([walk, walk[::-1], walk]))
    kp[..., :2] += rng.normal(0.0, 2.0, kp[..., :2].shape)
    kp[..., 2] = rng.uniform(0.1, 1.0, kp.shape[:3])
    kp[rng.random(kp.shape[:3]) < 0.1] = np.nan
    kp[5:9, -1] = np.nan
    return apply_swaps(kp, rng.random((len(kp), len(cams), K)) < 0.4)


@pytest.mark.parametrize("n_cams", [2, 3, 8])
def test_frames_triangulated_in_blocks_give_the_one_pass_result(walk, n_cams):
    """``block`` (frames triangulated at once in steps 1 and 2, bounding their work arrays on a long take)
    changes nothing: noisy detections, random swaps, unseen joints and a view missing in some frames."""
    cams = rig(n_cams)
    wrong = noisy_swapped(cams, walk, 10 + n_cams)
    whole = resolve_sides(cams, wrong, block=len(wrong))
    steps = view_swaps(cams, wrong, block=len(wrong))
    assert whole.swaps.any() and not whole.swaps.all() and steps.any()
    for block in (1, 5, 7) if n_cams < 8 else (7,):  # 8 views: one uneven block size (36 = 5 x 7 + 1)
        part = resolve_sides(cams, wrong, block=block)
        np.testing.assert_array_equal(part.swaps, whole.swaps)
        np.testing.assert_array_equal(part.keypoints, whole.keypoints)
        np.testing.assert_array_equal(part.handedness, whole.handedness)
        np.testing.assert_array_equal(view_swaps(cams, wrong, block=block), steps)
    for bad in (0, 2.5):
        with pytest.raises(ParameterError, match=f"block={bad}"):
            resolve_sides(cams, wrong, block=bad)


@pytest.mark.parametrize("n_cams", [2, 3])
def test_prior_swaps_in_blocks_of_frames_give_the_one_pass_swaps(walk, n_cams):
    cams = rig(n_cams)
    wrong = noisy_swapped(cams, walk, 20 + n_cams)
    prior = np.concatenate([walk, walk[::-1], walk]) + np.random.default_rng(n_cams).normal(0, 0.03, (36, N_JOINTS, 3))
    prior[3:6, :4] = np.nan
    whole = prior_swaps(cams, wrong, prior, block=len(wrong))
    assert whole.any() and not whole.all()
    for block in (1, 5, 7):
        np.testing.assert_array_equal(prior_swaps(cams, wrong, prior, block=block), whole)
    with pytest.raises(ParameterError, match="block=0"):
        prior_swaps(cams, wrong, prior, block=0)
