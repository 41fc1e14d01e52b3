"""The ``synth dataset`` stage: a TotalCapture-like set of synthetic captures from a mocap folder.

TotalCapture (Trumble et al., BMVC 2017) has 5 subjects performing sequence groups ROM (range of
motion), Walking, Freestyle and Acting in one 8-camera studio; its split trains on S1-S3
(ROM1-3, Walking1 and 3, Freestyle1-2, Acting1-2) and tests on Walking2, Freestyle3 and Acting3 of
all five subjects (S1-S3 "seen", S4-S5 "unseen").  This builder makes the same structure:

* **subjects** S1-S5: distinct bodies (heights and girths drawn in separate fifths of their
  ranges, so no two are alike) and outfits, each the same in all its sequences;
* **groups**: every clip of the mocap folder goes to a group by its MANIFEST ``action``
  (:data:`ACTION_RULES`, first match wins; :data:`DEFAULT_GROUP` otherwise or without a MANIFEST);
  the clips of a group, sorted by file, are its sequences ``<Group>1``, ``<Group>2``, ...;
* **split**: :data:`HELD_OUT` (``Walking2``, ``Freestyle3``, ``Acting3``, or the group's last
  sequence when it has fewer) are the test sequences; ``train`` = S1-S3 on the others,
  ``test_seen`` = S1-S3 on the held-out ones, ``test_unseen`` = S4-S5 on the held-out ones;
* **studio**: one rig and one room for the whole set (seeded by the dataset seed), as in
  TotalCapture; lighting, noise, heading and the part of each clip differ per capture.

Every capture is ``OUT/<subject>/<sequence>/`` (:func:`~semvol_cli.pipeline.synth.write_synth_capture`),
and ``OUT/dataset.toml`` lists the subjects, sequences, split and captures.  Generation is
resumable: a capture whose folder exists under its final name is complete (captures are written
under a temporary name and renamed), so a second run skips it and a deleted one is made again.
"""

from __future__ import annotations

import csv
import logging
import re
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli import __version__
from semvol_cli.errors import CaptureError, ConfigError, MotionError, OutputExistsError
from semvol_cli.io.frames import file_identity
from semvol_cli.io.stores import check_output_path
from semvol_cli.io.toml_writer import write_toml_file
from semvol_cli.pipeline.synth import write_synth_capture
from semvol_cli.synth.body import SHAPE_RANGES
from semvol_cli.synth.config import SynthConfig
from semvol_cli.synth.motion import load_motion
from semvol_cli.synth.scene import room_plates_for

__all__ = [
    "ACTION_RULES", "DEFAULT_GROUP", "GROUPS", "HELD_OUT", "PRESETS", "SUBJECTS", "DatasetPlan",
    "DatasetPreset", "DatasetResult", "group_of", "plan_dataset", "write_dataset",
]

log = logging.getLogger(__name__)

GROUPS = ("ROM", "Walking", "Freestyle", "Acting")
#: (group, regular expression searched in the lower-case MANIFEST action); the first match wins
ACTION_RULES: tuple[tuple[str, str], ...] = (
    ("ROM", r"range of motion|stretch|warm.?up|bend over|wash self"),
    ("Acting", r"acting|gestur|punch|strike|sword|climb|sitting"),
    ("Walking", r"walk|run|jump|hop|dribble"),
    ("Freestyle", r"danc|martial|karate|kata|kick|box"),
)
DEFAULT_GROUP = "Freestyle"
#: TotalCapture's held-out sequence number per group (ROM has none)
HELD_OUT = {"Walking": 2, "Freestyle": 3, "Acting": 3}
SUBJECTS = ("S1", "S2", "S3", "S4", "S5")
TRAIN_SUBJECTS = ("S1", "S2", "S3")
DATASET_FORMAT = 1
DATASET_TOML = "dataset.toml"


