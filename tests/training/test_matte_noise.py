"""The matte-error model: no error leaves the mask, each error does what it says."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import ConfigError
from semvol_cli.training.matte_noise import MatteNoise, corrupt_matte


def _mask() -> np.ndarray:
    m = np.zeros((120, 160), np.uint8)
    m[20:100, 60:100] = 1
    return m


def test_clean_model_returns_the_silhouette():
    out = corrupt_matte(_mask(), np.random.default_rng(0), MatteNoise.clean(), person_px=80)
    assert out.dtype == np.float32
    np.testing.assert_array_equal(out, _mask().astype(np.float32))


def test_default_model_stays_a_probability_and_keeps_the_body():
    rng = np.random.default_rng(1)
    inside, outside = [], []
    for _ in range(50):
        out = corrupt_matte(_mask(), rng, MatteNoise(), person_px=80)
        assert out.min() >= 0 and out.max() <= 1
        inside.append(out[_mask() > 0].mean())
        outside.append(np.median(out[_mask() == 0]))
    assert np.mean(inside) > 0.7
    assert 0.0 < np.mean(outside) < 0.2


def test_each_error_on_its_own():
    rng = np.random.default_rng(2)
    base = dict(MatteNoise.clean().__dict__)
    holes = corrupt_matte(_mask(), rng, MatteNoise(**base | {"holes": 1.0}), person_px=80)
    assert holes[_mask() > 0].min() < 0.5 and holes[_mask() == 0].max() == 0
    blobs = corrupt_matte(_mask(), rng, MatteNoise(**base | {"blobs": 1.0}), person_px=80)
    assert blobs[_mask() == 0].max() > 0.4
    kp = np.full((26, 2), np.nan)
    kp[[8, 9, 13, 14]] = [80.0, 98.0]
    shadow = corrupt_matte(_mask(), rng, MatteNoise(**base | {"shadow": 1.0}), person_px=80, keypoints=kp)
    assert shadow[100:110, 50:110].max() > 0.25
    kp[[19, 24, 8, 13, 18, 23]] = [80.0, 60.0]
    lost = corrupt_matte(_mask(), rng, MatteNoise(**base | {"lost_limb": 1.0}), person_px=80, keypoints=kp)
    assert lost[60, 80] == 0


def test_bad_values_refused():
    with pytest.raises(ConfigError, match="probability"):
        MatteNoise(holes=2.0)
