"""Detectors' 2D joint sets and their mapping onto the 26 contract joints (pure numpy).

Every joint set lists its keypoints in file order; :func:`to_joints26` turns a detector's people
``(P, K, 3)`` into ``(P, 26, 3)`` in the order of :data:`~semvol_cli.joints.JOINT_NAMES`.

Each of the 26 joints is either **measured** (one keypoint of the detector, confidence kept) or
**derived**: an affine combination ``sum_i w_i k_i`` (``sum_i w_i = 1``) of measured keypoints,
whose confidence is the smallest confidence of its inputs times :data:`DERIVED_CONFIDENCE`
(an interpolation, all ``0 <= w_i <= 1``) or :data:`EXTRAPOLATED_CONFIDENCE` (an extrapolation).
A derived joint is missing when one of its inputs is; a recipe may list alternatives, and the
first whose inputs are all present is used.

The fractions below are measured on the rest pose of the CC0 body rig that defines the 26 joints
(CONTRACT §4; ``BodyModel.default().rest_joints26``), projected onto the line between the two
reference joints (the off-line distance is what the 2D derivation cannot know):

========================  ======================================  ========  ========
joint                     from                                    fraction  off-line
========================  ======================================  ========  ========
Hips                      mid-hips -> Neck                        0.047     0 cm
LowerBack                 Hips -> Neck                            0.09      2.3 cm
Spine1                    Hips -> Neck                            0.70      1.6 cm
Neck                      mid-shoulders -> Head                   0.37      0.8 cm
HeadEnd                   Neck -> Head (extrapolated)             2.30      2.0 cm
Left/RightShoulder        Neck -> Left/RightArm                   0.29      8.2 cm
Left/RightHandEnd         ForeArm -> Hand (extrapolated)          1.41      3.7 cm
Left/RightToeBase         Foot -> ToeEnd                          0.885     0.7 cm
========================  ======================================  ========  ========

``Head`` (the head of the Head bone, at the skull base) is BODY_25B's ``UpperNeck``; for the
other sets it is the midpoint of the ears (the skull base lies at about the height of the ear
canals), else one ear (a profile view), else the eyes' midpoint, else the nose.  ``ToeEnd`` is
the midpoint of the big and small toe tips (else the big toe), where the set has them; sets
without feet (COCO-17, COCO-18) leave both toe joints missing.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from semvol_cli.errors import KeypointError, ParameterError
from semvol_cli.joints import BONES26, JOINT_NAMES, N_JOINTS

__all__ = [
    "BONES26",
    "DERIVED_CONFIDENCE",
    "EXTRAPOLATED_CONFIDENCE",
    "JOINT_SETS",
    "JointSet",
    "derived_joints",
    "get_joint_set",
    "guess_joint_set",
    "to_joints26",
]

#: confidence factor of a joint interpolated between measured keypoints
DERIVED_CONFIDENCE = 0.8
#: confidence factor of a joint extrapolated beyond measured keypoints
EXTRAPOLATED_CONFIDENCE = 0.6

# A recipe is a tuple of alternatives; an alternative is a tuple of (reference, weight) terms.
# A reference is a keypoint name of the set, "@Joint" (one of the 26, or a "_helper").
Term = tuple[str, float]
Recipe = tuple[tuple[Term, ...], ...]


def _kp(name: str) -> tuple[Term, ...]:
    return ((name, 1.0),)


def _mean(*names: str) -> tuple[Term, ...]:
    return tuple((n, 1.0 / len(names)) for n in names)


def _along(a: str, b: str, f: float) -> tuple[Term, ...]:
    """``a + f (b - a)``."""
    return ((a, 1.0 - f), (b, f))


def _first(*alternatives: tuple[Term, ...]) -> Recipe:
    return tuple(alternatives)


def _side(side: str, feet: bool) -> dict[str, Recipe]:
    s, full = side[0], side
    out: dict[str, Recipe] = {
        f"{full}UpLeg": (_kp(f"{s}Hip"),),
        f"{full}Leg": (_kp(f"{s}Knee"),),
        f"{full}Foot": (_kp(f"{s}Ankle"),),
        f"{full}Shoulder": (_along("@Neck", f"@{full}Arm", 0.29),),
        f"{full}Arm": (_kp(f"{s}Shoulder"),),
        f"{full}ForeArm": (_kp(f"{s}Elbow"),),
        f"{full}Hand": (_kp(f"{s}Wrist"),),
        f"{full}HandEnd": (_along(f"@{full}ForeArm", f"@{full}Hand", 1.41),),
    }
    if feet:
        out[f"{full}ToeEnd"] = _first(_mean(f"{s}BigToe", f"{s}SmallToe"), _kp(f"{s}BigToe"))
        out[f"{full}ToeBase"] = (_along(f"@{full}Foot", f"@{full}ToeEnd", 0.885),)
    return out


def _body(*, feet: bool, neck_kp: bool, mid_hip_kp: bool, upper_neck: bool, head_top: bool,
          ) -> dict[str, Recipe]:
    base = (_kp("Neck"),) if neck_kp else ()
    mid_hip = (_kp("MidHip"),) if mid_hip_kp else ()
    ears = _first(_mean("LEar", "REar"), _kp("LEar"), _kp("REar"), _mean("LEye", "REye"),
                  _kp("Nose"))
    recipes: dict[str, Recipe] = {
        "_MidShoulder": base + (_mean("LShoulder", "RShoulder"),),
        "_MidHip": mid_hip + (_mean("LHip", "RHip"),),
        "Hips": _first(_along("@_MidHip", "@Neck", 0.047), _kp("@_MidHip")),
        "LowerBack": (_along("@Hips", "@Neck", 0.09),),
        "Spine1": (_along("@Hips", "@Neck", 0.70),),
        "Neck": _first(_along("@_MidShoulder", "@Head", 0.37), _kp("@_MidShoulder")),
        "Head": (_kp("UpperNeck"),) if upper_neck else ears,
        "HeadEnd": (_kp("HeadTop"),) if head_top else (_along("@Neck", "@Head", 2.30),),
    }
    recipes.update(_side("Left", feet))
    recipes.update(_side("Right", feet))
    return recipes


@dataclass(frozen=True, kw_only=True)
class JointSet:
    """A detector's keypoint set and its mapping onto the 26 joints.

    Parameters
    ----------
    name : str
        Registry key (``--keypoint-format``).
    title : str
        Human-readable name.
    keypoints : tuple of str
        Keypoint names in file order (``L``/``R`` = the performer's left/right).
    recipes : Mapping[str, Recipe]
        How each of the 26 joints (and ``_helper`` points) is obtained; a joint without a recipe
        is always missing.
    """

    name: str
    title: str
    keypoints: tuple[str, ...]
    recipes: Mapping[str, Recipe]

    @property
    def count(self) -> int:
        return len(self.keypoints)

    def describe(self) -> dict[str, str]:
        """``{joint: how it is obtained}`` for the 26 joints (for store attributes and docs)."""
        out = {}
        for joint in JOINT_NAMES:
            alts = self.recipes.get(joint)
            if not alts:
                out[joint] = "missing"
                continue
            texts = []
            for alt in alts:
                if len(alt) == 1 and alt[0][1] == 1.0:
                    texts.append(alt[0][0].lstrip("@"))
                else:
                    texts.append(" + ".join(f"{w:.3g}*{r.lstrip('@')}" for r, w in alt))
            out[joint] = " else ".join(texts)
        return out


_COCO17 = ("Nose", "LEye", "REye", "LEar", "REar", "LShoulder", "RShoulder", "LElbow", "RElbow",
           "LWrist", "RWrist", "LHip", "RHip", "LKnee", "RKnee", "LAnkle", "RAnkle")
_FEET = ("LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel")

#: the joint sets semvol reads, by ``--keypoint-format`` name
JOINT_SETS: dict[str, JointSet] = {
    "body25": JointSet(
        name="body25", title="OpenPose BODY_25",
        keypoints=("Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
                   "MidHip", "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye",
                   "REar", "LEar") + _FEET,
        recipes=_body(feet=True, neck_kp=True, mid_hip_kp=True, upper_neck=False, head_top=False)),
    "body25b": JointSet(
        name="body25b", title="OpenPose BODY_25B",
        keypoints=_COCO17 + ("UpperNeck", "HeadTop", "LBigToe", "LSmallToe", "LHeel", "RBigToe",
                             "RSmallToe", "RHeel"),
        recipes=_body(feet=True, neck_kp=False, mid_hip_kp=False, upper_neck=True, head_top=True)),
    "coco18": JointSet(
        name="coco18", title="OpenPose COCO-18",
        keypoints=("Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
                   "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar",
                   "LEar"),
        recipes=_body(feet=False, neck_kp=True, mid_hip_kp=False, upper_neck=False,
                      head_top=False)),
    "coco17": JointSet(
        name="coco17", title="COCO-17 (MMPose, RTMPose, Detectron2, YOLO-pose)",
        keypoints=_COCO17,
        recipes=_body(feet=False, neck_kp=False, mid_hip_kp=False, upper_neck=False,
                      head_top=False)),
    "halpe26": JointSet(
        name="halpe26", title="HALPE-26 (RTMPose body8-halpe26, Pose2Sim's default)",
        keypoints=_COCO17 + ("HeadTop", "Neck", "MidHip", "LBigToe", "RBigToe", "LSmallToe",
                             "RSmallToe", "LHeel", "RHeel"),
        recipes=_body(feet=True, neck_kp=True, mid_hip_kp=True, upper_neck=False, head_top=True)),
    "semvol26": JointSet(
        name="semvol26", title="semvol's 26 joints (CONTRACT §4)",
        keypoints=JOINT_NAMES, recipes={j: (_kp(j),) for j in JOINT_NAMES}),
}


def get_joint_set(name: str) -> JointSet:
    """The joint set called ``name``; ParameterError listing the known ones otherwise."""
    try:
        return JOINT_SETS[name.lower()]
    except KeyError:
        raise ParameterError(f"unknown keypoint format {name!r}; known: {', '.join(JOINT_SETS)}") from None


def _resolve(ref: str, jset: JointSet, person: np.ndarray, index: Mapping[str, int],
             memo: dict[str, dict[str, float] | None]) -> dict[str, float] | None:
    """Weights over the set's keypoints that give ``ref`` for one person, or None if missing."""
    if not ref.startswith("@"):
        i = index.get(ref)
        return {ref: 1.0} if i is not None and person[i, 2] > 0 else None
    name = ref[1:]
    if name in memo:
        return memo[name]
    memo[name] = None  # guards against a cycle
    for alt in jset.recipes.get(name, ()):
        total: dict[str, float] = {}
        for sub, w in alt:
            got = _resolve(sub, jset, person, index, memo)
            if got is None:
                break
            for k, v in got.items():
                total[k] = total.get(k, 0.0) + w * v
        else:
            memo[name] = total
            break
    return memo[name]


def to_joints26(people: np.ndarray, joint_set: JointSet | str) -> np.ndarray:
    """Map detected people onto the 26 contract joints.

    Parameters
    ----------
    people : (P, K, 3) ndarray
        ``x, y`` in pixels and confidence per keypoint of the set (``NaN, NaN, 0`` = missing).
    joint_set : JointSet or str

    Returns
    -------
    (P, 26, 3) float64 ndarray
        ``x, y, confidence``; ``NaN, NaN, 0`` where a joint cannot be obtained.

    Raises
    ------
    KeypointError
        If ``K`` is not the set's keypoint count.
    """
    jset = get_joint_set(joint_set) if isinstance(joint_set, str) else joint_set
    people = np.asarray(people, dtype=np.float64)
    if people.ndim != 3 or people.shape[2] != 3 or people.shape[1] != jset.count:
        raise KeypointError(f"{jset.title} has {jset.count} keypoints per person, got people of "
                            f"shape {people.shape}")
    index = {n: i for i, n in enumerate(jset.keypoints)}
    out = np.full((people.shape[0], N_JOINTS, 3), np.nan)
    out[..., 2] = 0.0
    for p, person in enumerate(people):
        memo: dict[str, dict[str, float] | None] = {}
        for j, joint in enumerate(JOINT_NAMES):
            weights = _resolve("@" + joint, jset, person, index, memo)
            if not weights:
                continue
            rows = [index[k] for k in weights]
            w = np.array(list(weights.values()))
            xy = w @ person[rows, :2]
            conf = float(person[rows, 2].min())
            if len(rows) > 1 or abs(w[0] - 1.0) > 1e-12:
                conf *= DERIVED_CONFIDENCE if np.all((w >= -1e-12) & (w <= 1 + 1e-12)) \
                    else EXTRAPOLATED_CONFIDENCE
            out[p, j] = (xy[0], xy[1], conf)
    return out


def derived_joints(joint_set: JointSet | str) -> tuple[str, ...]:
    """Names of the 26 joints that the set does not measure directly (derived or missing)."""
    jset = get_joint_set(joint_set) if isinstance(joint_set, str) else joint_set
    direct = []
    for joint in JOINT_NAMES:
        alts = jset.recipes.get(joint, ())
        if alts and len(alts[0]) == 1 and not alts[0][0][0].startswith("@") and alts[0][0][1] == 1:
            direct.append(joint)
    return tuple(j for j in JOINT_NAMES if j not in direct)


def _midpoint_residuals(people: np.ndarray, mid: int, a: int, b: int) -> list[float]:
    """``|k_mid - (k_a + k_b) / 2| / |k_a - k_b|`` of every person who has the three."""
    out = []
    for p in people:
        if np.all(p[[mid, a, b], 2] > 0):
            span = np.linalg.norm(p[a, :2] - p[b, :2])
            if span > 1e-6:
                out.append(float(np.linalg.norm(p[mid, :2] - 0.5 * (p[a, :2] + p[b, :2])) / span))
    return out


def guess_joint_set(samples: list[np.ndarray], *, declared: str | None = None,
                    where: str = "keypoints") -> str:
    """Name of the joint set of some detections, from their keypoint count (and geometry).

    * 17 keypoints: ``coco17``; 18: ``coco18``; 26: ``halpe26`` unless the files declare
      ``semvol26``;
    * 25 keypoints: BODY_25 and BODY_25B differ in order.  In BODY_25 keypoint 1 (Neck) is the
      midpoint of 2 and 5 (the shoulders) and 8 (MidHip) that of 9 and 12 (the hips); in BODY_25B
      these are eyes, shoulders, an elbow, a wrist and a hip, far from such midpoints.  The median
      of these relative residuals over the samples is below 0.15 for BODY_25 (0.4 to 1.0 measured
      on Pose2Sim's BODY_25B demo).

    Parameters
    ----------
    samples : list of (P, K, 3) ndarray
        People of a few frames (of any cameras).
    declared : str, optional
        A format named by the files themselves (``"keypoint_format"``), which wins.
    where : str
        Names the detections in error messages.

    Raises
    ------
    KeypointError
        Unknown keypoint count, no detection at all, or BODY_25 and BODY_25B cannot be told apart.
    """
    if declared is not None:
        return get_joint_set(declared).name
    counts = {s.shape[1] for s in samples if s.shape[0]}
    if not counts:
        raise KeypointError(f"{where}: no person detected in the frames sampled; pass "
                            "keypoint_format=NAME")
    if len(counts) > 1:
        raise KeypointError(f"{where}: files have {sorted(counts)} keypoints per person; one "
                            "joint set per take")
    k = counts.pop()
    by_count = {17: "coco17", 18: "coco18", 26: "halpe26"}
    if k in by_count:
        return by_count[k]
    if k != 25:
        known = ", ".join(f"{s.name} ({s.count})" for s in JOINT_SETS.values())
        raise KeypointError(f"{where}: {k} keypoints per person matches no known joint set "
                            f"({known})")
    res = []
    for people in samples:
        if people.shape[0]:
            res += _midpoint_residuals(people, 1, 2, 5) + _midpoint_residuals(people, 8, 9, 12)
    median = float(np.median(res)) if res else float("nan")
    if median < 0.15:
        return "body25"
    if median > 0.25:
        return "body25b"
    raise KeypointError(f"{where}: 25 keypoints, but BODY_25 and BODY_25B cannot be told apart "
                        "from these detections; pass keypoint_format=body25 or body25b")
