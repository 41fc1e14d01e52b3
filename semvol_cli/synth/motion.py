"""Motion capture on the rig's bones: name mapping, units, axes, derived bones.

Pure numpy, apart from :func:`load_motion`, which reads the files through
:mod:`semvol_cli.io.bvh`; the forward kinematics, frame rates and resampling it uses are
:mod:`semvol_cli.synth.kinematics`.  ``docs/motion.md`` describes the schemes and conventions; in short:

* BVH is Y up.  World is CONTRACT §2: metres, right-handed, **Z up**.  A BVH vector
  ``(x, y, z)`` becomes ``s * (x, -z, y)`` (:data:`BVH_TO_WORLD`, a proper rotation; ``s`` the
  scheme's metres per unit).  A performer who faces +Z in the BVH (all three shipped schemes at
  rest) faces **-Y** in the world, with their left at +X, like the rig's Blender coordinates.
* A BVH joint's rotation channels are intrinsic Euler angles in degrees, composed in the order
  listed (``Zrotation Xrotation Yrotation`` -> ``Rz @ Rx @ Ry``); position channels are added to
  the OFFSET (or replace it, per name map).  FK: ``G_j = G_p @ L_j``, ``p_j = p_p + G_p @ t_j``.
* Rig bone ``b`` mapped from BVH joint ``j``: head = position of ``j``; rotation = world rotation
  of ``j`` relative to its rest-pose world orientation.  Tail = head of the bone's rig child that
  continues it (LowerBack for Hips, LeftFoot for LeftLeg, ...), or for a leaf bone the joint's End
  Site, the name map's ``[tails]`` entry, or its only child joint.
* Rig bones the scheme lacks ("derived") take the rotation of their nearest mapped ancestor; their
  heads lie on the straight line of the gap they fill (from the ancestor's head, or the parent's
  head for a branch like LHipJoint, to the next mapped head or the chain's end), at fractions from
  the name map or from the rig's own bone lengths.  So they move rigidly with that ancestor.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from semvol_cli.errors import MotionError, ParameterError
from semvol_cli.io.bvh import BvhFile, NameMap, builtin_name_maps, read_bvh, read_name_map
from semvol_cli.joints import JOINTS26
from semvol_cli.synth.kinematics import (
    forward_kinematics,
    local_transforms,
    resample_local,
    tpose_frame0,
    true_fps,
)

__all__ = [
    "BONE_NAMES",
    "BVH_TO_WORLD",
    "MotionClip",
    "MotionSource",
    "RIG_BONES",
    "detect_scheme",
    "load_motion",
    "motion_from_bvh",
    "standing_height",
]

log = logging.getLogger(__name__)

#: (bone, parent, continuing child, rest length in metres) of ../shared/body/rig.cmu_mb.json, in
#: parent-first order.  The continuing child is the child whose head is this bone's tail; the
#: lengths are from the rig's ``default_position`` values (used only for default fractions).
RIG_BONES: tuple[tuple[str, str, str, float], ...] = (
    ("Hips", "", "LowerBack", 0.0887),
    ("LHipJoint", "Hips", "LeftUpLeg", 0.1020), ("LeftUpLeg", "LHipJoint", "LeftLeg", 0.3944),
    ("LeftLeg", "LeftUpLeg", "LeftFoot", 0.4076), ("LeftFoot", "LeftLeg", "LeftToeBase", 0.1389),
    ("LeftToeBase", "LeftFoot", "", 0.0183),
    ("RHipJoint", "Hips", "RightUpLeg", 0.1020), ("RightUpLeg", "RHipJoint", "RightLeg", 0.3944),
    ("RightLeg", "RightUpLeg", "RightFoot", 0.4076),
    ("RightFoot", "RightLeg", "RightToeBase", 0.1389), ("RightToeBase", "RightFoot", "", 0.0183),
    ("LowerBack", "Hips", "Spine", 0.1424), ("Spine", "LowerBack", "Spine1", 0.1443),
    ("Spine1", "Spine", "Neck", 0.1766), ("Neck", "Spine1", "Neck1", 0.0541),
    ("Neck1", "Neck", "Head", 0.0541), ("Head", "Neck1", "", 0.1481),
    ("LeftShoulder", "Spine1", "LeftArm", 0.1491), ("LeftArm", "LeftShoulder", "LeftForeArm", 0.2421),
    ("LeftForeArm", "LeftArm", "LeftHand", 0.2386), ("LeftHand", "LeftForeArm", "LeftFingerBase", 0.0322),
    ("LeftFingerBase", "LeftHand", "LeftHandFinger1", 0.0747),
    ("LeftHandFinger1", "LeftFingerBase", "", 0.0258), ("LThumb", "LeftHand", "", 0.0309),
    ("RightShoulder", "Spine1", "RightArm", 0.1491),
    ("RightArm", "RightShoulder", "RightForeArm", 0.2421),
    ("RightForeArm", "RightArm", "RightHand", 0.2386),
    ("RightHand", "RightForeArm", "RightFingerBase", 0.0322),
    ("RightFingerBase", "RightHand", "RightHandFinger1", 0.0747),
    ("RightHandFinger1", "RightFingerBase", "", 0.0258), ("RThumb", "RightHand", "", 0.0309),
)  # fmt: skip
#: the 31 rig bone names, in :data:`RIG_BONES` order (= MotionClip.bone_names)
BONE_NAMES: tuple[str, ...] = tuple(b[0] for b in RIG_BONES)
_PARENT = {b: p for b, p, _, _ in RIG_BONES}
_NEXT = {b: c for b, _, c, _ in RIG_BONES}
_LENGTH = {b: n for b, _, _, n in RIG_BONES}


#: BVH (Y up) -> world (Z up): (x, y, z) -> (x, -z, y); det = +1
BVH_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


# --------------------------------------------------------------------------------------------
# mapping BVH joints onto the rig's bones

# a point: sum of weight * (p_joint + G_joint @ offset), offset in file units
_Point = list[tuple[float, int, np.ndarray]]
_ZERO = np.zeros(3)


@dataclass(frozen=True, kw_only=True)
class MotionSource:
    """Where a :class:`MotionClip` came from and how it was read.

    Attributes
    ----------
    file : Path
        The BVH file.
    scheme : str
        Name of the name map used.
    header_fps : float
        ``1 / Frame Time`` as written.
    source_fps : float
        The rate the file was taken to play at (see :func:`true_fps`).
    fps_reason : str
        ``"header"``, ``"CMU trial table"`` or ``"override"``.
    dropped_tpose_frame : bool
        Whether frame 0 was a synthetic T-pose and was left out.
    rest : str
        ``"offsets"`` (the OFFSET skeleton) or ``"frame N"`` (file frame N).
    metres_per_unit : float
        Scale applied to the file's lengths.
    derived_bones : tuple of str
        Rig bones the scheme lacks, derived from their neighbours.
    """

    file: Path
    scheme: str
    header_fps: float
    source_fps: float
    fps_reason: str
    dropped_tpose_frame: bool
    rest: str
    metres_per_unit: float
    derived_bones: tuple[str, ...]


@dataclass(frozen=True, kw_only=True, eq=False)
class MotionClip:
    """Motion expressed on the rig's 31 bones, in world coordinates (metres, Z up).

    Attributes
    ----------
    fps : float
        Frames per second of ``heads``, ``tails``, ``rotations``.
    bone_names : tuple of str
        The rig's bones (:data:`BONE_NAMES`), ``B = 31``.
    rest_heads, rest_tails : (B, 3) ndarray
        Bone heads and tails in the rest pose (the OFFSET skeleton unless ``source.rest`` says
        otherwise), metres.  A bone may have zero length (e.g. ``Spine1`` of the cgspeed
        MotionBuilder skeleton, whose Neck joint sits on the Spine1 joint).
    heads, tails : (T, B, 3) ndarray
        Bone heads and tails at each frame, metres.
    rotations : (T, B, 3, 3) ndarray
        World rotation of each bone relative to its own rest world orientation, so that
        ``rotations[t, b] @ (rest_tails[b] - rest_heads[b]) == tails[t, b] - heads[t, b]``.
    source : MotionSource
        File, scheme and reading details.
    """

    fps: float
    bone_names: tuple[str, ...]
    rest_heads: np.ndarray
    rest_tails: np.ndarray
    heads: np.ndarray
    tails: np.ndarray
    rotations: np.ndarray
    source: MotionSource

    @property
    def n_frames(self) -> int:
        """Number of frames ``T``."""
        return int(self.heads.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.n_frames - 1) / self.fps if self.n_frames else 0.0

    @property
    def times(self) -> np.ndarray:
        """(T,) seconds of each frame from the first."""
        return np.arange(self.n_frames) / self.fps

    def bone_index(self, name: str) -> int:
        """Index of bone ``name`` in :attr:`bone_names`."""
        try:
            return self.bone_names.index(name)
        except ValueError:
            raise MotionError(f"no bone {name!r}; bones are {', '.join(self.bone_names)}") from None

    def joint_positions26(self) -> np.ndarray:
        """(T, 26, 3) the 26 joints of CONTRACT §4 (bone heads and tails), metres.

        On the mocap skeleton: joints that the scheme places at one point coincide (cgspeed
        MotionBuilder: Hips = LowerBack, Spine1 = Neck = LeftShoulder = RightShoulder).
        """
        cols = [self.bone_index(bone) for _, bone, _ in JOINTS26]
        is_tail = np.array([end == "tail" for _, _, end in JOINTS26])
        return np.where(is_tail[None, :, None], self.tails[:, cols], self.heads[:, cols])


def _descendant(bvh: BvhFile, joint: int, ancestor: int) -> bool:
    while joint >= 0:
        joint = bvh.joints[joint].parent
        if joint == ancestor:
            return True
    return False


class _Plan:
    """Which BVH joint drives each rig bone, and its head and tail as points on the skeleton."""

    def __init__(self, bvh: BvhFile, name_map: NameMap):
        self.bvh, self.map = bvh, name_map
        where = f"{bvh.path} (name map {name_map.path or name_map.name})"
        mapped: dict[str, int] = {}
        for j, joint in enumerate(bvh.joints):
            for bone in name_map.bones.get(joint.name, ()):
                if bone not in _PARENT:
                    raise MotionError(f"{where}: {joint.name!r} maps to {bone!r}, which is not "
                                      f"a rig bone; use one of {', '.join(BONE_NAMES)}")
                if bone in mapped:
                    raise MotionError(f"{where}: both {bvh.joints[mapped[bone]].name!r} and "
                                      f"{joint.name!r} map to {bone!r}; map only one")
                mapped[bone] = j
        if "Hips" not in mapped:
            raise MotionError(f"{where}: no joint maps to the root bone 'Hips'; is this the "
                              "right name map?")
        self.frame: dict[str, int] = {}
        self.head: dict[str, _Point] = {}
        self.tail: dict[str, _Point] = {}
        for bone in BONE_NAMES:
            if bone in mapped:
                self.frame[bone] = mapped[bone]
                self.head[bone] = [(1.0, mapped[bone], _ZERO)]
                ancestor = _PARENT[bone]
                while ancestor and ancestor not in mapped:
                    ancestor = _PARENT[ancestor]
                if ancestor and mapped[bone] != mapped[ancestor] and not _descendant(
                        bvh, mapped[bone], mapped[ancestor]):
                    raise MotionError(
                        f"{where}: {bvh.joints[mapped[bone]].name!r} ({bone}) is not below "
                        f"{bvh.joints[mapped[ancestor]].name!r} ({ancestor}) in the file; fix "
                        "the name map")
            else:
                self.frame[bone] = self.frame[_PARENT[bone]]
        self.derived = tuple(b for b in BONE_NAMES if b not in mapped)
        self.zero: list[str] = []  # chains left without a tail
        for bone in BONE_NAMES:  # chains that continue a mapped bone (Spine after LowerBack)
            if bone in mapped:
                self._fill(bone, self.head[bone], mapped)
        for bone in BONE_NAMES:  # branches that start with a missing bone (LHipJoint)
            if bone not in self.head:
                self._fill(None, self.head[_PARENT[bone]], mapped, first=bone)
        if self.zero:
            log.warning("%s: no End Site, [tails] entry or single child to end %s: zero "
                        "length at their start", bvh.path, ", ".join(self.zero))

    def _leaf_end(self, j: int) -> _Point | None:
        joint = self.bvh.joints[j]
        for offset in joint.end_sites:
            if np.any(offset != 0.0):
                return [(1.0, j, offset)]
        spec = self.map.tails.get(joint.name)
        if isinstance(spec, tuple):
            return [(1.0, j, np.asarray(spec, dtype=np.float64))]
        if isinstance(spec, str):
            k = self.bvh.index(spec)
            if not _descendant(self.bvh, k, j):
                raise MotionError(f"{self.map.path}: [tails] {joint.name} = {spec!r} is not "
                                  f"below {joint.name!r} in {self.bvh.path}")
            return [(1.0, k, _ZERO)]
        children = [k for k, c in enumerate(self.bvh.joints) if c.parent == j]
        return [(1.0, children[0], _ZERO)] if len(children) == 1 else None

    def _fill(self, start_bone: str | None, start: _Point, mapped: dict[str, int],
              first: str | None = None) -> None:
        run: list[str] = [] if first is None else [first]
        nxt = _NEXT[start_bone] if first is None else _NEXT[first]
        while nxt and nxt not in mapped:
            run.append(nxt)
            nxt = _NEXT[nxt]
        if nxt:
            end = self.head[nxt]
        elif start_bone is not None:
            end = self._leaf_end(mapped[start_bone])
        else:
            end = None  # a branch of missing bones ending in a leaf: nothing to place it by
        if end is None:
            self.zero.append("/".join(b for b in (start_bone, *run) if b))
            end = start
        lengths = ([_LENGTH[start_bone]] if start_bone else []) + [_LENGTH[b] for b in run]
        total = sum(lengths) or 1.0
        points = []
        for i, bone in enumerate(run):
            default = sum(lengths[: i + (1 if start_bone else 0)]) / total
            f_head, _ = self.map.fractions.get(bone, (default, None))
            points.append(_lerp(start, end, f_head))
            self.head[bone] = points[-1]
        if start_bone:
            self.tail[start_bone] = points[0] if run else end
        for i, bone in enumerate(run):
            if i + 1 < len(run):
                self.tail[bone] = points[i + 1]
            elif nxt:
                self.tail[bone] = end
            else:
                f_tail = self.map.fractions.get(bone, (0.0, None))[1]
                self.tail[bone] = _lerp(start, end, 1.0 if f_tail is None else f_tail)


def _lerp(a: _Point, b: _Point, f: float) -> _Point:
    return [(w * (1.0 - f), j, o) for w, j, o in a] + [(w * f, j, o) for w, j, o in b]


def _evaluate(point: _Point, g: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(F, 3) positions of a point given global rotations (F, J, 3, 3) and positions (F, J, 3)."""
    out = np.zeros((p.shape[0], 3))
    for w, j, o in point:
        if w != 0.0:
            out += w * (p[:, j] + g[:, j] @ o)
    return out


