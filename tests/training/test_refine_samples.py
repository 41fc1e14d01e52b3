"""The joint refiner's samples: deterministic, their rays pass through the true joints, their estimates
are as far from the truth as the estimate-noise model says."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import ParameterError
from semvol_cli.training.detector_noise import DetectorNoise
from semvol_cli.training.motion_library import MotionLibrary
from semvol_cli.training.refine_samples import EstimateNoise, RefineSampleMaker, collate_refine
from semvol_cli.training.stream import StreamConfig

MOTION = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "motion"


@pytest.fixture(scope="module")
def library() -> MotionLibrary:
    return MotionLibrary([MOTION])


def _maker(library, *, estimate=None, **kw) -> RefineSampleMaker:
    return RefineSampleMaker(StreamConfig(**{"window": 3} | kw), library, seed=4, estimate=estimate)


def _ray_distance(sample) -> np.ndarray:
    """(T, V, 26) distance of each true joint to its view's ray, metres (NaN where not detected)."""
    w = sample.truth[:, None].astype(np.float64) - sample.centres[None, :, None, :]
    d = np.linalg.norm(np.cross(w, sample.directions.astype(np.float64)), axis=-1)
    return np.where(sample.conf > 0, d, np.nan)


def test_a_sample_is_a_function_of_seed_and_index(library):
    m = _maker(library)
    a, b = m.refine_sample(2), m.refine_sample(2)
    for f in ("truth", "estimate", "centres", "directions", "conf"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert not np.array_equal(a.truth, m.refine_sample(3).truth)


def test_exact_detections_give_rays_through_the_true_joints(library):
    m = _maker(library, detector=DetectorNoise.clean(), leg_swap=0.0, cams=(3,))
    s = m.refine_sample(0)
    t, v = s.conf.shape[:2]
    assert s.truth.shape == s.estimate.shape == (t, 26, 3) and s.centres.shape == (v, 3) and v == 3
    d = _ray_distance(s)
    assert np.isfinite(d).mean() > 0.9  # clean: every joint in the image is detected
    assert np.nanmax(d) < 1e-4
    np.testing.assert_allclose(np.linalg.norm(s.directions[s.conf > 0], axis=-1), 1.0, atol=1e-5)


def test_noisy_detections_are_off_by_about_the_jitter(library):
    noise = DetectorNoise(jitter=(0.02, 0.02), outlier=0.0, swap_view=0.0, swap_limb=0.0, miss=(0.0, 0.0),
                          joint_sets=(("semvol26", 1.0),))
    d = np.concatenate([_ray_distance(_maker(library, detector=noise, leg_swap=0.0).refine_sample(i)).ravel()
                        for i in range(6)])
    # 2 % of a person of about 1.7 m: ~34 mm per axis in the image plane, its median distance ~40 mm
    assert 0.02 < np.nanmedian(d) < 0.07


def test_the_estimate_error_follows_its_model(library):
    exact = _maker(library, estimate=EstimateNoise(shift_m=0.0, joint_m=(0.0, 0.0), outlier=0.0, leg_swap=0.0))
    s = exact.refine_sample(1)
    np.testing.assert_array_equal(s.estimate, s.truth)
    noisy = _maker(library, estimate=EstimateNoise(shift_m=0.0, joint_m=(0.05, 0.05), outlier=0.0, leg_swap=0.0))
    err = np.concatenate([np.linalg.norm(noisy.refine_sample(i).estimate - noisy.refine_sample(i).truth, axis=-1)
                          .ravel() for i in range(4)])
    # a 3D normal of 50 mm per axis: mean distance 50 * sqrt(8 / pi) = 79.8 mm
    assert err.mean() == pytest.approx(0.0798, rel=0.1)
    with pytest.raises(ParameterError, match="probability"):
        EstimateNoise(outlier=1.5)


def test_collate_pads_the_views_with_no_detection(library):
    a = _maker(library, cams=(2,)).refine_sample(0)
    b = _maker(library, cams=(4,)).refine_sample(0)
    batch = collate_refine([a, b])
    t = a.conf.shape[0]
    assert batch["conf"].shape == (2 * t, 4, 26) and batch["directions"].shape == (2 * t, 4, 26, 3)
    assert (batch["conf"][:t, 2:] == 0).all()
    np.testing.assert_array_equal(batch["centres"][t + 1], b.centres)
    np.testing.assert_array_equal(batch["truth"][t:], b.truth)
