"""``benchmarks/mesh_eval.py``: its resampling and mesh figures on analytic shapes."""

from __future__ import annotations

import numpy as np
import trimesh

from semvol_cli.volume.grid import VoxelGrid

from .conftest import import_script


def test_resampling_onto_a_shifted_grid_moves_a_volume_by_the_shift():
    mesh_eval = import_script("mesh_eval.py")
    vol = np.zeros((8, 8, 8), np.float32)
    vol[3, 4, 5] = 1.0
    src = VoxelGrid(origin=np.zeros(3), voxel_size=0.1, shape=(8, 8, 8))
    dst = VoxelGrid(origin=np.array([0.2, 0.1, 0.0]), voxel_size=0.1, shape=(8, 8, 8))
    out = mesh_eval._resample(vol, src, dst)
    assert out[3, 3, 3] == 1.0 and out.sum() == 1.0  # world (0.5, 0.4, 0.3) is dst voxel (3, 3, 3)


def test_surface_distance_and_height_of_concentric_spheres():
    mesh_eval = import_script("mesh_eval.py")
    rng = np.random.default_rng(1)
    inner = trimesh.creation.icosphere(subdivisions=4, radius=0.50)
    outer = trimesh.creation.icosphere(subdivisions=4, radius=0.55)
    stats = mesh_eval._mesh_stats(outer, inner, rng)
    assert abs(stats["surface_mm"] - 50.0) < 3.0
    assert abs(stats["height_err"] - 0.1) < 0.01 and stats["pieces"] == 1 and stats["largest_share"] == 1.0
    two = trimesh.util.concatenate([outer, trimesh.creation.icosphere(radius=0.1).apply_translation([3, 0, 0])])
    split = mesh_eval._mesh_stats(two, inner, rng)
    share = outer.volume / (outer.volume + trimesh.creation.icosphere(radius=0.1).volume)
    assert split["pieces"] == 2 and abs(split["largest_share"] - share) < 1e-6


def test_box_mean_gives_the_occupied_share_of_each_coarse_voxel():
    """A fine half-space (x < 0.3 m, 1 cm voxels) averaged onto 0.1 m voxels: full, empty, and the
    voxel the plane cuts in half holds 0.5."""
    mesh_eval = import_script("mesh_eval.py")
    fine = VoxelGrid(origin=np.full(3, -0.1), voxel_size=0.01, shape=(80, 80, 80))
    x = fine.origin[0] + fine.voxel_size * np.arange(80)
    vol = np.broadcast_to((x < 0.295).astype(np.float32), (80, 80, 80)).copy()  # (z, y, x)
    coarse = VoxelGrid(origin=np.zeros(3), voxel_size=0.1, shape=(4, 4, 5))
    out = mesh_eval._box_mean(vol, fine, coarse, sub=4)
    assert out.shape == (4, 4, 5)
    np.testing.assert_allclose(out[..., :3], 1.0, atol=1e-6)   # voxels centred at x 0, 0.1, 0.2
    np.testing.assert_allclose(out[..., 3], 0.5, atol=0.02)    # [0.25, 0.35): the plane at 0.3 halves it
    np.testing.assert_allclose(out[..., 4], 0.0, atol=1e-6)
