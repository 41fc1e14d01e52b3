"""Belief maps, Eq. 1 labels, joint-set mappings and person selection on constructed inputs."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from semvol_cli.errors import KeypointError, ParameterError, ShapeError
from semvol_cli.imaging.joint_maps import (
    belief_maps,
    belief_peaks,
    labels_from_beliefs,
    labels_from_keypoints,
    person_scale_px,
    select_person,
)
from semvol_cli.imaging.joint_sets import (
    BONES26,
    DERIVED_CONFIDENCE,
    EXTRAPOLATED_CONFIDENCE,
    JOINT_SETS,
    derived_joints,
    guess_joint_set,
    to_joints26,
)
from semvol_cli.joints import JOINT_NAMES, N_JOINTS

J = {n: i for i, n in enumerate(JOINT_NAMES)}


def empty_keypoints() -> np.ndarray:
    kp = np.full((N_JOINTS, 3), np.nan)
    kp[:, 2] = 0.0
    return kp


def skeleton(offset=(100.0, 20.0), scale=1.0) -> np.ndarray:
    """A standing 2D figure, about 190 px tall, all 26 joints (x right, y down)."""
    pts = {
        "Hips": (0, 90), "LowerBack": (0, 85), "Spine1": (0, 50), "Neck": (0, 35), "Head": (0, 25),
        "HeadEnd": (0, 8), "LeftUpLeg": (12, 92), "LeftLeg": (15, 135), "LeftFoot": (18, 175),
        "LeftToeBase": (24, 182), "LeftToeEnd": (27, 183), "RightUpLeg": (-12, 92),
        "RightLeg": (-15, 135), "RightFoot": (-18, 175), "RightToeBase": (-24, 182),
        "RightToeEnd": (-27, 183), "LeftShoulder": (5, 38), "LeftArm": (20, 40),
        "LeftForeArm": (35, 65), "LeftHand": (48, 88), "LeftHandEnd": (53, 97),
        "RightShoulder": (-5, 38), "RightArm": (-20, 40), "RightForeArm": (-35, 65),
        "RightHand": (-48, 88), "RightHandEnd": (-53, 97),
    }
    kp = np.zeros((N_JOINTS, 3))
    for name, (x, y) in pts.items():
        kp[J[name]] = (offset[0] + scale * x, offset[1] + scale * y, 0.9)
    return kp


# ----------------------------------------------------------------------------- belief maps
@pytest.mark.parametrize("limbs", [False, True])
def test_belief_maps_peak_at_the_keypoints(limbs):
    kp = skeleton()
    kp[:, :2] = np.round(kp[:, :2])  # integer pixels: the argmax is exact
    kp[:, 2] = np.linspace(0.3, 1.0, N_JOINTS)
    maps = belief_maps(kp, (200, 220), sigma_px=4.0, limbs=limbs)
    assert maps.shape == (N_JOINTS, 220, 200) and maps.dtype == np.float32
    for j in range(N_JOINTS):
        y, x = np.unravel_index(np.argmax(maps[j]), maps[j].shape)
        assert (x, y) == tuple(kp[j, :2].astype(int)), JOINT_NAMES[j]
        assert maps[j].max() == pytest.approx(kp[j, 2], rel=1e-6)
    assert maps.min() >= 0.0


def test_peaks_are_sub_pixel_and_follow_the_scale():
    kp = skeleton() + [[0.37, -0.21, 0.0]]
    maps = belief_maps(kp, (200, 220), sigma_px=4.0, limbs=False)
    peaks = belief_peaks(maps)
    assert np.abs(peaks[:, :2] - kp[:, :2]).max() < 0.05
    np.testing.assert_allclose(peaks[:, 2], 0.9, atol=0.01)
    with_limbs = belief_peaks(belief_maps(kp, (200, 220), sigma_px=4.0))
    assert np.abs(with_limbs[:, :2] - kp[:, :2]).max() < 0.5
    # quarter-resolution maps: peaks in full-frame pixels, within a (full-frame) pixel
    small = belief_maps(kp, (200, 220), sigma_px=8.0, limbs=False, scale=0.25)
    assert small.shape == (N_JOINTS, 55, 50)
    assert np.abs(belief_peaks(small, size=(200, 220))[:, :2] - kp[:, :2]).max() < 1.0


def test_missing_joints_have_empty_maps():
    kp = skeleton()
    kp[J["LeftHand"]] = (np.nan, np.nan, 0.0)
    kp[J["RightHand"], 2] = 0.0
    maps = belief_maps(kp, (200, 220), sigma_px=4.0)
    assert not maps[J["LeftHand"]].any() and not maps[J["RightHand"]].any()
    peaks = belief_peaks(maps)
    assert np.isnan(peaks[J["LeftHand"], :2]).all() and peaks[J["LeftHand"], 2] == 0
    # a joint far outside the frame has an empty map too
    kp[J["HeadEnd"], :2] = (-500.0, -500.0)
    assert not belief_maps(kp, (200, 220), sigma_px=4.0)[J["HeadEnd"]].any()


def test_bad_inputs():
    with pytest.raises(ShapeError):
        belief_maps(np.zeros((25, 3)), (10, 10), sigma_px=2.0)
    with pytest.raises(ParameterError):
        belief_maps(skeleton(), (10, 10), sigma_px=0.0)
    with pytest.raises(ParameterError):
        belief_maps(skeleton(), (0, 10), sigma_px=1.0)
    with pytest.raises(ShapeError):
        labels_from_beliefs(np.zeros((3, 4, 4)))


# ----------------------------------------------------------------------------- Eq. 1 labels
def test_argmax_labels_on_a_constructed_image():
    b = np.zeros((N_JOINTS, 3, 4), dtype=np.float32)
    b[0, 0, :] = 0.9           # row 0: joint 0 ...
    b[5, 0, 1] = 0.95          # ... except column 1 (joint 5)
    b[7, 1, :] = 0.4           # row 1: joint 7 against a weaker joint 8
    b[8, 1, :] = 0.3
    b[2, 2, 0] = b[3, 2, 0] = 0.6  # a tie goes to the lower index
    b[4, 2, 3] = 0.02          # below min_belief: background
    labels = labels_from_beliefs(b, min_belief=0.05)
    expected = np.array([[1, 6, 1, 1], [8, 8, 8, 8], [3, 0, 0, 0]], dtype=np.uint8)
    np.testing.assert_array_equal(labels, expected)
    assert labels.dtype == np.uint8
    matte = np.ones((3, 4))
    matte[1, 2:] = 0.2
    expected[1, 2:] = 0
    np.testing.assert_array_equal(labels_from_beliefs(b, min_belief=0.05, matte=matte), expected)
    with pytest.raises(ShapeError):
        labels_from_beliefs(b, matte=np.ones((4, 4)))


def test_labels_upsampled_from_low_resolution_maps():
    b = np.zeros((N_JOINTS, 4, 4), dtype=np.float32)
    b[3, :, :2] = 1.0
    b[9, :, 2:] = 1.0
    up = labels_from_beliefs(b, size=(16, 8))
    assert up.shape == (8, 16)
    assert np.all(up[:, :7] == 4) and np.all(up[:, 9:] == 10)


def _upsampled_labels(beliefs, size, min_belief, matte):
    """Eq. 1 on the whole frame: every map upsampled, the first best joint (if above 0), then the gates."""
    w, h = size
    up = np.stack([cv2.resize(m, (w, h), interpolation=cv2.INTER_LINEAR) for m in beliefs.astype(np.float32)])
    best = np.nan_to_num(up, nan=-1.0).max(axis=0)
    labels = np.where(best > 0, np.nan_to_num(up, nan=-1.0).argmax(axis=0) + 1, 0).astype(np.uint8)
    labels[np.maximum(best, 0) < min_belief] = 0
    labels[np.asarray(matte) < 0.5] = 0
    return labels


@pytest.mark.parametrize("min_belief", [0.05, 0.0])
def test_upsampled_labels_inside_a_matte_equal_the_whole_frame_computation(min_belief):
    """Only the box of the matte's foreground is compared: the labels are those of the whole frame."""
    rng = np.random.default_rng(3)
    b = (rng.random((N_JOINTS, 9, 13)) * (rng.random((N_JOINTS, 1, 1)) > 0.3)).astype(np.float32)
    b[:, :4] = 0.0
    b[2, 5, 5] = b[3, 5, 5] = 0.7  # a tie goes to the lower index
    b[6, 6, 6] = np.nan
    matte = np.zeros((30, 40), np.float32)
    matte[8:25, 12:31] = 0.8
    matte[27, 35] = np.nan  # not below 0.5: kept, outside the box of the pixels >= 0.5
    labels = labels_from_beliefs(b, min_belief=min_belief, matte=matte, size=(40, 30))
    np.testing.assert_array_equal(labels, _upsampled_labels(b, (40, 30), min_belief, matte))
    assert labels[8:25, 12:31].any() and labels[27, 35] > 0
    assert np.count_nonzero(labels[:8]) + np.count_nonzero(labels[25:]) == 1
    empty = labels_from_beliefs(b, matte=np.zeros((30, 40)), size=(40, 30))
    assert empty.shape == (30, 40) and empty.dtype == np.uint8 and not empty.any()
    with pytest.raises(ShapeError):
        labels_from_beliefs(b, matte=np.ones((30, 41)), size=(40, 30))


