"""Biovision hierarchy (BVH) motion files, and the TOML name maps that describe their joints.

A BVH file has two parts::

    HIERARCHY
    ROOT Hips
    {
        OFFSET 0.0 0.0 0.0
        CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
        JOINT LeftUpLeg
        {
            OFFSET 1.36 -1.79 0.84
            CHANNELS 3 Zrotation Yrotation Xrotation
            End Site
            {
                OFFSET 0.0 -7.0 0.0
            }
        }
    }
    MOTION
    Frames: 2
    Frame Time: 0.0083333
    9.37 17.87 -17.32 0 0 0 0 0 0
    9.40 17.86 -17.30 1 0 0 0 0 0

Keywords are read case-insensitively; CRLF or LF line ends, tabs or spaces, ``Frames:\\t2`` and
``.0083333`` are all accepted.  This module only parses: forward kinematics, units, axes and name
mapping are in :mod:`semvol_cli.synth.motion`.  Every malformed file raises
:class:`~semvol_cli.errors.MotionError` naming the file and the line.
"""

from __future__ import annotations

import logging
import tomllib
from dataclasses import dataclass, field
from importlib.resources import files
from pathlib import Path

import numpy as np

from semvol_cli.errors import MotionError

__all__ = [
    "CHANNEL_NAMES",
    "BvhFile",
    "BvhJoint",
    "NameMap",
    "builtin_name_maps",
    "read_bvh",
    "read_name_map",
]

log = logging.getLogger(__name__)

#: The six channel names of the BVH format, in their canonical spelling.
CHANNEL_NAMES = ("Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation")
_CANONICAL = {c.lower(): c for c in CHANNEL_NAMES}


@dataclass(frozen=True, kw_only=True, eq=False)
class BvhJoint:
    """One joint of a BVH hierarchy.

    Attributes
    ----------
    name : str
        The joint name as written after ``ROOT``/``JOINT``.
    parent : int
        Index of the parent joint in :attr:`BvhFile.joints`; ``-1`` for a root.
    offset : (3,) ndarray
        ``OFFSET`` from the parent joint, in file units, in the parent's frame.
    channels : tuple of str
        Channel names in file order (canonical spelling, e.g. ``"Zrotation"``).
    channel_start : int
        Column of the first channel in :attr:`BvhFile.motion`.
    end_sites : tuple of (3,) ndarray
        Offsets of the ``End Site`` blocks of this joint (usually zero or one).
    line : int
        1-based line of the ``ROOT``/``JOINT`` keyword, for messages.
    """

    name: str
    parent: int
    offset: np.ndarray
    channels: tuple[str, ...]
    channel_start: int
    end_sites: tuple[np.ndarray, ...] = ()
    line: int = 0


@dataclass(frozen=True, kw_only=True, eq=False)
class BvhFile:
    """The parsed contents of a BVH file.

    Attributes
    ----------
    path : Path
        Where it was read from.
    joints : tuple of BvhJoint
        Joints in file (depth-first) order; a parent always precedes its children.
    frame_time : float
        ``Frame Time`` of the header in seconds.  Some files lie: see
        :func:`semvol_cli.synth.motion.true_fps`.
    motion : (F, C) ndarray of float64
        One row per frame, the channels of all joints in file order.
    """

    path: Path
    joints: tuple[BvhJoint, ...]
    frame_time: float
    motion: np.ndarray

    @property
    def names(self) -> tuple[str, ...]:
        """Joint names in file order."""
        return tuple(j.name for j in self.joints)

    @property
    def n_frames(self) -> int:
        """Number of frames ``F``."""
        return int(self.motion.shape[0])

    @property
    def n_channels(self) -> int:
        """Number of channels ``C`` over all joints."""
        return int(self.motion.shape[1])

    @property
    def n_end_sites(self) -> int:
        """Number of ``End Site`` blocks."""
        return sum(len(j.end_sites) for j in self.joints)

    @property
    def header_fps(self) -> float:
        """``1 / frame_time``, as the header states it (not rounded)."""
        return 1.0 / self.frame_time

    def index(self, name: str) -> int:
        """Index of the joint called ``name``; :class:`MotionError` if absent."""
        for i, joint in enumerate(self.joints):
            if joint.name == name:
                return i
        raise MotionError(f"{self.path}: no joint named {name!r}")


def _fail(path: Path, line: int, message: str) -> MotionError:
    return MotionError(f"{path}:{line}: {message}; the BVH file is malformed, re-export it")


