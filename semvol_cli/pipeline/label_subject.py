"""``semvol label --subject largest|centre|ID``: one person of keypoint files with several people.

Every frame's detections of every camera are associated over the views and the people are followed
over the take, as ``triangulate --subject`` does (:func:`~semvol_cli.pipeline.triangulate_people.find_people`,
:func:`~semvol_cli.pipeline.triangulate_people.subject_column`); the chosen person's detection of
each view and frame is what is labelled, the same person in every frame.  A view where that person
is not seen, and a frame where it cannot be told apart from another (``ambiguous``), have no
keypoints (empty labels): never another person's, never a blend.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from semvol_cli.detectors import Detection
from semvol_cli.detectors.keypoints import KeypointFileDetector
from semvol_cli.errors import ConfigError
from semvol_cli.geometry.people import AssociationConfig
from semvol_cli.geometry.people_tracking import check_subject
from semvol_cli.geometry.rig import Rig
from semvol_cli.io.detections import format_frames
from semvol_cli.pipeline.joint_cleanup import CleanupConfig
from semvol_cli.pipeline.triangulate_people import (
    find_people,
    person_block,
    person_keypoints,
    read_people,
    subject_column,
)

__all__ = ["SubjectKeypoints"]

log = logging.getLogger(__name__)


class SubjectKeypoints:
    """A ``keypoints`` backend that gives one tracked person's detections (module notes).

    Parameters
    ----------
    inner : KeypointFileDetector
        The keypoint files, not yet prepared.
    rig : Rig
        The cameras (any order: they are matched by name).
    subject : str
        ``largest``, ``centre`` or an ID (:func:`~semvol_cli.geometry.people_tracking.choose_subject`).
    association : AssociationConfig, optional

    Raises
    ------
    ConfigError
        For another backend, or a subject that is no rule or ID.
    """

    name = "keypoints"
    needs_frames = False

    def __init__(self, inner: Any, *, rig: Rig, subject: str, association: AssociationConfig | None = None) -> None:
        if not isinstance(inner, KeypointFileDetector):
            raise ConfigError(f"--subject {subject}: it picks a person in keypoint files; give --detector keypoints "
                              "(or --keypoints DIR), or leave --subject out")
        self.inner = inner
        self.rig = rig
        self.subject = check_subject(subject)
        self.association = association or AssociationConfig()
        self.sides = getattr(inner, "sides", "body")
        self._kp: np.ndarray | None = None
        self._counts: np.ndarray | None = None
        self._rows: dict[int, int] = {}
        self._cols: dict[str, int] = {}
        self._block: dict[str, Any] = {}

    def prepare(self, *, cameras: Sequence[str], sizes: Mapping[str, tuple[int, int]],
                frames: Sequence[int]) -> None:
        """Read every person of every view and frame, follow them, and choose the subject."""
        self.inner.prepare(cameras=cameras, sizes=sizes, frames=frames)
        rig = self.rig.subset(list(cameras))
        seen = read_people(self.inner, rig.names, frames)
        tracks = find_people(rig, seen, association=self.association, room=CleanupConfig().room(list(rig)))
        column = subject_column(tracks, rig, self.subject)
        self._kp = person_keypoints(seen, tracks, column)
        self._counts = np.array([[v.shape[0] for v in views] for views in seen], dtype=np.int64).reshape(
            len(frames), len(rig.names))
        self._rows = {int(f): t for t, f in enumerate(frames)}
        self._cols = {n: c for c, n in enumerate(rig.names)}
        self._block = person_block(tracks, column, np.asarray(frames, dtype=np.int64), self.subject)
        ambiguous = self._block["ambiguous_frames"]
        if ambiguous:
            log.warning("labels: person %d could not be told apart from another in %d frame(s) (%s): no keypoints "
                        "there", self._block["id"], len(ambiguous), format_frames(ambiguous))
        log.info("labels: --subject %s is person %d of %d, seen in %d of %d frames", self.subject,
                 self._block["id"], len(tracks.ids), self._block["frames_seen"], len(frames))

    def detect(self, frame: np.ndarray | None, *, camera: str, index: int,
               matte: np.ndarray | None = None) -> Detection:
        """The subject's 26 joints in frame ``index`` of ``camera`` (NaN, NaN, 0 where it has none)."""
        if self._kp is None or self._counts is None:
            raise RuntimeError("prepare() must be called before detect()")
        t, c = self._rows[int(index)], self._cols[camera]
        kp = self._kp[t, c]
        count = int(self._counts[t, c])
        return Detection(keypoints=kp, people=count, dropped=count - int(bool((kp[:, 2] > 0).any())))

    def describe(self) -> dict[str, Any]:
        """The keypoint files' description, with the ``person`` block of the chosen subject."""
        return {**self.inner.describe(), "person": dict(self._block)}
