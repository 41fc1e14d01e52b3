"""The 26 joints of the 78-D pose vector (CONTRACT §4), defined on the CMU-named body rig.

A joint named after a bone is that bone's head; an ``...End`` joint is the tail of the bone named.
"""

from __future__ import annotations

__all__ = ["BONES26", "JOINTS26", "JOINT_GROUPS", "JOINT_NAMES", "MIRROR", "N_JOINTS", "SIDE_CHAINS", "SIDE_PAIRS"]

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

#: the kinematic tree of the 26 joints as (parent, child) pairs (the body rig's hierarchy)
BONES26: tuple[tuple[int, int], ...] = tuple(
    (JOINT_NAMES.index(a), JOINT_NAMES.index(b)) for a, b in (
        ("Hips", "LowerBack"), ("LowerBack", "Spine1"), ("Spine1", "Neck"), ("Neck", "Head"),
        ("Head", "HeadEnd"),
        ("Hips", "LeftUpLeg"), ("LeftUpLeg", "LeftLeg"), ("LeftLeg", "LeftFoot"),
        ("LeftFoot", "LeftToeBase"), ("LeftToeBase", "LeftToeEnd"),
        ("Hips", "RightUpLeg"), ("RightUpLeg", "RightLeg"), ("RightLeg", "RightFoot"),
        ("RightFoot", "RightToeBase"), ("RightToeBase", "RightToeEnd"),
        ("Spine1", "LeftShoulder"), ("LeftShoulder", "LeftArm"), ("LeftArm", "LeftForeArm"),
        ("LeftForeArm", "LeftHand"), ("LeftHand", "LeftHandEnd"),
        ("Spine1", "RightShoulder"), ("RightShoulder", "RightArm"), ("RightArm", "RightForeArm"),
        ("RightForeArm", "RightHand"), ("RightHand", "RightHandEnd"),
    )
)

#: Body parts of the semantic PVH (``semvol build-pvh --semantic parts``): (name, joints), a
#: partition of the 26 joints. A joint's label covers the half of each bone at it nearest to it
#: (docs/labels.md), so a group covers its joints' half-bones: ``left_upper_arm`` runs from the
#: middle of the clavicle to the middle of the forearm, ``left_forearm_hand`` from there to the
#: fingertips, ``left_thigh`` from the middle of the pelvis bone to the middle of the shin,
#: ``left_shin_foot`` from there to the toes; ``head`` is the skull and the upper half of the
#: neck; ``torso`` the rest (pelvis, spine, lower neck, clavicles).
JOINT_GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("head", ("Head", "HeadEnd")),
    ("torso", ("Hips", "LowerBack", "Spine1", "Neck", "LeftShoulder", "RightShoulder")),
    ("left_upper_arm", ("LeftArm", "LeftForeArm")),
    ("left_forearm_hand", ("LeftHand", "LeftHandEnd")),
    ("right_upper_arm", ("RightArm", "RightForeArm")),
    ("right_forearm_hand", ("RightHand", "RightHandEnd")),
    ("left_thigh", ("LeftUpLeg", "LeftLeg")),
    ("left_shin_foot", ("LeftFoot", "LeftToeBase", "LeftToeEnd")),
    ("right_thigh", ("RightUpLeg", "RightLeg")),
    ("right_shin_foot", ("RightFoot", "RightToeBase", "RightToeEnd")),
)


def _mirror() -> tuple[int, ...]:
    out = []
    for name in JOINT_NAMES:
        if name.startswith("Left"):
            out.append(JOINT_NAMES.index("Right" + name[4:]))
        elif name.startswith("Right"):
            out.append(JOINT_NAMES.index("Left" + name[5:]))
        else:
            out.append(JOINT_NAMES.index(name))
    return tuple(out)


#: ``MIRROR[j]`` is joint ``j``'s mirror joint (Left <-> Right; itself on the midline)
MIRROR: tuple[int, ...] = _mirror()
#: (left, right) joint indices of every mirrored pair, in joint order of the left one
SIDE_PAIRS: tuple[tuple[int, int], ...] = tuple(
    (j, MIRROR[j]) for j, name in enumerate(JOINT_NAMES) if name.startswith("Left"))
#: the limb chains that a detector may swap as a whole: name -> (left joints, right joints), root first
SIDE_CHAINS: dict[str, tuple[tuple[int, ...], tuple[int, ...]]] = {
    name: (tuple(JOINT_NAMES.index("Left" + p) for p in parts), tuple(JOINT_NAMES.index("Right" + p) for p in parts))
    for name, parts in (("legs", ("UpLeg", "Leg", "Foot", "ToeBase", "ToeEnd")),
                        ("arms", ("Shoulder", "Arm", "ForeArm", "Hand", "HandEnd")))
}
