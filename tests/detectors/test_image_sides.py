"""The ``"image"`` side convention of the cpm (detectors/cpm_model.py ``image_sides``) and the training
targets built with it (training/train_labeller.py ``make_example``): per limb chain, the Left rows hold
the chain lying more to the image's right, whatever the performer's facing and the crop's flip."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.detectors.cpm_model import FLIP_PERMUTATION, CPMConfig, decode_peaks, image_sides
from semvol_cli.errors import ConfigError, ShapeError
from semvol_cli.joints import JOINT_NAMES, N_JOINTS, SIDE_CHAINS
from semvol_cli.training.train_labeller import make_example

J = {n: i for i, n in enumerate(JOINT_NAMES)}
LEGS, ARMS = SIDE_CHAINS["legs"], SIDE_CHAINS["arms"]
LIMBS = [j for chain in SIDE_CHAINS.values() for side in chain for j in side]
MIDLINE = [j for j in range(N_JOINTS) if j not in LIMBS]


def chain_x(left: float, right: float) -> np.ndarray:
    """(26,) x: every Left joint at ``left`` + its rank, every Right one at ``right`` + its rank."""
    x = np.full(N_JOINTS, 50.0)
    for lefts, rights in SIDE_CHAINS.values():
        x[list(lefts)] = left + np.arange(5)
        x[list(rights)] = right + np.arange(5)
    return x


def test_chains_already_in_image_order_are_left_alone():
    perm = image_sides(chain_x(left=80.0, right=20.0))  # performer facing the camera
    np.testing.assert_array_equal(perm, np.arange(N_JOINTS))


def test_a_chain_lying_to_the_image_left_is_moved_to_the_right_rows():
    x = chain_x(left=20.0, right=80.0)  # back view: the performer's left is on the image's left
    x[list(ARMS[0])], x[list(ARMS[1])] = x[list(ARMS[1])].copy(), x[list(ARMS[0])].copy()  # arms crossed over
    perm = image_sides(x)
    assert sorted(perm.tolist()) == list(range(N_JOINTS)) and np.array_equal(perm[perm], np.arange(N_JOINTS))
    np.testing.assert_array_equal(perm[list(LEGS[0])], LEGS[1])
    np.testing.assert_array_equal(perm[list(LEGS[1])], LEGS[0])
    np.testing.assert_array_equal(perm[list(ARMS[0]) + list(ARMS[1])], list(ARMS[0]) + list(ARMS[1]))
    np.testing.assert_array_equal(perm[MIDLINE], MIDLINE)
    xs = x[perm]
    for lefts, rights in SIDE_CHAINS.values():
        assert xs[list(lefts)].mean() > xs[list(rights)].mean()


def test_only_joints_known_on_both_sides_count():
    nan = np.nan
    x = np.full(N_JOINTS, 50.0)
    # legs: the two known pairs say Left is on the image's left (10 < 20); the Left foot, whose
    # mirror is missing, would turn the chain means round (40 > 20) but does not count
    x[list(LEGS[0])] = [10.0, 10.0, 100.0, nan, nan]
    x[list(LEGS[1])] = [20.0, 20.0, nan, nan, nan]
    # arms: no pair known on both sides, whatever the chains' own means
    x[list(ARMS[0])] = [0.0, 0.0, nan, nan, nan]
    x[list(ARMS[1])] = [nan, nan, 90.0, 90.0, 90.0]
    perm = image_sides(x)
    np.testing.assert_array_equal(perm[list(LEGS[0])], LEGS[1])
    np.testing.assert_array_equal(perm[list(ARMS[0])], ARMS[0])
    np.testing.assert_array_equal(perm[MIDLINE], MIDLINE)
    np.testing.assert_array_equal(image_sides(np.full(N_JOINTS, nan)), np.arange(N_JOINTS))


def test_a_tie_keeps_the_order_and_bad_shapes_are_errors():
    np.testing.assert_array_equal(image_sides(chain_x(left=30.0, right=30.0)), np.arange(N_JOINTS))
    with pytest.raises(ShapeError):
        image_sides(np.zeros(N_JOINTS - 1))
    with pytest.raises(ConfigError):
        CPMConfig(sides="screen")
    assert CPMConfig.from_dict(CPMConfig(sides="image").to_dict()).sides == "image"


# ----------------------------------------------------------------------------- training targets
#: a back view in a 160 x 120 frame: the performer's left limbs on the image's left
FIGURE = {
    "Hips": (80, 50), "LowerBack": (80, 46), "Spine1": (80, 36), "Neck": (80, 28), "Head": (80, 24),
    "HeadEnd": (80, 16),
    "LeftUpLeg": (74, 52), "LeftLeg": (70, 70), "LeftFoot": (68, 88), "LeftToeBase": (66, 93),
    "LeftToeEnd": (64, 95),
    "RightUpLeg": (86, 52), "RightLeg": (90, 70), "RightFoot": (92, 88), "RightToeBase": (94, 93),
    "RightToeEnd": (96, 95),
    "LeftShoulder": (75, 30), "LeftArm": (69, 31), "LeftForeArm": (63, 42), "LeftHand": (59, 52),
    "LeftHandEnd": (57, 57),
    "RightShoulder": (85, 30), "RightArm": (91, 31), "RightForeArm": (97, 42), "RightHand": (101, 52),
    "RightHandEnd": (103, 57),
}  # fmt: skip


def _targets(config: CPMConfig, seed: int):
    uv = np.array([FIGURE[n] for n in JOINT_NAMES], dtype=np.float64)
    image = np.full((120, 160, 3), 90, np.uint8)
    crop, target, a = make_example(image, uv, config, rng=np.random.default_rng(seed), zoom_out=0.0)
    s = config.input_size
    assert crop.shape == (s, s, 3) and target.shape == (N_JOINTS + 1, s // 4, s // 4)
    xy = uv @ a[:, :2].T + a[:, 2]  # the performer's joints in the crop
    flipped = bool(np.linalg.det(a[:, :2]) < 0)
    return decode_peaks(target[:N_JOINTS])[:, :2], xy, flipped


def _inside(xy: np.ndarray, s: int) -> np.ndarray:
    return (xy >= 2).all(axis=1) & (xy <= s - 3).all(axis=1)


SEEDS = range(10)


def test_image_side_targets_put_the_left_maps_on_the_image_right_limb_flipped_or_not():
    config = CPMConfig(input_size=64, sides="image")
    seen = set()
    for seed in SEEDS:
        peaks, xy, flipped = _targets(config, seed)
        seen.add(flipped)
        for name, (lefts, rights) in SIDE_CHAINS.items():
            lo, ro = list(lefts), list(rights)
            # the performer's chain that lies more to the crop's right
            right_most, other = (lo, ro) if xy[lo, 0].mean() > xy[ro, 0].mean() else (ro, lo)
            # unflipped, the back view has the performer's right limbs on the right; flipped, the left ones
            assert (right_most == lo) == flipped, (seed, name)
            for rows, limb in ((lo, right_most), (ro, other)):
                ok = _inside(xy[limb], config.input_size)
                assert ok.sum() >= 3, (seed, name)
                np.testing.assert_allclose(peaks[rows][ok], xy[limb][ok], atol=2.0, err_msg=f"{seed} {name}")
        np.testing.assert_allclose(peaks[MIDLINE], xy[MIDLINE], atol=2.0)
    assert seen == {True, False}  # both kinds of crop were checked


def test_body_side_targets_follow_the_performer_instead():
    """The default convention on the same crops: the Left maps are the left limbs of the performer
    as seen in the crop (a flipped crop relabels them, FLIP_PERMUTATION), which this back view has on
    the image's left either way: the opposite of the ``"image"`` targets."""
    config = CPMConfig(input_size=64, sides="body")
    seen = set()
    for seed in SEEDS:
        peaks, xy, flipped = _targets(config, seed)
        seen.add(flipped)
        expect = xy[list(FLIP_PERMUTATION)] if flipped else xy
        ok = _inside(expect, config.input_size)
        np.testing.assert_allclose(peaks[ok], expect[ok], atol=2.0, err_msg=str(seed))
        lo, ro = list(LEGS[0]), list(LEGS[1])
        assert peaks[lo, 0].mean() < peaks[ro, 0].mean(), seed
    assert seen == {True, False}
