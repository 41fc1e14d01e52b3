"""Joint rotations of the 26-joint skeleton fitted to joint positions (pure numpy/scipy), for BVH.

The skeleton is the body rig's hierarchy over the 26 joints (:data:`~semvol_cli.joints.
BONES26`, root ``Hips``), with one joint added where a joint has several children: ``LeftUpLegRoot``
and ``RightUpLegRoot`` at ``Hips`` (the rig's ``LHipJoint``/``RHipJoint``), ``LeftShoulderRoot`` and
``RightShoulderRoot`` at ``Spine1``, each of no length and carrying the bone to its side's joint, so
that the hips and clavicles turn on their own, as the rig's do (the 26 joints alone would tie them
to the spine, which detectors do not: 45-59 mm off at the legs on the Pose2Sim take). Its rest pose
is the body model's (``BodyModel.default().rest_joints26``, CONTRACT §4), with every bone scaled to
its median length over the take. In every frame, walking from the root:

* a joint gets the smallest rotation that turns its bone, as its parent carries it, onto the
  measured direction (the twist about the bone is not observable from positions: it stays the
  parent's); ``Hips`` and ``Spine1`` are also turned about their bone so that the line from their
  right to their left child (hips, clavicles) is kept as nearly as that allows;
* a joint whose position or child's is missing keeps its previous frame's local rotation
  (identity in the first frame), the root its previous position.

So the fitted joints are the measured ones wherever the bone lengths are; the five ``...End``
joints are the tips (BVH end sites) of their parents' bones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semvol_cli.errors import NoSubjectError, check_shape
from semvol_cli.geometry.joint_bounds import bone_lengths
from semvol_cli.joints import BONES26, JOINT_NAMES, N_JOINTS

__all__ = ["SKELETON_NAMES", "SKELETON_PARENTS", "SkeletonMotion", "fit_skeleton", "forward_kinematics",
           "global_rotations"]

#: the roots inserted at a joint with several children: (name, joint it sits at, child it carries)
_ROOTS = (("LeftUpLegRoot", "Hips", "LeftUpLeg"), ("RightUpLegRoot", "Hips", "RightUpLeg"),
          ("LeftShoulderRoot", "Spine1", "LeftShoulder"), ("RightShoulderRoot", "Spine1", "RightShoulder"))
#: the skeleton's joints: the 26 (CONTRACT §4 order), then the 4 roots
SKELETON_NAMES: tuple[str, ...] = JOINT_NAMES + tuple(r[0] for r in _ROOTS)
_AT = {N_JOINTS + i: JOINT_NAMES.index(at) for i, (_, at, _) in enumerate(_ROOTS)}
_CARRIES = {JOINT_NAMES.index(child): N_JOINTS + i for i, (_, _, child) in enumerate(_ROOTS)}
#: parent of each skeleton joint (-1: the root)
SKELETON_PARENTS: tuple[int, ...] = tuple(
    _CARRIES.get(j, next((p for p, c in BONES26 if c == j), -1)) if j < N_JOINTS else _AT[j]
    for j in range(len(SKELETON_NAMES)))
#: a joint whose own rotation is also turned so that the line from its right to its left child is kept
_SIDES = {JOINT_NAMES.index("Hips"): ("LeftUpLeg", "RightUpLeg"), JOINT_NAMES.index("Spine1"): ("LeftShoulder",
                                                                                                 "RightShoulder")}
_CHILDREN = tuple(tuple(c for c, p in enumerate(SKELETON_PARENTS) if p == j) for j in range(len(SKELETON_NAMES)))
def _order() -> tuple[int, ...]:
    out, todo = [], [0]
    while todo:
        j = todo.pop(0)
        out.append(j)
        todo += list(_CHILDREN[j])
    return tuple(out)


_ORDER = _order()


@dataclass(frozen=True, kw_only=True)
class SkeletonMotion:
    """A fitted skeleton and its motion, over :data:`SKELETON_NAMES` (``J`` = 30 joints).

    Attributes
    ----------
    offsets : (J, 3) ndarray
        Each joint's rest offset from its parent, metres (the root's and the 4 roots': zeros).
    root : (T, 3) ndarray
        Root (``Hips``) position per frame, metres.
    local : (T, J, 3, 3) ndarray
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


