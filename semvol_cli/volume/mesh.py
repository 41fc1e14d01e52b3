"""Surface extraction from voxel volumes (marching cubes), smoothing and decimation.

Meshes are returned in world metres (CONTRACT §5) with outward-facing triangles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semvol_cli.errors import ParameterError, check_shape
from semvol_cli.volume.grid import VoxelGrid

__all__ = ["MAX_SMOOTH_ITERATIONS", "MAX_UPSAMPLE", "MeshConfig", "Surface", "decimate_clustering",
           "encloses_negative_volume", "extract_mesh", "extract_surface", "largest_piece", "needs_trimesh",
           "occupied_box", "upsample_volume"]


#: more Taubin passes than this take minutes per frame and flatten the body's detail
MAX_SMOOTH_ITERATIONS = 1000
#: finest resampling of a volume before marching cubes (4 x 64³ = 256³ voxels per frame)
MAX_UPSAMPLE = 4


def upsample_volume(volume: np.ndarray, grid: VoxelGrid, factor: int) -> tuple[np.ndarray, VoxelGrid]:
    """A volume resampled ``factor`` times finer, trilinearly, on the same cube.

    Parameters
    ----------
    volume : (nz, ny, nx) ndarray
    grid : VoxelGrid
        Its placement.
    factor : int

    Returns
    -------
    volume : (f nz, f ny, f nx) float32 ndarray
    grid : VoxelGrid
        Voxels of ``voxel_size / factor`` filling the same cube (its edges unchanged).
    """
    import torch

    check_shape("volume", volume, grid.shape)
    if factor == 1:
        return np.asarray(volume, dtype=np.float32), grid
    # zero voxels around the cube, then cell-centred trilinear resampling (fine voxel i sits at coarse
    # coordinate (i + 1/2) / f - 1/2), then the fine voxels of the cube itself
    padded = np.pad(np.asarray(volume, dtype=np.float32), 1)
    t = torch.from_numpy(padded)[None, None]
    up = torch.nn.functional.interpolate(t, scale_factor=factor, mode="trilinear", align_corners=False)[0, 0]
    fine = up[factor:-factor, factor:-factor, factor:-factor].numpy()
    s = grid.voxel_size
    origin = np.asarray(grid.origin) - s / 2 + s / (2 * factor)
    return fine.astype(np.float32), VoxelGrid(origin=origin, voxel_size=s / factor,
                                              shape=tuple(n * factor for n in grid.shape))


def occupied_box(volume: np.ndarray, level: float) -> tuple[np.ndarray, tuple[int, int, int]]:
    """The part of a volume that marching cubes at ``level`` needs, padded with zeros.

    A cube of voxels yields triangles only if one of its corners is above ``level``; the box of
    those voxels, one voxel wider on each side (zeros beyond the volume's edge, which close a
    surface touching it), holds every such cube, so marching cubes over it finds the same triangles,
    in the same order, as over the whole volume padded by one voxel.

    Parameters
    ----------
    volume : (nz, ny, nx) float32 ndarray
        With at least one voxel above ``level``.
    level : float

    Returns
    -------
    box : (mz, my, mx) float32 ndarray
        The occupied voxels and a border of one voxel.
    start : (3,) tuple of int
        The index (z, y, x) in ``volume`` of ``box[1, 1, 1]``, the first occupied voxel along each
        axis (``box[0, 0, 0]`` lies one voxel before it).
    """
    above = volume > level
    lo, hi = [], []
    for axis in range(3):
        hit = np.flatnonzero(above.any(axis=tuple(k for k in range(3) if k != axis)))
        lo.append(int(hit[0]))
        hi.append(int(hit[-1]) + 1)
    # one voxel of the volume around the occupied ones where there is one, zeros beyond it
    inner = tuple(slice(max(a - 1, 0), min(b + 1, n)) for a, b, n in zip(lo, hi, volume.shape, strict=True))
    box = np.zeros(tuple(b - a + 2 for a, b in zip(lo, hi, strict=True)), dtype=np.float32)
    at = tuple(slice(sl.start - a + 1, sl.stop - a + 1) for sl, a in zip(inner, lo, strict=True))
    box[at] = volume[inner]
    return box, (lo[0], lo[1], lo[2])


def encloses_negative_volume(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether a triangle mesh is closed (every edge in exactly two triangles, trimesh's
    ``is_watertight``) and its triangles face inwards (its signed volume is negative).

    Parameters
    ----------
    vertices : (V, 3) ndarray
    faces : (F, 3) int ndarray

    Returns
    -------
    bool
        False for an open mesh (its volume has no sign) or one without triangles.
    """
    if len(faces) == 0:
        return False
    start, end = faces.astype(np.int64).ravel(), faces[:, [1, 2, 0]].astype(np.int64).ravel()
    keys = np.sort(np.minimum(start, end) * (int(start.max()) + 1) + np.maximum(start, end))  # undirected edges
    # every edge exactly twice: sorted, the keys pair up, and no pair's key is the next pair's
    if len(keys) % 2 or np.any(keys[0::2] != keys[1::2]) or np.any(keys[1:-1:2] == keys[2::2]):
        return False
    a, b, c = (vertices[faces[:, k]].T for k in range(3))  # each (3, F)
    # six times the signed volume: the sum of a . (b x c) over the triangles
    six = a[0] * (b[1] * c[2] - b[2] * c[1]) + a[1] * (b[2] * c[0] - b[0] * c[2]) + a[2] * (b[0] * c[1] - b[1] * c[0])
    return float(six.sum()) < 0.0


