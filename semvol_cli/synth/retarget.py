"""Retarget a motion clip onto the body rig (pure numpy).

A clip (:class:`semvol_cli.synth.motion.MotionClip` or anything with the same fields) gives, in
metres with Z up, the BVH rest skeleton (``rest_heads``, ``rest_tails``, (B, 3)), the posed bone
ends (``heads``, ``tails``, (T, B, 3)) and ``rotations`` (T, B, 3, 3): the world rotation of each
bone from its BVH rest world orientation, so ``tails - heads = rotations @ (rest_tails -
rest_heads)``.  Bones are matched by name (the 31 rig names; ``LFingers`` / ``LeftHandIndex1``
and the right-hand twins are accepted for ``LeftHandFinger1`` / ``RightHandFinger1``).

Method (``docs/body.md``):

1. **Facing**: ``Y``, the rotation about +Z taking the rig's rest forward onto the clip's rest
   forward (forward = left x up, left = right hip -> left hip).
2. **Rest alignment** per bone, ``A_b``: the minimal world rotation taking ``Y d_rig`` (the
   yawed rig rest direction, A-pose) onto ``d_clip`` (the clip's rest direction, T-like), times
   ``Y``.  Bones that are zero-length in the clip (Hips, Spine1, hands, thumbs, fingers, head,
   toes in the CMU files) take their parent's ``A``; the root takes ``Y``; the hip-offset bones
   ``LHipJoint``/``RHipJoint`` take the root's, because CMU puts the hip joints in front of the
   root and the rig beside it, and aligning them would shear the pelvis.
3. **Pose**: the body bone's world delta rotation is ``G_b = R_b A_b``, ``R_b`` the clip's; a
   posed rig bone so points exactly where the clip bone points.
4. **Root**: the Hips head goes to ``s * clip_hips(t)``, ``s`` = rig leg length / clip leg
   length (thigh + shin, both sides averaged), so strides fit the body.
5. **Floor**: a vertical offset ``c(t)``.  Contact frames are those where the clip's lowest foot
   joint is within ``contact_height`` of the clip's floor (its 5th-percentile lowest-foot
   height); there ``c(t)`` puts the lowest foot vertex of the body exactly at z = 0.  Between
   contacts (jumps) ``c`` is interpolated linearly, so the mocap's flight arc is kept; finally
   any frame whose lowest foot vertex would still be below z = 0 is lifted onto it.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from semvol_cli.errors import MotionError, ParameterError, ShapeError
from semvol_cli.synth.body import BONE_NAMES, BodyModel, joints26, rotation_between

__all__ = ["FOOT_BONES", "BONE_ALIASES", "ClipLike", "PosedSequence", "retarget", "rest_alignment"]

log = logging.getLogger(__name__)

#: clip bone names accepted for a rig bone
BONE_ALIASES: dict[str, tuple[str, ...]] = {
    "LeftHandFinger1": ("LFingers", "LeftHandIndex1"),
    "RightHandFinger1": ("RFingers", "RightHandIndex1"),
}
#: bones whose dominant vertices form the left / right foot
FOOT_BONES = {"left": ("LeftFoot", "LeftToeBase"), "right": ("RightFoot", "RightToeBase")}
#: bones aligned as the root, whatever their clip rest direction
_ALIGN_AS_ROOT = ("LHipJoint", "RHipJoint")
#: a clip bone shorter than this (metres) has no usable rest direction
_MIN_BONE = 5e-3
#: clip bone ends whose minimum height detects foot contact
_FOOT_ENDS = (("LeftFoot", 0), ("LeftToeBase", 0), ("LeftToeBase", 1),
              ("RightFoot", 0), ("RightToeBase", 0), ("RightToeBase", 1))  # fmt: skip


class ClipLike(Protocol):
    """The fields of a motion clip that :func:`retarget` reads (metres, Z up)."""

    fps: float
    bone_names: tuple[str, ...]
    rest_heads: np.ndarray
    rest_tails: np.ndarray
    heads: np.ndarray
    tails: np.ndarray
    rotations: np.ndarray


@dataclass(frozen=True, kw_only=True, eq=False)
class PosedSequence:
    """A body performing a clip.  Vertices are skinned on demand (0.3 MB a frame).

    Attributes
    ----------
    body : BodyModel
        The (shaped) body.
    fps : float
        Frames per second.
    rotations : (T, B, 3, 3) ndarray
        World delta rotations of the body bones (:meth:`BodyModel.fk`).
    root_translations : (T, 3) ndarray
        Displacement of the Hips head from its rest position, metres (floor offset included).
    heads, tails : (T, B, 3) ndarray
        Posed bone ends, metres.
    joints26 : (T, 26, 3) ndarray
        CONTRACT §4 joints, metres.
    floor_offsets : (T,) ndarray
        Vertical correction ``c(t)`` added to the scaled clip root, metres.
    contact : (T,) bool ndarray
        Frames taken as foot contact.
    scale : float
        Leg-length ratio ``s`` (body / clip) applied to the root path.
    """

    body: BodyModel
    fps: float
    rotations: np.ndarray
    root_translations: np.ndarray
    heads: np.ndarray
    tails: np.ndarray
    joints26: np.ndarray
    floor_offsets: np.ndarray
    contact: np.ndarray
    scale: float

    def __len__(self) -> int:
        return len(self.rotations)

    @property
    def faces(self) -> np.ndarray:
        """(F, 3) body triangles."""
        return self.body.faces

    def vertices(self, frame: int) -> np.ndarray:
        """(n_body, 3) posed body vertices of ``frame``, metres."""
        if not -len(self) <= frame < len(self):
            raise ParameterError(f"frame {frame} is outside this {len(self)}-frame sequence")
        return self.body.skin(self.rotations[frame], self.heads[frame])

    def vertices_range(self, start: int, stop: int) -> np.ndarray:
        """(stop - start, n_body, 3) posed vertices of frames ``start:stop``."""
        return self.body.skin(self.rotations[start:stop], self.heads[start:stop])

    def foot_vertices(self, side: str, frames: slice = slice(None)) -> np.ndarray:
        """(T', K, 3) posed vertices of the ``"left"`` or ``"right"`` foot (dominant foot/toe bones)."""
        idx = self.body.dominant_vertices(FOOT_BONES[side])
        return self.body.skin(self.rotations[frames], self.heads[frames], vertex_indices=idx)


def _clip_index(clip: ClipLike) -> np.ndarray:
    names = list(clip.bone_names)
    out = []
    for b in BONE_NAMES:
        for cand in (b, *BONE_ALIASES.get(b, ())):
            if cand in names:
                out.append(names.index(cand))
                break
        else:
            raise MotionError(f"the motion clip has no bone {b!r}; retargeting needs the 31 CMU MotionBuilder bones")
    return np.array(out)


def _forward(heads: np.ndarray) -> np.ndarray:
    left = heads[BONE_NAMES.index("LeftUpLeg")] - heads[BONE_NAMES.index("RightUpLeg")]
    f = np.cross(left, [0.0, 0.0, 1.0])
    f[2] = 0.0
    n = np.linalg.norm(f)
    if n < 1e-6:
        raise MotionError("a rest skeleton has coincident hips; cannot tell which way it faces")
    return f / n


def _leg_length(heads: np.ndarray, tails: np.ndarray) -> float:
    idx = [BONE_NAMES.index(b) for b in ("LeftUpLeg", "LeftLeg", "RightUpLeg", "RightLeg")]
    return float(np.linalg.norm(tails[idx] - heads[idx], axis=1).sum() / 2)


def rest_alignment(body: BodyModel, clip_rest_heads: np.ndarray, clip_rest_tails: np.ndarray) -> np.ndarray:
    """Per-bone rotations taking the body's rest pose to the clip's rest pose (steps 1-2 above).

    Parameters
    ----------
    body : BodyModel
    clip_rest_heads, clip_rest_tails : (31, 3) ndarray
        The clip's rest bone ends in :data:`BONE_NAMES` order, metres, Z up.

    Returns
    -------
    (31, 3, 3) ndarray
        ``A_b``; ``A_b (tail_b - head_b)`` of the body is parallel to the clip's rest bone ``b``
        for every bone aligned by direction.
    """
    yaw = rotation_between(_forward(body.rest_heads), _forward(clip_rest_heads))
    d_clip = clip_rest_tails - clip_rest_heads
    d_body = (body.rest_tails - body.rest_heads) @ yaw.T
    n = len(BONE_NAMES)
    align = np.empty((n, 3, 3))
    align[0] = yaw
    for b in range(1, n):
        if BONE_NAMES[b] in _ALIGN_AS_ROOT:
            align[b] = align[0]
        elif np.linalg.norm(d_clip[b]) < _MIN_BONE or np.linalg.norm(d_body[b]) < 1e-9:
            align[b] = align[body.parents[b]]
        else:
            align[b] = rotation_between(d_body[b], d_clip[b]) @ yaw
    return align


def _floor_offsets(
    foot_min: np.ndarray, clip_foot_min: np.ndarray, contact_height: float
) -> tuple[np.ndarray, np.ndarray]:
    floor = np.percentile(clip_foot_min, 5.0)
    contact = clip_foot_min - floor < contact_height
    frames = np.arange(len(foot_min))
    offsets = np.interp(frames, frames[contact], -foot_min[contact])
    offsets = np.maximum(offsets, -foot_min)
    return offsets, contact


def retarget(body: BodyModel, clip: ClipLike, *, contact_height: float = 0.04) -> PosedSequence:
    """Make ``body`` perform ``clip`` with its feet on the floor z = 0.

    Parameters
    ----------
    body : BodyModel
        The body (e.g. :meth:`BodyModel.shaped`).
    clip : MotionClip or ClipLike
        Motion in metres, Z up (see the module docstring).
    contact_height : float
        Height above the clip's floor, metres (clip units), below which the clip's lowest foot
        joint counts as touching the floor.

    Returns
    -------
    PosedSequence

    Raises
    ------
    MotionError
        If the clip lacks a rig bone, is empty, or its rest skeleton is not upright in Z.
    ShapeError
        If the clip's arrays have inconsistent shapes.
    """
    idx = _clip_index(clip)
    nb = len(clip.bone_names)
    rest_heads = np.asarray(clip.rest_heads, dtype=np.float64)
    rest_tails = np.asarray(clip.rest_tails, dtype=np.float64)
    rot = np.asarray(clip.rotations, dtype=np.float64)
    c_heads = np.asarray(clip.heads, dtype=np.float64)
    c_tails = np.asarray(clip.tails, dtype=np.float64)
    t = len(rot)
    if (
        rest_heads.shape != (nb, 3)
        or rest_tails.shape != (nb, 3)
        or rot.shape != (t, nb, 3, 3)
        or (c_heads.shape != (t, nb, 3) or c_tails.shape != (t, nb, 3))
    ):
        raise ShapeError(
            f"motion clip: expected rest (B, 3), heads/tails (T, B, 3), rotations (T, B, 3, 3) with B = {nb}; got "
            f"{rest_heads.shape}, {c_heads.shape}, {c_tails.shape}, {rot.shape}"
        )
    if t == 0 or not float(clip.fps) > 0:
        raise MotionError(f"motion clip has {t} frames at {clip.fps} fps; need at least one frame and fps > 0")
    rest_heads, rest_tails = rest_heads[idx], rest_tails[idx]
    rot, c_heads, c_tails = rot[:, idx], c_heads[:, idx], c_tails[:, idx]
    if rest_heads[BONE_NAMES.index("Head"), 2] - rest_heads[0, 2] < 0.2:
        raise MotionError("motion clip: the rest head is not above the hips; convert the clip to Z up first")

    g = rot @ rest_alignment(body, rest_heads, rest_tails)
    scale = _leg_length(body.rest_heads, body.rest_tails) / _leg_length(rest_heads, rest_tails)
    trans = scale * c_heads[:, 0] - body.rest_heads[0]
    heads, tails = body.fk(g, trans)

    feet = body.dominant_vertices(FOOT_BONES["left"] + FOOT_BONES["right"])
    foot_min = np.empty(t)
    for s in range(0, t, 256):
        foot_min[s : s + 256] = body.skin(g[s : s + 256], heads[s : s + 256], vertex_indices=feet, coordinate=2).min(-1)
    ends = np.stack([(c_heads, c_tails)[e][:, BONE_NAMES.index(b), 2] for b, e in _FOOT_ENDS], axis=1)
    offsets, contact = _floor_offsets(foot_min, scale * ends.min(axis=1), scale * contact_height)
    trans[:, 2] += offsets
    heads[..., 2] += offsets[:, None]
    tails[..., 2] += offsets[:, None]
    log.debug("retargeted %d frames, leg ratio %.3f, %d contact frames", t, scale, contact.sum())
    return PosedSequence(
        body=body,
        fps=float(clip.fps),
        rotations=g,
        root_translations=trans,
        heads=heads,
        tails=tails,
        joints26=joints26(heads, tails),
        floor_offsets=offsets,
        contact=contact,
        scale=float(scale),
    )
