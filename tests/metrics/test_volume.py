"""Volume metrics and resampling against hand-computed answers."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.metrics import iou, resample_volume, to_probability, volume_mse
from semvol_cli.volume.grid import VoxelGrid


def _cube(shape, lo, hi) -> np.ndarray:
    v = np.zeros(shape, dtype=bool)
    v[lo[0]:hi[0], lo[1]:hi[1], lo[2]:hi[2]] = True
    return v


def test_mse_per_frame_and_uint8():
    a = np.zeros((2, 4, 4, 4), dtype=np.float32)
    b = a.copy()
    b[0] = 0.1  # every voxel off by 0.1
    b[1, 0, 0, 0] = 1.0  # one voxel of 64 off by 1
    np.testing.assert_allclose(volume_mse(a, b), [0.01, 1 / 64], rtol=1e-6)
    assert volume_mse(np.full((3, 3, 3), 255, np.uint8), np.ones((3, 3, 3))) == pytest.approx(0.0)
    assert to_probability(np.array([0, 51, 255], np.uint8)).tolist() == pytest.approx([0.0, 0.2, 1.0])


def test_iou_of_two_offset_cubes():
    # 4^3 cubes offset by (1, 2, 0): intersection 3 x 2 x 4 = 24, union 64 + 64 - 24 = 104
    a = _cube((10, 10, 10), (2, 2, 2), (6, 6, 6))
    b = _cube((10, 10, 10), (3, 4, 2), (7, 8, 6))
    assert iou(a.astype(np.float32), b) == pytest.approx(24 / 104)
    assert iou(a, a) == 1.0
    # the threshold: 0.5 counts, 0.49 does not
    p = np.where(a, 0.5, 0.49).astype(np.float32)
    assert iou(p, a) == 1.0
    assert iou(p, a, threshold=0.6) == 0.0
    # frames, a uint8 truth (voxel fractions x 255), and empty volumes
    both = np.stack([a, a]).astype(np.float32)
    truth = np.stack([b, np.zeros_like(b)]).astype(np.uint8) * 255
    np.testing.assert_allclose(iou(both, truth), [24 / 104, 0.0])
    assert np.isnan(iou(np.zeros((3, 3, 3)), np.zeros((3, 3, 3), bool)))


def test_resample_box_onto_a_shifted_grid():
    src = VoxelGrid(origin=np.array([0.0, 0.0, 0.0]), voxel_size=0.1, shape=(10, 10, 10))
    box = _cube((10, 10, 10), (2, 3, 4), (5, 6, 8)).astype(np.float32)  # z 2-4, y 3-5, x 4-7
    # target shifted by whole voxels (+2 in x, -1 in z): the box moves by the opposite amounts
    dst = VoxelGrid(origin=np.array([0.2, 0.0, -0.1]), voxel_size=0.1, shape=(10, 10, 10))
    for method in ("nearest", "trilinear"):
        out = resample_volume(box, src, dst, method=method)
        np.testing.assert_allclose(out, _cube((10, 10, 10), (3, 3, 2), (6, 6, 6)), atol=1e-6)
    # half a voxel in x: nearest rounds the tie up, trilinear gives 0.5 on both faces
    half = VoxelGrid(origin=np.array([0.05, 0.0, 0.0]), voxel_size=0.1, shape=(10, 10, 10))
    near = resample_volume(box, src, half, method="nearest")
    np.testing.assert_array_equal(near, _cube((10, 10, 10), (2, 3, 3), (5, 6, 7)))
    tri = resample_volume(box, src, half, method="trilinear")
    row = tri[3, 4]
    np.testing.assert_allclose(row, [0, 0, 0, 0.5, 1, 1, 1, 0.5, 0, 0], atol=1e-6)
    # a finer grid of half the voxel size over the same space
    fine = VoxelGrid(origin=np.array([0.0, 0.0, 0.0]), voxel_size=0.05, shape=(20, 20, 20))
    f = resample_volume(box, src, fine, method="nearest")
    # source voxel k covers the fine centres 2k - 1 and 2k (the tie at 2k - 1 rounds up): 8 per voxel
    assert f.sum() == 8 * box.sum()
    np.testing.assert_array_equal(f[1::2, 1::2, 1::2], np.roll(box, -1, axis=(0, 1, 2)))
    np.testing.assert_array_equal(f[::2, ::2, ::2], box)


def test_resample_outside_the_source_is_fill():
    src = VoxelGrid(origin=np.zeros(3), voxel_size=1.0, shape=(2, 2, 2))
    ones = np.ones((2, 2, 2), dtype=np.float32)
    far = VoxelGrid(origin=np.array([10.0, 0.0, 0.0]), voxel_size=1.0, shape=(2, 2, 2))
    assert resample_volume(ones, src, far, method="nearest").max() == 0
    assert resample_volume(ones, src, far, method="trilinear").max() == 0
    assert resample_volume(ones, src, far, method="nearest", fill=0.25).min() == pytest.approx(0.25)
    # trilinear blends to the fill within one voxel beyond the last centre
    edge = VoxelGrid(origin=np.array([1.25, 0.0, 0.0]), voxel_size=0.5, shape=(2, 2, 3))
    np.testing.assert_allclose(resample_volume(ones, src, edge, method="trilinear")[0, 0], [0.75, 0.25, 0.0])


def test_bad_input():
    g = VoxelGrid(origin=np.zeros(3), voxel_size=1.0, shape=(2, 2, 2))
    with pytest.raises(ShapeError, match="expected shape"):
        resample_volume(np.zeros((3, 2, 2)), g, g)
    with pytest.raises(ParameterError, match="nearest or trilinear"):
        resample_volume(np.zeros((2, 2, 2)), g, g, method="cubic")
    with pytest.raises(ShapeError):
        volume_mse(np.zeros((2, 2, 2)), np.zeros((2, 2, 3)))
    with pytest.raises(ShapeError):
        iou(np.zeros((4, 4)), np.zeros((4, 4)))
    with pytest.raises(ParameterError):
        iou(np.zeros((2, 2, 2)), np.zeros((2, 2, 2)), threshold=0)
    with pytest.raises(ShapeError, match="int"):
        to_probability(np.zeros(3, dtype=np.int32))