def _triad(rest: tuple[np.ndarray, np.ndarray], measured: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """(3, 3) rotation turning ``rest[0]`` onto ``measured[0]`` exactly and ``rest[1]`` as nearly onto
    ``measured[1]`` as that allows."""
    def frame(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        a = a / np.linalg.norm(a)
        b = b - (b @ a) * a
        b = b / np.linalg.norm(b)
        return np.stack([a, b, np.cross(a, b)], axis=1)

    return frame(*measured) @ frame(*rest).T


def _frame(x: np.ndarray, offsets: np.ndarray, sides: dict[int, np.ndarray], previous: np.ndarray) -> np.ndarray:
    """Local rotations (J, 3, 3) of one frame's skeleton positions ``x`` (J, 3)."""
    local = previous.copy()
    world = np.zeros_like(previous)
    for j in _ORDER:
        parent = world[SKELETON_PARENTS[j]] if SKELETON_PARENTS[j] >= 0 else np.eye(3)
        kid = next((c for c in _CHILDREN[j] if np.any(offsets[c])), None)
        if kid is not None and np.isfinite(x[[j, kid]]).all():
            carried = parent @ offsets[kid]
            g = _minimal_rotation(carried, x[kid] - x[j]) @ parent
            if j in sides:
                left, right = (JOINT_NAMES.index(n) for n in _SIDES[j])
                if np.isfinite(x[[left, right]]).all():
                    g = _triad((offsets[kid], sides[j]), (x[kid] - x[j], x[left] - x[right]))
            local[j] = parent.T @ g
        world[j] = parent @ local[j]
    return local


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
        raise NoSubjectError(f"no frame has the root joint {JOINT_NAMES[0]}: nothing to fit a skeleton to")
    n = len(SKELETON_NAMES)
    x = np.concatenate([joints, joints[:, [_AT[r] for r in range(N_JOINTS, n)]]], axis=1)
    offsets = np.zeros((n, 3))
    lengths = bone_lengths(joints, BONES26)
    for b, (p, c) in enumerate(BONES26):
        v = rest[c] - rest[p]
        known = lengths[np.isfinite(lengths[:, b]), b]
        offsets[c] = v if not known.size else v / np.linalg.norm(v) * float(np.median(known))
    sides = {j: rest[JOINT_NAMES.index(a)] - rest[JOINT_NAMES.index(b)] for j, (a, b) in _SIDES.items()}
    local = np.zeros((joints.shape[0], n, 3, 3))
    previous = np.broadcast_to(np.eye(3), (n, 3, 3))
    root = np.zeros((joints.shape[0], 3))
    last_root = joints[np.flatnonzero(np.isfinite(joints[:, 0]).all(-1))[0], 0]
    for t, xt in enumerate(x):
        local[t] = previous = _frame(xt, offsets, sides, previous)
        last_root = xt[0] if np.isfinite(xt[0]).all() else last_root
        root[t] = last_root
    return SkeletonMotion(offsets=offsets, root=root, local=local)


def global_rotations(motion: SkeletonMotion) -> np.ndarray:
    """(T, J, 3, 3) each skeleton joint's rotation from the rest pose in the world (the product of the
    local rotations from the root): it carries the rest offsets of the joint's children."""
    t_count, n = motion.local.shape[:2]
    world = np.zeros((t_count, n, 3, 3))
    for j in _ORDER:
        p = SKELETON_PARENTS[j]
        world[:, j] = motion.local[:, j] if p < 0 else world[:, p] @ motion.local[:, j]
    return world


def forward_kinematics(motion: SkeletonMotion) -> np.ndarray:
    """(T, J, 3) skeleton joint positions of a motion, metres (the 26 joints first)."""
    world = global_rotations(motion)
    pos = np.zeros(world.shape[:3])
    for j in _ORDER:
        p = SKELETON_PARENTS[j]
        pos[:, j] = motion.root if p < 0 else pos[:, p] + np.einsum("tij,j->ti", world[:, p], motion.offsets[j])
    return pos
