"""The mocap clips that streamed training samples are posed from, split by performer.

:class:`MotionLibrary` reads every BVH file under the folders it is given (the CMU clips of
``../shared/mocap`` and ``../shared/mocap-extra``, or a user's own), resampled to one frame rate,
and assigns each clip to ``train`` or ``test`` by its **performer** (CMU subject number, the
``subject`` column of a MANIFEST.csv beside the clips, else the file's stem before ``_``):
a held-out clip is a motion *and* a person the network never saw. :data:`HELD_OUT_SUBJECTS`
are CMU subjects 3 (walking on uneven terrain), 5 (modern dance), 61 (salsa) and 135 (karate):
10 of the 55 clips of the two shared folders, four kinds of motion.
"""

from __future__ import annotations

import csv
import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from semvol_cli.errors import ConfigError, MotionError
from semvol_cli.synth.body import BONE_NAMES
from semvol_cli.synth.motion import load_motion

log = logging.getLogger(__name__)

__all__ = ["BONE_MIRROR", "HELD_OUT_SUBJECTS", "Clip", "MotionLibrary", "held_out_subject"]

#: CMU subjects held out of training (the test split)
HELD_OUT_SUBJECTS = frozenset({"3", "5", "61", "135"})


def _bone_mirror() -> np.ndarray:
    idx = np.arange(len(BONE_NAMES))
    for i, b in enumerate(BONE_NAMES):
        for a, c in (("Left", "Right"), ("Right", "Left"), ("LHip", "RHip"), ("RHip", "LHip"),
                     ("LThumb", "RThumb"), ("RThumb", "LThumb")):
            if b.startswith(a):
                idx[i] = BONE_NAMES.index(c + b[len(a):])
                break
    return idx


#: bone index of each rig bone's mirror image (left <-> right)
BONE_MIRROR = _bone_mirror()


def held_out_subject(subject: str) -> bool:
    """Whether a performer belongs to the held-out (test) split (:data:`HELD_OUT_SUBJECTS`)."""
    return subject.strip().lstrip("0") in HELD_OUT_SUBJECTS


@dataclass(frozen=True, kw_only=True, eq=False)
class Clip:
    """One clip's motion on the rig's bones (float32 to save memory).

    Attributes
    ----------
    name : str
        ``folder/file`` of the BVH.
    subject : str
        The performer.
    fps : float
    rest_heads, rest_tails : (B, 3) ndarray
    heads, tails : (T, B, 3) ndarray
    rotations : (T, B, 3, 3) ndarray
    """

    name: str
    subject: str
    fps: float
    rest_heads: np.ndarray
    rest_tails: np.ndarray
    heads: np.ndarray
    tails: np.ndarray
    rotations: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.heads.shape[0])


def _manifest_subjects(folder: Path) -> dict[str, str]:
    out: dict[str, str] = {}
    for m in (folder / "MANIFEST.csv",):
        if m.is_file():
            with m.open(newline="") as fh:
                for row in csv.DictReader(fh):
                    if row.get("file") and row.get("subject"):
                        out[str(Path(row["file"]))] = row["subject"]
    return out


class MotionLibrary:
    """Clips read from BVH folders, with their train/test split.

    Parameters
    ----------
    folders : sequence of Path
        Folders searched recursively for ``*.bvh``.
    fps : float
        Frame rate every clip is resampled to.
    max_clips : int, optional
        Read at most this many (sorted by path), for tests.

    Raises
    ------
    MotionError
        If no clip could be read.
    """

    def __init__(self, folders: Sequence[Path], *, fps: float = 60.0, max_clips: int | None = None) -> None:
        self.clips: list[Clip] = []
        skipped = []
        files: list[tuple[Path, Path]] = []
        for folder in folders:
            folder = Path(folder)
            if not folder.is_dir():
                raise ConfigError(f"--mocap {folder}: not a folder of BVH files; give the folder that holds them")
            files += [(folder, p) for p in sorted(folder.rglob("*.bvh"))]
        if max_clips is not None:
            files = files[:max_clips]
        subjects = {f: _manifest_subjects(f) for f in {f for f, _ in files}}
        for folder, path in files:
            rel = str(path.relative_to(folder))
            subject = subjects[folder].get(rel) or path.stem.split("_")[0]
            try:
                clip = load_motion(path, fps=fps)
            except (MotionError, ConfigError) as exc:
                skipped.append(f"{path.name} ({exc})")
                continue
            if clip.n_frames < 8:
                skipped.append(f"{path.name} ({clip.n_frames} frames)")
                continue
            self.clips.append(Clip(name=f"{folder.name}/{rel}", subject=str(subject), fps=float(clip.fps),
                                   rest_heads=clip.rest_heads.astype(np.float32),
                                   rest_tails=clip.rest_tails.astype(np.float32),
                                   heads=clip.heads.astype(np.float32), tails=clip.tails.astype(np.float32),
                                   rotations=clip.rotations.astype(np.float32)))
        if skipped:
            log.warning("mocap: skipped %d clip(s): %s", len(skipped), "; ".join(skipped[:5]))
        if not self.clips:
            raise MotionError(f"--mocap {', '.join(map(str, folders))}: no readable BVH clip found")
        log.info("mocap: %d clips (%d frames at %g fps) from %s; %d held out (performers %s)", len(self.clips),
                 sum(c.n_frames for c in self.clips), fps, ", ".join(map(str, folders)), len(self.split("test")),
                 ", ".join(sorted({c.subject for c in self.split("test")})) or "none")

    def split(self, which: str) -> list[Clip]:
        """The clips of ``"train"``, ``"test"`` or ``"all"``."""
        if which == "all":
            return list(self.clips)
        if which not in ("train", "test"):
            raise ConfigError(f"split {which!r}: choose train, test or all")
        return [c for c in self.clips if held_out_subject(c.subject) == (which == "test")]