@dataclass(frozen=True, kw_only=True)
class DatasetPreset:
    """Size of a dataset.

    Parameters
    ----------
    name : str
    frames : int
        Frames per capture at 30 fps (fewer when the clip is shorter).
    rig : str
        :attr:`SynthConfig.rig` of the studio.
    size : (int, int)
        Image size.
    grid_resolution, supersample : int
        Occupancy cube (2.2 m).
    train_sequences, test_sequences : int or None
        At most this many training / held-out sequences, taken in turn from each group (None:
        all).
    masks : bool
        Write silhouettes.
    """

    name: str
    frames: int
    rig: str = "ring8"
    size: tuple[int, int] = (640, 360)
    grid_resolution: int = 64
    supersample: int = 2
    train_sequences: int | None = None
    test_sequences: int | None = None
    masks: bool = True


PRESETS = {
    "tiny": DatasetPreset(name="tiny", frames=4, rig="ring4", size=(160, 90), grid_resolution=32, supersample=1,
                          train_sequences=1, test_sequences=1, masks=False),
    "small": DatasetPreset(name="small", frames=60, size=(320, 180), train_sequences=4, test_sequences=3),
    # what the shipped volumetric model trains on (docs/training.md): every sequence, 32^3 occupancy
    "compact": DatasetPreset(name="compact", frames=90, size=(320, 180), grid_resolution=32, supersample=1),
    # the same plan (subjects, clips, rig, seeds) rendered at twice the image size (docs/labels.md)
    "compact-hd": DatasetPreset(name="compact-hd", frames=90, size=(640, 360), grid_resolution=32, supersample=1),
    "medium": DatasetPreset(name="medium", frames=150),
    "large": DatasetPreset(name="large", frames=900),
}


def group_of(action: str | None) -> str:
    """The sequence group of a MANIFEST action (:data:`ACTION_RULES`)."""
    text = (action or "").lower()
    for group, pattern in ACTION_RULES:
        if re.search(pattern, text):
            return group
    return DEFAULT_GROUP


@dataclass(frozen=True, kw_only=True)
class _Sequence:
    name: str
    group: str
    clip: str
    action: str
    held_out: bool


@dataclass(frozen=True, kw_only=True)
class PlannedCapture:
    """One capture of the plan; ``path`` is relative to the dataset folder."""

    path: str
    subject: str
    sequence: str
    group: str
    split: str
    clip: str
    start: int
    frames: int
    seed: int


@dataclass(frozen=True, kw_only=True, eq=False)
class DatasetPlan:
    """Everything :func:`write_dataset` will make (:func:`plan_dataset`)."""

    out: Path
    mocap: Path
    preset: DatasetPreset
    seed: int
    subjects: tuple[dict[str, Any], ...]
    sequences: tuple[_Sequence, ...]
    captures: tuple[PlannedCapture, ...]
    manifest: bool
    clip_frames: dict[str, int] = field(default_factory=dict)

    @property
    def total_frames(self) -> int:
        return sum(c.frames for c in self.captures)

    def split(self) -> dict[str, list[str]]:
        out: dict[str, list[str]] = {"train": [], "test_seen": [], "test_unseen": []}
        for c in self.captures:
            out[c.split].append(c.path)
        return out

    def to_dict(self, *, complete: bool) -> dict[str, Any]:
        return {
            "format": DATASET_FORMAT, "software": f"semvol {__version__}", "complete": complete,
            "preset": self.preset.name, "seed": self.seed, "mocap": str(self.mocap),
            "grouping": "MANIFEST action" if self.manifest else f"no MANIFEST.csv: every clip in {DEFAULT_GROUP}",
            "preset_settings": {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self.preset).items()
                                if v is not None},
            "groups": {"rules": [list(r) for r in ACTION_RULES], "default": DEFAULT_GROUP,
                       "held_out": HELD_OUT},
            "split": self.split(),
            "subjects": list(self.subjects),
            "sequences": [asdict(s) for s in self.sequences],
            "captures": [asdict(c) for c in self.captures],
        }


@dataclass(frozen=True, kw_only=True)
class DatasetResult:
    """What :func:`write_dataset` did."""

    path: Path
    written: tuple[str, ...]
    skipped: tuple[str, ...]


