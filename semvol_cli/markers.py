"""Marker sets for OpenSim: the 26 joints (CONTRACT §4) under the names of Pose2Sim's setups.

Pose2Sim's OpenSim models (``Model_Pose2Sim_<set>.osim`` and their scaling / IK setups) expect TRC
markers named as the keypoints of the detector that made them. :data:`MARKER_SETS` maps each of
those markers onto the 26 joints by what it is (not by position in a list), and leaves out the
markers that have no counterpart among the 26 joints (the face, the big and small toes and the
heels: our ``ToeEnd`` is the middle of the toe tips, which is neither toe). OpenSim ignores a
marker of the setup that the file lacks.

=================  =============================  ==========================================
marker             joint(s)                       sets
=================  =============================  ==========================================
L/RHip             Left/RightUpLeg                body25b, halpe26, coco17
L/RKnee            Left/RightLeg                  body25b, halpe26, coco17
L/RAnkle           Left/RightFoot                 body25b, halpe26, coco17
L/RShoulder        Left/RightArm                  body25b, halpe26, coco17
L/RElbow           Left/RightForeArm              body25b, halpe26, coco17
L/RWrist           Left/RightHand                 body25b, halpe26, coco17
Neck               Head (BODY_25B's UpperNeck)    body25b
Head               HeadEnd (BODY_25B's HeadTop)   body25b
Hip                mean of Left/RightUpLeg        halpe26
Neck               Neck (base of the neck)        halpe26
Head               HeadEnd (HALPE's head top)     halpe26
=================  =============================  ==========================================

Left out: Nose, eyes, ears, L/RBigToe, L/RSmallToe, L/RHeel (every set). ``semvol26`` writes the
26 joints under their own names.
"""

from __future__ import annotations

import numpy as np

from semvol_cli.errors import ParameterError, check_shape
from semvol_cli.joints import JOINT_NAMES, N_JOINTS

__all__ = ["MARKER_SETS", "markers_from_joints"]

#: a marker: (name, ((joint, weight), ...)) with weights summing to 1
Marker = tuple[str, tuple[tuple[str, float], ...]]


def _limbs() -> tuple[Marker, ...]:
    parts = (("Hip", "UpLeg"), ("Knee", "Leg"), ("Ankle", "Foot"), ("Shoulder", "Arm"), ("Elbow", "ForeArm"),
             ("Wrist", "Hand"))
    return tuple((f"{s[0]}{marker}", ((f"{s}{joint}", 1.0),)) for s in ("Right", "Left") for marker, joint in parts)


#: ``--markers`` choices: the markers written, in order
MARKER_SETS: dict[str, tuple[Marker, ...]] = {
    "semvol26": tuple((j, ((j, 1.0),)) for j in JOINT_NAMES),
    "body25b": _limbs() + (("Neck", (("Head", 1.0),)), ("Head", (("HeadEnd", 1.0),))),
    "halpe26": (("Hip", (("LeftUpLeg", 0.5), ("RightUpLeg", 0.5))),) + _limbs()
    + (("Neck", (("Neck", 1.0),)), ("Head", (("HeadEnd", 1.0),))),
    "coco17": _limbs(),
}


def markers_from_joints(joints: np.ndarray, marker_set: str = "semvol26") -> tuple[tuple[str, ...], np.ndarray]:
    """The markers of a set from the 26 joints.

    Parameters
    ----------
    joints : (T, 26, 3) ndarray
        World metres; NaN where missing.
    marker_set : str
        A key of :data:`MARKER_SETS`.

    Returns
    -------
    names : tuple of str
    markers : (T, M, 3) ndarray
        NaN where one of a marker's joints is.
    """
    if marker_set not in MARKER_SETS:
        raise ParameterError(f"marker_set={marker_set!r}: choose {', '.join(MARKER_SETS)}", "marker_set")
    joints = np.asarray(joints, dtype=np.float64)
    check_shape("joints", joints, (None, N_JOINTS, 3))
    chosen = MARKER_SETS[marker_set]
    out = np.zeros((joints.shape[0], len(chosen), 3))
    for m, (_, terms) in enumerate(chosen):
        for joint, w in terms:
            out[:, m] += w * joints[:, JOINT_NAMES.index(joint)]
    return tuple(name for name, _ in chosen), out