def detect_scheme(names, maps: dict[str, NameMap] | None = None) -> NameMap:
    """The name map whose ``detect`` joints are all among ``names``.

    Raises
    ------
    MotionError
        If none or several match (the message lists the known schemes).
    """
    maps = builtin_name_maps() if maps is None else maps
    hits = [m for m in maps.values() if m.matches(names)]
    if len(hits) == 1:
        return hits[0]
    known = ", ".join(sorted(maps))
    if not hits:
        raise MotionError(f"joint names ({', '.join(list(names)[:6])}, ...) match no known BVH "
                          f"naming scheme ({known}); write a name map TOML (docs/motion.md) and "
                          "pass it as bvh_map=FILE")
    raise MotionError(f"joint names match several schemes ({', '.join(m.name for m in hits)}); "
                      "choose one with scheme=NAME")


def motion_from_bvh(bvh: BvhFile, name_map: NameMap, *, fps: float | None = None,
                    source_fps: float | None = None, drop_tpose_frame: bool = True,
                    rest: int | str | None = None) -> MotionClip:
    """Map a parsed BVH onto the rig's bones (pure; :func:`load_motion` reads the files).

    Parameters
    ----------
    bvh : BvhFile
    name_map : NameMap
    fps : float, optional
        Resample to this rate (local rotations by slerp, translations linearly, then FK).
    source_fps : float, optional
        The rate the file really plays at, overriding :func:`true_fps`.
    drop_tpose_frame : bool
        Leave out frame 0 if :func:`tpose_frame0` says it is a synthetic T-pose.
    rest : int or str, optional
        The rest pose that ``rest_heads``/``rest_tails`` show and ``rotations`` are relative to:
        ``"offsets"`` (the OFFSET skeleton, all channels zero), ``"upright"`` (the clip frame
        standing tallest on both feet with the hands low), or a file frame index (0-based,
        before any dropping: ``0`` is the synthetic T-pose of a cgspeed file).  By default the name
        map's ``rest`` (``"offsets"`` unless the OFFSET skeleton is not a human pose).

    Returns
    -------
    MotionClip
    """
    plan = _Plan(bvh, name_map)
    if source_fps is not None:
        if not source_fps > 0:
            raise ParameterError(f"source_fps must be > 0, got {source_fps}")
        src_fps, reason = float(source_fps), "override"
    else:
        src_fps, reason = true_fps(bvh, name_map)
    if reason == "CMU trial table" and abs(src_fps - bvh.header_fps) > 1e-3 * src_fps:
        log.info("%s: header says %.3f fps, the CMU index %.1f fps; using %.1f", bvh.path,
                 bvh.header_fps, src_fps, src_fps)
    parents = [j.parent for j in bvh.joints]
    replace = name_map.position_channels == "replace"
    dropped = drop_tpose_frame and tpose_frame0(bvh)
    motion = bvh.motion[1:] if dropped else bvh.motion
    if motion.shape[0] == 0:
        raise MotionError(f"{bvh.path}: no motion frames")
    rot, trans = local_transforms(bvh, motion, replace_offset=replace)
    out_fps = src_fps
    if fps is not None:
        if not fps > 0:
            raise ParameterError(f"fps must be > 0, got {fps}")
        if abs(fps - src_fps) > 1e-9 * src_fps:
            rot, trans = resample_local(rot, trans, src_fps, fps)
        out_fps = float(fps)
    g, p = forward_kinematics(parents, rot, trans)
    scale, c = name_map.metres_per_unit, BVH_TO_WORLD

    def world(points: dict[str, _Point], gg: np.ndarray, pp: np.ndarray) -> np.ndarray:
        xyz = np.stack([_evaluate(points[b], gg, pp) for b in BONE_NAMES], axis=1)
        return scale * xyz @ c.T

    heads, tails = world(plan.head, g, p), world(plan.tail, g, p)
    rest = name_map.rest if rest is None else rest
    if isinstance(rest, str) and rest == "offsets":
        g0, p0 = forward_kinematics(parents, *local_transforms(
            bvh, np.zeros((1, bvh.n_channels)), replace_offset=replace))
    elif isinstance(rest, str) and rest == "upright":
        k = int(np.argmax(_upright_score(heads, tails)))
        g0, p0, rest = g[k:k + 1], p[k:k + 1], f"upright: clip frame {k}"
    elif isinstance(rest, int | np.integer) and 0 <= rest < bvh.n_frames:
        g0, p0 = forward_kinematics(parents, *local_transforms(
            bvh, bvh.motion[rest:rest + 1], replace_offset=replace))
        rest = f"file frame {rest}"
    else:
        raise ParameterError(f"rest must be 'offsets', 'upright' or a frame index in "
                             f"0..{bvh.n_frames - 1} of {bvh.path}, got {rest!r}")
    frames = np.array([plan.frame[b] for b in BONE_NAMES])
    rel = g[:, frames] @ np.swapaxes(g0[0, frames], -1, -2)[None]
    clip = MotionClip(
        fps=out_fps, bone_names=BONE_NAMES,
        rest_heads=world(plan.head, g0, p0)[0], rest_tails=world(plan.tail, g0, p0)[0],
        heads=heads, tails=tails, rotations=c @ rel @ c.T,
        source=MotionSource(
            file=bvh.path, scheme=name_map.name, header_fps=bvh.header_fps, source_fps=src_fps,
            fps_reason=reason, dropped_tpose_frame=dropped, rest=str(rest),
            metres_per_unit=scale, derived_bones=plan.derived,
        ),
    )
    _check_rigid(clip)
    return clip


