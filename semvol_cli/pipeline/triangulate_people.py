"""``semvol triangulate --keypoints DIR --people all | --subject largest|centre|ID``: several people.

Every camera's detection files hold every person it saw (in any order: OpenPose's ``person_id`` is
-1, untracked).  The people of each frame are associated over the views and followed over the take
(:mod:`~semvol_cli.geometry.people`, :mod:`~semvol_cli.geometry.people_tracking`); a person whose
trunk lies outside the capture volume (``--volume``) is left out before tracking (a bystander
behind the cameras).  Each person is then triangulated from **its own detections only**, as one
person is (:func:`~semvol_cli.pipeline.triangulate.triangulate_and_write`: RANSAC, the clean-up),
so a person's joints never mix in another's; a frame where the person is unseen, or cannot be told
apart from another (:class:`~semvol_cli.geometry.people_tracking.PeopleTracks` ``ambiguous``), is an
empty row.

``--people all`` writes one joints CSV (CONTRACT §3) per person, ``<stem>_P<ID><suffix>`` beside the
``-o`` name (``joints.csv`` -> ``joints_P1.csv``, ``joints_P2.csv``), IDs 1, 2, ... in the order the
people appear (the largest in the images first); ``--subject`` writes the chosen person to the
``-o`` name itself.  Each summary (``<csv>.json``) has a ``person`` block: the ID, the people of the
take, the frames seen and the ambiguous frames.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.errors import ConfigError, NoSubjectError
from semvol_cli.geometry.joint_bounds import CaptureVolume
from semvol_cli.geometry.people import AssociationConfig, frame_hypotheses
from semvol_cli.geometry.people_tracking import (
    PeopleTracks,
    TrackingConfig,
    check_subject,
    choose_hypotheses,
    choose_subject,
    track_people,
    where_is,
)
from semvol_cli.geometry.rig import Rig
from semvol_cli.geometry.sanity import rig_target
from semvol_cli.io.detections import format_frames
from semvol_cli.io.stores import check_output_path
from semvol_cli.joints import N_JOINTS
from semvol_cli.pipeline.joint_cleanup import CleanupConfig
from semvol_cli.pipeline.triangulate import TriangulationResult, summary_path, triangulate_and_write
from semvol_cli.pipeline.triangulate_files import open_keypoint_files

__all__ = ["PEOPLE_ALL", "find_people", "person_block", "person_keypoints", "person_path", "read_people",
           "subject_column", "triangulate_people_files"]

log = logging.getLogger(__name__)

#: the one value of ``--people``
PEOPLE_ALL = "all"


def person_path(out: Path, person_id: int) -> Path:
    """``joints.csv`` -> ``joints_P1.csv`` (any suffix alike)."""
    out = Path(out)
    return out.with_name(f"{out.stem}_P{person_id}{out.suffix}")


def read_people(detector: Any, cameras: Sequence[str], frames: Sequence[int]) -> list[list[np.ndarray]]:
    """Every person of every view and frame in a prepared keypoint-file detector, each view's checked
    (``detector.check_people``): ``T`` frames of ``C`` views' ``(P_c, 26, 3)`` detections, for
    :func:`find_people`."""
    seen = [[detector.people(camera=name, index=f) for name in cameras] for f in frames]
    for f, views in zip(frames, seen, strict=True):
        for name, found in zip(cameras, views, strict=True):
            detector.check_people(found, camera=name, index=f)
    return seen


def find_people(rig: Rig, people: Sequence[Sequence[np.ndarray]], *, association: AssociationConfig | None = None,
                tracking: TrackingConfig | None = None, room: CaptureVolume | None = None) -> PeopleTracks:
    """Associate every frame's detections over the views and follow the people over the take.

    Parameters
    ----------
    rig : Rig
        The ``C`` cameras, in the order of each frame's views.
    people : sequence of sequence of (P_c, 26, 3) ndarray
        ``T`` frames of ``C`` views' detections (``x, y`` px and confidence).
    association, tracking : optional
        The settings (defaults: :class:`AssociationConfig`, :class:`TrackingConfig`).
    room : CaptureVolume, optional
        People whose trunk lies outside it are left out.

    Returns
    -------
    PeopleTracks
    """
    association = association or AssociationConfig()
    options, outside = [], 0
    for views in people:
        hypotheses = frame_hypotheses(list(rig), views, association)
        if room is not None:
            inside = [replace(h, people=[c for c in h.people if room.contains(where_is(c.joints))])
                      for h in hypotheses]
            outside += len(hypotheses[0].people) - len(inside[0].people)
            hypotheses = inside
        options.append(hypotheses)
    if outside:
        log.warning("people: %d person-frame(s) stand outside the capture volume (%s) and are left out; widen "
                    "--volume to keep them", outside, room.describe())
    frames, changed = choose_hypotheses(options, tracking)
    if changed:
        log.info("people: %d frame(s) whose pairing of the 2 views' detections was ambiguous were paired as the "
                 "frames around them", changed)
    tracks = track_people(frames, views=len(rig.names), config=tracking)
    seen = tracks.present.sum(axis=0)
    log.info("people: %d in %d frame(s): %s", len(tracks.ids), len(people),
             ", ".join(f"{pid} seen in {n} frame(s) (ambiguous in {a})"
                       for pid, n, a in zip(tracks.ids, seen, tracks.ambiguous.sum(axis=0), strict=True)) or "none")
    return tracks


def person_keypoints(people: Sequence[Sequence[np.ndarray]], tracks: PeopleTracks, column: int) -> np.ndarray:
    """(T, C, 26, 3) the detections of one person (``tracks`` column ``column``), NaN, NaN, 0 where the
    person has none (unseen, or ambiguous)."""
    t_count, _, c_count = tracks.members.shape
    kp = np.full((t_count, c_count, N_JOINTS, 3), np.nan)
    kp[..., 2] = 0.0
    for t in range(t_count):
        for v in range(c_count):
            d = tracks.members[t, column, v]
            if d >= 0:
                kp[t, v] = people[t][v][d]
    return kp


def person_block(tracks: PeopleTracks, column: int, frame_index: np.ndarray, rule: str | None) -> dict:
    """The ``person`` block of a summary or a store: the ID, the rule that chose it (None: ``--people
    all``), the people of the take, the frames seen and the ambiguous frames (of ``frame_index``)."""
    ambiguous = frame_index[tracks.ambiguous[:, column]]
    return {"id": tracks.ids[column], "subject": rule, "people": list(tracks.ids),
            "frames_seen": int(tracks.present[:, column].sum()), "ambiguous_frames": [int(f) for f in ambiguous]}


def _chosen(tracks: PeopleTracks, rig: Rig, people: str | None, subject: str | None) -> list[int]:
    """The columns to write."""
    if people is not None:
        if not tracks.ids:
            raise NoSubjectError("--people all: no person is seen in 2 views of any frame; check the detections "
                                 "and the calibration")
        return list(range(len(tracks.ids)))
    return [subject_column(tracks, rig, subject or "largest")]


def subject_column(tracks: PeopleTracks, rig: Rig, subject: str) -> int:
    """The ``tracks`` column of the person ``subject`` names
    (:func:`~semvol_cli.geometry.people_tracking.choose_subject`; ``centre`` is the point the cameras
    of ``rig`` look at together).

    Raises
    ------
    NoSubjectError, ConfigError
        As :func:`~semvol_cli.geometry.people_tracking.choose_subject`.
    """
    return tracks.column(choose_subject(tracks, subject, target=rig_target(list(rig))))


def _outputs(out: Path, tracks: PeopleTracks, columns: list[int], every: bool, also: Sequence[str],
             overwrite: bool) -> list[Path]:
    """The CSV of each column, checked (with its summary and the ``also`` suffixes) before any is written."""
    paths = [person_path(out, tracks.ids[c]) if every else out for c in columns]
    for p in paths:
        check_output_path(p, overwrite=overwrite, folder=False, replaces=(".csv",))
        check_output_path(summary_path(p), overwrite=overwrite, folder=False, replaces=(".json",))
        for suffix in also:
            check_output_path(p.with_suffix(suffix), overwrite=overwrite, folder=False, replaces=(suffix,))
    if every:
        stale = sorted(set(out.parent.glob(f"{out.stem}_P*{out.suffix}")) - set(paths))
        if stale:
            log.warning("%s: left from an earlier run (this take has %d people); remove it", ", ".join(map(str, stale)),
                        len(tracks.ids))
    return paths


def triangulate_people_files(rig: Rig, keypoints_dir: Path, out: Path, *, views: Sequence[str] | None = None,
                             keypoint_format: str = "auto", frames: str | None = None, min_conf: float = 0.3,
                             threshold_px: float = 15.0, resolve_sides: bool = False,
                             cleanup: CleanupConfig | None = None, people: str | None = None,
                             subject: str | None = None, also: Sequence[str] = (), overwrite: bool = False,
                             ) -> list[TriangulationResult]:
    """Triangulate every person (``people="all"``) or one (``subject``) of detection files with several
    people per view, and write a joints CSV and its summary per person.

    Parameters
    ----------
    rig, keypoints_dir, views, keypoint_format, frames, min_conf, threshold_px, resolve_sides, cleanup
        As :func:`~semvol_cli.pipeline.triangulate_files.triangulate_keypoint_files`.
    out : Path
        The joints CSV: the subject's, or the stem of each person's (:func:`person_path`).
    people : str, optional
        ``"all"``: every person.
    subject : str, optional
        ``largest``, ``centre`` or an ID (:func:`~semvol_cli.geometry.people_tracking.choose_subject`).
    also : sequence of str
        Suffixes of files that will be written beside each CSV (``.trc``), checked with it.

    Returns
    -------
    list of TriangulationResult
        One per person written, in the order of their IDs.
    """
    if people is not None and subject is not None:
        raise ConfigError("--people all writes every person and --subject picks one: give one of the two")
    if people not in (None, PEOPLE_ALL):
        raise ConfigError(f"--people {people}: the one value is 'all' (or pick one person with --subject)")
    if subject is not None:
        check_subject(subject)
    out = Path(out)
    cleanup = cleanup or CleanupConfig()
    sub = rig if views is None else rig.subset(list(views))
    detector, chosen = open_keypoint_files(sub, keypoints_dir, keypoint_format=keypoint_format, frames=frames)
    seen = read_people(detector, sub.names, chosen)
    tracks = find_people(sub, seen, association=AssociationConfig(min_conf=min_conf, threshold_px=threshold_px),
                         room=cleanup.room(list(sub)))
    columns = _chosen(tracks, sub, people, subject)
    paths = _outputs(out, tracks, columns, people is not None, also, overwrite)
    frame_index = np.asarray(chosen, dtype=np.int64)
    described = detector.describe()
    results = []
    for column, path in zip(columns, paths, strict=True):
        block = person_block(tracks, column, frame_index, None if people is not None else (subject or "largest"))
        if block["ambiguous_frames"]:
            log.warning("person %d could not be told apart from another in %d frame(s) (%s): left empty",
                        block["id"], len(block["ambiguous_frames"]), format_frames(block["ambiguous_frames"]))
        head = {"keypoints": str(keypoints_dir), "calibration": rig.source, "detector": "keypoints",
                "keypoint_format": described.get("keypoint_format"), "sources": described.get("sources"),
                "person": block}
        results.append(triangulate_and_write(sub, person_keypoints(seen, tracks, column), frame_index, path,
                                             head=head, min_conf=min_conf, threshold_px=threshold_px,
                                             resolve_sides=resolve_sides, cleanup=cleanup))
        log.info("person %d: wrote %s (seen in %d of %d frames)", block["id"], path, block["frames_seen"],
                 len(chosen))
    return results
