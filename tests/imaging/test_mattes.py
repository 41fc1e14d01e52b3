"""Soft HSV mattes against synthetic frames with a known foreground mask."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.imaging.mattes import (
    MatteConfig,
    ReducedMatte,
    clean_matte,
    dequantize_matte,
    hsv_distance,
    hsv_features,
    matte_scale,
    occupancy_from_distance,
    prepare_plate,
    quantize_matte,
    soft_matte,
)

H, W = 240, 320


def hsv_to_bgr(h_deg, s, v) -> np.ndarray:
    """(…, 3) uint8 BGR from HSV arrays (hue in degrees, s and v in [0, 1])."""
    h_deg, s, v = np.broadcast_arrays(np.asarray(h_deg, np.float32) % 360.0,
                                      np.asarray(s, np.float32), np.asarray(v, np.float32))
    hsv = np.stack([h_deg, s, v], axis=-1).astype(np.float32)
    flat = hsv.reshape(-1, 1, 3)
    bgr = cv2.cvtColor(flat, cv2.COLOR_HSV2BGR).reshape(hsv.shape)
    return np.clip(np.rint(bgr * 255.0), 0, 255).astype(np.uint8)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max(1, (a | b).sum()))


def scene(seed: int = 0, noise: float = 2.0):
    """A plate with several coloured regions and a grey region of random hue, a frame with
    foreground shapes of several hues (one just across the 0/360 hue seam), and the true mask."""
    rng = np.random.default_rng(seed)
    hue = np.zeros((H, W), np.float32)
    sat = np.full((H, W), 0.8, np.float32)
    val = np.full((H, W), 0.7, np.float32)
    hue[:, : W // 3] = 2.0  # red, just above the seam
    hue[:, W // 3: 2 * W // 3] = 120.0  # green
    grey = np.zeros((H, W), bool)
    grey[:, 2 * W // 3:] = True  # grey wall: saturation 0.03, hue pure noise
    hue[grey] = rng.uniform(0, 360, grey.sum())
    sat[grey] = 0.03
    val[grey] = 0.55
    plate = hsv_to_bgr(hue, sat, val)

    fh, fs, fv = hue.copy(), sat.copy(), val.copy()
    mask = np.zeros((H, W), bool)
    yy, xx = np.mgrid[:H, :W]
    # 1. on the red plate: the same red seen as 358 deg (NOT foreground), and a cyan disk
    #    (182 deg, foreground)
    seam = (xx < W // 3) & (yy < H // 2)
    fh[seam] = 358.0
    disk = (xx - 50) ** 2 + (yy - 170) ** 2 < 35 ** 2
    fh[disk] = 182.0
    mask |= disk
    # 2. on the green plate: a magenta rectangle and a dark blue ellipse
    rect = (xx > 120) & (xx < 190) & (yy > 30) & (yy < 120)
    fh[rect], fs[rect], fv[rect] = 300.0, 0.7, 0.8
    mask |= rect
    ell = ((xx - 160) / 30.0) ** 2 + ((yy - 180) / 40.0) ** 2 < 1
    fh[ell], fs[ell], fv[ell] = 230.0, 0.9, 0.35
    mask |= ell
    # 3. on the grey wall: new random hues (still grey, NOT foreground) and an orange square
    fh[grey] = rng.uniform(0, 360, grey.sum())
    sq = (xx > 240) & (xx < 300) & (yy > 60) & (yy < 140)
    fh[sq], fs[sq], fv[sq] = 30.0, 0.8, 0.8
    mask |= sq
    frame = hsv_to_bgr(fh, fs, fv)

    def noisy(img):
        out = img.astype(np.float32) + rng.normal(0, noise, img.shape)
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)

    return noisy(frame), noisy(plate), mask, seam & ~mask, grey & ~mask


def test_matte_recovers_known_mask() -> None:
    frame, plate, mask, seam, grey = scene()
    m = soft_matte(frame, plate)
    assert m.shape == (H, W) and m.dtype == np.float32
    assert 0.0 <= m.min() and m.max() <= 1.0
    fg = m >= 0.5
    assert iou(fg, mask) >= 0.98
    # hue 358 on a hue-2 plate is the same colour: background
    assert fg[seam].mean() < 0.002
    # grey pixels whose hue changed at random: background
    assert fg[grey].mean() < 0.002


def test_matte_is_soft_and_monotone_across_a_blended_edge() -> None:
    plate = hsv_to_bgr(np.full((20, 100), 120.0), 0.6, 0.6)
    fg = hsv_to_bgr(np.full((20, 100), 300.0), 0.6, 0.6)
    alpha = np.clip(np.linspace(-0.25, 1.25, 100), 0, 1)[None, :, None]
    frame = np.rint(alpha * fg + (1 - alpha) * plate).astype(np.uint8)  # a motion-blurred edge
    m = soft_matte(frame, plate)
    row = m[10]
    assert row[0] == 0.0 and row[-1] > 0.99
    assert np.all(np.diff(row) >= -1e-6)
    assert ((row > 0.05) & (row < 0.95)).sum() >= 3


def test_hue_wraps_around() -> None:
    cfg = MatteConfig(blur_sigma=0.0, clean_radius=0)
    plate = hsv_to_bgr(np.full((8, 8), 2.0), 1.0, 0.8)
    near = hsv_to_bgr(np.full((8, 8), 358.0), 1.0, 0.8)
    far = hsv_to_bgr(np.full((8, 8), 182.0), 1.0, 0.8)
    assert soft_matte(near, plate, cfg).max() < 0.1
    assert soft_matte(far, plate, cfg).min() > 0.99
    # the distance is the chord of the hue circle, scaled by saturation
    d = hsv_distance(hsv_features(far, cfg), hsv_features(plate, cfg), cfg)
    assert np.allclose(d, 2.0, atol=0.03)
    d = hsv_distance(hsv_features(near, cfg), hsv_features(plate, cfg), cfg)
    assert np.allclose(d, 2 * math.sin(math.radians(2.0)), atol=0.02)


def test_grey_hue_is_ignored() -> None:
    cfg = MatteConfig(blur_sigma=0.0, clean_radius=0)
    rng = np.random.default_rng(1)
    plate = hsv_to_bgr(rng.uniform(0, 360, (32, 32)), 0.02, 0.5)
    frame = hsv_to_bgr(rng.uniform(0, 360, (32, 32)), 0.02, 0.5)
    assert soft_matte(frame, plate, cfg).max() < 0.1


def test_dark_pixels_fade_saturation() -> None:
    # near-black pixels: saturation is noise; their features have (almost) no chroma
    dark = hsv_to_bgr(np.array([[10.0, 200.0]]), 1.0, 0.05)
    f = hsv_features(dark, MatteConfig(blur_sigma=0.0))
    assert np.linalg.norm(f[..., :2], axis=-1).max() < 0.4
    f = hsv_features(dark, MatteConfig(blur_sigma=0.0, dark_value=0.0))
    assert np.linalg.norm(f[..., :2], axis=-1).min() > 0.9


def test_shadow_weight_discounts_darkening() -> None:
    plate = hsv_to_bgr(np.full((8, 8), 210.0), 0.5, 0.6)
    shadow = hsv_to_bgr(np.full((8, 8), 210.0), 0.5, 0.6 - 0.16)
    brighter = hsv_to_bgr(np.full((8, 8), 210.0), 0.5, 0.6 + 0.16)
    base = MatteConfig(blur_sigma=0.0, clean_radius=0)
    assert soft_matte(shadow, plate, base).max() < 0.5 < soft_matte(brighter, plate, base).min()
    even = MatteConfig(blur_sigma=0.0, clean_radius=0, shadow_weight=1.0)
    assert soft_matte(shadow, plate, even).min() > 0.5
    low_value = MatteConfig(blur_sigma=0.0, clean_radius=0, value_weight=0.5)
    assert soft_matte(brighter, plate, low_value).max() < 0.1


def test_occupancy_curve() -> None:
    cfg = MatteConfig()
    d = np.array([[0.0, cfg.threshold, 1.0, 10.0]], np.float32)
    p = occupancy_from_distance(d, cfg)
    assert p[0, 0] == 0.0
    assert p[0, 1] == pytest.approx(0.5, abs=0.01)
    assert p[0, 2] == pytest.approx(1.0, abs=1e-6) and p[0, 3] == 1.0
    ramp = occupancy_from_distance(np.linspace(0, 1, 200, dtype=np.float32)[None], cfg)
    assert np.all(np.diff(ramp) >= 0)


def test_cleanup_removes_salt_noise_and_keeps_softness() -> None:
    frame, plate, mask, _, _ = scene(seed=3)
    rng = np.random.default_rng(4)
    salt = np.zeros((H, W), bool)
    salt.flat[rng.choice(H * W, 600, replace=False)] = True
    salt &= ~cv2.dilate(mask.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool)
    frame = frame.copy()
    frame[salt] = rng.integers(0, 256, (salt.sum(), 3))
    raw = soft_matte(frame, plate, MatteConfig(blur_sigma=0.0, clean_radius=0))
    assert (raw >= 0.5)[salt].mean() > 0.5  # the specks are there without clean-up
    cleaned = soft_matte(frame, plate, MatteConfig(blur_sigma=0.0, clean_radius=2))
    fg = cleaned >= 0.5
    assert fg[salt].sum() == 0
    assert iou(fg, mask) >= 0.98


def test_grey_opening_preserves_soft_edges() -> None:
    m = np.zeros((60, 80), np.float32)
    m[10:50, 20:60] = np.clip(np.linspace(-0.2, 1.2, 40), 0, 1)[None, :]  # soft ramp in x
    m[10:50, 60:70] = 1.0
    out = clean_matte(m, MatteConfig(clean_radius=2))
    assert np.allclose(out[15:45, 25:60], m[15:45, 25:60], atol=1e-6)


def test_min_area_and_hole_filling() -> None:
    m = np.zeros((80, 80), np.float32)
    m[10:70, 10:70] = 1.0
    m[30:34, 30:34] = 0.0  # small hole (16 px)
    m[45:60, 45:60] = 0.0  # large hole (225 px)
    m[2:5, 74:77] = 1.0  # small blob (9 px)
    out = clean_matte(m, MatteConfig(clean_radius=0, min_area=20, max_hole_area=50))
    assert out[3, 75] == 0.0
    assert np.all(out[30:34, 30:34] == 1.0)
    assert np.all(out[46:59, 46:59] == 0.0)
    assert np.all(out[12:28, 12:28] == 1.0)


def test_prepared_plate_matches_and_checks_config() -> None:
    frame, plate, _, _, _ = scene(seed=5)
    cfg = MatteConfig()
    prepared = prepare_plate(plate, cfg)
    assert prepared.size == (W, H)
    assert np.array_equal(soft_matte(frame, prepared, cfg), soft_matte(frame, plate, cfg))
    with pytest.raises(ParameterError, match="prepare_plate"):
        soft_matte(frame, prepared, MatteConfig(blur_sigma=2.0))


def test_shape_errors() -> None:
    frame = np.zeros((48, 64, 3), np.uint8)
    with pytest.raises(ShapeError, match=r"clean plate is 32x48 but the frame is 64x48"):
        soft_matte(frame, np.zeros((48, 32, 3), np.uint8))
    with pytest.raises(ShapeError, match="uint8"):
        soft_matte(frame.astype(np.float32), frame)
    with pytest.raises(ShapeError, match=r"\(H, W, 3\)"):
        soft_matte(frame[..., 0], frame)
    with pytest.raises(ShapeError, match=r"\(H, W\)"):
        clean_matte(np.zeros((4, 4, 1)))


def test_config_round_trip_and_validation() -> None:
    cfg = MatteConfig(threshold=0.2, softness=0.05, clean_radius=3, min_area=100)
    assert MatteConfig.from_dict(cfg.to_dict()) == cfg
    assert MatteConfig.from_dict({"clean_radius": 2.0}).clean_radius == 2
    with pytest.raises(ParameterError, match="unknown matte option.*thresh"):
        MatteConfig.from_dict({"thresh": 0.1})
    with pytest.raises(TypeError):
        MatteConfig(0.1)  # keyword-only
    with pytest.raises(AttributeError):
        cfg.threshold = 0.3  # frozen


@pytest.mark.parametrize("bad", [
    {"threshold": 0.0}, {"threshold": -1}, {"threshold": float("nan")}, {"softness": 0},
    {"value_weight": -0.1}, {"shadow_weight": 1.5}, {"dark_value": 1.0}, {"blur_sigma": -1},
    {"clean_radius": -1}, {"clean_radius": 1.5}, {"min_area": True}, {"threshold": "0.1"},
])
def test_config_rejects_bad_values(bad) -> None:
    with pytest.raises(ParameterError, match=next(iter(bad))):
        MatteConfig(**bad)


def test_quantize_round_trip() -> None:
    m = np.random.default_rng(0).random((30, 40)).astype(np.float32)
    q = quantize_matte(m)
    assert q.dtype == np.uint8
    assert np.abs(dequantize_matte(q) - m).max() <= 1 / 510 + 1e-7
    assert np.array_equal(quantize_matte(dequantize_matte(q)), q)
    assert quantize_matte(np.array([-0.5, 0.0, 1.0, 2.0])).tolist() == [0, 0, 255, 255]
    with pytest.raises(ShapeError, match="uint8"):
        dequantize_matte(m)


def test_matte_scale_brings_the_long_side_down_only() -> None:
    assert matte_scale((1920, 1080), 640) == pytest.approx(1 / 3)
    assert matte_scale((1080, 1920), 640) == pytest.approx(1 / 3)
    assert matte_scale((320, 180), 640) == 1.0 and matte_scale((1920, 1080), 0) == 1.0
    with pytest.raises(ParameterError, match="max_side"):
        matte_scale((320, 180), -1)


def test_a_reduced_matte_at_scale_one_is_the_matte() -> None:
    frame, plate, *_ = scene()
    np.testing.assert_array_equal(ReducedMatte.prepare(plate, MatteConfig(), 1.0)(frame), soft_matte(frame, plate))


def test_a_reduced_matte_agrees_with_the_full_resolution_one() -> None:
    # the scene at 3 times the size, matted at a third of it: the same mask but within a pixel of
    # the reduced image (3 px here) of its edges
    frame, plate, mask, seam, grey = scene()
    big = [cv2.resize(a, (3 * W, 3 * H), interpolation=cv2.INTER_NEAREST) for a in (frame, plate)]
    truth = cv2.resize(mask.astype(np.uint8), (3 * W, 3 * H), interpolation=cv2.INTER_NEAREST).astype(bool)
    reduced = ReducedMatte.prepare(big[1], MatteConfig(), 1 / 3)
    assert reduced.config.clean_radius == 1 and reduced.plate.size == (W, H)
    m = reduced(big[0])
    assert m.shape == (3 * H, 3 * W) and m.dtype == np.float32 and 0 <= m.min() and m.max() <= 1
    full = soft_matte(*big) >= 0.5
    assert iou(m >= 0.5, truth) >= 0.97 and iou(m >= 0.5, full) >= 0.97
    edge = cv2.dilate(truth.astype(np.uint8), np.ones((7, 7), np.uint8)) != cv2.erode(
        truth.astype(np.uint8), np.ones((7, 7), np.uint8))
    assert ((m >= 0.5) != truth)[~edge].mean() < 0.002  # away from the edges they agree
