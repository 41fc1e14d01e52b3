"""The ``keypoints`` backend: import of existing 2D detections (OpenPose, MMPose/RTMPose, COCO).

The detections of each camera are found by :func:`~semvol_cli.io.detections.open_detections`,
their joint set is given or guessed (:func:`~semvol_cli.imaging.joint_sets.guess_joint_set`),
every person is mapped onto the 26 joints, and the subject is picked among several people by
:func:`~semvol_cli.imaging.joint_maps.select_person` (with the matte when there is one).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.detectors import Detection
from semvol_cli.errors import KeypointError
from semvol_cli.imaging.joint_maps import select_person
from semvol_cli.imaging.joint_sets import JointSet, get_joint_set, guess_joint_set, to_joints26
from semvol_cli.io.detections import CameraDetections, open_detections
from semvol_cli.joints import N_JOINTS

__all__ = ["KeypointFileDetector", "OUTSIDE_MARGIN"]

log = logging.getLogger(__name__)

#: detections may reach this fraction of the frame size beyond its edges before they are
#: taken as detected on frames of another size
OUTSIDE_MARGIN = 0.1
#: frames sampled per camera to guess the joint set
_SAMPLES = 5


class KeypointFileDetector:
    """Reads detections from files instead of detecting.

    Parameters
    ----------
    keypoints_dir : Path
        The detections folder (one folder or file per camera, docs/labels.md).
    keypoint_format : str
        ``"auto"`` or a :data:`~semvol_cli.imaging.joint_sets.JOINT_SETS` name.
    min_conf : float
        Keypoints below this confidence do not count when choosing the subject.
    """

    name = "keypoints"
    needs_frames = False

    def __init__(self, *, keypoints_dir: Path, keypoint_format: str = "auto",
                 min_conf: float = 0.1) -> None:
        self.keypoints_dir = Path(keypoints_dir)
        self.requested = keypoint_format.lower()
        if self.requested != "auto":
            get_joint_set(self.requested)  # refuses an unknown name early
        self.min_conf = float(min_conf)
        self.joint_set: JointSet | None = None
        self.cameras: dict[str, CameraDetections] = {}
        self.sizes: dict[str, tuple[int, int]] = {}

    def prepare(self, *, cameras: Sequence[str], sizes: Mapping[str, tuple[int, int]],
                frames: Sequence[int]) -> None:
        """Index every camera's detections, check they cover ``frames``, settle the joint set."""
        self.cameras = open_detections(self.keypoints_dir, cameras)
        self.sizes = dict(sizes)
        for det in self.cameras.values():
            det.check_covers(frames)
        if self.requested != "auto":
            self.joint_set = get_joint_set(self.requested)
        else:
            samples, declared = [], None
            for det in self.cameras.values():
                step = max(1, len(frames) // _SAMPLES)
                for f in list(frames)[::step][:_SAMPLES]:
                    people, declared_here = det.read(f)
                    samples.append(people)
                    declared = declared or declared_here
            self.joint_set = get_joint_set(guess_joint_set(
                samples, declared=declared, where=str(self.keypoints_dir)))
        log.info("detections: %s, %s (%s)", self.keypoints_dir,
                 ", ".join(f"{c}: {d.source.name}" for c, d in self.cameras.items()),
                 self.joint_set.title)

    def detect(self, frame: np.ndarray | None, *, camera: str, index: int,
               matte: np.ndarray | None = None) -> Detection:
        """The subject's 26 joints in frame ``index`` of ``camera``."""
        people26 = self.people(camera=camera, index=index)
        where = self.cameras[camera].path_of(index)
        choice = select_person(people26, matte=matte, min_conf=self.min_conf)
        if choice.index is None:
            kp = np.full((N_JOINTS, 3), np.nan)
            kp[:, 2] = 0.0
            if people26.shape[0]:
                log.debug("%s: none of %d people matches the matte (scores %s)", where,
                          people26.shape[0], np.round(choice.scores, 2))
        else:
            kp = people26[choice.index]
            self._check_inside(kp, camera, where)
            if choice.dropped:
                log.debug("%s: kept person %d of %d (%s scores %s)", where, choice.index,
                          people26.shape[0], choice.rule, np.round(choice.scores, 2))
        return Detection(keypoints=kp, people=int(people26.shape[0]), dropped=choice.dropped)

    def people(self, *, camera: str, index: int) -> np.ndarray:
        """(P, 26, 3) every person of frame ``index`` of ``camera``, on the 26 joints (``x, y`` px and
        confidence; NaN, NaN, 0 where missing), in the file's order."""
        if self.joint_set is None:
            raise RuntimeError("prepare() must be called before detect()")
        det = self.cameras[camera]
        people, _ = det.read(index)
        if people.shape[0] and people.shape[1] != self.joint_set.count:
            raise KeypointError(f"{det.path_of(index)}: {people.shape[1]} keypoints per person, but the take "
                                f"is {self.joint_set.title} ({self.joint_set.count}); pass "
                                "--keypoint-format")
        return to_joints26(people.reshape(-1, self.joint_set.count, 3), self.joint_set)

    def check_people(self, people26: np.ndarray, *, camera: str, index: int) -> None:
        """Refuse, as :meth:`detect` does for the subject, people whose keypoints reach well beyond the
        frames of ``camera`` (detections of another video)."""
        for kp in people26:
            self._check_inside(kp, camera, self.cameras[camera].path_of(index))

    def _check_inside(self, kp: np.ndarray, camera: str, where: Path) -> None:
        w, h = self.sizes[camera]
        ok = kp[:, 2] > 0
        if not ok.any():
            return
        x, y = kp[ok, 0], kp[ok, 1]
        mx, my = OUTSIDE_MARGIN * w, OUTSIDE_MARGIN * h
        if x.min() < -mx or x.max() > w + mx or y.min() < -my or y.max() > h + my:
            raise KeypointError(
                f"{where}: keypoints reach x {x.min():.0f}..{x.max():.0f}, y {y.min():.0f}..{y.max():.0f} "
                f"px, outside the {w}x{h} frames of camera {camera!r}; were they detected on "
                "another video (or another size)?")

    def describe(self) -> dict[str, Any]:
        """Settings and the joint mapping, for the store's attributes."""
        jset = self.joint_set
        return {
            "name": self.name,
            "keypoints_dir": str(self.keypoints_dir),
            "sources": {c: str(d.source) for c, d in self.cameras.items()},
            "keypoint_format": jset.name if jset else self.requested,
            "keypoint_format_title": jset.title if jset else None,
            "mapping": jset.describe() if jset else None,
            "min_conf_selection": self.min_conf,
        }