def test_fused_labels_equal_argmax_of_the_maps():
    kp = skeleton()
    kp[:, 2] = np.random.default_rng(0).uniform(0.2, 1.0, N_JOINTS)
    kp[J["RightHandEnd"]] = (np.nan, np.nan, 0.0)
    matte = np.zeros((220, 200))
    matte[:, :120] = 1.0
    for limbs in (False, True):
        maps = belief_maps(kp, (200, 220), sigma_px=5.0, limbs=limbs)
        fused = labels_from_keypoints(kp, (200, 220), sigma_px=5.0, limbs=limbs, matte=matte,
                                      min_belief=0.05)
        np.testing.assert_array_equal(fused, labels_from_beliefs(maps, matte=matte, min_belief=0.05))
        assert not fused[:, 120:].any()  # matte gating


def test_limbs_make_labels_connected_along_a_bone():
    kp = empty_keypoints()
    a, b = J["LeftForeArm"], J["LeftHand"]
    kp[a] = (20.0, 50.0, 0.8)
    kp[b] = (180.0, 50.0, 0.8)
    with_limbs = labels_from_keypoints(kp, (200, 100), sigma_px=4.0)
    row = with_limbs[50, 20:181]
    assert np.all(row > 0)  # covered along the whole bone
    assert np.all(row[:80] == a + 1) and np.all(row[81:] == b + 1)  # each joint its half
    # the band is about as wide as the Gaussian (min_belief 0.05 at the bone's middle: 1.7 sigma)
    assert 5 <= np.count_nonzero(with_limbs[:, 100]) <= 17
    dots = labels_from_keypoints(kp, (200, 100), sigma_px=4.0, limbs=False)
    assert not dots[50, 60:140].any()  # without limbs: two dots
    # a whole skeleton is one connected region
    full = labels_from_keypoints(skeleton(), (200, 220), sigma_px=4.0)
    count, _ = cv2.connectedComponents((full > 0).astype(np.uint8))
    assert count == 2
    present = set(np.unique(full)) - {0}
    assert present == set(range(1, N_JOINTS + 1))


