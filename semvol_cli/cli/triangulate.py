"""``semvol triangulate``: 2D joints (a labels store, or detection files) + calibration -> joints CSV."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import (
    CalibrationOpt,
    CamsOpt,
    Markers,
    MarkersOpt,
    OverwriteOpt,
    StartViewOpt,
    ViewsOpt,
    handle_errors,
)


class Filter(StrEnum):
    none = "none"
    butterworth = "butterworth"
    one_euro = "one-euro"


class People(StrEnum):
    all = "all"


class Interpolation(StrEnum):
    linear = "linear"
    cubic = "cubic"


def register(app: typer.Typer) -> None:
    app.command("triangulate")(triangulate)


def _opt(flag: str, text: str) -> typer.models.OptionInfo:
    return typer.Option(flag, help=text)


CleanupOpts = {
    "max_error_px": _opt("--max-error-px", "Reject a joint reprojected further than this (px) in a view it was "
                         "triangulated from (default: only joints behind a camera)."),
    "volume": _opt("--volume", "Capture volume: auto (a box around the cameras and where they look), none, or "
                   "XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX in metres; joints outside are rejected."),
    "volume_margin": _opt("--volume-margin", "Margin of the auto volume, metres."),
    "bone_factor": _opt("--bone-factor", "Reject a joint that makes a bone longer or shorter than its median over "
                        "the take by more than this factor (e.g. 1.5)."),
    "fill_gaps": _opt("--fill-gaps", "Interpolate gaps of at most N frames (0: none)."),
    "interpolation": _opt("--interpolation", "For --fill-gaps: straight lines, or a cubic spline (Pose2Sim's)."),
    "filter": _opt("--filter", "Low-pass the tracks: butterworth (zero-phase, as Pose2Sim) or one-euro (causal)."),
    "cutoff": _opt("--cutoff", "Butterworth cut-off, Hz."),
    "order": _opt("--order", "Butterworth order (forward-backward, even)."),
    "min_cutoff": _opt("--min-cutoff", "One-euro cut-off at rest, Hz."),
    "beta": _opt("--beta", "One-euro cut-off growth with speed, Hz per m/s."),
    "fps": _opt("--fps", "Frame rate of the take (default: the capture's); needed by --filter."),
}


@handle_errors
def triangulate(
    capture: Annotated[Path | None, typer.Argument(
        help="Capture folder (CONTRACT §1); not needed with --keypoints and --calibration.")] = None,
    *,
    output: Annotated[Path, typer.Option("--output", "-o", help="Joints CSV to write (CONTRACT §3), or .trc, .c3d, "
                                         ".bvh (with a CSV beside it).")],
    markers: MarkersOpt = Markers.semvol26,
    labels: Annotated[Path | None, typer.Option("--labels", "-l", help="Labels store from `semvol label`.")] = None,
    keypoints: Annotated[Path | None, typer.Option("--keypoints", help="Or: a detections folder (one folder or "
                                                   "file per camera: OpenPose JSON, MMPose, COCO, DeepLabCut CSV, "
                                                   "SLEAP analysis HDF5), read without video frames.")] = None,
    keypoint_format: Annotated[str, typer.Option("--keypoint-format", help="Joint set of --keypoints (auto: "
                                                 "guessed).")] = "auto",
    cams: CamsOpt = None,
    start_view: StartViewOpt = None,
    views: ViewsOpt = None,
    min_conf: Annotated[float, typer.Option("--min-conf", help="Ignore detections below this confidence.")] = 0.3,
    threshold_px: Annotated[
        float, typer.Option("--threshold-px", help="RANSAC inlier reprojection error (more than 2 views), px.")
    ] = 15.0,
    frames: Annotated[
        str | None, typer.Option("--frames", help="START:STOP[:STEP] of the labels store's frames (with "
                                 "--keypoints: of the frames every camera has).")
    ] = None,
    resolve_sides: Annotated[
        bool, typer.Option("--resolve-sides", help="First make left and right consistent across the views and "
                           "with the body (for detections that swap them, e.g. OpenPose on back views).")
    ] = False,
    max_error_px: Annotated[float | None, CleanupOpts["max_error_px"]] = None,
    volume: Annotated[str, CleanupOpts["volume"]] = "auto",
    volume_margin: Annotated[float, CleanupOpts["volume_margin"]] = 0.5,
    bone_factor: Annotated[float | None, CleanupOpts["bone_factor"]] = None,
    fill_gaps: Annotated[int, CleanupOpts["fill_gaps"]] = 0,
    interpolation: Annotated[Interpolation, CleanupOpts["interpolation"]] = Interpolation.linear,
    filter: Annotated[Filter, CleanupOpts["filter"]] = Filter.none,
    cutoff: Annotated[float, CleanupOpts["cutoff"]] = 6.0,
    order: Annotated[int, CleanupOpts["order"]] = 4,
    min_cutoff: Annotated[float, CleanupOpts["min_cutoff"]] = 1.0,
    beta: Annotated[float, CleanupOpts["beta"]] = 0.5,
    fps: Annotated[float | None, CleanupOpts["fps"]] = None,
    calibration: CalibrationOpt = None,
    people: Annotated[People | None, typer.Option("--people", help="With --keypoints holding several people per "
                                                  "view: write each person's joints, to <stem>_P1.csv, "
                                                  "<stem>_P2.csv, ...")] = None,
    subject: Annotated[str | None, typer.Option("--subject", help="With --keypoints holding several people per "
                                                "view: the one person to write, the same in every frame: "
                                                "largest (in the images), centre (of the rig) or an ID of "
                                                "--people all.")] = None,
    overwrite: OverwriteOpt = False,
) -> None:
    """Triangulate 2D joints (confidence-weighted DLT, RANSAC over >2 views), then optionally reject outliers,
    fill gaps and low-pass filter the tracks (docs/triangulation.md)."""
    from semvol_cli.pipeline.joint_cleanup import CleanupConfig
    from semvol_cli.pipeline.triangulate_request import TriangulationOptions, run_triangulation

    settings = dict(max_error_px=max_error_px, volume=volume, volume_margin_m=volume_margin, bone_factor=bone_factor,
                    fill_gaps=fill_gaps, interpolation=interpolation.value, filter=filter.value, cutoff_hz=cutoff,
                    order=order, min_cutoff_hz=min_cutoff, beta=beta)
    options = TriangulationOptions(
        keypoint_format=keypoint_format, cams=cams, start_view=start_view, views=views, min_conf=min_conf,
        threshold_px=threshold_px, frames=frames, resolve_sides=resolve_sides,
        cleanup=lambda rate: CleanupConfig(**settings, fps=fps or rate), markers=markers.value,
        people=None if people is None else people.value, subject=subject)
    run_triangulation(capture=capture, output=output, labels=labels, keypoints=keypoints, calibration=calibration,
                      options=options, overwrite=overwrite)
