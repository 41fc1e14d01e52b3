"""``semvol build-pvh --subject-joints FILE --other-joints FILE ...``: a PVH of the subject alone.

Each view's matte is cleared of the other people before the hull is carved: the pixels of the
capsules round their bones that are not also the subject's
(:func:`~semvol_cli.imaging.people_mask.others_footprint`), from their joints CSVs (CONTRACT §3:
e.g. ``semvol triangulate --keypoints DIR --people all`` writes one per person).  The subject's
joints say where the subject may be; a frame where they are missing is left as it is.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.errors import ConfigError
from semvol_cli.geometry.camera import Camera
from semvol_cli.imaging.people_mask import CAPSULE_RADIUS_M, others_footprint
from semvol_cli.io.joints_csv import read_joints_csv

__all__ = ["PeopleExclusion"]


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

    def apply(self, frame: int, camera: Camera, matte: np.ndarray) -> np.ndarray:
        """``matte`` ((H, W) uint8 of ``camera``, frame ``frame`` of the take) with the others cleared (a copy)."""
        subject = self.subject.get(int(frame))
        others = [o[int(frame)] for o in self.others if int(frame) in o]
        if subject is None or not others:
            return matte
        clear = others_footprint(camera, subject, others, radius_m=self.radius_m)
        out = matte.copy()
        out[clear[:out.shape[0], :out.shape[1]]] = 0
        return out

    def describe(self) -> dict[str, Any]:
        """What the store records (``attrs.semvol.people_mask``)."""
        return dict(self.sources or {"radius_m": self.radius_m})
