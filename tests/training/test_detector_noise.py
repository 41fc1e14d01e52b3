"""The detector-error model: statistics of the jitter, swaps, misses and joint sets."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import ConfigError
from semvol_cli.joints import JOINT_NAMES
from semvol_cli.training.detector_noise import SWAP, DetectorNoise, corrupt_keypoints, joint_set_masks

TRUTH = np.stack([np.linspace(100, 300, 26), np.linspace(50, 450, 26)], axis=1)


def test_clean_detector_returns_the_truth():
    kp = corrupt_keypoints(TRUTH, np.random.default_rng(0), DetectorNoise.clean(), person_px=400)
    np.testing.assert_allclose(kp[:, :2], TRUTH)
    assert (kp[:, 2] == 1).all()


def test_jitter_is_the_asked_fraction_of_the_person():
    noise = DetectorNoise(**DetectorNoise.clean().__dict__ | {"jitter": (0.02, 0.02), "extremity_factor": 1.0})
    rng = np.random.default_rng(1)
    d = np.concatenate([corrupt_keypoints(TRUTH, rng, noise, person_px=400)[:, :2] - TRUTH for _ in range(400)])
    assert abs(d.std() / (0.02 * 400) - 1) < 0.05
    assert abs(d.mean()) < 0.3


def test_a_swapped_view_exchanges_left_and_right():
    noise = DetectorNoise(**DetectorNoise.clean().__dict__ | {"swap_view": 1.0})
    kp = corrupt_keypoints(TRUTH, np.random.default_rng(2), noise, person_px=400)
    np.testing.assert_allclose(kp[:, :2], TRUTH[SWAP])
    assert JOINT_NAMES[SWAP[JOINT_NAMES.index("LeftHand")]] == "RightHand"


def test_misses_and_joint_sets():
    noise = DetectorNoise(**DetectorNoise.clean().__dict__ | {"miss": (0.3, 0.3)})
    rng = np.random.default_rng(3)
    missed = np.mean([(corrupt_keypoints(TRUTH, rng, noise, person_px=400)[:, 2] == 0).mean() for _ in range(300)])
    assert abs(missed - 0.3) < 0.03
    kp = corrupt_keypoints(TRUTH, rng, DetectorNoise.clean(), person_px=400, joint_set="coco17")
    toes = [JOINT_NAMES.index(n) for n in ("LeftToeBase", "LeftToeEnd", "RightToeBase", "RightToeEnd")]
    assert (kp[toes, 2] == 0).all() and np.isnan(kp[toes, :2]).all()
    measured, derived = joint_set_masks("body25")
    assert measured[JOINT_NAMES.index("LeftForeArm")] and derived[JOINT_NAMES.index("Hips")]
    assert kp[JOINT_NAMES.index("Hips"), 2] <= 0.8 + 1e-9


def test_bad_values_refused():
    with pytest.raises(ConfigError):
        DetectorNoise(joint_sets=(("nosuchset", 1.0),))
    with pytest.raises(ConfigError, match="probability"):
        DetectorNoise(outlier=1.5)
