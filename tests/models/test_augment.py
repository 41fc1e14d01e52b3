"""Joint normalisation against the PVH grid convention, and the vertical-axis rotation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.models import (
    denormalize_joints,
    normalize_joints,
    quarter_turn_average,
    random_vertical_rotation,
    rotate_joints,
    rotate_volume,
)
from semvol_cli.volume.grid import GridConfig

N = 32


def blob_volume(joints: torch.Tensor, n: int = N, sigma_vox: float = 1.0) -> torch.Tensor:
    """(B, J, n, n, n): channel j is a Gaussian blob at joint j (normalised coordinates)."""
    c = (2 * torch.arange(n, dtype=torch.float64) + 1) / n - 1  # voxel centres, align_corners=False
    z, y, x = torch.meshgrid(c, c, c, indexing="ij")
    p = torch.stack([x, y, z], -1)  # (n, n, n, 3) in (x, y, z)
    d2 = ((p[None, None] - joints[:, :, None, None, None, :]) ** 2).sum(-1)
    return torch.exp(-d2 / (2 * (sigma_vox * 2 / n) ** 2))


def centroids(volume: torch.Tensor) -> torch.Tensor:
    """(B, J, 3) weighted centroids (x, y, z) of each channel, normalised coordinates."""
    n = volume.shape[-1]
    c = (2 * torch.arange(n, dtype=volume.dtype) + 1) / n - 1
    w = volume.sum((2, 3, 4))
    x = (volume.sum((2, 3)) * c).sum(-1) / w
    y = (volume.sum((2, 4)) * c).sum(-1) / w
    z = (volume.sum((3, 4)) * c).sum(-1) / w
    return torch.stack([x, y, z], -1)


def random_joints(b: int, seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    r = 0.6 * torch.rand(b, 26, generator=g, dtype=torch.float64).sqrt()
    a = 2 * math.pi * torch.rand(b, 26, generator=g, dtype=torch.float64)
    z = 1.2 * torch.rand(b, 26, generator=g, dtype=torch.float64) - 0.6
    return torch.stack([r * torch.cos(a), r * torch.sin(a), z], -1)


def test_normalisation_matches_the_pvh_grid():
    grid = GridConfig(size_m=2.2, resolution=N).grid_at(np.array([0.4, -1.3, 1.0]))
    pts = torch.from_numpy(grid.points()[[0, 5, 31], [0, 7, 31], [0, 9, 31]])  # voxels [k, j, i]
    origin = torch.from_numpy(grid.origin)
    norm = normalize_joints(pts[None], origin[None], grid.voxel_size, N)[0]
    ijk = torch.tensor([[0, 0, 0], [9, 7, 5], [31, 31, 31]], dtype=torch.float64)
    torch.testing.assert_close(norm, (2 * ijk + 1) / N - 1)
    # the cube centre is 0 and its faces are +-1
    c = torch.from_numpy(grid.centre)[None, None]
    torch.testing.assert_close(normalize_joints(c, origin[None], grid.voxel_size, N), torch.zeros(1, 1, 3,
                               dtype=torch.float64))
    back = denormalize_joints(norm[None], origin[None], grid.voxel_size, N)[0]
    torch.testing.assert_close(back, pts)
    # per-frame voxel sizes broadcast too
    vs = torch.tensor([grid.voxel_size, 2 * grid.voxel_size], dtype=torch.float64)
    two = normalize_joints(pts[None].expand(2, -1, -1), origin[None].expand(2, -1), vs, N)
    torch.testing.assert_close(two[0], norm)


def test_rotate_joints_is_counter_clockwise_about_z():
    j = torch.tensor([[[1.0, 0.0, 0.3], [0.0, 0.5, -0.2]]], dtype=torch.float64)
    r = rotate_joints(j, math.pi / 2)
    torch.testing.assert_close(r, torch.tensor([[[0.0, 1.0, 0.3], [-0.5, 0.0, -0.2]]], dtype=torch.float64))
    torch.testing.assert_close(rotate_joints(r, -math.pi / 2), j)


@pytest.mark.parametrize("angle_deg", [90, 180, 270, -90, 30, 117, 205.5])
def test_rotated_joints_land_on_the_rotated_blobs(angle_deg):
    joints = random_joints(2, seed=int(angle_deg * 10) % 97)
    vol = blob_volume(joints)
    a = torch.tensor([math.radians(angle_deg), math.radians(angle_deg) + 2 * math.pi])
    rv, rj = rotate_volume(vol, a), rotate_joints(joints, a)
    err = (centroids(rv) - rj).abs().max()
    assert err < 1.0 / N  # half a voxel (a voxel is 2 / N)
    if angle_deg % 90 == 0:  # quarter turns are exact: they rotate the blobs' own centroids
        torch.testing.assert_close(centroids(rv), rotate_joints(centroids(vol), a), atol=1e-12, rtol=0)
        torch.testing.assert_close(rv.sum(), vol.sum())
    # the true joints sit inside the rotated blobs: the voxel under each joint is near the peak
    idx = ((rj + 1) * N / 2).floor().long().clamp(0, N - 1)
    b, j = torch.meshgrid(torch.arange(2), torch.arange(26), indexing="ij")
    under = rv[b, j, idx[..., 2], idx[..., 1], idx[..., 0]]
    assert float(under.min()) > 0.3


def test_quarter_turn_matches_resampling():
    joints = random_joints(1, seed=5)
    vol = blob_volume(joints).float()
    exact = rotate_volume(vol, math.pi / 2)
    resampled = rotate_volume(vol, math.pi / 2 + 1e-6)  # not a multiple: goes through grid_sample
    torch.testing.assert_close(resampled, exact, atol=1e-4, rtol=0)


def test_random_rotation_is_consistent_for_input_target_and_joints():
    joints = random_joints(4, seed=11)
    inp = blob_volume(joints).float()
    tgt = 2 * blob_volume(joints, sigma_vox=1.5).float()
    g = torch.Generator().manual_seed(0)
    ri, rt, rj, angles = random_vertical_rotation(inp, tgt, joints.float(), generator=g)
    assert angles.shape == (4,) and float(angles.min()) >= 0 and float(angles.max()) < 2 * math.pi
    assert len(set(angles.tolist())) == 4  # one angle per sample
    assert (centroids(ri.double()) - rj.double()).abs().max() < 1.0 / N
    assert (centroids(rt.double()) - rj.double()).abs().max() < 1.0 / N
    # the same generator state gives the same rotation; quarter turns are exact
    g2 = torch.Generator().manual_seed(0)
    torch.testing.assert_close(random_vertical_rotation(inp, tgt, joints.float(), generator=g2)[0], ri)
    qi, _, qj, qa = random_vertical_rotation(inp, None, joints.float(), generator=g, quarter_turns=True)
    assert torch.all(torch.remainder(qa, math.pi / 2) == 0)
    assert (centroids(qi.double()) - qj.double()).abs().max() < 1e-5


def test_rotation_shape_errors():
    with pytest.raises(ShapeError, match="cubic"):
        rotate_volume(torch.zeros(1, 1, 8, 8, 4), 0.3)
    with pytest.raises(ShapeError, match="one per sample"):
        rotate_volume(torch.zeros(2, 1, 8, 8, 8), torch.zeros(3))
    with pytest.raises(ShapeError, match=r"\(B, J, 3\)"):
        rotate_joints(torch.zeros(2, 26), 0.1)
    with pytest.raises(ShapeError, match="joints batch"):
        random_vertical_rotation(torch.zeros(2, 1, 8, 8, 8), None, torch.zeros(3, 26, 3))


def test_shift_moves_volume_and_joints_together():
    """A voxel marked at a joint's cell stays under the joint after a whole-voxel shift."""
    from semvol_cli.models.augment import random_shifts, shift_joints, shift_volume

    n = 8
    vol = torch.zeros(2, 1, n, n, n)
    idx = torch.tensor([[1, 2, 3], [6, 5, 4]])  # (i, j, k) = (x, y, z) voxel indices
    for b, (i, j, k) in enumerate(idx.tolist()):
        vol[b, 0, k, j, i] = 1.0
    joints = ((2 * idx + 1) / n - 1).to(torch.float64)[:, None, :]  # voxel centres, normalised
    shifts = torch.tensor([[2, -1, 3], [-6, 0, 1]])
    out = shift_volume(vol, shifts)
    moved = shift_joints(joints, shifts, n)
    # sample 0: the marked voxel is at (3, 1, 6) and the joint at its centre
    assert out[0, 0, 6, 1, 3] == 1.0 and out[0].sum() == 1.0
    np.testing.assert_allclose(moved[0, 0].numpy(), ((2 * np.array([3, 1, 6]) + 1) / n - 1))
    # sample 1: x 6 - 6 = 0 stays inside; nothing wraps around
    assert out[1, 0, 5, 5, 0] == 1.0 and out[1].sum() == 1.0
    # a shift past the edge empties the volume instead of wrapping
    gone = shift_volume(vol, torch.tensor([[7, 0, 0], [0, 0, -n]]))
    assert gone.sum() == 0.0
    s = random_shifts(1000, 3, torch.Generator().manual_seed(0))
    assert s.shape == (1000, 3) and s.min() == -3 and s.max() == 3