def test_person_scale():
    kp = skeleton(scale=2.0)
    assert person_scale_px(kp) == pytest.approx(2 * 175)
    kp[:, 2] = 0.05
    assert person_scale_px(kp) == 0.0


# ----------------------------------------------------------------------------- joint sets
def rest_joints() -> np.ndarray:
    from semvol_cli.synth.body import BodyModel

    return BodyModel.default().rest_joints26


def body25b_from(joints: np.ndarray, axes: tuple[int, int]) -> np.ndarray:
    """BODY_25B keypoints of a body (its 2D coordinates: the two world ``axes``)."""
    jset = JOINT_SETS["body25b"]
    src = {"LShoulder": "LeftArm", "RShoulder": "RightArm", "LElbow": "LeftForeArm",
           "RElbow": "RightForeArm", "LWrist": "LeftHand", "RWrist": "RightHand",
           "LHip": "LeftUpLeg", "RHip": "RightUpLeg", "LKnee": "LeftLeg", "RKnee": "RightLeg",
           "LAnkle": "LeftFoot", "RAnkle": "RightFoot", "UpperNeck": "Head", "HeadTop": "HeadEnd",
           "LBigToe": "LeftToeEnd", "LSmallToe": "LeftToeEnd", "RBigToe": "RightToeEnd",
           "RSmallToe": "RightToeEnd", "Nose": "Head", "LEye": "Head", "REye": "Head",
           "LEar": "Head", "REar": "Head", "LHeel": "LeftFoot", "RHeel": "RightFoot"}
    people = np.ones((1, jset.count, 3))
    for i, name in enumerate(jset.keypoints):
        people[0, i, :2] = joints[J[src[name]], list(axes)]
    return people


