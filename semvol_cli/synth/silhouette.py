"""Silhouettes of a posed mesh, without rendering (pure numpy + OpenCV's polygon fill).

A training sample needs each camera's foreground mask, not its image: every triangle of the
posed body is projected (with the camera's lens distortion) and filled into the mask with
sub-pixel vertex positions. At the small working resolutions the PVH needs (a voxel a few
pixels wide) one call fills the 26 k triangles of the body in about a millisecond.
"""

from __future__ import annotations

import cv2
import numpy as np

from semvol_cli.errors import ShapeError
from semvol_cli.geometry.camera import Camera

__all__ = ["silhouette", "working_scale"]

#: fractional bits of the vertex positions given to cv2.fillPoly
_SHIFT = 3


def working_scale(camera: Camera, voxel_m: float, distance_m: float, *, px_per_voxel: float = 3.0) -> float:
    """Image scale (<= 1) at which a voxel ``voxel_m`` wide at ``distance_m`` spans ``px_per_voxel`` pixels."""
    footprint = float(camera.matrix[0, 0]) * voxel_m / max(distance_m, 0.3)
    return float(min(1.0, px_per_voxel / max(footprint, 1e-6)))


def silhouette(camera: Camera, vertices: np.ndarray, faces: np.ndarray, *, near: float = 0.05) -> np.ndarray:
    """Binary foreground mask of a triangle mesh seen by ``camera``.

    Parameters
    ----------
    camera : Camera
        Its ``size`` is the mask's size.
    vertices : (V, 3) ndarray
        World positions, metres.
    faces : (F, 3) int ndarray
        Triangles.
    near : float
        Triangles with a vertex closer than this to the camera plane (metres) are skipped.

    Returns
    -------
    (H, W) uint8 ndarray
        1 where a triangle covers the pixel centre, else 0.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ShapeError(f"silhouette: expected vertices (V, 3) and faces (F, 3), got {v.shape} and {f.shape}")
    w, h = camera.size
    mask = np.zeros((h, w), dtype=np.uint8)
    pix, depth = camera.project(v)
    keep = (depth[f] > near).all(axis=1)
    tri = pix[f[keep]]
    # triangles wholly outside the image are dropped (OpenCV clips the rest)
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    inside = (hi[:, 0] >= -1) & (lo[:, 0] <= w) & (hi[:, 1] >= -1) & (lo[:, 1] <= h)
    tri = tri[inside]
    if len(tri):
        pts = np.round(np.clip(tri, -4 * max(w, h), 4 * max(w, h)) * (1 << _SHIFT)).astype(np.int32)
        cv2.fillPoly(mask, list(pts), 1, lineType=cv2.LINE_8, shift=_SHIFT)
    return mask


def proxy_mesh(vertices: np.ndarray, faces: np.ndarray, *, cell_m: float = 0.025) -> tuple[np.ndarray, np.ndarray]:
    """A coarse stand-in of a mesh for its silhouettes: one vertex per ``cell_m`` cell.

    Vertices are clustered on a cubic lattice of the rest pose and each cluster is represented by
    one of its own vertices (so that the proxy is skinned with that vertex's weights); faces that
    collapse are dropped. At 2.5 cm the body's 26.8 k triangles become about 5 k, and its
    silhouettes move by less than the cell, a third of a 32³ voxel over 2.2 m.

    Parameters
    ----------
    vertices : (V, 3) ndarray
        Rest positions, metres.
    faces : (F, 3) int ndarray
    cell_m : float
        Lattice cell edge, metres.

    Returns
    -------
    index : (K,) int ndarray
        The representative vertices (indices into ``vertices``).
    faces : (F', 3) int ndarray
        Triangles over ``index`` (indices into it).
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
        raise ShapeError(f"proxy_mesh: expected vertices (V, 3) and faces (F, 3), got {v.shape} and {f.shape}")
    key = np.floor((v - v.min(axis=0)) / cell_m).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    nf = inv.reshape(-1)[f]
    ok = (nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])
    return first.astype(np.int64), np.unique(np.sort(nf[ok], axis=1), axis=0)
