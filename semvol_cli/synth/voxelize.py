"""True occupancy of a closed triangle mesh on a voxel grid (pure numpy).

A voxel centre is inside a closed mesh when a ray from it crosses the surface an odd number of
times. semvol casts the rays along +z for whole voxel columns at once: every triangle is
intersected with the vertical lines through the voxel centres its xy footprint covers, and the
parity of the crossings below each voxel centre is accumulated up the column. Exact for
watertight meshes (the body mesh is one), at any resolution.
"""

from __future__ import annotations

import numpy as np

from semvol_cli.errors import ShapeError
from semvol_cli.volume.grid import VoxelGrid

__all__ = ["voxelize_mesh"]


def voxelize_mesh(vertices: np.ndarray, faces: np.ndarray, grid: VoxelGrid, *, supersample: int = 1) -> np.ndarray:
    """Occupancy of a closed mesh at the voxel centres of a grid.

    Parameters
    ----------
    vertices : (V, 3) ndarray
        World positions in metres.
    faces : (F, 3) int ndarray
        Triangles (orientation does not matter).
    grid : VoxelGrid
    supersample : int
        Evaluate ``supersample**3`` points per voxel and return the fraction inside (1: the
        voxel centre only, a boolean field).

    Returns
    -------
    (nz, ny, nx) float32 ndarray
        1 inside, 0 outside (fractions with ``supersample > 1``).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ShapeError(f"voxelize: expected vertices (V, 3) and faces (F, 3), got {v.shape} and {f.shape}")
    n = int(supersample)
    if n < 1:
        raise ShapeError("supersample must be >= 1")
    s = grid.voxel_size / n
    nz, ny, nx = grid.shape
    origin = grid.origin - (n - 1) / 2.0 * s
    fine = _parity_voxelize(v, f, origin, s, (nz * n, ny * n, nx * n))
    if n == 1:
        return fine.astype(np.float32)
    return fine.reshape(nz, n, ny, n, nx, n).mean(axis=(1, 3, 5), dtype=np.float32)


def _parity_voxelize(v: np.ndarray, f: np.ndarray, origin: np.ndarray, s: float,
                     shape: tuple[int, int, int]) -> np.ndarray:
    nz, ny, nx = shape
    # a tiny irrational shift of the columns keeps them off mesh edges and vertices
    eps = s * 1e-7 * np.array([np.sqrt(2.0), np.sqrt(3.0)])
    p = (v[:, :2] - origin[:2] - eps) / s  # column coordinates: column (i, j) at (i, j)
    z = (v[:, 2] - origin[2]) / s
    a, b, c = p[f[:, 0]], p[f[:, 1]], p[f[:, 2]]
    za, zb, zc = z[f[:, 0]], z[f[:, 1]], z[f[:, 2]]
    lo = np.ceil(np.minimum(np.minimum(a, b), c)).astype(np.int64)
    hi = np.floor(np.maximum(np.maximum(a, b), c)).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, np.array([nx - 1, ny - 1]))
    span = hi - lo + 1
    keep = (span > 0).all(axis=1)
    area = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    keep &= np.abs(area) > 1e-15  # vertical triangles are crossed by no column
    idx = np.flatnonzero(keep)
    counts = np.zeros((nz + 1) * ny * nx, dtype=np.int32)
    if idx.size:
        max_span = span[idx].max(axis=0)
        for dj in range(int(max_span[1])):
            for di in range(int(max_span[0])):
                sel = idx[(span[idx, 0] > di) & (span[idx, 1] > dj)]
                if sel.size == 0:
                    continue
                qi = lo[sel, 0] + di
                qj = lo[sel, 1] + dj
                q = np.stack([qi, qj], axis=1).astype(np.float64)
                w0 = _edge(b[sel], c[sel], q)
                w1 = _edge(c[sel], a[sel], q)
                w2 = _edge(a[sel], b[sel], q)
                ar = area[sel]
                inside = np.where(ar > 0, (w0 >= 0) & (w1 >= 0) & (w2 >= 0), (w0 <= 0) & (w1 <= 0) & (w2 <= 0))
                if not inside.any():
                    continue
                sel, qi, qj = sel[inside], qi[inside], qj[inside]
                w0, w1, w2, ar = w0[inside] / ar[inside], w1[inside] / ar[inside], w2[inside] / ar[inside], None
                zh = w0 * za[sel] + w1 * zb[sel] + w2 * zc[sel]
                # a crossing at height zh toggles every voxel centre above it: k >= ceil(zh)
                k0 = np.clip(np.ceil(zh), 0, nz).astype(np.int64)
                np.add.at(counts, (k0 * ny + qj) * nx + qi, 1)
    parity = np.cumsum(counts.reshape(nz + 1, ny, nx), axis=0)[:nz] & 1
    return parity.astype(bool)


def _edge(p0: np.ndarray, p1: np.ndarray, q: np.ndarray) -> np.ndarray:
    """2D edge function (cross product) of points q against the directed edges p0 -> p1."""
    return (p1[:, 0] - p0[:, 0]) * (q[:, 1] - p0[:, 1]) - (p1[:, 1] - p0[:, 1]) * (q[:, 0] - p0[:, 0])