def _floats(path: Path, line: int, tokens: list[str], count: int, what: str) -> np.ndarray:
    if len(tokens) != count:
        raise _fail(path, line, f"{what} needs {count} numbers, got {len(tokens)}")
    try:
        values = np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError as exc:
        raise _fail(path, line, f"{what}: {exc}") from None
    if not np.all(np.isfinite(values)):
        raise _fail(path, line, f"{what} is not finite")
    return values


def _channel_list(path: Path, lineno: int, tokens: list[str]) -> tuple[str, ...]:
    """The canonical channel names of a ``CHANNELS <count> <name>...`` line (split into ``tokens``)."""
    try:
        count = int(tokens[1])
    except (IndexError, ValueError):
        raise _fail(path, lineno, "CHANNELS needs a count") from None
    names = tokens[2:]
    if len(names) != count:
        raise _fail(path, lineno, f"CHANNELS {count} lists {len(names)} names")
    try:
        canonical = tuple(_CANONICAL[c.lower()] for c in names)
    except KeyError as exc:
        raise _fail(path, lineno, f"unknown channel {exc.args[0]!r}; expected one of "
                                  f"{', '.join(CHANNEL_NAMES)}") from None
    if len(set(canonical)) != len(canonical):
        raise _fail(path, lineno, "a channel is listed twice")
    return canonical


def _set_offset(path: Path, lineno: int, joint: dict, offset: np.ndarray, *, end_site: bool) -> None:
    """Record an OFFSET line in ``joint`` (its own offset, or that of its open End Site)."""
    if end_site:
        if joint["end_sites"][-1] is not None:
            raise _fail(path, lineno, "second OFFSET in an End Site")
        joint["end_sites"][-1] = offset
    elif joint["offset"] is not None:
        raise _fail(path, lineno, f"second OFFSET in joint {joint['name']!r}")
    else:
        joint["offset"] = offset


def _parse_hierarchy(path: Path, lines: list[str]) -> tuple[list[BvhJoint], int]:
    """Joints of the HIERARCHY section and the index of the ``MOTION`` line."""
    n = 0
    while n < len(lines) and not lines[n].strip():
        n += 1
    if n == len(lines) or lines[n].split()[0].upper() != "HIERARCHY":
        raise _fail(path, n + 1, "expected 'HIERARCHY' as the first word")
    n += 1
    joints: list[dict] = []
    stack: list[tuple[str, int]] = []  # ("joint" | "end", owning joint index) of open blocks
    pending: tuple[str, int, int] | None = None  # (kind, joint, line) awaiting '{'
    channel_count = 0
    while n < len(lines):
        tokens = lines[n].split()
        lineno = n + 1
        n += 1
        if not tokens:
            continue
        word = tokens[0].upper()
        in_end = bool(stack) and stack[-1][0] == "end"
        if pending is not None and word != "{":
            raise _fail(path, lineno, f"expected '{{' after line {pending[2]}")
        if word in ("ROOT", "JOINT"):
            if (word == "ROOT") == bool(stack) or in_end:
                raise _fail(path, lineno, f"{word} {'inside a block' if stack else 'at top level'}")
            name = " ".join(tokens[1:])
            if not name:
                raise _fail(path, lineno, f"{word} without a name")
            joints.append({"name": name, "parent": stack[-1][1] if stack else -1, "offset": None,
                           "channels": None, "channel_start": channel_count, "end_sites": [],
                           "line": lineno})
            pending = ("joint", len(joints) - 1, lineno)
        elif word == "END":
            if not stack or in_end:
                raise _fail(path, lineno, "End Site outside a joint")
            pending = ("end", stack[-1][1], lineno)
        elif word == "{":
            if pending is None or len(tokens) > 1:
                raise _fail(path, lineno, "unexpected '{'")
            stack.append((pending[0], pending[1]))
            if pending[0] == "end":
                joints[pending[1]]["end_sites"].append(None)
            pending = None
        elif word == "}":
            if not stack:
                raise _fail(path, lineno, "unbalanced '}'")
            kind, index = stack.pop()
            joint = joints[index]
            if kind == "end" and joint["end_sites"][-1] is None:
                raise _fail(path, lineno, f"End Site of {joint['name']!r} has no OFFSET")
            if kind == "joint" and (joint["offset"] is None or joint["channels"] is None):
                raise _fail(path, lineno, f"joint {joint['name']!r} lacks OFFSET or CHANNELS")
        elif word == "OFFSET":
            if not stack:
                raise _fail(path, lineno, "OFFSET outside a joint")
            _set_offset(path, lineno, joints[stack[-1][1]], _floats(path, lineno, tokens[1:], 3, "OFFSET"),
                        end_site=in_end)
        elif word == "CHANNELS":
            if not stack or in_end:
                raise _fail(path, lineno, "CHANNELS outside a joint")
            joint = joints[stack[-1][1]]
            if joint["channels"] is not None:
                raise _fail(path, lineno, f"second CHANNELS in joint {joint['name']!r}")
            joint["channels"] = _channel_list(path, lineno, tokens)
            joint["channel_start"] = channel_count
            channel_count += len(joint["channels"])
        elif word == "MOTION":
            if stack or pending is not None or not joints:
                raise _fail(path, lineno, f"MOTION before the hierarchy is complete "
                                          f"({len(stack)} block(s) left open)")
            out = [BvhJoint(name=j["name"], parent=j["parent"], offset=j["offset"],
                            channels=j["channels"], channel_start=j["channel_start"],
                            end_sites=tuple(j["end_sites"]), line=j["line"]) for j in joints]
            return out, n - 1
        else:
            raise _fail(path, lineno, f"unexpected {tokens[0]!r} in the hierarchy")
    raise _fail(path, len(lines), "no MOTION section (the file is truncated)")


