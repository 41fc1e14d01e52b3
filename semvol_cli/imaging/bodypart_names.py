"""Free body-part names (DeepLabCut, SLEAP) mapped onto a known joint set by what they name (pure).

DeepLabCut and SLEAP projects name their body parts as their authors like (``left_shoulder``,
``LShoulder``, ``shoulder_l``, ``Shoulder.L``...). A name is reduced to lower-case letters and digits,
a side is taken from a ``left``/``right`` (or a lone ``l``/``r``) at its start or end, and the rest is
looked up in :data:`PARTS`; the result is a keypoint of HALPE-26 (:data:`~semvol_cli.imaging.
joint_sets.JOINT_SETS`, the set with the most body keypoints), which the 26 joints are then made
from as for any HALPE-26 detector. Body parts named exactly as the 26 contract joints (``LeftUpLeg``,
``Hips``...) are read as ``semvol26``. A name that matches nothing is left out (and listed).

==========================================  ==================
body part (after the side)                  HALPE-26 keypoint
==========================================  ==================
nose                                        Nose
eye                                         L/REye
ear                                         L/REar
shoulder                                    L/RShoulder
elbow                                       L/RElbow
wrist, hand                                 L/RWrist
hip                                         L/RHip
knee                                        L/RKnee
ankle                                       L/RAnkle
bigtoe, toe, footindex                      L/RBigToe
smalltoe, littletoe                         L/RSmallToe
heel                                        L/RHeel
neck                                        Neck
midhip, pelvis, hipcenter, hipcentre        MidHip
headtop, tophead, crown                     HeadTop
==========================================  ==================
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from semvol_cli.errors import KeypointError
from semvol_cli.imaging.joint_sets import JOINT_SETS
from semvol_cli.joints import JOINT_NAMES

__all__ = ["PARTS", "map_bodyparts"]

#: body part without its side -> HALPE-26 keypoint name without its side letter
PARTS: dict[str, str] = {
    "nose": "Nose", "eye": "Eye", "ear": "Ear", "shoulder": "Shoulder", "elbow": "Elbow", "wrist": "Wrist",
    "hand": "Wrist", "hip": "Hip", "knee": "Knee", "ankle": "Ankle", "bigtoe": "BigToe", "toe": "BigToe",
    "footindex": "BigToe", "smalltoe": "SmallToe", "littletoe": "SmallToe", "heel": "Heel",
}
_MIDLINE = {"nose": "Nose", "neck": "Neck", "midhip": "MidHip", "pelvis": "MidHip", "hipcenter": "MidHip",
            "hipcentre": "MidHip", "headtop": "HeadTop", "tophead": "HeadTop", "crown": "HeadTop"}
_SIDES = (("left", "L"), ("right", "R"), ("l", "L"), ("r", "R"))


def _keypoint(name: str) -> str | None:
    n = re.sub(r"[^a-z0-9]", "", name.lower())
    if n in _MIDLINE:
        return _MIDLINE[n]
    for word, side in _SIDES:
        for rest in (n[len(word):] if n.startswith(word) else None, n[:-len(word)] if n.endswith(word) else None):
            if rest and rest in PARTS and PARTS[rest] != "Nose":
                return side + PARTS[rest]
    return None


def map_bodyparts(names: Sequence[str], *, where: str = "body parts") -> tuple[str, np.ndarray, list[str]]:
    """Which keypoint of a joint set each body part is.

    Parameters
    ----------
    names : sequence of str
        The file's body-part names, in its order.
    where : str
        Names the file in errors.

    Returns
    -------
    joint_set : str
        ``"semvol26"`` or ``"halpe26"``.
    index : (len(names),) int ndarray
        The keypoint of the set each body part fills; -1 where it is left out.
    unmapped : list of str
        The names left out.

    Raises
    ------
    KeypointError
        If fewer than 4 body parts map (nothing a body could be made from), naming them.
    """
    if sum(n in JOINT_NAMES for n in names) >= 4:
        target, found = "semvol26", [n if n in JOINT_NAMES else None for n in names]
    else:
        target, found = "halpe26", [_keypoint(n) for n in names]
    keypoints = JOINT_SETS[target].keypoints
    index = np.array([keypoints.index(k) if k is not None else -1 for k in found], dtype=np.int64)
    taken = index[index >= 0]
    if len(set(taken.tolist())) != len(taken):
        dup = sorted({keypoints[i] for i in taken.tolist() if (taken == i).sum() > 1})
        raise KeypointError(f"{where}: several body parts map onto {', '.join(dup)}; rename them (docs/labels.md)")
    if len(taken) < 4:
        raise KeypointError(f"{where}: only {len(taken)} of the body parts {', '.join(names)} name a human joint "
                            "semvol knows (left_shoulder, right_knee, nose, ...; docs/labels.md)")
    return target, index, [n for n, k in zip(names, found, strict=True) if k is None]
