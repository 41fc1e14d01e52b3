"""Marching cubes against analytic volumes."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.volume.grid import GridConfig, VoxelGrid
from semvol_cli.volume.mesh import MeshConfig, decimate_clustering, extract_mesh


def sphere_volume(grid: VoxelGrid, centre, radius):
    d = np.linalg.norm(grid.points() - np.asarray(centre), axis=-1)
    # signed distance mapped to a soft occupancy whose 0.5 level is the sphere
    return np.clip(0.5 - (d - radius) / grid.voxel_size, 0.0, 1.0).astype(np.float32)


@pytest.mark.parametrize("radius", [0.3, 0.6])
def test_sphere_volume_within_two_percent(radius):
    grid = GridConfig(size_m=2.2, resolution=64).grid_at(np.array([0.3, -0.2, 1.0]))
    mesh = extract_mesh(sphere_volume(grid, [0.3, -0.2, 1.0], radius), grid)
    assert mesh.is_watertight
    true = 4 / 3 * np.pi * radius**3
    assert abs(mesh.volume / true - 1) < 0.02
    # world metres: the mesh is centred where the sphere is
    np.testing.assert_allclose(mesh.vertices.mean(axis=0), [0.3, -0.2, 1.0], atol=0.01)
    # outward normals
    out = mesh.triangles_center - np.array([0.3, -0.2, 1.0])
    assert (np.einsum("ij,ij->i", out, mesh.face_normals) > 0).mean() > 0.99


def test_surface_touching_the_boundary_is_closed():
    grid = VoxelGrid(origin=np.zeros(3), voxel_size=0.1, shape=(10, 10, 10))
    mesh = extract_mesh(np.ones(grid.shape, np.float32), grid)
    assert mesh.is_watertight


def test_smoothing_and_decimation():
    grid = GridConfig(size_m=2.2, resolution=64).grid_at(np.zeros(3))
    vol = sphere_volume(grid, [0, 0, 0], 0.6)
    full = extract_mesh(vol, grid)
    smooth = extract_mesh(vol, grid, MeshConfig(smooth_iterations=10))
    assert abs(smooth.volume / full.volume - 1) < 0.02  # Taubin does not shrink
    dec = decimate_clustering(full, 0.25)
    assert 0.1 * len(full.faces) < len(dec.faces) <= 0.3 * len(full.faces)
    r = np.linalg.norm(dec.vertices, axis=1)
    assert np.abs(r - 0.6).max() < 0.05


def test_empty_volume_and_bad_input():
    grid = VoxelGrid(origin=np.zeros(3), voxel_size=0.1, shape=(8, 8, 8))
    assert extract_mesh(np.zeros(grid.shape), grid) is None
    with pytest.raises(ShapeError):
        extract_mesh(np.zeros((4, 4, 4)), grid)
    with pytest.raises(ParameterError):
        MeshConfig(decimate=0.0)


def test_upsampled_sphere_is_closer_to_the_analytic_sphere_and_one_piece():
    import numpy as np

    from semvol_cli.volume.grid import VoxelGrid
    from semvol_cli.volume.mesh import MeshConfig, extract_mesh, upsample_volume

    n, s = 16, 0.1
    grid = VoxelGrid(origin=np.array([0.05, 0.05, 0.05]), voxel_size=s, shape=(n, n, n))
    c = (np.arange(n) + 0.5) * s
    z, y, x = np.meshgrid(c, c, c, indexing="ij")
    r = 0.5
    d = np.sqrt((x - 0.8) ** 2 + (y - 0.8) ** 2 + (z - 0.8) ** 2)
    vol = (d < r).astype(np.float32)  # a binary ball: the coarse surface is a staircase
    vol[1:3, 1:3, 1:3] = 1.0  # a floater
    fine, fgrid = upsample_volume(vol, grid, 2)
    assert fine.shape == (32, 32, 32) and abs(fgrid.voxel_size - 0.05) < 1e-12
    # the cube's edges do not move: first voxel centre half a fine voxel from the cube's corner
    np.testing.assert_allclose(fgrid.origin, grid.origin - s / 2 + s / 4)
    true_v = 4 / 3 * np.pi * r**3
    coarse = extract_mesh(vol, grid, MeshConfig(largest=True))
    one = extract_mesh(vol, grid, MeshConfig(upsample=2, largest=True, smooth_iterations=10))
    assert len(extract_mesh(vol, grid, MeshConfig(upsample=2)).split(only_watertight=False)) == 2
    assert len(one.split(only_watertight=False)) == 1 and one.is_watertight
    assert abs(one.volume - true_v) / true_v < 0.05 and abs(coarse.volume - true_v) / true_v < 0.05
    # finer and closer to the sphere, vertex by vertex
    assert len(one.vertices) > 3 * len(coarse.vertices)

    def radial_error(m):
        return np.abs(np.linalg.norm(m.vertices - 0.8, axis=1) - r).mean()

    assert radial_error(one) < radial_error(coarse)
    np.testing.assert_allclose(one.centroid, [0.8, 0.8, 0.8], atol=0.01)


def _reference_marching_cubes(vol: np.ndarray, grid: VoxelGrid, level: float = 0.5):
    """Marching cubes over the whole volume padded by one voxel of zeros (extract_mesh before the crop)."""
    from skimage.measure import marching_cubes

    s = grid.voxel_size
    verts, faces, _, _ = marching_cubes(np.pad(vol, 1), level=level, spacing=(s, s, s), allow_degenerate=False)
    return verts[:, ::-1].astype(np.float64) - s + grid.origin, faces


@pytest.mark.parametrize("centre", [(0.1, -0.2, 0.0), (0.95, 0.0, -0.95)])  # inside; touching two faces
def test_marching_cubes_on_the_occupied_box_finds_the_whole_volumes_triangles(centre):
    import trimesh

    from semvol_cli.volume.mesh import occupied_box

    grid = GridConfig(size_m=2.2, resolution=48).grid_at(np.zeros(3))
    vol = sphere_volume(grid, centre, 0.4)
    box, start = occupied_box(vol, 0.5)
    assert box.shape < vol.shape and np.all(np.asarray(start) >= 0)
    assert box[1, 1, 1] == vol[start]
    verts, faces = _reference_marching_cubes(vol, grid)
    ref = trimesh.Trimesh(vertices=verts, faces=faces, process=True)
    mesh = extract_mesh(vol, grid)
    # the same triangles in the same order, the vertices to float32 rounding of the old offsets
    assert len(mesh.vertices) == len(ref.vertices) and np.array_equal(mesh.faces, ref.faces)
    np.testing.assert_allclose(mesh.vertices, ref.vertices, atol=1e-6)


def test_encloses_negative_volume_is_trimeshs_watertight_and_volume_sign():
    import trimesh

    from semvol_cli.volume.mesh import encloses_negative_volume

    ball = trimesh.creation.icosphere(subdivisions=2)
    v, f = np.asarray(ball.vertices), np.asarray(ball.faces)
    assert ball.is_watertight and ball.volume > 0 and not encloses_negative_volume(v, f)
    assert encloses_negative_volume(v, f[:, ::-1])  # the triangles turned inwards
    assert not encloses_negative_volume(v, f[1:, ::-1])  # open: no sign
    assert not encloses_negative_volume(v, f[:0])


def test_vertices_are_merged_as_trimesh_merges_them():
    import trimesh

    from semvol_cli.volume.mesh import _merged

    rng = np.random.default_rng(3)
    vertices = rng.normal(size=(60, 3))
    vertices[40:50] = vertices[5:15] + 1e-10  # the same to 1e-8 m
    vertices[50:] = vertices[20:30]
    faces = rng.integers(0, 58, size=(80, 3))  # vertices 58, 59 unused
    merged, remapped = _merged(vertices, faces)
    ref = trimesh.Trimesh(vertices=vertices, faces=faces, process=True)
    assert len(merged) == len(ref.vertices) < 48
    np.testing.assert_array_equal(merged, ref.vertices)
    np.testing.assert_array_equal(remapped, ref.faces)
    same, kept = _merged(vertices[:40], faces[faces.max(axis=1) < 40])  # nothing to merge
    ref = trimesh.Trimesh(vertices=vertices[:40], faces=faces[faces.max(axis=1) < 40], process=True)
    np.testing.assert_array_equal(same, ref.vertices)
    np.testing.assert_array_equal(kept, ref.faces)


@pytest.mark.parametrize("volume", ["sphere", "levels"])
def test_the_surface_arrays_are_extract_meshs_mesh_without_trimesh(volume):
    from semvol_cli.errors import ParameterError
    from semvol_cli.volume.mesh import extract_surface

    grid = GridConfig(size_m=2.2, resolution=32).grid_at(np.zeros(3))
    vol = sphere_volume(grid, [0.2, 0.1, -0.3], 0.5)
    if volume == "levels":  # voxels exactly at the level: vertices on voxel centres, shared by several edges
        vol = np.round(vol * 2) / 2
    surface = extract_surface(vol, grid)
    mesh = extract_mesh(vol, grid)
    import trimesh

    ref = trimesh.Trimesh(*_reference_marching_cubes(vol, grid), process=True)  # the mesh before the fast path
    assert len(surface.vertices) == len(mesh.vertices) == len(ref.vertices)
    np.testing.assert_array_equal(surface.faces, mesh.faces)
    np.testing.assert_array_equal(np.sort(mesh.faces, axis=1), np.sort(ref.faces, axis=1))  # ref not yet outward
    np.testing.assert_allclose(surface.vertices, mesh.vertices, atol=1e-12)
    assert mesh.is_watertight and mesh.volume > 0  # outward
    with pytest.raises(ParameterError):
        extract_surface(vol, grid, MeshConfig(largest=True))
    assert extract_surface(np.zeros(grid.shape), grid) is None
