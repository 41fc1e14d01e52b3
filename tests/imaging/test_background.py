"""Clean plate by temporal median."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from semvol_cli.errors import ConfigError, ShapeError
from semvol_cli.imaging.background import estimate_clean_plate, plate_sample_frames

H, W = 60, 90


def moving_square_take(count: int, side: int = 20, seed: int = 0):
    """A textured plate and frames where a square of random colour sweeps left to right."""
    rng = np.random.default_rng(seed)
    plate = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    coverage = np.zeros((H, W), int)
    frames = []
    for k in range(count):
        frame = plate.copy()
        x = int(round(k * (W - side) / max(1, count - 1)))
        y = (H - side) // 2 + int(10 * np.sin(k))
        frame[y:y + side, x:x + side] = rng.integers(0, 256, 3, dtype=np.uint8)
        coverage[y:y + side, x:x + side] += 1
        frames.append(frame)
    return plate, frames, coverage


@pytest.mark.parametrize("count", [9, 10])  # odd and even number of frames
def test_median_recovers_plate(count: int) -> None:
    plate, frames, coverage = moving_square_take(count)
    assert coverage.max() < count / 2  # the premise: each pixel covered less than half the time
    estimate = estimate_clean_plate(iter(frames))  # any iterable, consumed once
    assert estimate.dtype == np.uint8 and estimate.shape == (H, W, 3)
    assert np.array_equal(estimate, plate)


def test_median_with_noise_is_close() -> None:
    plate, frames, _ = moving_square_take(15, seed=2)
    rng = np.random.default_rng(3)
    noisy = [np.clip(f + rng.normal(0, 3, f.shape), 0, 255).astype(np.uint8) for f in frames]
    err = np.abs(estimate_clean_plate(noisy).astype(int) - plate.astype(int))
    assert err.mean() < 1.5 and np.percentile(err, 99) <= 8


def test_median_fails_where_subject_stays() -> None:
    # documented limitation: an object present in most frames stays in the plate
    plate = np.zeros((8, 8, 3), np.uint8)
    frames = [plate.copy() for _ in range(5)]
    for f in frames[:3]:
        f[2:4, 2:4] = 200
    assert estimate_clean_plate(frames)[3, 3, 0] == 200


def test_even_count_rounds_half_up() -> None:
    a = np.zeros((2, 2, 3), np.uint8)
    b = np.full((2, 2, 3), 3, np.uint8)
    assert np.all(estimate_clean_plate([a, b]) == 2)
    assert np.array_equal(estimate_clean_plate([b]), b)


def test_bad_frames() -> None:
    with pytest.raises(ShapeError, match="no frame"):
        estimate_clean_plate([])
    with pytest.raises(ShapeError, match="frame 1 has shape"):
        estimate_clean_plate([np.zeros((4, 4, 3), np.uint8), np.zeros((4, 5, 3), np.uint8)])
    with pytest.raises(ShapeError, match="uint8"):
        estimate_clean_plate([np.zeros((4, 4, 3), np.float32)])


def test_tall_frames_span_several_row_blocks() -> None:
    plate, frames, _ = moving_square_take(7)
    tall_plate = np.concatenate([plate] * 3, axis=0)  # 180 rows: blocks of 64 rows
    tall = [np.concatenate([f, plate, f], axis=0) for f in frames]
    assert np.array_equal(estimate_clean_plate(tall), tall_plate)


@given(n=st.integers(1, 5000), m=st.integers(1, 60), start=st.integers(0, 50),
       step=st.integers(1, 3))
def test_sample_frames_properties(n: int, m: int, start: int, step: int) -> None:
    take = range(start, start + n * step, step)
    picked = plate_sample_frames(take, m)
    assert isinstance(picked, range)
    assert 1 <= len(picked) <= m
    assert len(picked) == min(m, n) or len(picked) > m // 2  # evenly spread, not bunched
    assert all(i in take for i in picked)
    # centred: the unused margins at either end differ by at most one stride
    head = picked[0] - take[0]
    tail = take[-1] - picked[-1]
    assert abs(head - tail) <= picked.step


def test_sample_frames_examples_and_errors() -> None:
    assert plate_sample_frames(100, 25) == range(1, 98, 4)
    assert plate_sample_frames(10, 25) == range(10)
    with pytest.raises(ConfigError, match="no frame"):
        plate_sample_frames(0)
    with pytest.raises(ConfigError, match="max_frames"):
        plate_sample_frames(10, 0)
