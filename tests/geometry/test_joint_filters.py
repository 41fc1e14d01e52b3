"""Gap filling and low-pass filters on a known trajectory with noise (semvol_cli.geometry.joint_filters)."""

import numpy as np
import pytest

from semvol_cli.errors import ParameterError
from semvol_cli.geometry.joint_filters import butterworth, fill_gaps, jitter, one_euro, runs

FPS = 60.0


def _truth(frames: int = 240, joints: int = 4) -> np.ndarray:
    """Smooth motion: each joint on a 0.5 Hz circle of 0.3 m, at its own phase, 1 m up."""
    t = np.arange(frames)[:, None] / FPS
    phase = np.arange(joints)[None, :]
    w = 2 * np.pi * 0.5
    return np.stack([0.3 * np.cos(w * t + phase), 0.3 * np.sin(w * t + phase), 1.0 + 0.0 * t + 0.1 * phase], -1)


def _noisy(truth: np.ndarray, sigma: float = 0.01, seed: int = 0) -> np.ndarray:
    return truth + np.random.default_rng(seed).normal(0, sigma, truth.shape)


def _err(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.nanmean(np.linalg.norm(a - b, axis=-1)))


def test_runs():
    assert runs(np.array([0, 1, 1, 0, 1], bool)) == [(1, 3), (4, 5)] and runs(np.zeros(2, bool)) == []


@pytest.mark.parametrize("method", ["linear", "cubic"])
def test_fill_gaps_fills_short_gaps_within_tolerance_and_leaves_long_ones(method):
    truth = _truth()
    x = truth.copy()
    x[50:55, 0] = np.nan      # 5 frames: filled
    x[100:130, 1] = np.nan    # 30 frames: too long
    x[:3, 2] = np.nan         # at the start: not between two known frames
    got, filled = fill_gaps(x, 10, method=method)
    assert filled[50:55, 0].all() and filled.sum() == 5
    assert np.isnan(got[100:130, 1]).all() and np.isnan(got[:3, 2]).all()
    tol = 0.005 if method == "linear" else 1e-4  # metres: the chord of the arc (3.7 mm); the spline follows it
    assert np.abs(got[50:55, 0] - truth[50:55, 0]).max() < tol


def test_fill_gaps_holds_edges_when_asked():
    x = _truth()
    x[:3, 2] = np.nan
    got, _ = fill_gaps(x, None, hold_edges=True)
    np.testing.assert_allclose(got[:3, 2], np.repeat(x[3:4, 2], 3, axis=0))


def test_butterworth_lowers_the_error_and_the_jitter_of_a_noisy_track():
    truth = _truth()
    noisy = _noisy(truth)
    smooth, short = butterworth(noisy, fps=FPS, cutoff_hz=6.0)
    assert short == 0
    assert _err(smooth, truth) < 0.5 * _err(noisy, truth)
    assert jitter(smooth) < 0.1 * jitter(noisy)


def test_butterworth_is_zero_phase():
    """A clean slow sinusoid passes unshifted (a causal filter would lag it)."""
    truth = _truth()
    smooth, _ = butterworth(truth, fps=FPS, cutoff_hz=6.0)
    assert _err(smooth[20:-20], truth[20:-20]) < 1e-4


def test_butterworth_filters_each_run_and_keeps_the_gaps():
    noisy = _noisy(_truth())
    noisy[100:110, 0] = np.nan
    noisy[200:205, 1] = np.nan
    noisy[205:210, 1] = 5.0  # a run of 5 frames: too short to filter
    noisy[210:215, 1] = np.nan
    smooth, short = butterworth(noisy, fps=FPS, cutoff_hz=6.0)
    assert np.isnan(smooth[100:110, 0]).all() and np.isfinite(smooth[110:, 0]).all()
    assert short >= 3 and np.all(smooth[205:210, 1] == 5.0)


def test_one_euro_smooths_and_follows():
    truth = _truth()
    noisy = _noisy(truth)
    got = one_euro(noisy, fps=FPS, min_cutoff_hz=1.0, beta=2.0)
    assert jitter(got) < 0.3 * jitter(noisy)
    assert _err(got[30:], truth[30:]) < 0.06
    x = noisy.copy()
    x[100:102, 0] = np.nan
    again = one_euro(x, fps=FPS)
    assert np.isnan(again[100:102, 0]).all() and np.allclose(again[102, 0], x[102, 0])  # restarts after a gap


@pytest.mark.parametrize("kwargs", [dict(cutoff_hz=40.0), dict(cutoff_hz=0.0), dict(cutoff_hz=6.0, order=3)])
def test_butterworth_refuses_bad_settings(kwargs):
    with pytest.raises(ParameterError):
        butterworth(_truth(), fps=FPS, **kwargs)


def test_jitter_of_a_straight_line_at_constant_speed_is_zero():
    t = np.arange(10)[:, None, None] * np.ones((1, 2, 3))
    assert jitter(t) == pytest.approx(0.0)
    assert np.isnan(jitter(t[:2]))