def largest_piece(mesh):
    """The connected piece of ``mesh`` that encloses the most volume (or has the most faces)."""
    pieces = mesh.split(only_watertight=False)
    if len(pieces) <= 1:
        return mesh
    return max(pieces, key=lambda m: (abs(m.volume) if m.is_watertight else 0.0, len(m.faces)))


@dataclass(frozen=True, kw_only=True)
class MeshConfig:
    """Options of surface extraction.

    Parameters
    ----------
    level : float
        Iso-level of the occupancy probability, in (0, 1) (0.5 by default).
    smooth_iterations : int
        Taubin smoothing passes (0 = none, at most :data:`MAX_SMOOTH_ITERATIONS`); Taubin
        smoothing does not shrink the volume.
    decimate : float
        Fraction of triangles to keep (1.0 = all), by vertex clustering.
    upsample : int
        Resample the volume this many times finer (trilinear, voxel centres kept in place) before
        marching cubes: 2 turns a 32³ volume over 2.2 m into a 64³ one of 34 mm voxels, a smoother
        surface without the staircase of the coarse voxels.
    largest : bool
        Keep only the largest connected piece (by volume): one body, without floaters.
    """

    level: float = 0.5
    smooth_iterations: int = 0
    decimate: float = 1.0
    upsample: int = 1
    largest: bool = False

    def __post_init__(self) -> None:
        if not (np.isfinite(self.level) and 0.0 < self.level < 1.0):
            raise ParameterError(f"level={self.level}: the iso-level of a probability; give a number in (0, 1) "
                                 "(0.5 by default)", "level")
        if not 0 <= self.smooth_iterations <= MAX_SMOOTH_ITERATIONS:
            raise ParameterError(f"smooth_iterations={self.smooth_iterations}: give 0 (no smoothing) to "
                                 f"{MAX_SMOOTH_ITERATIONS} Taubin iterations (10-50 are typical)", "smooth_iterations")
        if not 0.0 < self.decimate <= 1.0:
            raise ParameterError(f"decimate={self.decimate}: give the fraction of faces to keep, in (0, 1]",
                                 "decimate")
        if not 1 <= self.upsample <= MAX_UPSAMPLE:
            raise ParameterError(f"upsample={self.upsample}: give 1 (none) to {MAX_UPSAMPLE}", "upsample")

    def to_dict(self) -> dict[str, float | int]:
        return {"level": self.level, "smooth_iterations": self.smooth_iterations,
                "decimate": self.decimate, "upsample": self.upsample, "largest": self.largest}


@dataclass(frozen=True, kw_only=True)
class Surface:
    """A triangle mesh as arrays: what :func:`extract_surface` returns (no trimesh object).

    Parameters
    ----------
    vertices : (V, 3) float64 ndarray
        World metres.
    faces : (F, 3) int64 ndarray
        Vertex indices, counted from 0, outward-facing where the mesh is closed.
    """

    vertices: np.ndarray
    faces: np.ndarray


def needs_trimesh(config: MeshConfig) -> bool:
    """Whether ``config`` asks for more than marching cubes (the largest piece, smoothing, decimation):
    then only :func:`extract_mesh` makes the mesh; otherwise :func:`extract_surface` makes the same one."""
    return config.largest or config.smooth_iterations > 0 or config.decimate < 1.0


