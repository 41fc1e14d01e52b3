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


def test_camouflage_loses_about_the_drawn_share_of_the_body_in_smooth_patches():
    base = dict(MatteNoise.clean().__dict__)
    noise = MatteNoise(**base | {"camouflage": 1.0, "camouflage_share": (0.3, 0.3)})
    body = _mask() > 0
    for seed in range(3):
        out = corrupt_matte(_mask(), np.random.default_rng(seed), noise, person_px=80)
        lost = out[body] < 0.5
        assert 0.25 < lost.mean() < 0.35  # the quantile of the field inside the body
        assert out[~body].max() == 0
        # patches, not speckle: most lost pixels have lost 4-neighbours
        lost_img = (out < 0.5) & body
        inner = (lost_img[1:-1, 1:-1] & lost_img[:-2, 1:-1] & lost_img[2:, 1:-1]
                 & lost_img[1:-1, :-2] & lost_img[1:-1, 2:])
        assert inner.sum() > 0.5 * lost_img.sum()  # speckle of that share would give about 0.3 ** 4


def test_no_plate_leaves_a_ghost_beside_the_body_and_holes_where_they_overlap():
    base = dict(MatteNoise.clean().__dict__)
    noise = MatteNoise(**base | {"no_plate": 1.0, "ghost_shift": (0.25, 0.25)})
    body = _mask() > 0
    ghosts, losses = [], []
    for seed in range(6):
        out = corrupt_matte(_mask(), np.random.default_rng(seed), noise, person_px=80)
        assert out.min() >= 0 and out.max() <= 1
        ghosts.append((out[~body] > 0.4).sum())  # the moved silhouette, 20 px away: outside the body
        losses.append((out[body] < 0.5).mean())
    assert min(ghosts) > 100
    assert max(losses) > 0.2
