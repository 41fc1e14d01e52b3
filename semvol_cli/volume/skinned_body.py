"""The body model's own surface posed by a take's joints (pure numpy): ``export-mesh --shape skinned``.

The capsule body (:mod:`semvol_cli.volume.body_shape`) is one watertight piece around the joints,
but capsules are not a body: on the body model's own rest skeleton they are 28 mm from its surface.
Here the body model's mesh (the bundled CC0 MakeHuman body, 13 380 vertices, watertight) is posed
instead:

1. **Size**: the body is made the performer's size (:meth:`~semvol_cli.synth.body.BodyModel.shaped`
   to its height times the take's :func:`~semvol_cli.volume.body_shape.size_scale`, the median ratio
   of the spine, leg and arm lengths to the body's).
2. **Rotations**: the 26-joint skeleton's rotations are fitted to the joints
   (:func:`~semvol_cli.geometry.skeleton_fit.fit_skeleton`: per bone the smallest rotation onto the
   measured direction, the pelvis and the clavicles turned to keep their left-right lines; the twist
   about a limb is not observable and stays its parent's). Each of the rig's 31 bones takes the
   rotation of the skeleton joint that carries it (:func:`bone_carriers`): the bone from a joint to
   its child turns with that joint, the hip and clavicle bones with the skeleton's inserted roots,
   a bone without a joint of its own (spine, neck, fingers, thumb) with its parent bone.
3. **Skinning**: forward kinematics of the rig from those rotations, its root placed on the
   measured ``Hips``, then the rig's linear-blend skinning (:meth:`~semvol_cli.synth.body.BodyModel.skin`).

The result keeps the body model's topology: one closed surface per frame. A frame whose root joint
is missing takes the last known root (as the skeleton fit does).
"""

from __future__ import annotations

import numpy as np

from semvol_cli.errors import ShapeError, check_shape
from semvol_cli.geometry.skeleton_fit import SKELETON_NAMES, fit_skeleton, global_rotations
from semvol_cli.io.body import BONE_NAMES
from semvol_cli.joints import JOINTS26, N_JOINTS
from semvol_cli.volume.body_shape import size_scale

__all__ = ["SkinnedBody", "bone_carriers", "performer_body", "skinned_vertices"]

#: bones carried by one of the skeleton's inserted roots (the rig's hip and clavicle bones)
_ROOT_CARRIED = {"LHipJoint": "LeftUpLegRoot", "RHipJoint": "RightUpLegRoot"}


def bone_carriers(parents) -> tuple[int, ...]:
    """``out[b]``: the skeleton joint (:data:`~semvol_cli.geometry.skeleton_fit.SKELETON_NAMES`) whose
    rotation the rig's bone ``b`` (:data:`~semvol_cli.io.body.BONE_NAMES` order; ``parents[b]`` its
    parent bone, -1 for the root, parents listed first) takes."""
    heads = {bone: SKELETON_NAMES.index(joint) for joint, bone, end in JOINTS26 if end == "head"}
    out: list[int] = []
    for b, name in enumerate(BONE_NAMES):
        if name in _ROOT_CARRIED:
            out.append(SKELETON_NAMES.index(_ROOT_CARRIED[name]))
        elif name in heads:
            out.append(heads[name])
        else:  # no joint of its own: it turns with its parent bone
            out.append(out[int(parents[b])])
    return tuple(out)


def performer_body(body, joints: np.ndarray):
    """``body`` made the performer's size (step 1 of the module docstring) and that size's scale.

    Parameters
    ----------
    body : BodyModel
        The rest body model (:meth:`~semvol_cli.synth.body.BodyModel.default`).
    joints : (T, 26, 3) ndarray
        The take's joints, world metres (NaN where missing).

    Returns
    -------
    (BodyModel, float)
        ``body.shaped`` to its height times :func:`~semvol_cli.volume.body_shape.size_scale`, and that scale.
    """
    scale = size_scale(joints, body.rest_joints26)
    return body.shaped(body.height * scale), scale


class SkinnedBody:
    """The rig's rotations fitted once over a take; :meth:`vertices` skins one frame (module docstring).

    Parameters
    ----------
    joints : (T, 26, 3) ndarray
        World metres, NaN where missing (a frame keeps the previous frame's rotation of a bone it
        lacks, and the last known root).
    body : BodyModel
        The rig to pose (:class:`~semvol_cli.synth.body.BodyModel`), already at the performer's size;
        its faces are the meshes'.

    Raises
    ------
    NoSubjectError
        If no frame has the root joint.
    """

    def __init__(self, joints: np.ndarray, body) -> None:
        joints = np.asarray(joints, dtype=np.float64)
        check_shape("joints", joints, (None, N_JOINTS, 3))
        if len(body.bone_names) != len(BONE_NAMES):
            raise ShapeError(f"body: a rig of {len(BONE_NAMES)} bones is needed, this one has {len(body.bone_names)}")
        self.body = body
        self.frames = len(joints)
        if not self.frames:
            self.rotations, self.heads = np.zeros((0, len(BONE_NAMES), 3, 3)), np.zeros((0, len(BONE_NAMES), 3))
            return
        motion = fit_skeleton(joints, body.rest_joints26)  # raises NoSubjectError without a root
        #: (T, 31, 3, 3) each bone's rotation from its rest orientation, and (T, 31, 3) its posed head
        self.rotations = global_rotations(motion)[:, list(bone_carriers(body.parents))]
        self.heads, _ = body.fk(self.rotations, motion.root - body.rest_heads[0])

    @property
    def faces(self) -> np.ndarray:
        """(F, 3) the body's triangles."""
        return self.body.faces

    def vertices(self, t: int) -> np.ndarray:
        """(n_body, 3) frame ``t``'s posed vertices, world metres."""
        return self.body.skin(self.rotations[t], self.heads[t])


def skinned_vertices(joints: np.ndarray, body) -> np.ndarray:
    """:class:`SkinnedBody`'s vertices of every frame: ``(T, n_body, 3)``, world metres (0.32 MB a frame)."""
    posed = SkinnedBody(joints, body)
    return posed.body.skin(posed.rotations, posed.heads) if posed.frames else np.zeros((0, body.n_body, 3))
