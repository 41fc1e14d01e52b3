"""BVH export of a fitted 26-joint skeleton (:mod:`semvol_cli.geometry.skeleton_fit`), written by the
maintained ``bvhio`` library.

The file is Y up like most BVH files and Blender's BVH importer's default: a world point ``(x, y, z)``
(Z up) is written ``(y, z, x)``, as the TRC files are (:func:`~semvol_cli.io.trc.zup_to_trc`); units are
metres. The root ``Hips`` has 6 channels (position, then rotation), every other joint 3 rotation
channels, ``Zrotation Xrotation Yrotation`` (intrinsic, the order most BVH readers expect); the five
``...End`` joints are end sites, and the 4 roots of the hips and clavicles
(:data:`~semvol_cli.geometry.skeleton_fit.SKELETON_NAMES`) are joints of no length.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

with warnings.catch_warnings():  # bvhio imports PyGLM as `glm`, which PyGLM now says is deprecated
    warnings.filterwarnings("ignore", "Importing PyGLM", PendingDeprecationWarning)
    import bvhio
    from pyglm import glm
    from SpatialTransform import Pose

from semvol_cli.geometry.skeleton_fit import SKELETON_NAMES, SKELETON_PARENTS, SkeletonMotion
from semvol_cli.io.atomic import atomic_file

__all__ = ["ZUP_TO_YUP", "bvhio", "write_skeleton_bvh"]

#: the rotation taking semvol's Z-up world to the BVH's Y-up frame: (x, y, z) -> (y, z, x)
ZUP_TO_YUP = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
_ROTATIONS = ["Zrotation", "Xrotation", "Yrotation"]


def _build(j: int, motion: SkeletonMotion, quats: np.ndarray, root: np.ndarray) -> bvhio.BvhJoint:
    joint = bvhio.BvhJoint(SKELETON_NAMES[j], glm.vec3(*(ZUP_TO_YUP @ motion.offsets[j])))
    is_root = SKELETON_PARENTS[j] < 0
    joint.Channels = (["Xposition", "Yposition", "Zposition"] if is_root else []) + _ROTATIONS
    for t in range(quats.shape[0]):
        x, y, z, w = quats[t, j]
        joint.Keyframes.append(Pose(glm.vec3(*root[t]) if is_root else None, glm.quat(w, x, y, z)))
    children = [c for c, p in enumerate(SKELETON_PARENTS) if p == j]
    for c in children:
        if c in SKELETON_PARENTS:
            joint.Children.append(_build(c, motion, quats, root))
        else:
            joint.EndSite = glm.vec3(*(ZUP_TO_YUP @ motion.offsets[c]))
    return joint


def write_skeleton_bvh(path: Path, motion: SkeletonMotion, *, fps: float, precision: int = 6) -> None:
    """Write ``motion`` as a BVH file (atomically).

    Parameters
    ----------
    path : Path
    motion : SkeletonMotion
        Z-up world, metres.
    fps : float
        Frames per second (``Frame Time`` is its inverse).
    """
    t_count = motion.root.shape[0]
    local = ZUP_TO_YUP @ motion.local.reshape(-1, 3, 3) @ ZUP_TO_YUP.T
    quats = Rotation.from_matrix(local).as_quat().reshape(t_count, len(SKELETON_NAMES), 4)
    root = motion.root @ ZUP_TO_YUP.T
    container = bvhio.BvhContainer(_build(0, motion, quats, root), t_count, 1.0 / fps)
    with atomic_file(Path(path)) as tmp:
        bvhio.writeBvh(str(tmp), container, precision)
