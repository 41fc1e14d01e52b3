"""What ``semvol triangulate`` was asked: where the 2D joints and the calibration come from, which
views, and the clean-up; resolved here so that the command stays a thin porch."""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from semvol_cli.errors import ConfigError, ParameterError
from semvol_cli.geometry.rig import Rig
from semvol_cli.io.calibration import read_calibration
from semvol_cli.io.capture import load_capture
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.stores import Provenance, check_output_path, open_store
from semvol_cli.pipeline.export_joints import joint_format, write_joints_file
from semvol_cli.pipeline.joint_cleanup import CleanupConfig
from semvol_cli.pipeline.selection import choose_views, parse_frames
from semvol_cli.pipeline.triangulate import (
    TriangulationResult,
    check_triangulation_options,
    summary_path,
    triangulate_label_store,
)
from semvol_cli.pipeline.triangulate_files import triangulate_keypoint_files
from semvol_cli.pipeline.triangulate_people import person_path, triangulate_people_files

__all__ = ["TriangulationOptions", "run_triangulation"]

log = logging.getLogger(__name__)


def _no_cleanup(fps: float | None) -> CleanupConfig:
    """The default clean-up: none, at the capture's frame rate (None when unknown)."""
    return CleanupConfig(fps=fps)


@dataclass(frozen=True, kw_only=True)
class TriangulationOptions:
    """How ``semvol triangulate`` reads the 2D joints, picks the views and frames, and cleans the tracks.

    Parameters
    ----------
    keypoint_format : str
        The joint set of detection files (``"auto"``: guessed from the files).
    cams, start_view, views
        The views (:func:`~semvol_cli.pipeline.selection.choose_views`; all by default).
    min_conf : float
        Detections below this confidence are ignored, in [0, 1].
    threshold_px : float
        RANSAC inlier reprojection error with more than 2 views, pixels (> 0).
    frames : str, optional
        ``START:STOP[:STEP]`` of the frames (all by default).
    resolve_sides : bool
        First make left and right consistent across the views and with the body.
    cleanup : callable
        Makes the clean-up config from the capture's frame rate (None when unknown); none by default.
    markers : str
        Marker names of a TRC or C3D output.
    people, subject : str, optional
        ``"all"``, or one person (``largest``, ``centre``, an ID) of detection files with several people
        per view (:mod:`~semvol_cli.pipeline.triangulate_people`); neither: the subject is picked in each
        view on its own, as for one person.

    Raises
    ------
    ParameterError
        ``min_conf`` outside [0, 1], ``threshold_px`` not above 0, or a ``cleanup`` that is not callable.
    """

    keypoint_format: str = "auto"
    cams: int | None = None
    start_view: str | None = None
    views: str | None = None
    min_conf: float = 0.3
    threshold_px: float = 15.0
    frames: str | None = None
    resolve_sides: bool = False
    cleanup: Callable[[float | None], CleanupConfig] = _no_cleanup
    markers: str = "semvol26"
    people: str | None = None
    subject: str | None = None

    def __post_init__(self) -> None:
        check_triangulation_options(min_conf=self.min_conf, threshold_px=self.threshold_px)
        if not callable(self.cleanup):
            raise ParameterError(f"cleanup={self.cleanup!r}: give a function of the frame rate that returns a "
                                 "CleanupConfig", "cleanup")


