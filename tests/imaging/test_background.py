"""Clean plate by temporal median, and with the performer left out (masks from its detections)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from semvol_cli.errors import CaptureError, ParameterError, ShapeError
from semvol_cli.imaging.background import SubjectMaskConfig, estimate_clean_plate, plate_sample_frames, subject_mask
from semvol_cli.joints import JOINT_NAMES, N_JOINTS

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


def test_the_median_of_any_count_of_frames_is_numpys_rounded_half_up() -> None:
    # the median is selected by a comparison network made for each count: every count to 2 x 25 frames
    rng = np.random.default_rng(3)
    for count in range(1, 51):
        frames = list(rng.integers(0, 256, (count, 70, 9, 3), dtype=np.uint8))
        frames[0][:5] = frames[-1][:5]  # ties
        want = np.floor(np.median(np.stack(frames).astype(float), axis=0) + 0.5).astype(np.uint8)
        np.testing.assert_array_equal(estimate_clean_plate(frames), want, err_msg=f"{count} frames")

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
    with pytest.raises(CaptureError, match="no frame"):
        plate_sample_frames(0)
    with pytest.raises(ParameterError, match="max_frames"):
        plate_sample_frames(10, 0)


def _still_performer_take():
    """A smooth plate (a gradient: what inpainting can restore) and 9 frames: a block stands at one place
    in 6 of them and elsewhere in 3; a bar at the left edge is in every frame. Returns the plate, the
    frames and each frame's mask (the block's and the bar's pixels, a margin around them)."""
    yy, xx = np.mgrid[0:H, 0:W]
    plate = np.stack([60 + xx, 80 + yy, 120 + 0 * xx], axis=-1).astype(np.uint8)
    frames, masks = [], []
    for k in range(9):
        x0 = 50 if k < 6 else 10 + 8 * (k - 6)
        frame = plate.copy()
        frame[20:40, x0:x0 + 12] = (250, 10, 10)
        frame[25:35, 0:4] = 255  # always there
        mask = np.zeros((H, W), bool)
        mask[18:42, x0 - 2:x0 + 14] = True
        mask[23:37, 0:6] = True
        frames.append(frame)
        masks.append(mask)
    return plate, frames, masks


def test_masked_median_recovers_the_plate_behind_a_still_performer():
    plate, frames, masks = _still_performer_take()
    plain = estimate_clean_plate(frames)
    guided = estimate_clean_plate(frames, masks=masks)
    stance = (slice(20, 40), slice(50, 62))
    assert np.abs(plain[stance].astype(int) - plate[stance]).mean() > 20  # the plain median keeps the block
    np.testing.assert_array_equal(guided[stance], plate[stance])  # free in 3 frames: their median, exact
    held = (slice(25, 35), slice(0, 4))  # covered in every frame: filled from around it
    assert np.abs(guided[held].astype(int) - plate[held]).max() <= 12
    assert np.abs(plain[held].astype(int) - plate[held]).min() > 100
    free = np.ones((H, W), bool)
    free[18:42, 8:64] = free[23:37, 0:6] = False
    np.testing.assert_array_equal(guided[free], plain[free])  # pixels never masked: the plain median


def test_masked_median_of_an_even_count_rounds_half_up_and_a_frame_without_mask_is_left_out():
    a, b, c = (np.full((4, 4, 3), v, np.uint8) for v in (1, 2, 250))
    no = np.zeros((4, 4), bool)
    assert np.all(estimate_clean_plate([a, b, c], masks=[no, no, None]) == 2)  # (1 + 2 + 1) // 2
    everywhere = np.ones((4, 4), bool)
    assert np.all(estimate_clean_plate([a, b, c], masks=[everywhere, no, no]) == 126)  # (2 + 250 + 1) // 2
    np.testing.assert_array_equal(estimate_clean_plate([a, b, c], masks=[None, None, None]),
                                  estimate_clean_plate([a, b, c]))  # nothing known: the plain median
    with pytest.raises(ShapeError, match="2 masks for 3 frames"):
        estimate_clean_plate([a, b, c], masks=[no, no])
    with pytest.raises(ShapeError, match="mask 1"):
        estimate_clean_plate([a, b, c], masks=[no, np.zeros((3, 4), bool), no])


def _reference_plate(frames: list[np.ndarray], masks: list[np.ndarray | None]) -> np.ndarray:
    """What :func:`estimate_clean_plate` is defined to give, pixel by pixel: numpy's (masked) median of the
    frames that leave a pixel free, rounded half up; where none does, the plain median of all frames,
    then inpainted there."""
    import cv2

    stack = np.stack(frames).astype(float)  # (n, H, W, 3)
    covered = np.stack([np.ones(frames[0].shape[:2], bool) if m is None else m for m in masks])
    hidden = np.broadcast_to(covered[..., None], stack.shape)
    free = np.ma.median(np.ma.masked_array(stack, mask=hidden), axis=0).filled(np.nan)
    plain = np.median(stack, axis=0)
    held = covered.all(axis=0)
    plate = np.floor(np.where(held[..., None], plain, free) + 0.5).astype(np.uint8)
    if held.any() and not held.all():
        plate = cv2.inpaint(plate, held.astype(np.uint8), 5, cv2.INPAINT_TELEA)
    return plate


