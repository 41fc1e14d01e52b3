"""``semvol triangulate``: labels store keypoints -> joints CSV (the triangulation baseline)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import (
    CalibrationOpt,
    CamsOpt,
    CaptureArg,
    OverwriteOpt,
    StartViewOpt,
    ViewsOpt,
    handle_errors,
)
from semvol_cli.pipeline.selection import choose_views, parse_frames


def register(app: typer.Typer) -> None:
    app.command("triangulate")(triangulate)


@handle_errors
def triangulate(
    capture: CaptureArg,
    labels: Annotated[Path, typer.Option("--labels", "-l", help="Labels store from `semvol label`.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Joints CSV to write (CONTRACT §3).")],
    cams: CamsOpt = None,
    start_view: StartViewOpt = None,
    views: ViewsOpt = None,
    min_conf: Annotated[float, typer.Option("--min-conf", help="Ignore detections below this confidence.")] = 0.3,
    threshold_px: Annotated[
        float, typer.Option("--threshold-px", help="RANSAC inlier reprojection error (more than 2 views), px.")
    ] = 15.0,
    frames: Annotated[
        str | None, typer.Option("--frames", help="START:STOP[:STEP] of the labels store's frames.")
    ] = None,
    resolve_sides: Annotated[
        bool, typer.Option("--resolve-sides", help="First make left and right consistent across the views and "
                           "with the body (for detections that swap them, e.g. OpenPose on back views).")
    ] = False,
    calibration: CalibrationOpt = None,
    overwrite: OverwriteOpt = False,
) -> None:
    """Triangulate the labelled 2D joints (confidence-weighted DLT, RANSAC over >2 views)."""
    from semvol_cli.io.capture import load_capture
    from semvol_cli.io.stores import check_output_path, open_store
    from semvol_cli.pipeline.triangulate import check_triangulation_options, summary_path, triangulate_label_store

    check_triangulation_options(min_conf=min_conf, threshold_px=threshold_px)
    check_output_path(output, overwrite=overwrite, folder=False, replaces=(".csv",))
    check_output_path(summary_path(output), overwrite=overwrite, folder=False, replaces=(".json",))
    g = open_store(labels, stage="labels")
    with load_capture(capture, calibration=calibration, frames=slice(0, None)) as cap:
        rig, provenance = cap.rig, cap.provenance
    chosen = choose_views(rig, cams, start_view, views)
    positions = parse_frames(frames, g["frame_index"].shape[0])
    triangulate_label_store(rig, labels, output, views=chosen, min_conf=min_conf,
                            threshold_px=threshold_px, positions=positions, overwrite=overwrite,
                            resolve_sides=resolve_sides, made_from=provenance)