def _upright_score(heads: np.ndarray, tails: np.ndarray) -> np.ndarray:
    """(T,) how well each frame serves as a rest pose: standing tall on both feet, hands low.

    Height of the top of the head above the higher ankle, less how far the hands are above the
    shoulders; frames with an ankle more than 15 cm above the clip's floor (the 5th percentile
    of the lower ankle) score -inf unless no frame qualifies.
    """
    b = BONE_NAMES.index
    ankles = heads[:, [b("LeftFoot"), b("RightFoot")], 2]
    hands = heads[:, [b("LeftHand"), b("RightHand")], 2]
    shoulders = heads[:, [b("LeftArm"), b("RightArm")], 2]
    score = tails[:, b("Head"), 2] - ankles.max(axis=1)
    score = score - np.clip(hands - shoulders, 0.0, None).sum(axis=1)
    grounded = ankles.max(axis=1) <= np.percentile(ankles.min(axis=1), 5) + 0.15
    return np.where(grounded, score, -np.inf) if grounded.any() else score


def _check_rigid(clip: MotionClip) -> None:
    """Warn about bones whose tail does not follow their rotation (a name map skipping a joint
    that moves)."""
    rest = clip.rest_tails - clip.rest_heads
    now = clip.tails - clip.heads
    err = np.linalg.norm(np.einsum("tbij,bj->tbi", clip.rotations, rest) - now, axis=-1).max(0)
    bad = [f"{b} ({e * 1000:.1f} mm)" for b, e in zip(clip.bone_names, err, strict=True)
           if e > 1e-4]
    if bad:
        log.warning("%s: tails do not follow the bone rotation for %s; the name map skips a "
                    "moving joint", clip.source.file, ", ".join(bad))