def run_triangulation(*, capture: Path | None, output: Path, labels: Path | None = None,
                      keypoints: Path | None = None, calibration: Path | None = None,
                      options: TriangulationOptions = TriangulationOptions(),
                      overwrite: bool = False) -> list[TriangulationResult]:
    """Run the triangulation from a labels store (with its capture) or from detection files (with a
    capture or only a calibration).

    Parameters
    ----------
    capture : Path, optional
        The capture folder; None with ``keypoints`` and ``calibration``.
    output : Path
        The joints CSV; a ``.trc``, ``.c3d`` or ``.bvh`` name writes that file and the CSV beside it
        (``<name>.csv``).
    labels, keypoints : Path, optional
        A labels store (`semvol label`), or a folder of detection files: one of the two.
    calibration : Path, optional
        The calibration file (default: the capture's).
    options : TriangulationOptions
        The views, frames, thresholds, clean-up and people.
    overwrite : bool
        Replace the outputs.

    Returns
    -------
    list of TriangulationResult
        One per joints CSV written (one per person with ``people="all"``).

    Raises
    ------
    ConfigError
        When neither or both of ``labels`` and ``keypoints`` are given, or neither a capture nor a
        calibration.
    """
    if (labels is None) == (keypoints is None):
        raise ConfigError("give the 2D joints: --labels STORE (from `semvol label`) or --keypoints DIR "
                          "(detection files), one of the two")
    if capture is None and (labels is not None or calibration is None):
        raise ConfigError("give the CAPTURE folder, or --keypoints DIR with --calibration FILE")
    opt, people = options, options.people
    several = people is not None or opt.subject is not None
    if several and keypoints is None:
        raise ConfigError("--people and --subject need --keypoints DIR: a labels store holds one person per view")
    fmt = joint_format(output, None)
    if fmt == "csv" and opt.markers != "semvol26":
        log.warning("--markers %s names the markers of a TRC or C3D output; the CSV has the 26 joints (CONTRACT §3)",
                    opt.markers)
    export, output = (None, output) if fmt == "csv" else (output, output.with_suffix(".csv"))
    if export is not None and people is None:
        check_output_path(export, overwrite=overwrite, folder=False, replaces=(f".{fmt}",))
    if people is None:
        check_output_path(output, overwrite=overwrite, folder=False, replaces=(".csv",))
        check_output_path(summary_path(output), overwrite=overwrite, folder=False, replaces=(".json",))
    fps = provenance = None
    if capture is not None:
        with load_capture(capture, calibration=calibration, frames=slice(0, None)) as cap:
            rig, provenance, fps = cap.rig, cap.provenance, cap.fps
    else:
        rig = read_calibration(calibration)
    chosen = choose_views(rig, opt.cams, opt.start_view, opt.views)
    config = opt.cleanup(fps)
    if several:
        results = triangulate_people_files(rig, keypoints, output, views=chosen, keypoint_format=opt.keypoint_format,
                                           frames=opt.frames, min_conf=opt.min_conf, threshold_px=opt.threshold_px,
                                           resolve_sides=opt.resolve_sides, cleanup=config, people=people,
                                           subject=opt.subject, also=() if export is None else (export.suffix,),
                                           overwrite=overwrite)
    else:
        results = [_triangulate(rig, chosen, output, labels=labels, keypoints=keypoints, options=opt, config=config,
                                provenance=provenance, overwrite=overwrite)]
    if export is not None:
        _export(results, export, each=people is not None, fps=config.fps, markers=opt.markers)
    return results


def _export(results: list[TriangulationResult], export: Path, *, each: bool, fps: float | None, markers: str) -> None:
    """Write the TRC / C3D / BVH ``export`` beside each joints CSV (``<stem>_P<ID>`` of it for each person)."""
    fmt = joint_format(export, None)
    for result in results:
        frame_index, joints = read_joints_csv(result.path)
        target = person_path(export, result.summary["person"]["id"]) if each else export
        write_joints_file(target, frame_index, joints, format=fmt, fps=fps, markers=markers)
        log.info("wrote %s (%s) beside %s", target, fmt, result.path)


def _triangulate(rig: Rig, chosen: list[str] | None, output: Path, *, labels: Path | None, keypoints: Path | None,
                 options: TriangulationOptions, config: CleanupConfig, provenance: Provenance | None,
                 overwrite: bool) -> TriangulationResult:
    """From the detection files, or the labels store (checked to come from the capture of ``provenance``)."""
    opt = options
    if keypoints is not None:
        return triangulate_keypoint_files(rig, keypoints, output, views=chosen, keypoint_format=opt.keypoint_format,
                                          frames=opt.frames, min_conf=opt.min_conf, threshold_px=opt.threshold_px,
                                          resolve_sides=opt.resolve_sides, cleanup=config, overwrite=overwrite)
    g = open_store(labels, stage="labels")
    positions = parse_frames(opt.frames, g["frame_index"].shape[0])
    return triangulate_label_store(rig, labels, output, views=chosen, min_conf=opt.min_conf,
                                   threshold_px=opt.threshold_px, positions=positions, overwrite=overwrite,
                                   resolve_sides=opt.resolve_sides, made_from=provenance, cleanup=config)
