"""The cpm's test-time options against analytic truth: the flip test (mirrored crops, Left and Right
swapped back) and the sub-cell decoders of the map peaks; the options recorded by the backend."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from semvol_cli.detectors import create_detector
from semvol_cli.detectors.cpm import DEFAULT_DECODER, DEFAULT_FLIP_TEST, CPMDetector, CPMPredictor, load_cpm
from semvol_cli.detectors.cpm_model import (
    DECODERS,
    FLIP_PERMUTATION,
    STRIDE,
    CPMConfig,
    decode_peaks,
    flip_merged_maps,
)
from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.joints import JOINT_NAMES, N_JOINTS

MIRROR = list(FLIP_PERMUTATION)


class _MirrorNet(nn.Module):
    """A stand-in network that mirrors exactly with its input, Left and Right swapped: joint ``j``'s
    map is the crop's brightness (pooled to the map grid) times a ramp in x, rising to the right for
    the Left joints, falling for the Right ones and flat on the midline."""

    def __init__(self, size: int = 32) -> None:
        super().__init__()
        self.config = CPMConfig(input_size=size, backbone=(4, 4, 4), stage_channels=4, stages=1, sigma_px=1.5)
        m = size // STRIDE
        up = (torch.arange(m, dtype=torch.float32) + 0.5) / m
        ramps = [up if n.startswith("Left") else 1 - up if n.startswith("Right") else torch.full((m,), 0.5)
                 for n in JOINT_NAMES]
        self.ramps = torch.stack(ramps + [torch.full((m,), 0.5)])  # (27, m): the background too

    def forward(self, images: torch.Tensor) -> list[torch.Tensor]:
        bright = nn.functional.avg_pool2d(images.mean(dim=1, keepdim=True) + 0.5, STRIDE)  # (N, 1, m, m)
        return [bright * self.ramps[None, :, None, :]]


def _crops(n: int = 3, size: int = 32, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).integers(0, 256, size=(n, size, size, 3), dtype=np.uint8)


def test_the_flip_test_of_a_network_that_mirrors_exactly_is_its_direct_pass():
    """Mirrored back with Left and Right swapped, the mirrored crops' maps are the direct ones; without the
    swap (or without mirroring back) they are not: the test sees a wrong swap."""
    net, crops = _MirrorNet(), _crops()
    direct = CPMPredictor(net, flip_test=False).maps(crops)
    flipped = CPMPredictor(net, flip_test=True).maps(crops)
    np.testing.assert_allclose(flipped, direct, atol=1e-6)
    mirrored = CPMPredictor(net, flip_test=False).maps(crops[:, :, ::-1])
    assert np.abs(0.5 * (direct + mirrored[:, :, :, ::-1]) - direct).max() > 0.05  # not swapped
    assert np.abs(0.5 * (direct + mirrored[:, MIRROR]) - direct).max() > 0.05  # not mirrored back
    left, right = JOINT_NAMES.index("LeftHand"), JOINT_NAMES.index("RightHand")
    assert np.abs(direct[:, left] - direct[:, right]).max() > 0.1  # the sides' maps differ


def test_the_flip_tests_maps_of_a_mirror_symmetric_crop_are_mirror_symmetric():
    """The packaged network on a left/right symmetric crop: its direct maps are not exactly symmetric,
    the flip test's are (mirrored, sides swapped) to float precision."""
    model, _ = load_cpm()
    s = model.config.input_size
    half = _crops(2, s, seed=4)[:, :, : s // 2]
    crops = np.concatenate([half, half[:, :, ::-1]], axis=2)
    assert np.array_equal(crops, crops[:, :, ::-1])
    direct = CPMPredictor(model, flip_test=False).maps(crops)
    merged = CPMPredictor(model, flip_test=True).maps(crops)
    assert np.abs(direct - direct[:, MIRROR, :, ::-1]).max() > 1e-3
    np.testing.assert_allclose(merged, merged[:, MIRROR, :, ::-1], atol=1e-6)
    np.testing.assert_allclose(merged, 0.5 * (direct + direct[:, MIRROR, :, ::-1]), atol=1e-6)


def test_flip_merged_maps_checks_shapes():
    with pytest.raises(ShapeError):
        flip_merged_maps(np.zeros((1, N_JOINTS, 8, 8)), np.zeros((1, N_JOINTS, 8, 7)))


def _gaussians(true: np.ndarray, m: int, *, sigma: float | tuple[float, float] = 0.7, angle: float = 0.0,
               peak: float = 0.8) -> np.ndarray:
    """(26, m, m) maps: an (anisotropic, rotated) Gaussian of ``sigma`` cells at each ``true`` (26, 2) cell."""
    sx, sy = (sigma, sigma) if np.isscalar(sigma) else sigma
    gy, gx = np.mgrid[0:m, 0:m].astype(np.float64)
    dx, dy = gx[None] - true[:, 0, None, None], gy[None] - true[:, 1, None, None]
    c, s = np.cos(angle), np.sin(angle)
    u, v = c * dx + s * dy, -s * dx + c * dy
    return peak * np.exp(-0.5 * ((u / sx) ** 2 + (v / sy) ** 2))


def _cells(kp: np.ndarray) -> np.ndarray:
    return (kp[:, :2] + 0.5) / STRIDE - 0.5


def test_the_taylor_decoders_recover_a_gaussians_sub_cell_peak_where_the_parabola_is_biased():
    """A Gaussian of 0.7 cells (about the packaged targets' 0.94): the log-quadratic step is exact, the
    smoothed one (dark) within 0.01 cell, the parabola on the values up to 0.09 cell off (measured)."""
    true = np.random.default_rng(3).uniform(5, 10, size=(N_JOINTS, 2))
    maps = _gaussians(true, 16)
    err = {d: np.abs(_cells(decode_peaks(maps, decoder=d)) - true).max() for d in DECODERS}
    assert err["taylor"] < 1e-9
    assert err["dark"] < 0.01
    assert err["parabola"] > 0.05
    assert err["softargmax"] < err["parabola"]
    # a rotated, elongated blob: the Hessian's cross term keeps the Taylor step exact
    tilted = _gaussians(true, 16, sigma=(1.4, 0.6), angle=0.6)
    assert np.abs(_cells(decode_peaks(tilted, decoder="taylor")) - true).max() < 1e-9
    assert np.abs(_cells(decode_peaks(tilted, decoder="parabola")) - true).max() > 0.05
    for d in DECODERS:  # the confidence is the map's peak value whatever the decoder
        np.testing.assert_allclose(decode_peaks(maps, decoder=d)[:, 2], maps.reshape(N_JOINTS, -1).max(axis=1))


def test_decoders_keep_border_peaks_on_their_cell_and_report_empty_maps_missing():
    maps = np.zeros((N_JOINTS, 8, 8))
    maps[0, 0, 3] = 0.9  # a peak on the top row: no Taylor step across the border
    maps[1, 4, 4] = 0.5  # a lone cell: log-curvature only where its neighbours are 0
    for d in DECODERS:
        kp = decode_peaks(maps, decoder=d)
        assert np.allclose(_cells(kp[:1]), [[3, 0]], atol=0.5)
        assert np.allclose(_cells(kp[1:2]), [[4, 4]], atol=1e-6)
        assert np.isnan(kp[2:, :2]).all() and (kp[2:, 2] == 0).all()
    with pytest.raises(ParameterError, match="decoder='gauss'"):
        decode_peaks(maps, decoder="gauss")


def test_the_options_are_recorded_and_rebuild_the_same_detector():
    det = create_detector("cpm", flip_test=not DEFAULT_FLIP_TEST, decoder="softargmax")
    det.prepare(cameras=["a"], sizes={"a": (64, 48)}, frames=[0])
    d = det.describe()
    assert d["flip_test"] is (not DEFAULT_FLIP_TEST) and d["decoder"] == "softargmax"
    assert det.predictor.flip_test is (not DEFAULT_FLIP_TEST) and det.predictor.decoder == "softargmax"
    again = CPMDetector(**{k: d[k] for k in ("beliefs", "separate_sides", "flip_test", "decoder")})
    again.prepare(cameras=["a"], sizes={"a": (64, 48)}, frames=[0])
    assert again.describe() == d
    plain = CPMDetector().describe()
    assert plain["flip_test"] is DEFAULT_FLIP_TEST and plain["decoder"] == DEFAULT_DECODER
    with pytest.raises(ParameterError, match="decoder='x'"):
        CPMDetector(decoder="x")


def test_flip_tested_keypoints_and_belief_maps_come_from_the_same_merged_maps():
    """With the flip test the frame's keypoints are the peaks of the merged maps that the belief maps
    are resampled from (the label stage's beliefs agree with its keypoints)."""
    det = CPMDetector(flip_test=True, decoder="taylor")
    det.prepare(cameras=["a"], sizes={}, frames=[0])
    image = np.zeros((120, 160, 3), np.uint8)
    image[20:110, 70:90] = 200  # a bright upright bar as the "person"
    image[40:50, 50:110] = 200
    matte = (image[:, :, 0] > 0).astype(np.float32)
    res = det.predictor.predict_many([image], [matte])[0]
    direct = CPMPredictor(det.predictor.model, flip_test=False).predict_many([image], [matte])[0]
    assert np.abs(res.maps - direct.maps).max() > 1e-3  # the merge changed the maps
    a = np.vstack([res.transform, [0, 0, 1]])
    fin = np.isfinite(res.keypoints[:, :2]).all(axis=1)
    crop_xy = (a @ np.column_stack([res.keypoints[fin, :2], np.ones(fin.sum())]).T).T[:, :2]
    np.testing.assert_allclose(crop_xy, decode_peaks(res.maps, decoder="taylor")[fin, :2], atol=1e-6)
    found = det.detect(image, camera="a", index=0, matte=matte)
    np.testing.assert_allclose(found.keypoints, res.keypoints, atol=1e-4)
    np.testing.assert_allclose(found.beliefs, det.predictor.frame_beliefs(res, (160, 120)), atol=1e-6)