def _merged(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The vertices at the same position to 1e-8 m made one, as ``trimesh.Trimesh(process=True)`` makes
    them: first occurrences kept in order, vertices no face uses left out."""
    used = np.zeros(len(vertices), dtype=bool)
    used[faces] = True
    keys = np.round(vertices[used] * 10**8).astype(np.int64)
    ordered = keys[np.lexsort(keys.T[::-1])]
    if not np.any(np.all(ordered[1:] == ordered[:-1], axis=1)):  # marching cubes' usual case: none to merge
        index = np.cumsum(used) - 1
        return vertices[used], index[faces]
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    order = first.argsort()
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    index = np.zeros(len(vertices), dtype=np.int64)
    index[used] = rank[inverse.reshape(-1)]
    return vertices[np.flatnonzero(used)[first[order]]], index[faces]


def extract_surface(volume: np.ndarray, grid: VoxelGrid, config: MeshConfig | None = None) -> Surface | None:
    """:func:`extract_mesh` without trimesh, for a ``config`` that :func:`needs_trimesh` does not.

    The same vertices (merged as trimesh merges them) and triangles (outward-facing where the mesh is
    closed), as arrays: no trimesh import (0.3 s) and no mesh object to build.

    Parameters
    ----------
    volume : (nz, ny, nx) ndarray
    grid : VoxelGrid
    config : MeshConfig, optional
        Of ``level`` and ``upsample`` only.

    Returns
    -------
    Surface or None
        None when the level is never crossed.
    """
    from skimage.measure import marching_cubes

    config = config or MeshConfig()
    if needs_trimesh(config):
        raise ParameterError("extract_surface makes no largest piece, smoothing or decimation: use extract_mesh",
                             "config")
    check_shape("volume", volume, grid.shape)
    volume, grid = upsample_volume(volume, grid, config.upsample)
    volume = np.asarray(volume, dtype=np.float32)
    # the zeros of the padding are part of the range (NaN anywhere: nothing to mesh)
    if not (min(float(volume.min()), 0.0) < config.level < max(float(volume.max()), 0.0)):
        return None
    vol, start = occupied_box(volume, config.level)
    s = grid.voxel_size
    verts, faces, _normals, _ = marching_cubes(vol, level=config.level, spacing=(s, s, s),
                                               allow_degenerate=False)
    # (z, y, x) -> world (x, y, z), from the box's first voxel (one before the occupied ones)
    world = verts[:, ::-1] + s * (np.asarray(start[::-1], dtype=np.float64) - 1) + grid.origin
    vertices, faces = _merged(world, np.asarray(faces, dtype=np.int64))
    if encloses_negative_volume(vertices, faces):
        faces = np.ascontiguousarray(faces[:, ::-1])  # outward-facing triangles
    return Surface(vertices=vertices, faces=faces)


def extract_mesh(volume: np.ndarray, grid: VoxelGrid, config: MeshConfig | None = None):
    """Marching-cubes surface of a volume at an iso-level, in world metres.

    The volume is padded by one voxel of zeros so that the surface is closed where the subject
    touches the grid boundary; marching cubes runs over the occupied box only (:func:`occupied_box`).

    Parameters
    ----------
    volume : (nz, ny, nx) ndarray
        Scalar field, e.g. occupancy probability.
    grid : VoxelGrid
        Placement of the volume in the world.
    config : MeshConfig, optional

    Returns
    -------
    trimesh.Trimesh or None
        None when the level is never crossed (nothing to mesh).
    """
    import trimesh

    config = config or MeshConfig()
    plain = MeshConfig(level=config.level, upsample=config.upsample)
    surface = extract_surface(volume, grid, plain)
    if surface is None:
        return None
    if not config.largest:  # extract_surface's mesh, outward already
        return _finished(trimesh.Trimesh(vertices=surface.vertices, faces=surface.faces, process=False), config)
    mesh = largest_piece(trimesh.Trimesh(vertices=surface.vertices, faces=surface.faces, process=False))
    if encloses_negative_volume(np.asarray(mesh.vertices), np.asarray(mesh.faces)):
        mesh.invert()  # outward-facing triangles
    return _finished(mesh, config)


def _finished(mesh, config: MeshConfig):
    """``mesh`` smoothed and decimated as ``config`` says."""
    import trimesh

    if config.smooth_iterations:
        trimesh.smoothing.filter_taubin(mesh, iterations=config.smooth_iterations)
    if config.decimate < 1.0:
        mesh = decimate_clustering(mesh, config.decimate)
    return mesh


def decimate_clustering(mesh, keep: float):
    """Decimate a mesh by vertex clustering to about ``keep`` of its faces.

    Vertices are merged per cubic cell (the cell size found by bisection) at the mean of their
    positions; faces that collapse are dropped. Fast and robust, if less faithful than quadric
    decimation.

    Parameters
    ----------
    mesh : trimesh.Trimesh
    keep : float
        Target fraction of faces, in (0, 1].

    Returns
    -------
    trimesh.Trimesh
    """
    import trimesh

    if keep >= 1.0 or len(mesh.faces) == 0:
        return mesh
    target = max(int(len(mesh.faces) * keep), 4)
    v = np.asarray(mesh.vertices)
    f = np.asarray(mesh.faces)
    edge = float(np.mean(np.linalg.norm(v[f[:, 0]] - v[f[:, 1]], axis=1)))

    def cluster(cell: float):
        key = np.floor((v - v.min(axis=0)) / cell).astype(np.int64)
        _, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        n = int(inv.max()) + 1
        counts = np.bincount(inv, minlength=n).astype(np.float64)
        pos = np.stack([np.bincount(inv, weights=v[:, a], minlength=n) for a in range(3)], 1) / counts[:, None]
        nf = inv[f]
        ok = (nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])
        return pos, nf[ok]

    lo, hi = edge * 0.5, edge * 20.0
    best = cluster(lo)
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        pos, nf = cluster(mid)
        if len(nf) > target:
            lo = mid
        else:
            hi = mid
            best = (pos, nf)
    pos, nf = best
    out = trimesh.Trimesh(vertices=pos, faces=nf, process=True)
    out.update_faces(out.unique_faces())
    out.remove_unreferenced_vertices()
    return out