# ------------------------------------------------------------------------------------ planning
def _clips(mocap: Path) -> tuple[list[tuple[str, str]], bool]:
    """``[(relative BVH path, action)]`` sorted by path, and whether a MANIFEST was used."""
    files = sorted(p.relative_to(mocap).as_posix() for p in mocap.rglob("*") if p.suffix.lower() == ".bvh"
                   and not any(part.startswith(".") for part in p.relative_to(mocap).parts))
    manifest = mocap / "MANIFEST.csv"
    if not manifest.is_file():
        return [(f, "") for f in files], False
    try:
        with open(manifest, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise MotionError(f"{manifest}: cannot read it ({exc}); fix it or remove it to group all clips together"
                          ) from None
    if rows and ("file" not in rows[0] or "action" not in rows[0]):
        raise MotionError(f"{manifest}: needs the columns 'file' and 'action'; fix it or remove it")
    actions = {r["file"].strip(): r["action"] for r in rows}
    for f in sorted(set(actions) - set(files)):
        log.warning("%s lists %s, which is not in %s; skipped", manifest.name, f, mocap)
    for f in sorted(set(files) - set(actions)):
        log.info("%s is not in %s; it goes to %s", f, manifest.name, DEFAULT_GROUP)
    return [(f, actions.get(f, "")) for f in files], True


def _sequences(clips: list[tuple[str, str]], manifest: bool) -> list[_Sequence]:
    by_group: dict[str, list[tuple[str, str]]] = {g: [] for g in GROUPS}
    for f, action in clips:
        by_group[group_of(action) if manifest else DEFAULT_GROUP].append((f, action))
    out = []
    for g in GROUPS:
        members = by_group[g]
        h = HELD_OUT.get(g)
        if h is not None and len(members) < h:
            h = len(members) if len(members) >= 2 else None
        out += [_Sequence(name=f"{g}{k}", group=g, clip=f, action=a, held_out=k == h)
                for k, (f, a) in enumerate(members, start=1)]
    return out


def _take_in_turn(seqs: list[_Sequence], limit: int | None) -> list[_Sequence]:
    """At most ``limit`` sequences, one from each group in turn (all with None)."""
    if limit is None:
        return seqs
    queues = [[s for s in seqs if s.group == g] for g in GROUPS]
    picked: list[_Sequence] = []
    while len(picked) < limit and any(queues):
        for q in queues:
            if q and len(picked) < limit:
                picked.append(q.pop(0))
    return [s for s in seqs if s in picked]


def _subjects(seed: int) -> tuple[dict[str, Any], ...]:
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(101,)))
    n = len(SUBJECTS)
    strata = {k: rng.permutation(n) for k in ("height_m", "girth")}
    out = []
    for k, name in enumerate(SUBJECTS):
        def fifth(key: str, k: int = k) -> float:
            lo, hi = SHAPE_RANGES[key]
            return float(lo + (hi - lo) * (strata[key][k] + rng.uniform(0.1, 0.9)) / n)

        shape = {"height_m": fifth("height_m"),
                 "proportions": {p: float(rng.uniform(*SHAPE_RANGES[p])) for p in ("legs", "torso", "arms")},
                 "girth": fifth("girth")}
        out.append({"name": name, "subject_seed": int(np.random.SeedSequence(seed, spawn_key=(102, k))
                                                     .generate_state(1)[0]),
                    "body_shape": shape, "role": "train" if name in TRAIN_SUBJECTS else "unseen"})
    return tuple(out)