def _header_value(path: Path, lines: list[str], n: int, key: str) -> str:
    """The value after ``key:`` on line ``n`` (0-based)."""
    text = lines[n].strip() if n < len(lines) else ""
    head, sep, value = text.partition(":")
    if not sep or " ".join(head.split()).lower() != key.lower() or not value.strip():
        raise _fail(path, n + 1, f"expected '{key}: <value>'")
    return value.strip()


def read_bvh(path: Path) -> BvhFile:
    """Read a BVH file.

    Parameters
    ----------
    path : Path
        The ``.bvh`` file.

    Returns
    -------
    BvhFile
        Joints, header frame time and the ``(F, C)`` channel values, as written (file units,
        degrees, no axis change).

    Raises
    ------
    MotionError
        If the file cannot be read, the hierarchy is unbalanced or incomplete, a channel name is
        unknown, or the motion does not hold ``Frames x channels`` finite numbers.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise MotionError(f"{path}: cannot read the BVH file ({exc})") from exc
    text = raw.decode("utf-8", errors="replace")
    lines = text.splitlines()
    joints, motion_line = _parse_hierarchy(path, lines)
    n_channels = sum(len(j.channels) for j in joints)
    try:
        frames = int(_header_value(path, lines, motion_line + 1, "Frames"))
    except ValueError:
        raise _fail(path, motion_line + 2, "'Frames:' is not an integer") from None
    try:
        frame_time = float(_header_value(path, lines, motion_line + 2, "Frame Time"))
    except ValueError:
        raise _fail(path, motion_line + 3, "'Frame Time:' is not a number") from None
    if frames < 0 or not (np.isfinite(frame_time) and frame_time > 0):
        raise _fail(path, motion_line + 2, f"Frames {frames} / Frame Time {frame_time} invalid")
    first = motion_line + 3
    body = lines[first:]
    try:
        values = np.array(" ".join(body).split(), dtype=np.float64)
    except ValueError:
        values = None
    if values is None or values.size != frames * n_channels or not np.all(np.isfinite(values)):
        raise _locate_motion_error(path, body, first, frames, n_channels)
    motion = values.reshape(frames, n_channels)
    log.debug("%s: %d joints, %d channels, %d frames", path, len(joints), n_channels, frames)
    return BvhFile(path=path, joints=tuple(joints), frame_time=frame_time, motion=motion)


def _locate_motion_error(path: Path, body: list[str], first: int, frames: int,
                         n_channels: int) -> MotionError:
    """The error for a motion section that is not ``frames x n_channels`` finite numbers."""
    row = 0
    for k, text in enumerate(body):
        tokens = text.split()
        if not tokens:
            continue
        lineno = first + k + 1
        for token in tokens:
            try:
                ok = np.isfinite(float(token))
            except ValueError:
                ok = False
            if not ok:
                return _fail(path, lineno, f"frame {row}: {token!r} is not a finite number")
        if row >= frames:
            return _fail(path, lineno, f"more frame lines than 'Frames: {frames}'")
        if len(tokens) != n_channels:
            return _fail(path, lineno, f"frame {row} has {len(tokens)} values, the hierarchy "
                                       f"declares {n_channels} channels")
        row += 1
    return _fail(path, first + len(body), f"only {row} of {frames} frames (truncated file)")


# --------------------------------------------------------------------------------------------
# Name maps (TOML data files)


@dataclass(frozen=True, kw_only=True)
class NameMap:
    """How the joints of one BVH naming scheme map onto the rig's bones (a TOML data file).

    Attributes
    ----------
    name : str
        Scheme name (``"cmu_mb"``, ``"cmu_daz"``, ``"iclone_cc"``, or a user's).
    description : str
        Free text.
    metres_per_unit : float
        Scale of the file's OFFSET and position values, metres per file unit.
    bones : dict of str to tuple of str
        Scheme joint name -> rig bone name(s).  Several scheme names may map to one bone (aliases
        of different releases; a file may use only one of them), and one joint may drive several
        bones (iClone's CC_Base_Pelvis -> LHipJoint and RHipJoint).  Unlisted joints are carried
        along by forward kinematics but not reported.
    detect : tuple of str
        Joint names that identify the scheme: a file is of this scheme when it has all of them.
    tails : dict of str to (3-tuple of float or str)
        Scheme joint name -> where the tail of its bone lies when the file gives no non-zero End
        Site: an offset in the joint's own frame (file units) or the name of a child joint.
    fractions : dict of str to (float, float or None)
        Rig bone the scheme lacks -> (head, tail) position along the gap it fills, as fractions
        from the start (0) to the end (1) of the gap; ``tail`` only matters for a bone that ends
        a chain (toes).  Unlisted bones get fractions from the rig's own bone lengths.
    position_channels : str
        ``"add"`` (default): a joint's ``?position`` channels are added to its OFFSET (the
        cgspeed and iClone convention).  ``"replace"``: they replace it (Blender's exporter).
    cmu_trial_fps : bool
        True for conversions (cgspeed) that wrote ``Frame Time: 0.0083333`` for every CMU trial:
        a file named ``<subject>_<trial>.bvh`` then gets its true rate from :attr:`trial_fps`.
    trial_fps : dict of str to float
        ``"<subject>_<trial>"`` (two-digit zero padding at least) -> true frames per second.
    rest : str
        Default rest pose of clips of this scheme: ``"offsets"`` (the OFFSET skeleton) or
        ``"upright"`` (a standing frame of the clip, for schemes whose OFFSET skeleton is not a
        human pose); see :func:`semvol_cli.synth.motion.motion_from_bvh`.
    rest_pose : str
        What the OFFSET skeleton looks like, for documentation and messages.
    path : Path or None
        The TOML file it was read from.
    """

    name: str
    description: str = ""
    metres_per_unit: float
    bones: dict[str, tuple[str, ...]]
    detect: tuple[str, ...]
    tails: dict[str, tuple[float, float, float] | str] = field(default_factory=dict)
    fractions: dict[str, tuple[float, float | None]] = field(default_factory=dict)
    position_channels: str = "add"
    cmu_trial_fps: bool = False
    trial_fps: dict[str, float] = field(default_factory=dict)
    rest: str = "offsets"
    rest_pose: str = ""
    path: Path | None = None

    def matches(self, names) -> bool:
        """Whether a file with these joint names is of this scheme (has every ``detect`` name)."""
        have = set(names)
        return bool(self.detect) and all(n in have for n in self.detect)


_MAPS_DIR = "bvh_maps"


def _builtin_dir() -> Path:
    return Path(str(files("semvol_cli") / "data" / _MAPS_DIR))


def _expand_trials(path: Path, table: dict) -> dict[str, float]:
    """``{"60": {"fps": 60, "trials": "1-15"}}`` -> ``{"60_01": 60.0, ...}``."""
    out: dict[str, float] = {}
    for subject, spec in table.items():
        try:
            fps = float(spec["fps"])
            for part in str(spec["trials"]).split(","):
                lo, _, hi = part.strip().partition("-")
                for trial in range(int(lo), int(hi or lo) + 1):
                    out[f"{int(subject):02d}_{trial:02d}"] = fps
        except (KeyError, TypeError, ValueError) as exc:
            raise MotionError(f"{path}: [trial_fps] {subject} needs fps = <number> and "
                              f"trials = \"1-3,5\" ({exc})") from None
    return out


def _read_toml(path: Path, what: str) -> dict:
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise MotionError(f"{path}: cannot read the {what} ({exc})") from exc
    except tomllib.TOMLDecodeError as exc:
        raise MotionError(f"{path}: not valid TOML ({exc}); fix the {what}") from exc


def _parse_tail(value) -> tuple[float, float, float] | str:
    if isinstance(value, str):
        return value
    vec = tuple(float(v) for v in value)
    if len(vec) != 3 or not all(np.isfinite(vec)):
        raise ValueError(f"a tail is a joint name or 3 numbers, got {value!r}")
    return vec  # type: ignore[return-value]


def _parse_fraction(value) -> tuple[float, float | None]:
    if isinstance(value, int | float):
        return float(value), None
    head, tail = (float(v) for v in value)
    return head, tail


def read_name_map(path: Path) -> NameMap:
    """Read a name-map TOML file.

    The format (``docs/motion.md`` has the details)::

        [scheme]
        name = "my_scheme"
        metres_per_unit = 0.01
        detect = ["pelvis", "thigh_l"]      # all must be present for auto-detection
        [bones]                            # scheme joint = rig bone
        pelvis = "Hips"
        thigh_l = "LeftUpLeg"
        [tails]                            # optional: leaf tails without End Sites
        head = [0.0, 19.5, 1.0]
        [fractions]                        # optional: where derived bones start
        Spine = 0.5

    Raises
    ------
    MotionError
        If the file is not TOML or lacks ``[scheme]``/``[bones]`` entries of the right types.
    """
    path = Path(path)
    doc = _read_toml(path, "name map")
    scheme = doc.get("scheme", {})
    try:
        name = str(scheme["name"])
        scale = float(scheme["metres_per_unit"])
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError("metres_per_unit must be > 0")
        detect = tuple(str(n) for n in scheme.get("detect", ()))
        bones = {str(k): (v,) if isinstance(v, str) else tuple(v)
                 for k, v in doc.get("bones", {}).items()}
        if not bones or not all(v and all(isinstance(b, str) for b in v)
                                for v in bones.values()):
            raise ValueError("[bones] must map scheme joint names to rig bone names (a string "
                             "or a list of strings)")
        tails = {str(k): _parse_tail(v) for k, v in doc.get("tails", {}).items()}
        fractions = {str(k): _parse_fraction(v) for k, v in doc.get("fractions", {}).items()}
        rest = str(scheme.get("rest", "offsets"))
        if rest not in ("offsets", "upright"):
            raise ValueError(f"rest must be 'offsets' or 'upright', got {rest!r}")
        mode = str(scheme.get("position_channels", "add"))
        if mode not in ("add", "replace"):
            raise ValueError(f"position_channels must be 'add' or 'replace', got {mode!r}")
    except (KeyError, TypeError, ValueError) as exc:
        raise MotionError(f"{path}: bad name map ({exc}); it needs [scheme] name, "
                          "metres_per_unit, detect and a [bones] table (docs/motion.md)") from None
    trial_fps: dict[str, float] = {}
    table = scheme.get("trial_fps_table")
    if table:
        candidates = [path.parent / str(table), _builtin_dir() / str(table)]
        found = next((c for c in candidates if c.is_file()), None)
        if found is None:
            raise MotionError(f"{path}: trial_fps_table {table!r} not found beside the map or "
                              "among the built-in maps")
        trial_fps.update(_expand_trials(found, _read_toml(found, "trial table").get(
            "trial_fps", {})))
    trial_fps.update(_expand_trials(path, doc.get("trial_fps", {})))
    return NameMap(
        name=name, description=str(scheme.get("description", "")), metres_per_unit=scale,
        bones=dict(bones), detect=detect, tails=tails, fractions=fractions,
        position_channels=mode, cmu_trial_fps=bool(scheme.get("cmu_trial_fps", False)),
        trial_fps=trial_fps, rest=rest, rest_pose=str(scheme.get("rest_pose", "")), path=path,
    )


def builtin_name_maps() -> dict[str, NameMap]:
    """The name maps shipped in ``semvol_cli/data/bvh_maps`` (files not starting with ``_``)."""
    maps = [read_name_map(p) for p in sorted(_builtin_dir().glob("*.toml"))
            if not p.name.startswith("_")]
    return {m.name: m for m in maps}
