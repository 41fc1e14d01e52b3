"""Ground truth of a rendered take: which joints a camera sees, and the true occupancy volume.

Visibility of a joint in a camera (:func:`joint_visibility`): it projects inside the image, in
front of the camera, and the surface the z-buffer holds at its pixel does not hide it, i.e. there
is none, or it lies less than :data:`VISIBILITY_TOLERANCE_M` (0.12 m) in front of the joint, or
it belongs to the joint's own body part (skinned mostly to the joint's bone, its parent or its
children).  The last rule is needed because joints lie inside the body: the hip joint is 10-30 cm
behind the skin of the pelvis, so a pure depth test would call it hidden in most views.
"""

from __future__ import annotations

import numpy as np

from semvol_cli.geometry.camera import Camera
from semvol_cli.joints import JOINTS26, N_JOINTS
from semvol_cli.synth.raster import Fragments
from semvol_cli.synth.voxelize import voxelize_mesh
from semvol_cli.volume.grid import VoxelGrid

__all__ = ["VISIBILITY_TOLERANCE_M", "joint_adjacency", "joint_visibility", "occupancy_of"]

#: a surface at most this far in front of a joint (metres along the optical axis) does not hide it
VISIBILITY_TOLERANCE_M = 0.12


def joint_adjacency(bone_names: tuple[str, ...], parents: np.ndarray) -> np.ndarray:
    """(26, B) bool: the bones whose surface counts as a joint's own body part.

    A head joint (the head of bone ``b``) owns ``b``, its parent and its children; a tail joint
    (``...End``, the tail of ``b``) owns ``b`` and its children.
    """
    n = len(bone_names)
    out = np.zeros((N_JOINTS, n), dtype=bool)
    for j, (_, bone, end) in enumerate(JOINTS26):
        b = bone_names.index(bone)
        out[j, b] = True
        out[j, [c for c in range(n) if parents[c] == b]] = True
        if end == "head" and parents[b] >= 0:
            out[j, parents[b]] = True
    return out


def joint_visibility(camera: Camera, fragments: Fragments, joints: np.ndarray, *,
                     vertex_bones: np.ndarray | None = None, adjacency: np.ndarray | None = None,
                     tolerance: float = VISIBILITY_TOLERANCE_M) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project joints and decide which ones the camera sees (see the module notes).

    Parameters
    ----------
    camera : Camera
    fragments : Fragments
        The body as ``camera`` sees it (:func:`~semvol_cli.synth.raster.rasterize`).
    joints : (J, 3) ndarray
        World metres.
    vertex_bones : (V,) int ndarray, optional
        Bone carrying each vertex's largest skinning weight; with ``adjacency``, enables the
        own-body-part rule.
    adjacency : (J, B) bool ndarray, optional
        :func:`joint_adjacency`.
    tolerance : float
        Metres.

    Returns
    -------
    uv : (J, 2) float64 ndarray
        Pixel coordinates (lens distortion included).
    depth : (J,) float64 ndarray
        Metres along the optical axis.
    visible : (J,) bool ndarray
    """
    uv, depth = camera.project(np.asarray(joints, dtype=np.float64))
    inside = camera.in_image(uv, depth) & np.isfinite(uv).all(axis=1)
    h, w = fragments.shape
    x = np.clip(np.rint(np.nan_to_num(uv[:, 0])), 0, w - 1).astype(np.int64)
    y = np.clip(np.rint(np.nan_to_num(uv[:, 1])), 0, h - 1).astype(np.int64)
    zbuf = fragments.depth[y, x]
    face = fragments.face[y, x]
    visible = (face < 0) | (depth - zbuf <= tolerance)
    if vertex_bones is not None and adjacency is not None:
        hit = face >= 0
        tri = fragments.faces[face[hit]]
        corner = np.argmax(fragments.bary[y[hit], x[hit]], axis=1)
        bone = vertex_bones[tri[np.arange(tri.shape[0]), corner]]
        own = np.zeros(len(face), dtype=bool)
        own[hit] = adjacency[np.flatnonzero(hit), bone]
        visible |= own
    return uv, depth, visible & inside


def occupancy_of(vertices: np.ndarray, faces: np.ndarray, grid: VoxelGrid, *, supersample: int = 2) -> np.ndarray:
    """(nz, ny, nx) float32 fraction of each voxel inside a closed mesh.

    :func:`~semvol_cli.synth.voxelize.voxelize_mesh` on the smallest block of the grid's voxels
    that holds the mesh (the same voxel centres and samples), pasted into an empty volume: a body
    fills a few percent of a 2.2 m cube, so this is 10 times faster than voxelizing the cube.
    """
    v = np.asarray(vertices, dtype=np.float64)
    out = np.zeros(grid.shape, dtype=np.float32)
    s = grid.voxel_size
    lo = np.floor((v.min(axis=0) - grid.origin) / s).astype(np.int64) - 1  # (i, j, k)
    hi = np.ceil((v.max(axis=0) - grid.origin) / s).astype(np.int64) + 2
    shape_xyz = np.array(grid.shape[::-1])
    lo, hi = np.clip(lo, 0, shape_xyz), np.clip(hi, 0, shape_xyz)
    if np.any(hi <= lo):
        return out
    sub = VoxelGrid(origin=grid.origin + s * lo, voxel_size=s, shape=tuple((hi - lo)[::-1]))
    out[lo[2]:hi[2], lo[1]:hi[1], lo[0]:hi[0]] = voxelize_mesh(v, faces, sub, supersample=supersample)
    return out