def plan_dataset(out: Path, mocap: Path, *, preset: str = "small", seed: int = 0) -> DatasetPlan:
    """Decide every capture of a dataset (loads the clips it uses, to know their lengths).

    Parameters
    ----------
    out : Path
        The dataset folder.
    mocap : Path
        A folder of BVH files (searched recursively), optionally with ``MANIFEST.csv`` (columns
        ``file``, relative to the folder, and ``action``).
    preset : str
        A key of :data:`PRESETS`.
    seed : int
        Seeds subjects, studio and captures.

    Raises
    ------
    ConfigError
        Unknown preset, a missing mocap folder.
    MotionError
        A mocap folder without BVH clips, a bad MANIFEST.
    """
    if preset not in PRESETS:
        raise ConfigError(f"unknown size preset {preset!r}; use one of {', '.join(PRESETS)}")
    if not isinstance(seed, int) or seed < 0:
        raise ConfigError(f"--seed must be a non-negative integer, got {seed!r}")
    p = PRESETS[preset]
    mocap = Path(mocap)
    if not mocap.is_dir():
        raise ConfigError(f"{mocap}: no such mocap folder; --mocap takes a folder of .bvh files")
    clips, manifest = _clips(mocap)
    if not clips:
        raise MotionError(f"{mocap}: no .bvh files found; --mocap takes a folder of .bvh files")
    seqs = _sequences(clips, manifest)
    train = _take_in_turn([s for s in seqs if not s.held_out], p.train_sequences)
    test = _take_in_turn([s for s in seqs if s.held_out], p.test_sequences)
    used = [s for s in seqs if s in train or s in test]
    lengths = {s.clip: _clip_frames(mocap / s.clip) for s in used}
    captures = []
    for qi, s in enumerate(used):
        subjects = SUBJECTS if s.held_out else TRAIN_SUBJECTS
        for name in subjects:
            k = SUBJECTS.index(name)
            frames = min(p.frames, lengths[s.clip])
            rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(103, k, qi)))
            split = "train" if not s.held_out else ("test_seen" if name in TRAIN_SUBJECTS else "test_unseen")
            captures.append(PlannedCapture(
                path=f"{name}/{s.name}", subject=name, sequence=s.name, group=s.group, split=split, clip=s.clip,
                start=int(rng.integers(0, lengths[s.clip] - frames + 1)), frames=int(frames),
                seed=int(rng.integers(0, 2**31))))
    return DatasetPlan(out=Path(out), mocap=mocap.resolve(), preset=p, seed=seed, subjects=_subjects(seed),
                       sequences=tuple(seqs), captures=tuple(captures), manifest=manifest, clip_frames=lengths)


def capture_config(plan: DatasetPlan, c: PlannedCapture) -> Any:
    """The :class:`~semvol_cli.synth.config.SynthConfig` of one planned capture."""
    subj = next(s for s in plan.subjects if s["name"] == c.subject)
    p = plan.preset
    return SynthConfig(motion=str(plan.mocap / c.clip), fps=30.0, start=c.start, max_frames=c.frames, rig=p.rig,
                       size=p.size, seed=c.seed, subject_seed=subj["subject_seed"], rig_seed=plan.seed,
                       room_seed=plan.seed, body_shape=subj["body_shape"], subject=c.subject,
                       sequence=f"{c.sequence} ({c.group}; {c.clip} from frame {c.start})",
                       grid_resolution=p.grid_resolution, supersample=p.supersample, masks=p.masks)


# ------------------------------------------------------------------------------------ writing
def _check_existing(plan: DatasetPlan, overwrite: bool) -> None:
    check_output_path(plan.out, overwrite=True, folder=True)  # a file on the way, or a file there
    path = plan.out / DATASET_TOML
    if not path.is_file():
        if plan.out.exists() and any(plan.out.iterdir()) and not overwrite:
            raise OutputExistsError(f"{plan.out} is not empty and holds no {DATASET_TOML}; choose an empty or new "
                                    "folder")
        return
    try:
        old = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise CaptureError(f"{path}: unreadable ({exc}); delete it or choose another folder") from None
    new = plan.to_dict(complete=False)
    same = all(old.get(k) == new[k] for k in ("preset", "seed", "captures"))
    if not same and not overwrite:
        raise OutputExistsError(
            f"{path}: this folder holds a dataset of preset {old.get('preset')!r}, seed {old.get('seed')} (or other "
            "clips); rerun with the same options to resume, pass --overwrite to replace it, or choose another folder")


def _dataset_motion(load_motion: Callable[..., Any], path: Path) -> Any:
    """A clip of the mocap folder at 30 fps; a clip of an unknown skeleton is named with the dataset's fix."""
    try:
        return load_motion(path, fps=30.0)
    except MotionError as exc:
        text = str(exc).replace("write a name map TOML (docs/motion.md) and pass it as bvh_map=FILE",
                                "a dataset reads the known schemes only: move the file out of --mocap, or render it "
                                "alone with `semvol synth capture --bvh-map`")
        raise MotionError(text) from None


