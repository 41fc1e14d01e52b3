"""``semvol triangulate --keypoints DIR --calibration FILE``: detection files + a calibration -> joints,
without the video frames or a labels store.

The detections are found and mapped onto the 26 joints as ``semvol label --keypoints`` does
(:class:`~semvol_cli.detectors.keypoints.KeypointFileDetector`: OpenPose JSON per camera folder as
Pose2Sim writes them, MMPose / RTMPose, COCO, DeepLabCut CSV, SLEAP analysis HDF5; docs/labels.md),
the subject is picked among several people per view as there, and the frames are those every chosen
camera has detections for.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from semvol_cli.detectors.keypoints import KeypointFileDetector
from semvol_cli.errors import KeypointError
from semvol_cli.geometry.rig import Rig
from semvol_cli.io.detections import format_frames, open_detections
from semvol_cli.io.stores import check_output_path
from semvol_cli.joints import N_JOINTS
from semvol_cli.pipeline.joint_cleanup import CleanupConfig
from semvol_cli.pipeline.selection import parse_frames
from semvol_cli.pipeline.triangulate import TriangulationResult, summary_path, triangulate_and_write

__all__ = ["open_keypoint_files", "read_keypoint_files", "triangulate_keypoint_files"]

log = logging.getLogger(__name__)


def read_keypoint_files(rig: Rig, keypoints_dir: Path, *, keypoint_format: str = "auto", frames: str | None = None,
                        ) -> tuple[np.ndarray, np.ndarray, dict]:
    """Read every camera's detections of the frames they all have.

    Parameters
    ----------
    rig : Rig
        The cameras to read, named as the detections' folders or files.
    keypoints_dir : Path
    keypoint_format : str
        ``"auto"`` or a joint set name (``--keypoint-format``).
    frames : str, optional
        ``START:STOP[:STEP]`` over the common frames.

    Returns
    -------
    keypoints : (T, C, 26, 3) ndarray
        ``x, y`` pixels and confidence; NaN, NaN, 0 where missing.
    frame_index : (T,) int ndarray
    described : dict
        The detector's description (sources, joint set, mapping).
    """
    names = list(rig.names)
    detector, chosen = open_keypoint_files(rig, keypoints_dir, keypoint_format=keypoint_format, frames=frames)
    kp = np.full((len(chosen), len(names), N_JOINTS, 3), np.nan)
    kp[..., 2] = 0.0
    crowded = 0
    for t, f in enumerate(chosen):
        found = [detector.detect(None, camera=name, index=f) for name in names]
        kp[t] = [d.keypoints for d in found]
        crowded += sum(d.people >= 2 for d in found) >= 2
    if crowded:
        log.warning("%s: %d of %d frame(s) show 2 or more people in 2 or more views; the subject is picked in each "
                    "view on its own (the largest), which can mix people: pass --subject largest|centre|ID or "
                    "--people all (docs/triangulation.md)", keypoints_dir, crowded, len(chosen))
    return kp, np.asarray(chosen, dtype=np.int64), detector.describe()


def open_keypoint_files(rig: Rig, keypoints_dir: Path, *, keypoint_format: str = "auto", frames: str | None = None,
                        ) -> tuple[KeypointFileDetector, list[int]]:
    """The detector of every camera's detection files (prepared) and the frames they all have
    (``frames`` of them: see :func:`read_keypoint_files`)."""
    names = list(rig.names)
    found = open_detections(keypoints_dir, names)
    common = sorted(set.intersection(*(set(d.frames) for d in found.values())))
    every = sorted(set.union(*(set(d.frames) for d in found.values())))
    if not common:
        raise KeypointError(f"{keypoints_dir}: the cameras {', '.join(names)} have no frame with detections in "
                            "common; check the folders")
    if len(every) > len(common):
        log.warning("%s: %d frame(s) lack detections in some camera and are left out: %s", keypoints_dir,
                    len(every) - len(common), format_frames(sorted(set(every) - set(common))))
    chosen = [common[i] for i in parse_frames(frames, len(common))]
    detector = KeypointFileDetector(keypoints_dir=keypoints_dir, keypoint_format=keypoint_format)
    detector.prepare(cameras=names, sizes={c.name: c.size for c in rig}, frames=chosen)
    return detector, chosen


def triangulate_keypoint_files(rig: Rig, keypoints_dir: Path, out: Path, *, views: Sequence[str] | None = None,
                               keypoint_format: str = "auto", frames: str | None = None, min_conf: float = 0.3,
                               threshold_px: float = 15.0, resolve_sides: bool = False,
                               cleanup: CleanupConfig | None = None, overwrite: bool = False) -> TriangulationResult:
    """Triangulate detection files with a calibration and write the joints CSV and its summary.

    Parameters
    ----------
    rig : Rig
        The calibration.
    keypoints_dir : Path
        One folder (per-frame files) or file (whole take) of detections per camera.
    out : Path
        The joints CSV (CONTRACT §3); ``<out>.json`` gets the summary.
    views : sequence of str, optional
        The cameras to use (all of the calibration's by default).
    keypoint_format, frames
        See :func:`read_keypoint_files`.
    min_conf, threshold_px, resolve_sides, cleanup
        See :func:`~semvol_cli.pipeline.triangulate.triangulate_and_write`.
    """
    out = Path(out)
    check_output_path(out, overwrite=overwrite, folder=False, replaces=(".csv",))
    check_output_path(summary_path(out), overwrite=overwrite, folder=False, replaces=(".json",))
    sub = rig if views is None else rig.subset(list(views))
    kp, frame_index, described = read_keypoint_files(sub, keypoints_dir, keypoint_format=keypoint_format,
                                                     frames=frames)
    head = {"keypoints": str(keypoints_dir), "calibration": rig.source, "detector": "keypoints",
            "keypoint_format": described.get("keypoint_format"), "sources": described.get("sources")}
    return triangulate_and_write(sub, kp, frame_index, out, head=head, min_conf=min_conf, threshold_px=threshold_px,
                                 resolve_sides=resolve_sides, cleanup=cleanup)