@pytest.mark.parametrize("count", [2, 7, 8, 25])
def test_the_masked_median_over_row_blocks_equals_the_per_pixel_definition(count: int) -> None:
    # 180 rows (blocks of 64): a corner covered in every frame (held: the plain median of all frames, which
    # cv2.inpaint reads at the top and left edges), a performer free in some frames, a patch covered in one
    # frame, pixels never covered; frames without a detection (left out of the masked median)
    rng = np.random.default_rng(count)
    frames = [rng.integers(0, 256, (180, 70, 3), dtype=np.uint8) for _ in range(count)]
    masks: list[np.ndarray | None] = []
    for k in range(count):
        if k % 3 == 2:
            masks.append(None)
            continue
        m = np.zeros((180, 70), bool)
        m[70:100, 5 + 4 * k:25 + 4 * k] = True  # moves: free in some frames
        m[0:30, 0:25] = True  # covered in every frame with a detection
        masks.append(m)
    masks[0][140:150, 10:20] = True  # and in one frame only
    np.testing.assert_array_equal(estimate_clean_plate(frames, masks=masks), _reference_plate(frames, masks))
    every = [np.ones((180, 70), bool)] + [None] * (count - 1)  # nothing known anywhere: the plain median
    np.testing.assert_array_equal(estimate_clean_plate(frames, masks=every), estimate_clean_plate(frames))
    np.testing.assert_array_equal(estimate_clean_plate(frames, masks=every), _reference_plate(frames, every))


def _standing(scale: float = 100.0) -> np.ndarray:
    """(26, 3) keypoints of a figure standing upright, ``scale`` px tall, centred at (160, 120)."""
    kp = np.zeros((N_JOINTS, 3))
    for name, (x, y) in {"Hips": (0, 0), "LowerBack": (0, -0.1), "Spine1": (0, -0.25), "Neck": (0, -0.4),
                         "Head": (0, -0.45), "HeadEnd": (0, -0.55), "LeftShoulder": (0.1, -0.38),
                         "RightShoulder": (-0.1, -0.38), "LeftUpLeg": (0.06, 0.02),
                         "RightUpLeg": (-0.06, 0.02)}.items():
        kp[JOINT_NAMES.index(name)] = (x, y, 1)
    for side, sx in (("Left", 1), ("Right", -1)):
        for part, (x, y) in {"Leg": (0.07, 0.25), "Foot": (0.07, 0.45), "ToeBase": (0.09, 0.47),
                             "ToeEnd": (0.11, 0.47), "Arm": (0.14, -0.36), "ForeArm": (0.16, -0.15),
                             "Hand": (0.17, 0.0), "HandEnd": (0.17, 0.05)}.items():
            kp[JOINT_NAMES.index(side + part)] = (sx * x, y, 1)
    kp[:, :2] = kp[:, :2] * scale + (160, 120)
    return kp


def test_subject_mask_covers_the_skeleton_as_wide_as_its_share_of_the_person():
    kp = _standing()
    mask = subject_mask(kp, (320, 240))
    assert mask.shape == (240, 320)
    xy = np.round(kp[:, :2]).astype(int)
    assert mask[xy[:, 1], xy[:, 0]].all()  # every joint
    mid = (xy[JOINT_NAMES.index("LeftLeg")] + xy[JOINT_NAMES.index("LeftFoot")]) // 2
    assert mask[mid[1], mid[0]]  # along the bones
    assert not mask[10, 10] and not mask[120, 300]  # far from the person
    wide = subject_mask(kp, (320, 240), config=SubjectMaskConfig(limb=0.14))
    assert wide.sum() > 1.4 * mask.sum() and (wide | mask).sum() == wide.sum()


def test_subject_mask_is_none_without_enough_confident_keypoints_and_checks_its_input():
    kp = _standing()
    kp[4:, 2] = 0.05  # only 4 confident (above 0.1)
    assert subject_mask(kp, (320, 240)) is not None
    kp[3, 2] = 0.0
    assert subject_mask(kp, (320, 240)) is None
    nan = _standing()
    nan[:, :2] = np.nan
    assert subject_mask(nan, (320, 240)) is None
    with pytest.raises(ShapeError):
        subject_mask(np.zeros((25, 3)), (320, 240))
    with pytest.raises(ParameterError, match="limb"):
        SubjectMaskConfig(limb=0)