def load_motion(path: Path, *, scheme: str | None = None, name_map: Path | None = None,
                fps: float | None = None, source_fps: float | None = None,
                drop_tpose_frame: bool = True, rest: int | str | None = None) -> MotionClip:
    """Read a BVH file and express its motion on the rig's bones.

    Parameters
    ----------
    path : Path
        The ``.bvh`` file.
    scheme : str, optional
        Name of the naming scheme (``"cmu_mb"``, ``"cmu_daz"``, ``"iclone_cc"``, or the name in
        ``name_map``).  By default detected from the joint names.
    name_map : Path, optional
        A user's name-map TOML (``--bvh-map``); used when ``scheme`` is None or names it.
    fps : float, optional
        Resample to this frame rate.
    source_fps : float, optional
        The file's true frame rate, if its header is wrong and no table knows it.
    drop_tpose_frame : bool
        Leave out a synthetic T-pose in frame 0 (detected from the data).
    rest : int or str, optional
        Rest pose: ``"offsets"``, ``"upright"`` or a file frame index; see
        :func:`motion_from_bvh`.  By default the name map's (``"upright"`` for iClone, whose
        OFFSET skeleton is not a human pose; ``"offsets"`` otherwise).

    Returns
    -------
    MotionClip

    Raises
    ------
    MotionError
        Malformed BVH or name map, unknown or ambiguous scheme.
    """
    bvh = read_bvh(Path(path))
    maps = builtin_name_maps()
    user = read_name_map(Path(name_map)) if name_map is not None else None
    if user is not None and scheme in (None, user.name):
        chosen = user
    elif scheme is not None:
        if user is not None:
            maps = {**maps, user.name: user}
        if scheme not in maps:
            raise MotionError(f"unknown BVH scheme {scheme!r}; known: {', '.join(sorted(maps))}")
        chosen = maps[scheme]
    else:
        try:
            chosen = detect_scheme(bvh.names, maps)
        except MotionError as exc:
            raise MotionError(f"{bvh.path}: {exc}") from None
    log.debug("%s: scheme %s", bvh.path, chosen.name)
    return motion_from_bvh(bvh, chosen, fps=fps, source_fps=source_fps,
                           drop_tpose_frame=drop_tpose_frame, rest=rest)


def standing_height(clip: MotionClip, *, percentile: float = 95.0) -> float:
    """Standing height seen in a clip, metres.

    The ``percentile`` over frames of the vertical distance from the lowest foot point (ankles,
    toe bases, toe ends) up to the top of the head (``Head`` tail).  A joint-based stature: the
    soles and the scalp lie a few centimetres beyond.
    """
    top = clip.tails[:, clip.bone_index("Head"), 2]
    feet = [clip.heads[:, clip.bone_index(b), 2] for b in
            ("LeftFoot", "LeftToeBase", "RightFoot", "RightToeBase")]
    feet += [clip.tails[:, clip.bone_index(b), 2] for b in ("LeftToeBase", "RightToeBase")]
    return float(np.percentile(top - np.min(feet, axis=0), percentile))
