"""Joint rotations of the 26-joint skeleton fitted to joint positions (pure numpy/scipy), for BVH.

The skeleton is the body rig's hierarchy over the 26 joints (:data:`~semvol_cli.imaging.joint_sets.
BONES26`, root ``Hips``); its rest pose is the body model's (``BodyModel.default().rest_joints26``,
CONTRACT §4), with every bone scaled to its median length over the take so that the fitted skeleton
can reach the positions. In every frame, walking from the root:

* a joint with one child gets the smallest rotation that turns its bone, as its parent carries it,
  onto the measured direction (the twist about the bone is not observable from positions: it stays
  the parent's);
* a joint with several children (``Hips``: spine and both hips; ``Spine1``: neck and both clavicles)
  gets the rotation that best maps its rest child offsets onto the measured ones (Kabsch); those
  offsets are first made the take's: their median over the frames, in the joint's fitted frame;
* a joint whose position or children's are missing keeps its previous frame's local rotation
  (identity in the first frame), the root its previous position.

The five ``...End`` joints are the tips (BVH end sites) of their parents' bones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semvol_cli.errors import ConfigError, check_shape
from semvol_cli.geometry.joint_bounds import bone_lengths
from semvol_cli.imaging.joint_sets import BONES26
from semvol_cli.joints import JOINT_NAMES, N_JOINTS

__all__ = ["PARENTS", "SkeletonMotion", "fit_skeleton", "forward_kinematics"]

#: parent joint index of each of the 26 joints (-1: the root)
PARENTS: tuple[int, ...] = tuple(next((p for p, c in BONES26 if c == j), -1) for j in range(N_JOINTS))
_CHILDREN: tuple[tuple[int, ...], ...] = tuple(tuple(c for p, c in BONES26 if p == j) for j in range(N_JOINTS))
_ORDER = (0, *(c for _, c in BONES26))  # BONES26 lists every parent before its children


@dataclass(frozen=True, kw_only=True)
class SkeletonMotion:
    """A fitted skeleton and its motion.

    Attributes
    ----------
    offsets : (26, 3) ndarray
        Each joint's rest offset from its parent, metres (the root's: zeros).
    root : (T, 3) ndarray
        Root (``Hips``) position per frame, metres.
    local : (T, 26, 3, 3) ndarray
        Each joint's rotation relative to its parent (the root's: to the world); identity for the end
        joints, which have no bone of their own.
    """

    offsets: np.ndarray
    root: np.ndarray
    local: np.ndarray


def _minimal_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(3, 3) smallest rotation turning direction ``a`` onto direction ``b``."""
    a = a / np.linalg.norm(a)
    b = b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if c < -1 + 1e-9:  # opposite: half a turn about any axis perpendicular to a
        axis = np.cross(a, np.eye(3)[np.argmin(np.abs(a))])
        axis /= np.linalg.norm(axis)
        return 2 * np.outer(axis, axis) - np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


def _kabsch(rest: np.ndarray, measured: np.ndarray) -> np.ndarray:
    """(3, 3) rotation R minimising ``sum |R rest_i - measured_i|^2`` over the rows."""
    u, _, vt = np.linalg.svd(measured.T @ rest)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def _frame(x: np.ndarray, offsets: np.ndarray, previous: np.ndarray) -> np.ndarray:
    """Local rotations (26, 3, 3) of one frame's positions ``x`` (26, 3)."""
    local = previous.copy()
    world = np.zeros((N_JOINTS, 3, 3))
    for j in _ORDER:
        parent = world[PARENTS[j]] if PARENTS[j] >= 0 else np.eye(3)
        kids = [c for c in _CHILDREN[j] if np.isfinite(x[c]).all()]
        if kids and np.isfinite(x[j]).all() and len(kids) == len(_CHILDREN[j]):
            measured = x[kids] - x[j]
            carried = offsets[kids] @ parent.T
            if len(kids) == 1:
                g = _minimal_rotation(carried[0], measured[0]) @ parent
            else:
                g = _kabsch(offsets[kids], measured)
            local[j] = parent.T @ g
        world[j] = parent @ local[j]
    return local


def _take_shape(joints: np.ndarray, offsets: np.ndarray) -> None:
    """Replace, in place, the rest offsets of the children of every joint with several children by
    their median over the take in the joint's fitted frame (the rest pose's orientation, the take's
    hip and shoulder widths), so that those joints' children can be reached."""
    for j, kids in enumerate(_CHILDREN):
        if len(kids) < 2:
            continue
        ok = np.isfinite(joints[:, (j, *kids)]).all(axis=(1, 2))
        if not ok.any():
            continue
        seen = []
        for x in joints[ok]:
            measured = x[list(kids)] - x[j]
            seen.append(measured @ _kabsch(offsets[list(kids)], measured))
        offsets[list(kids)] = np.median(np.stack(seen), axis=0)


def fit_skeleton(joints: np.ndarray, rest: np.ndarray) -> SkeletonMotion:
    """Fit the skeleton's rotations to joint positions (module notes).

    Parameters
    ----------
    joints : (T, 26, 3) ndarray
        World metres; NaN where missing (fill gaps first for a smooth result).
    rest : (26, 3) ndarray
        The rest pose's joints, metres (its bone directions are kept, its lengths replaced by the
        take's medians where the take has the bone).

    Returns
    -------
    SkeletonMotion
    """
    joints = np.asarray(joints, dtype=np.float64)
    check_shape("joints", joints, (None, N_JOINTS, 3))
    rest = np.asarray(rest, dtype=np.float64)
    check_shape("rest", rest, (N_JOINTS, 3))
    if not np.isfinite(joints[:, 0]).all(axis=-1).any():
        raise ConfigError(f"no frame has the root joint {JOINT_NAMES[0]}: nothing to fit a skeleton to")
    offsets = np.zeros((N_JOINTS, 3))
    lengths = bone_lengths(joints, BONES26)
    for b, (p, c) in enumerate(BONES26):
        v = rest[c] - rest[p]
        known = lengths[np.isfinite(lengths[:, b]), b]
        offsets[c] = v if not known.size else v / np.linalg.norm(v) * float(np.median(known))
    _take_shape(joints, offsets)
    local = np.zeros((joints.shape[0], N_JOINTS, 3, 3))
    previous = np.broadcast_to(np.eye(3), (N_JOINTS, 3, 3))
    root = np.zeros((joints.shape[0], 3))
    last_root = joints[np.flatnonzero(np.isfinite(joints[:, 0]).all(-1))[0], 0]
    for t, x in enumerate(joints):
        local[t] = previous = _frame(x, offsets, previous)
        last_root = x[0] if np.isfinite(x[0]).all() else last_root
        root[t] = last_root
    return SkeletonMotion(offsets=offsets, root=root, local=local)


def forward_kinematics(motion: SkeletonMotion) -> np.ndarray:
    """(T, 26, 3) joint positions of a skeleton motion, metres."""
    t_count = motion.root.shape[0]
    pos = np.zeros((t_count, N_JOINTS, 3))
    world = np.zeros((t_count, N_JOINTS, 3, 3))
    for j in _ORDER:
        p = PARENTS[j]
        if p < 0:
            world[:, j] = motion.local[:, j]
            pos[:, j] = motion.root
        else:
            world[:, j] = world[:, p] @ motion.local[:, j]
            pos[:, j] = pos[:, p] + np.einsum("tij,j->ti", world[:, p], motion.offsets[j])
    return pos
