"""Mesh voxelization against analytic solids."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.synth.voxelize import voxelize_mesh
from semvol_cli.volume.grid import GridConfig, VoxelGrid


def test_sphere_occupancy_matches_the_analytic_ball():
    import trimesh

    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.6)
    sphere.apply_translation([0.1, -0.2, 1.0])
    grid = GridConfig(size_m=2.2, resolution=64).grid_at(np.array([0.1, -0.2, 1.0]))
    occ = voxelize_mesh(sphere.vertices, sphere.faces, grid)
    truth = np.linalg.norm(grid.points() - [0.1, -0.2, 1.0], axis=-1) <= 0.6
    iou = ((occ > 0.5) & truth).sum() / ((occ > 0.5) | truth).sum()
    assert iou > 0.98
    # the discrete volume matches the mesh volume
    assert abs(occ.sum() * grid.voxel_size**3 / sphere.volume - 1) < 0.02


def test_box_is_exact_and_supersampling_gives_fractions():
    import trimesh

    box = trimesh.creation.box(extents=[0.5, 0.3, 0.7])
    box.apply_translation([0.02, 0.01, 0.013])
    grid = VoxelGrid(origin=np.array([-0.5, -0.5, -0.5]), voxel_size=0.05, shape=(21, 21, 21))
    occ = voxelize_mesh(box.vertices, box.faces, grid)
    p = grid.points()
    truth = (np.abs(p[..., 0] - 0.02) < 0.25) & (np.abs(p[..., 1] - 0.01) < 0.15) & (np.abs(p[..., 2] - 0.013) < 0.35)
    np.testing.assert_array_equal(occ > 0.5, truth)
    frac = voxelize_mesh(box.vertices, box.faces, grid, supersample=4)
    assert 0 < frac.min() + 1e-9 and frac.max() == 1.0
    assert abs(frac.sum() * 0.05**3 / box.volume - 1) < 0.01
    assert ((frac > 0) & (frac < 1)).any()


def test_open_or_bad_input():
    from semvol_cli.errors import ShapeError

    grid = VoxelGrid(origin=np.zeros(3), voxel_size=0.1, shape=(4, 4, 4))
    with pytest.raises(ShapeError):
        voxelize_mesh(np.zeros((3, 2)), np.zeros((1, 3), int), grid)
    assert voxelize_mesh(np.zeros((0, 3)), np.zeros((0, 3), int), grid).sum() == 0