#: frames of the clips planned in this process, at 30 fps, by :func:`~semvol_cli.io.frames.file_identity`: a plan
#: made again (a resume, another preset of the same mocap) does not read its clips again
_CLIP_FRAMES: dict[tuple[str, int, int, int, int], int] = {}


def _clip_frames(path: Path) -> int:
    """The clip's frame count at 30 fps (:func:`_dataset_motion`), kept while its file is unchanged."""
    key = file_identity(path)
    if key is None:
        return _dataset_motion(load_motion, path).n_frames
    if key not in _CLIP_FRAMES:
        _CLIP_FRAMES[key] = _dataset_motion(load_motion, path).n_frames
    return _CLIP_FRAMES[key]


def _clip_loader(plan: DatasetPlan) -> Callable[[str], Any]:
    cache: dict[str, Any] = {}

    def get(clip: str) -> Any:
        if clip not in cache:
            cache.clear()  # captures come clip by clip: keep one
            cache[clip] = _dataset_motion(load_motion, plan.mocap / clip)
        return cache[clip]

    return get


def write_dataset(plan: DatasetPlan, *, overwrite: bool = False, advance: Callable[[int], None] | None = None,
                  workers: int = 1) -> DatasetResult:
    """Write (or resume) a planned dataset.

    Parameters
    ----------
    plan : DatasetPlan
    overwrite : bool
        Regenerate every capture, and replace a ``dataset.toml`` of other options.
    advance : callable, optional
        Called with a number of frames as they are written (skipped captures count at once).
    workers : int
        Captures rendered at the same time, in separate processes (1: in this process).

    Raises
    ------
    OutputExistsError
        If the folder holds another dataset (or other files) and ``overwrite`` is false.
    """
    _check_existing(plan, overwrite)
    plan.out.mkdir(parents=True, exist_ok=True)
    write_toml_file(plan.out / DATASET_TOML, plan.to_dict(complete=False))
    todo, skipped = [], []
    for c in plan.captures:
        if (plan.out / c.path).is_dir() and not overwrite:
            skipped.append(c.path)
            if advance:
                advance(c.frames)
        else:
            todo.append(c)
    if skipped:
        log.info("%s: %d of %d captures are complete; skipped", plan.out, len(skipped), len(plan.captures))
    if workers > 1 and len(todo) > 1:
        _write_parallel(plan, todo, advance, workers)
    else:
        clip_of = _clip_loader(plan)
        plates: dict[str, Any] = {}
        for c in todo:
            cfg = capture_config(plan, c)
            clip = clip_of(c.clip)
            if "room" not in plates:  # one studio: render its room plates once
                plates["room"] = room_plates_for(cfg)
            write_synth_capture(cfg, plan.out / c.path, overwrite=True, advance=advance, clip=clip,
                                room_plates=plates["room"])
    write_toml_file(plan.out / DATASET_TOML, plan.to_dict(complete=True))
    log.info("dataset %s: %d captures written, %d skipped", plan.out, len(todo), len(skipped))
    return DatasetResult(path=plan.out, written=tuple(c.path for c in todo), skipped=tuple(skipped))


_WORKER: dict[str, Any] = {}


def _worker_write(args: tuple[DatasetPlan, PlannedCapture]) -> int:
    import cv2

    plan, c = args
    cv2.setNumThreads(1)
    if "clip_of" not in _WORKER:
        _WORKER["clip_of"] = _clip_loader(plan)
    cfg = capture_config(plan, c)
    clip = _WORKER["clip_of"](c.clip)
    if "room" not in _WORKER:
        _WORKER["room"] = room_plates_for(cfg)
    write_synth_capture(cfg, plan.out / c.path, overwrite=True, clip=clip, room_plates=_WORKER["room"])
    return c.frames


def _write_parallel(plan: DatasetPlan, todo: Sequence[PlannedCapture],
                    advance: Callable[[int], None] | None, workers: int) -> None:
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(min(workers, len(todo))) as pool:
        for frames in pool.imap_unordered(_worker_write, [(plan, c) for c in todo]):
            if advance:
                advance(frames)
