"""``semvol build-pvh --subject-joints FILE --other-joints FILE ...``: a PVH of the subject alone.

Each view's matte is cleared of the other people before the hull is carved: the pixels of the
capsules round their bones that are not also the subject's
(:func:`~semvol_cli.imaging.people_mask.others_footprint`), from their joints CSVs (CONTRACT §3:
e.g. ``semvol triangulate --keypoints DIR --people all`` writes one per person).  The subject's
joints say where the subject may be; a frame where they are missing is left as it is.

:class:`OthersBlanked` gives a labeller (``infer``'s ``cpm``) the frames with the same pixels
painted over by the camera's clean plate, so that it sees the subject alone: a matte cleared of
the others still crops the image round the subject, and the other person's limbs inside the crop
drew about a third of the packaged ``cpm``'s joints on the two-person benchmark
(``benchmarks/people_pvh.py``), which the fusion then trusted.  It clears the matte it hands the
labeller the same way (``semvol label --mattes`` of uncleared mattes crops round the subject alone).

``--people-joints`` (``semvol infer``, one CSV per person): :func:`every_person` makes one exclusion
per person, that person the subject and the others excluded, and :func:`people_outputs` names a
result store per person after its CSV (``result.zarr`` + ``joints_P1.csv`` -> ``result_P1.zarr``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.detectors import Detection, Detector
from semvol_cli.errors import CaptureError, ConfigError, check_shape, frame_list
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.rig import Rig
from semvol_cli.imaging.people_mask import CAPSULE_RADIUS_M, others_footprint
from semvol_cli.io.capture import Capture
from semvol_cli.io.joints_csv import read_joints_csv

__all__ = ["OthersBlanked", "PeopleExclusion", "blank_others", "every_person", "people_outputs", "person_labels"]


def _by_frame(path: Path) -> dict[int, np.ndarray]:
    frames, joints = read_joints_csv(Path(path))
    return {int(f): j for f, j in zip(frames, joints, strict=True)}


@dataclass(frozen=True, kw_only=True, eq=False)
class PeopleExclusion:
    """The other people to clear from the mattes, frame by frame (module notes).

    Attributes
    ----------
    subject : dict of int to (26, 3) ndarray
        The subject's joints per frame of the take, metres.
    others : tuple of dict of int to (26, 3) ndarray
        Each other person's joints per frame.
    radius_m : float
        Capsule radius.
    sources : dict
        The files, for the store's attributes.
    """

    subject: dict[int, np.ndarray]
    others: tuple[dict[int, np.ndarray], ...]
    radius_m: float = CAPSULE_RADIUS_M
    sources: dict[str, Any] | None = None

    @classmethod
    def from_files(cls, subject: Path, others: Sequence[Path], *, radius_m: float = CAPSULE_RADIUS_M
                   ) -> PeopleExclusion:
        """Read the subject's and the other people's joints CSVs.

        Raises
        ------
        ConfigError
            Without another person, with the subject's file among them, or a radius that is not positive.
        """
        if not others:
            raise ConfigError(f"--subject-joints {subject}: give the other people's joints with --other-joints FILE "
                              "(e.g. joints_P2.csv of `semvol triangulate --people all`)")
        if any(Path(o).resolve() == Path(subject).resolve() for o in others):
            raise ConfigError(f"--other-joints {subject} is the subject's own file; give the other people's")
        if not np.isfinite(radius_m) or radius_m <= 0:
            raise ConfigError(f"capsule radius {radius_m} m: give a positive radius (default {CAPSULE_RADIUS_M})")
        return cls(subject=_by_frame(subject), others=tuple(_by_frame(o) for o in others), radius_m=float(radius_m),
                   sources={"subject": str(subject), "others": [str(o) for o in others], "radius_m": float(radius_m)})

    @classmethod
    def from_options(cls, subject_joints: Path | None, other_joints: Sequence[Path]) -> PeopleExclusion | None:
        """``--subject-joints`` and ``--other-joints`` (of ``build-pvh``, ``infer``): None when neither is given.

        Raises
        ------
        ConfigError
            Other people without the subject, or as :meth:`from_files`.
        """
        if subject_joints is None:
            if other_joints:
                raise ConfigError(f"--other-joints {other_joints[0]}: give the subject's joints too "
                                  "(--subject-joints FILE): they keep the pixels the subject may be on")
            return None
        return cls.from_files(subject_joints, list(other_joints))

    def check_frames(self, frames: Sequence[int], *, take: Path, frame_count: int) -> None:
        """Refuse a joints CSV that lacks rows of ``frames`` (the take's frames to process) or holds
        frames beyond the take's ``frame_count``: a CSV of another take, or of part of this one.

        Raises
        ------
        CaptureError
            One line naming the file, the frames and the fix.
        """
        files = [self.sources["subject"], *self.sources["others"]] if self.sources else []
        for path, rows in zip(files, (self.subject, *self.others), strict=False):
            missing = sorted(set(int(f) for f in frames) - rows.keys())
            beyond = sorted(f for f in rows if not 0 <= f < frame_count)
            fix = (f"give the joints CSV that `semvol triangulate --people all` wrote for {take} "
                   "(a row per frame, empty where the person is unseen)")
            if beyond:
                raise CaptureError(f"{path}: frames {frame_list(beyond)} are beyond the {frame_count} frames of "
                                   f"{take} (a CSV of another take?); {fix}")
            if missing:
                raise CaptureError(f"{path}: no rows for frames {frame_list(missing)} of {take}; {fix}")

    def footprint(self, frame: int, camera: Camera) -> np.ndarray | None:
        """(H, W) bool: the pixels of ``camera`` to clear at frame ``frame`` of the take
        (:func:`~semvol_cli.imaging.people_mask.others_footprint`); None where the frame has no
        subject's joints or no other person's."""
        subject = self.subject.get(int(frame))
        others = [o[int(frame)] for o in self.others if int(frame) in o]
        if subject is None or not others:
            return None
        return others_footprint(camera, subject, others, radius_m=self.radius_m)

    def apply(self, frame: int, camera: Camera, matte: np.ndarray) -> np.ndarray:
        """``matte`` ((H, W) uint8 of ``camera``, frame ``frame`` of the take) with the others cleared (a copy)."""
        clear = self.footprint(frame, camera)
        if clear is None:
            return matte
        out = matte.copy()
        out[clear[:out.shape[0], :out.shape[1]]] = 0
        return out

    def blank(self, frame: int, camera: Camera, image: np.ndarray, plate: np.ndarray) -> np.ndarray:
        """``image`` ((H, W, 3) uint8 of ``camera``) with the others' pixels taken from ``plate``
        (the camera's clean plate, the same shape), a copy; ``image`` itself where none is cleared."""
        check_shape("plate", plate, image.shape)
        clear = self.footprint(frame, camera)
        return _painted(image, clear, plate)

    def describe(self) -> dict[str, Any]:
        """What the store records (``attrs.semvol.people_mask``)."""
        return dict(self.sources or {"radius_m": self.radius_m})


class OthersBlanked:
    """A labeller that sees every frame with the other people painted over by the clean plate.

    Wraps any backend (:class:`~semvol_cli.detectors.Detector`); one that does not look at the pixels
    (``needs_frames`` false: imported keypoints) is served as it is.

    Parameters
    ----------
    inner : Detector
    exclude : PeopleExclusion
    rig : Rig
        The capture's cameras, sized as its frames.
    plate : callable
        ``plate(camera)`` -> the camera's ``(H, W, 3) uint8`` clean plate
        (:meth:`~semvol_cli.io.capture.Capture.clean_plate`).
    """

    def __init__(self, inner: Detector, *, exclude: PeopleExclusion, rig: Rig,
                 plate: Callable[[str], np.ndarray]) -> None:
        self.inner, self.exclude, self.rig, self.plate = inner, exclude, rig, plate
        self.name = inner.name
        self.needs_frames = inner.needs_frames

    @property
    def sides(self) -> str:
        """The inner backend's (read after its :meth:`prepare`)."""
        return getattr(self.inner, "sides", "body")

    def prepare(self, *, cameras: Sequence[str], sizes: Mapping[str, tuple[int, int]],
                frames: Sequence[int]) -> None:
        self.inner.prepare(cameras=cameras, sizes=sizes, frames=frames)

    def detect(self, frame: np.ndarray | None, *, camera: str, index: int,
               matte: np.ndarray | None = None) -> Detection:
        """The inner backend's detection in ``frame`` with the others painted over, and ``matte``
        (when given) with them cleared."""
        clear = self.exclude.footprint(index, self.rig[camera])
        if frame is not None:
            plate = self.plate(camera)
            check_shape("plate", plate, frame.shape)
            frame = _painted(frame, clear, plate)
        if matte is not None:
            matte = _painted(matte, clear, np.zeros_like(matte))
        return self.inner.detect(frame, camera=camera, index=index, matte=matte)

    def describe(self) -> dict[str, Any]:
        """The inner backend's block with ``others_blanked`` (the exclusion's files and radius)."""
        return {**self.inner.describe(), "others_blanked": self.exclude.describe()}


def blank_others(backend: Detector, exclude: PeopleExclusion | None, capture: Capture) -> Detector:
    """``semvol label --subject-joints``: ``backend`` seeing ``capture``'s frames with the others painted
    over (:class:`OthersBlanked`); ``backend`` itself without ``exclude``.

    Raises
    ------
    ConfigError
        A backend that does not look at the pixels (imported keypoints: pick the person with
        ``--subject``), or joints CSVs that do not cover the capture's frames.
    """
    if exclude is None:
        return backend
    if not backend.needs_frames:
        raise ConfigError(f"--subject-joints: the {backend.name!r} detector does not look at the frames: "
                          "nobody to paint over; for keypoint files, give --subject largest|centre|ID")
    exclude.check_frames(capture.frames, take=capture.root, frame_count=capture.frame_count)
    return OthersBlanked(backend, exclude=exclude, rig=capture.rig, plate=capture.clean_plate)


def _painted(image: np.ndarray, clear: np.ndarray | None, fill: np.ndarray) -> np.ndarray:
    """``image`` with the ``clear`` pixels taken from ``fill`` (the same shape), a copy; ``image``
    itself where none is cleared."""
    if clear is None or not clear.any():
        return image
    out = np.array(image, copy=True)
    clear = clear[:out.shape[0], :out.shape[1]]
    out[clear] = fill[clear]
    return out


def person_labels(paths: Sequence[Path]) -> list[str]:
    """What tells the people's CSVs apart: their stems less the prefix they share up to its last
    ``_`` (``joints_P1.csv``, ``joints_P2.csv`` -> ``P1``, ``P2``; ``anna.csv``, ``ben.csv`` ->
    ``anna``, ``ben``).

    Raises
    ------
    ConfigError
        Two files of the same stem.
    """
    stems = [Path(p).stem for p in paths]
    if len(set(stems)) < len(stems):
        twice = next(s for s in stems if stems.count(s) > 1)
        raise ConfigError(f"--people-joints: two files are named {twice!r}; give each person's CSV a name of "
                          "its own (the result stores are named after them)")
    shared = stems[0]
    for s in stems[1:]:
        while not s.startswith(shared):
            shared = shared[:-1]
    cut = shared.rfind("_") + 1
    return [s[cut:] for s in stems]


def people_outputs(output: Path, paths: Sequence[Path]) -> list[Path]:
    """One result store per person beside ``output``: ``result.zarr`` -> ``result_P1.zarr``, ...
    (:func:`person_labels`)."""
    output = Path(output)
    return [output.with_name(f"{output.stem}_{label}{output.suffix}") for label in person_labels(paths)]


def every_person(paths: Sequence[Path], *, radius_m: float = CAPSULE_RADIUS_M) -> list[PeopleExclusion]:
    """One exclusion per person of ``paths`` (their joints CSVs): that person the subject, the others excluded.

    Raises
    ------
    ConfigError
        Fewer than two people, a file given twice, or as :meth:`PeopleExclusion.from_files`.
    """
    paths = [Path(p) for p in paths]
    if len(paths) < 2:
        raise ConfigError(f"--people-joints {paths[0] if paths else ''}: give every person's joints CSV, one "
                          "--people-joints each (two or more); for one person, infer without it")
    person_labels(paths)  # distinct names
    return [PeopleExclusion.from_files(p, [o for o in paths if o != p], radius_m=radius_m) for p in paths]