def test_derived_joints_match_the_rig_within_their_off_line_distance():
    joints = rest_joints()
    # the mappings are affine, so mapping two orthogonal 2D views recovers 3D positions
    front = to_joints26(body25b_from(joints, (0, 2)), "body25b")[0]
    side = to_joints26(body25b_from(joints, (1, 2)), "body25b")[0]
    est = np.stack([front[:, 0], side[:, 0], front[:, 1]], axis=1)
    off_line_cm = {"Hips": 0.3, "LowerBack": 2.3, "Spine1": 1.6, "Neck": 0.8, "LeftShoulder": 8.2,
                   "RightShoulder": 8.2, "LeftHandEnd": 3.7, "RightHandEnd": 3.7,
                   "LeftToeBase": 0.7, "RightToeBase": 0.7}
    for name, cm in off_line_cm.items():
        err = np.linalg.norm(est[J[name]] - joints[J[name]]) * 100
        assert err < cm + 0.7, (name, err)  # + the error of derived references (Neck: 0.8 cm)
    direct = [n for n in JOINT_NAMES if n not in derived_joints("body25b")]
    assert "Head" in direct and "HeadEnd" in direct and "LeftHand" in direct
    np.testing.assert_allclose(est[[J[n] for n in direct if "Toe" not in n]],
                               joints[[J[n] for n in direct if "Toe" not in n]], atol=1e-12)


def test_derived_confidences_and_fallbacks():
    jset = JOINT_SETS["coco17"]
    rng = np.random.default_rng(3)
    people = np.concatenate([rng.uniform(0, 500, (1, 17, 2)), rng.uniform(0.5, 1, (1, 17, 1))], -1)
    idx = {n: i for i, n in enumerate(jset.keypoints)}
    out = to_joints26(people, jset)[0]
    c = people[0, :, 2]
    # measured directly: confidence kept
    assert out[J["LeftHand"], 2] == c[idx["LWrist"]]
    # interpolated: 0.8 x the smallest input
    np.testing.assert_allclose(out[J["Hips"], :2], people[0, [idx["LHip"], idx["RHip"]], :2].mean(0)
                               + 0.047 * (out[J["Neck"], :2] - people[0, [idx["LHip"], idx["RHip"]], :2]
                                          .mean(0)), atol=1e-9)
    assert out[J["Head"], 2] == pytest.approx(DERIVED_CONFIDENCE * min(c[idx["LEar"]], c[idx["REar"]]))
    # extrapolated: 0.6 x the smallest input
    assert out[J["LeftHandEnd"], 2] == pytest.approx(
        EXTRAPOLATED_CONFIDENCE * min(c[idx["LElbow"]], c[idx["LWrist"]]))
    # no feet in COCO-17: toes missing
    assert np.isnan(out[J["LeftToeEnd"], :2]).all() and out[J["LeftToeBase"], 2] == 0
    # a missing ear: the other ear (a profile view); a missing wrist: hand and its end missing
    people[0, idx["REar"]] = (np.nan, np.nan, 0.0)
    people[0, idx["LWrist"]] = (np.nan, np.nan, 0.0)
    out = to_joints26(people, jset)[0]
    np.testing.assert_allclose(out[J["Head"], :2], people[0, idx["LEar"], :2])
    assert out[J["LeftHand"], 2] == 0 and out[J["LeftHandEnd"], 2] == 0
    with pytest.raises(KeypointError, match="17 keypoints"):
        to_joints26(np.zeros((1, 25, 3)), jset)


