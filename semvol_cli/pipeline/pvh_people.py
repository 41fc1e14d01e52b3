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
(``benchmarks/people_pvh.py``), which the fusion then trusted.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.detectors import Detection, Detector
from semvol_cli.errors import ConfigError, check_shape
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.rig import Rig
from semvol_cli.imaging.people_mask import CAPSULE_RADIUS_M, others_footprint
from semvol_cli.io.joints_csv import read_joints_csv

__all__ = ["OthersBlanked", "PeopleExclusion"]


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
        if clear is None or not clear.any():
            return image
        out = np.array(image, copy=True)
        clear = clear[:out.shape[0], :out.shape[1]]
        out[clear] = plate[clear]
        return out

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
        """The inner backend's detection in ``frame`` with the others painted over."""
        if frame is not None:
            frame = self.exclude.blank(index, self.rig[camera], frame, self.plate(camera))
        return self.inner.detect(frame, camera=camera, index=index, matte=matte)

    def describe(self) -> dict[str, Any]:
        """The inner backend's block with ``others_blanked`` (the exclusion's files and radius)."""
        return {**self.inner.describe(), "others_blanked": self.exclude.describe()}
