"""The 26 joints of the 78-D pose vector (CONTRACT §4), defined on the CMU-named body rig.

A joint named after a bone is that bone's head; an ``...End`` joint is the tail of the bone named.
"""

from __future__ import annotations

__all__ = ["JOINTS26", "JOINT_NAMES", "N_JOINTS"]

#: (joint, rig bone, "head" or "tail"), in CSV order
JOINTS26: tuple[tuple[str, str, str], ...] = (
    ("Hips", "Hips", "head"), ("LowerBack", "LowerBack", "head"), ("Spine1", "Spine1", "head"),
    ("Neck", "Neck", "head"), ("Head", "Head", "head"), ("HeadEnd", "Head", "tail"),
    ("LeftUpLeg", "LeftUpLeg", "head"), ("LeftLeg", "LeftLeg", "head"), ("LeftFoot", "LeftFoot", "head"),
    ("LeftToeBase", "LeftToeBase", "head"), ("LeftToeEnd", "LeftToeBase", "tail"),
    ("RightUpLeg", "RightUpLeg", "head"), ("RightLeg", "RightLeg", "head"), ("RightFoot", "RightFoot", "head"),
    ("RightToeBase", "RightToeBase", "head"), ("RightToeEnd", "RightToeBase", "tail"),
    ("LeftShoulder", "LeftShoulder", "head"), ("LeftArm", "LeftArm", "head"),
    ("LeftForeArm", "LeftForeArm", "head"), ("LeftHand", "LeftHand", "head"),
    ("LeftHandEnd", "LeftFingerBase", "tail"),
    ("RightShoulder", "RightShoulder", "head"), ("RightArm", "RightArm", "head"),
    ("RightForeArm", "RightForeArm", "head"), ("RightHand", "RightHand", "head"),
    ("RightHandEnd", "RightFingerBase", "tail"),
)  # fmt: skip

JOINT_NAMES: tuple[str, ...] = tuple(j[0] for j in JOINTS26)
N_JOINTS = len(JOINTS26)