def test_every_set_maps_all_joints_it_can():
    for name, jset in JOINT_SETS.items():
        people = np.concatenate([np.random.default_rng(0).uniform(0, 100, (2, jset.count, 2)),
                                 np.full((2, jset.count, 1), 0.9)], axis=-1)
        out = to_joints26(people, jset)
        known = out[..., 2] > 0
        no_feet = name in ("coco17", "coco18")
        toes = [J[n] for n in JOINT_NAMES if "Toe" in n]
        expect = np.ones(N_JOINTS, dtype=bool)
        if no_feet:
            expect[toes] = False
        assert np.array_equal(known[0], expect), name
        assert set(jset.describe()) == set(JOINT_NAMES)
    assert derived_joints("semvol26") == ()
    assert len(BONES26) == N_JOINTS - 1


def test_guess_joint_set():
    rng = np.random.default_rng(1)
    body25 = np.concatenate([rng.uniform(0, 500, (3, 25, 2)), np.full((3, 25, 1), 0.8)], -1)
    body25[:, 1, :2] = (body25[:, 2, :2] + body25[:, 5, :2]) / 2  # Neck between the shoulders
    body25[:, 8, :2] = (body25[:, 9, :2] + body25[:, 12, :2]) / 2  # MidHip between the hips
    assert guess_joint_set([body25]) == "body25"
    assert guess_joint_set([np.ones((1, 17, 3))]) == "coco17"
    assert guess_joint_set([np.ones((1, 18, 3))]) == "coco18"
    assert guess_joint_set([np.ones((1, 26, 3))]) == "halpe26"
    assert guess_joint_set([np.ones((1, 26, 3))], declared="semvol26") == "semvol26"
    with pytest.raises(KeypointError, match="keypoint_format="):
        guess_joint_set([np.zeros((0, 25, 3))])
    with pytest.raises(KeypointError, match="no known joint set"):
        guess_joint_set([np.ones((1, 33, 3))])


# ----------------------------------------------------------------------------- person selection
def test_select_person_by_matte_and_by_size():
    big = skeleton(offset=(60, 10))
    small = skeleton(offset=(160, 100), scale=0.5)
    people = np.stack([big, small])
    choice = select_person(people)
    assert choice.index == 0 and choice.rule == "size" and choice.dropped == 1
    # the matte covers only the small person: it is the subject
    matte = (labels_from_keypoints(small, (220, 220), sigma_px=3.0) > 0).astype(np.float32)
    choice = select_person(people, matte=matte)
    assert choice.index == 1 and choice.rule == "matte"
    assert choice.scores[1] > 0.8 and choice.scores[0] < 0.3
    # a matte with nobody on it: no subject
    none = select_person(people, matte=np.zeros((220, 220)))
    assert none.index is None and none.dropped == 2
    empty = select_person(np.zeros((0, 26, 3)))
    assert empty.index is None and empty.rule == "none"
