"""The people of every frame followed over time, with IDs that stay with them (pure numpy/scipy).

:func:`track_people` takes each frame's 3D people (:func:`~semvol_cli.geometry.people.associate_frame`)
and matches them to the tracks of the frames before:

* each live track predicts its pose in the new frame: its last pose moved by its velocity (the
  median motion of its joints between its last two frames, smoothed) times the frames since;
* the cost of giving a person to a track is the median distance between the joints of the
  prediction and of the person (:func:`~semvol_cli.geometry.people.pose_distance`, metres); the
  assignment of least total cost (``scipy.optimize.linear_sum_assignment``) is made over the pairs
  within ``max_jump_m``;
* a pair is **ambiguous** when another assignment (giving the person to another track, or the
  track to another person, or exchanging two pairs) costs less than ``ambiguity_m`` more: the people
  cannot be told apart there (they overlap in 3D).  The track then takes nobody in that frame (an
  empty frame, never one person's joints under another's ID) and keeps its prediction;
* a person given to no track starts a new one (newcomers of one frame the largest in the images
  first, so the IDs do not depend on the order of the detections); a track unseen for
  more than ``max_missing`` frames ends; tracks of fewer than ``min_frames`` frames are dropped.

IDs are 1, 2, ... in the order the tracks start (of the tracks kept).  :func:`choose_subject` picks one of them.

Where a frame's detections may be paired into people in several ways (2 views,
:func:`~semvol_cli.geometry.people.frame_hypotheses`), :func:`choose_hypotheses` first picks one per frame:
the sequence of least total cost over the take (Viterbi over the frames): how well each frame's pairs
meet (the sum of their ray distances) plus the change from one frame's people to the next's (the
least-cost assignment of their median joint distances, a person left unmatched costing
``max_jump_m``), so that a pairing the two views cannot refute in a frame is decided by the frames
before and after it, where it can be told.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from semvol_cli.errors import NoSubjectError, ParameterError
from semvol_cli.geometry.people import Hypothesis, PersonCandidate, pose_distance
from semvol_cli.joints import JOINT_NAMES, N_JOINTS

__all__ = ["PeopleTracks", "TrackingConfig", "check_subject", "choose_hypotheses", "choose_subject", "track_people",
           "where_is"]

#: a cost no pair within the gate reaches
_BLOCKED = 1e9
#: joints of the trunk: where a person is (the mean of those it has), for ordering and ``centre``
_TRUNK = tuple(JOINT_NAMES.index(n) for n in ("Hips", "LowerBack", "Spine1", "Neck", "LeftUpLeg", "RightUpLeg"))


@dataclass(frozen=True, kw_only=True)
class TrackingConfig:
    """Settings of the tracking over frames.

    Attributes
    ----------
    max_jump_m : float
        Largest distance (metres, median over joints) between a track's predicted pose and the
        person it takes in the next frame.
    max_missing : int
        Frames a track may go unseen before it ends.
    ambiguity_m : float
        A pair whose best alternative costs less than this more (metres) is ambiguous.
    min_frames : int
        Tracks seen in fewer frames are dropped.
    """

    max_jump_m: float = 0.5
    max_missing: int = 15
    ambiguity_m: float = 0.05
    min_frames: int = 5

    def __post_init__(self) -> None:
        if not self.max_jump_m > 0:
            raise ParameterError(f"max_jump_m must be positive, got {self.max_jump_m}")
        if not self.ambiguity_m >= 0:
            raise ParameterError(f"ambiguity_m must be >= 0, got {self.ambiguity_m}")
        if self.max_missing < 0 or self.min_frames < 1:
            raise ParameterError(f"max_missing must be >= 0 and min_frames >= 1, got {self.max_missing}, "
                                 f"{self.min_frames}")


@dataclass(frozen=True, kw_only=True, eq=False)
class PeopleTracks:
    """Every person of a take, frame by frame.

    Attributes
    ----------
    ids : tuple of int
        The ``N`` people's IDs (1, 2, ... in the order they appear).
    members : (T, N, C) int ndarray
        The index of each person's detection in each view and frame; -1 where none.
    joints : (T, N, 26, 3) ndarray
        The association's 3D joints (metres); NaN where the person is not seen or ambiguous.
    ambiguous : (T, N) bool ndarray
        Frames where the person could not be told apart from another one (left empty).
    sizes : (T, N) ndarray
        The person's 2D size in the frame (:attr:`~semvol_cli.geometry.people.PersonCandidate.size`), 0
        where not seen.
    """

    ids: tuple[int, ...]
    members: np.ndarray
    joints: np.ndarray
    ambiguous: np.ndarray
    sizes: np.ndarray

    @property
    def present(self) -> np.ndarray:
        """(T, N) bool: frames where the person has detections."""
        return (self.members >= 0).any(axis=-1)

    def column(self, person_id: int) -> int:
        """The position of ``person_id`` along the N axis."""
        return self.ids.index(person_id)


@dataclass(kw_only=True, eq=False)
class _Track:
    last: np.ndarray
    last_t: int
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    seen: dict[int, PersonCandidate] = field(default_factory=dict)
    ambiguous: set[int] = field(default_factory=set)

    def predict(self, t: int, horizon: int) -> np.ndarray:
        return self.last + self.velocity * min(t - self.last_t, horizon)

    def update(self, t: int, cand: PersonCandidate) -> None:
        step = (cand.joints - self.last) / (t - self.last_t)
        ok = np.isfinite(step).all(axis=1)
        if self.seen and ok.any():
            self.velocity = 0.5 * self.velocity + 0.5 * np.median(step[ok], axis=0)
        known = np.isfinite(cand.joints).all(axis=1)
        self.last = np.where(known[:, None], cand.joints, self.predict(t, t - self.last_t))
        self.last_t = t
        self.seen[t] = cand


def where_is(joints: np.ndarray) -> np.ndarray:
    """(3,) the mean of the trunk joints a pose has (of all its joints when it has none); NaN if none."""
    trunk = joints[list(_TRUNK)]
    trunk = trunk[np.isfinite(trunk).all(axis=1)]
    if trunk.shape[0] == 0:
        trunk = joints[np.isfinite(joints).all(axis=1)]
    return trunk.mean(axis=0) if trunk.shape[0] else np.full(3, np.nan)


def _rivals(gate: np.ndarray, pairs: list[tuple[int, int]], r: int,
            c: int) -> list[tuple[float, int | None, int | None]]:
    """The alternatives to the pair (track r, person c): (extra cost, other track, other person)."""
    of_person = {pc: pr for pr, pc in pairs}
    matched = {pr for pr, _ in pairs}
    base = gate[r, c]
    out: list[tuple[float, int | None, int | None]] = []
    for c2 in range(gate.shape[1]):
        if c2 == c or gate[r, c2] >= _BLOCKED:
            continue
        r2 = of_person.get(c2)
        if r2 is None:
            out.append((gate[r, c2] - base, None, c2))
        elif gate[r2, c] < _BLOCKED:
            out.append((gate[r, c2] + gate[r2, c] - base - gate[r2, c2], r2, c2))
    for r2 in range(gate.shape[0]):
        if r2 != r and r2 not in matched and gate[r2, c] < _BLOCKED:
            out.append((gate[r2, c] - base, r2, None))
    return out


def _assign(cost: np.ndarray, config: TrackingConfig) -> tuple[list[tuple[int, int]], set[int], set[int]]:
    """Match tracks (rows) to people (columns): the pairs kept, the ambiguous tracks, and the people
    that must not start a track (they belong to an ambiguous pair)."""
    if cost.size == 0:
        return [], set(), set()
    from scipy.optimize import linear_sum_assignment  # ~0.4 s to import: only when several people are tracked

    gate = np.where(np.isfinite(cost) & (cost <= config.max_jump_m), cost, _BLOCKED)
    rows, cols = linear_sum_assignment(gate)
    pairs = [(int(r), int(c)) for r, c in zip(rows, cols, strict=True) if gate[r, c] < _BLOCKED]
    unsure: set[int] = set()
    consumed: set[int] = set()
    for r, c in pairs:
        for extra, r2, c2 in _rivals(gate, pairs, r, c):
            if extra < config.ambiguity_m:
                unsure.add(r)
                consumed.add(c)
                unsure.update([] if r2 is None else [r2])
                consumed.update([] if c2 is None else [c2])
    consumed.update(c for r, c in pairs if r in unsure)
    return [(r, c) for r, c in pairs if r not in unsure], unsure, consumed


def _newcomers(cands: Sequence[PersonCandidate], taken: set[int]) -> list[int]:
    """The people no track took, the largest in the images first (then by position, x then y), so that
    the IDs do not depend on the order of the detections."""
    left = [d for d in range(len(cands)) if d not in taken]
    where = {d: np.nan_to_num(where_is(cands[d].joints)) for d in left}
    return sorted(left, key=lambda d: (-cands[d].size, where[d][0], where[d][1]))


def _follow(frames: Sequence[Sequence[PersonCandidate]], config: TrackingConfig) -> list[_Track]:
    """Every track, in the order they start."""
    tracks: list[_Track] = []
    for t, cands in enumerate(frames):
        live = [k for k in tracks if t - k.last_t <= config.max_missing + 1]
        cost = np.full((len(live), len(cands)), np.inf)
        for i, k in enumerate(live):
            pred = k.predict(t, config.max_missing + 1)
            for d, cand in enumerate(cands):
                cost[i, d] = pose_distance(pred, cand.joints)
        pairs, unsure, consumed = _assign(cost, config)
        for i, d in pairs:
            live[i].update(t, cands[d])
        for i in unsure:
            live[i].ambiguous.add(t)
        for d in _newcomers(cands, consumed | {d for _, d in pairs}):
            if np.isfinite(cands[d].joints).any():
                tracks.append(_Track(last=cands[d].joints.copy(), last_t=t, seen={t: cands[d]}))
    return tracks


def _change(a: Sequence[PersonCandidate], b: Sequence[PersonCandidate], penalty: float) -> float:
    """The change from the people ``a`` to the people ``b``: the least total median joint distance of an
    assignment (metres, each pair at most ``2 penalty``) plus ``penalty`` per person left unmatched."""
    if not a or not b:
        return penalty * (len(a) + len(b))
    cost = np.array([[pose_distance(x.joints, y.joints) for y in b] for x in a])
    cost = np.minimum(np.nan_to_num(cost, nan=2 * penalty), 2 * penalty)
    from scipy.optimize import linear_sum_assignment  # ~0.4 s to import: only when several people are tracked

    rows, cols = linear_sum_assignment(cost)
    return float(cost[rows, cols].sum()) + penalty * (len(a) + len(b) - 2 * len(rows))


def choose_hypotheses(options: Sequence[Sequence[Hypothesis]], config: TrackingConfig | None = None,
                      *, prefer_first_m: float = 1e-3) -> tuple[list[list[PersonCandidate]], int]:
    """One hypothesis per frame: the sequence of least total cost over the take (module notes).

    The cost of a sequence is the sum over its frames of each hypothesis's ``ray_m`` (how well its
    pairs meet) and over consecutive frames with people of the change between them (:func:`_change`).

    Parameters
    ----------
    options : sequence of sequence of Hypothesis
        ``T`` frames, each with its hypotheses (:func:`~semvol_cli.geometry.people.frame_hypotheses`:
        the first is :func:`~semvol_cli.geometry.people.associate_frame`'s).
    config : TrackingConfig, optional
        ``max_jump_m`` is the cost of a person left unmatched between two frames.
    prefer_first_m : float
        Cost (metres) of each hypothesis other than the first: the first where nothing else tells.

    Returns
    -------
    frames : list of list of PersonCandidate
        The chosen people of each frame (``[]`` for a frame without hypotheses).
    changed : int
        Frames where another hypothesis than the first was chosen.
    """
    config = config or TrackingConfig()
    frames = [list(o[0].people) if o else [] for o in options]
    steps = [t for t, o in enumerate(options) if any(h.people for h in o)]
    if not any(len(options[t]) > 1 for t in steps):
        return frames, 0

    def own(t: int) -> np.ndarray:
        return np.array([h.ray_m + prefer_first_m * (k > 0) for k, h in enumerate(options[t])])

    total = [own(steps[0])]
    back: list[np.ndarray] = []
    for prev, t in zip(steps, steps[1:], strict=False):
        change = np.array([[_change(a.people, b.people, config.max_jump_m) for b in options[t]]
                           for a in options[prev]])
        through = total[-1][:, None] + change
        back.append(np.argmin(through, axis=0))
        total.append(through.min(axis=0) + own(t))
    pick = [int(np.argmin(total[-1]))]
    for b in reversed(back):
        pick.append(int(b[pick[-1]]))
    pick.reverse()
    for t, k in zip(steps, pick, strict=True):
        frames[t] = list(options[t][k].people)
    return frames, sum(k > 0 for k in pick)


def track_people(frames: Sequence[Sequence[PersonCandidate]], *, views: int,
                 config: TrackingConfig | None = None) -> PeopleTracks:
    """Follow the people of every frame over the take.

    Parameters
    ----------
    frames : sequence of sequence of PersonCandidate
        ``T`` frames, each with its people (:func:`~semvol_cli.geometry.people.associate_frame`).
    views : int
        ``C``, the number of cameras the members' view indices refer to.
    config : TrackingConfig, optional

    Returns
    -------
    PeopleTracks
    """
    config = config or TrackingConfig()
    kept = [k for k in _follow(frames, config) if len(k.seen) >= config.min_frames]
    t_count, n = len(frames), len(kept)
    members = np.full((t_count, n, views), -1, dtype=np.int64)
    joints = np.full((t_count, n, N_JOINTS, 3), np.nan)
    ambiguous = np.zeros((t_count, n), dtype=bool)
    sizes = np.zeros((t_count, n))
    for i, k in enumerate(kept):
        for t, cand in k.seen.items():
            for v, d in cand.members.items():
                members[t, i, v] = d
            joints[t, i] = cand.joints
            sizes[t, i] = cand.size
        ambiguous[sorted(k.ambiguous), i] = True
    return PeopleTracks(ids=tuple(range(1, n + 1)), members=members, joints=joints, ambiguous=ambiguous,
                        sizes=sizes)


def _ranked(scores: dict[int, float], *, higher: bool) -> list[int]:
    return sorted(scores, key=lambda i: -scores[i] if higher else scores[i])


def check_subject(subject: str) -> str:
    """``subject`` as :func:`choose_subject` reads it (``largest``, ``centre`` or digits); refuses others.

    Raises
    ------
    ParameterError
        For anything else, naming the choices.
    """
    name = subject.strip().lower().replace("center", "centre")
    if name in ("largest", "centre") or (name.isdigit() and int(name) > 0):
        return name
    raise ParameterError(f"subject={subject}: give largest, centre or a person's ID (1, 2, ...)", "subject")


def choose_subject(tracks: PeopleTracks, subject: str, *, target: np.ndarray | None = None,
                   tie: float = 0.05, tie_m: float = 0.1) -> int:
    """The ID of the person ``subject`` names.

    Parameters
    ----------
    tracks : PeopleTracks
    subject : str
        ``largest``: the person largest in the images over the take (the mean over all frames of
        its 2D size, 0 where unseen: the nearest, most complete and most present person);
        ``centre``: among the people seen in at least half as many frames as the most seen one,
        the one whose trunk stays nearest (median over its frames) to ``target``; or an ID.
    target : (3,) ndarray, optional
        Where the cameras look together (metres), needed by ``centre``.
    tie : float
        ``largest``: a runner-up within this fraction of the largest cannot be told apart.
    tie_m : float
        ``centre``: a runner-up within this distance (metres) of the nearest cannot be told apart.

    Raises
    ------
    NoSubjectError
        When the take has nobody, or two people fit the rule equally well.
    ParameterError
        For an unknown rule or ID.
    """
    name = check_subject(subject)
    if not tracks.ids:
        raise NoSubjectError("no person is seen in 2 views of any frame; check the detections and the calibration")
    if name.isdigit():
        if int(name) not in tracks.ids:
            raise ParameterError(f"subject={subject}: the take has people {', '.join(map(str, tracks.ids))} "
                                 "(see people=all)", "subject")
        return int(name)
    if name == "largest":
        scores = {pid: float(tracks.sizes[:, i].mean()) for i, pid in enumerate(tracks.ids)}
        order = _ranked(scores, higher=True)
        close = len(order) > 1 and scores[order[1]] >= (1 - tie) * scores[order[0]]
        what, unit = "as large in the images as each other (mean size {} and {} px)", "{:.0f}"
    else:
        if target is None:
            raise ParameterError("subject=centre: the calibration does not say where the cameras look; pass an ID",
                                 "subject")
        frames = tracks.present.sum(axis=0)
        scores = {}
        for i, pid in enumerate(tracks.ids):
            if frames[i] >= 0.5 * frames.max():
                where = np.stack([where_is(j) for j in tracks.joints[tracks.present[:, i], i]])
                scores[pid] = float(np.nanmedian(np.linalg.norm(where - target, axis=1)))
        order = _ranked(scores, higher=False)
        close = len(order) > 1 and scores[order[1]] - scores[order[0]] < tie_m
        what, unit = "as near the centre as each other ({} and {} m from where the cameras look)", "{:.2f}"
    if close:
        a, b = order[:2]
        raise NoSubjectError(f"subject={name}: people {a} and {b} are " + what.format(
            unit.format(scores[a]), unit.format(scores[b])) + f"; pick one by ID (subject={a} or {b}; people=all "
            "writes each)")
    return order[0]