class _Out:
    def __init__(self, volume: torch.Tensor, joints: torch.Tensor) -> None:
        self.volume, self.joints = volume, joints


def test_quarter_turn_average_of_an_equivariant_net_is_the_net_and_cancels_a_fixed_bias():
    joints = random_joints(2, seed=11)
    vol = blob_volume(joints)

    def equivariant(x):  # reads the joints off the blobs: turning the input turns the output
        return _Out(x, centroids(x))

    v1, j1 = quarter_turn_average(equivariant, vol, 1)
    for turns in (2, 4):
        v, j = quarter_turn_average(equivariant, vol, turns)
        torch.testing.assert_close(v, v1, atol=1e-12, rtol=0)
        torch.testing.assert_close(j, j1, atol=1e-12, rtol=0)
    bias = torch.tensor([0.1, -0.05, 0.02], dtype=torch.float64)

    def biased(x):  # always off by the same vector in its own frame
        return _Out(x, centroids(x) + bias)

    _, j4 = quarter_turn_average(biased, vol, 4)  # the 4 turned-back biases cancel but for z
    torch.testing.assert_close(j4 - j1, bias.new_tensor([0.0, 0.0, 0.02]).expand_as(j1), atol=1e-12, rtol=0)
    _, j2 = quarter_turn_average(biased, vol, 2)  # 0 and 90 degrees: the mean of bias and bias turned back by 90
    back = bias.new_tensor([(0.1 + -0.05) / 2, (-0.05 - 0.1) / 2, 0.02])
    torch.testing.assert_close(j2 - j1, back.expand_as(j1), atol=1e-12, rtol=0)
    for bad in (0, 5, 2.5, "x"):
        with pytest.raises(ParameterError, match="1 to 4 quarter turns"):
            quarter_turn_average(equivariant, vol, bad)
