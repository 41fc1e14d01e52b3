"""``semvol build-pvh``: mattes (+ joint labels) -> multi-channel probabilistic visual hull store."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import (
    CalibrationOpt,
    CamsOpt,
    CaptureArg,
    MaxMemoryOpt,
    OverwriteOpt,
    StartViewOpt,
    ViewsOpt,
    handle_errors,
    progress_bar,
)


def register(app: typer.Typer) -> None:
    app.command("build-pvh")(build_pvh)


@handle_errors
def build_pvh(
    capture: CaptureArg,
    mattes: Annotated[Path, typer.Option("--mattes", "-m", help="Mattes store from `semvol mattes`.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="PVH store to write (e.g. pvh.zarr).")],
    cams: CamsOpt = None,
    start_view: StartViewOpt = None,
    views: ViewsOpt = None,
    size: Annotated[
        float, typer.Option("--size", help="Edge of the cube around the subject, metres (0.05 to 50).")
    ] = 2.2,
    resolution: Annotated[
        int, typer.Option("--resolution", help="Voxels along each edge (2 to 322, and within --max-memory).")
    ] = 64,
    combine: Annotated[
        str,
        typer.Option(
            "--combine",
            help="'product' of per-view probabilities (standard PVH) or 'paper' "
            "(Eq. 4 as printed: product of logistics).",
        ),
    ] = "product",
    outside: Annotated[
        str,
        typer.Option(
            "--outside", help="A voxel outside a view's image is 'empty' (carved) or 'ignore' (that view is left out)."
        ),
    ] = "empty",
    frames: Annotated[
        str | None, typer.Option("--frames", help="START:STOP[:STEP] of the mattes store's frames.")
    ] = None,
    search_box: Annotated[
        str | None,
        typer.Option(
            "--search-box",
            help="xmin,ymin,zmin,xmax,ymax,zmax (m) where the subject may be; default: the area of the rig, z 0-2.5 m.",
        ),
    ] = None,
    grid_like: Annotated[
        Path | None,
        typer.Option(
            "--grid-like",
            help="Reuse the per-frame grids of another PVH store (e.g. the 8-view target of a 2-view input).",
        ),
    ] = None,
    labels: Annotated[
        Path | None,
        typer.Option("--labels", "-l", help="Labels store from `semvol label` (for --semantic dual|parts)."),
    ] = None,
    semantic: Annotated[
        str | None,
        typer.Option(
            "--semantic",
            help="Semantic channels after occupancy: 'none', 'dual' (the paper's one joint-label channel) "
            "or 'parts' (one channel per body part). Default: none.",
        ),
    ] = None,
    semantic_combine: Annotated[
        str | None,
        typer.Option(
            "--semantic-combine",
            help="How views combine the semantic channels: 'mean' (occupancy x the views' average; dual: "
            "majority vote) or 'product' (every view must agree). Default: mean.",
        ),
    ] = None,
    subject_joints: Annotated[
        Path | None, typer.Option("--subject-joints", help="The subject's joints CSV: with --other-joints, the PVH "
                                  "of the subject alone (docs/pvh.md, 'Several people').")
    ] = None,
    other_joints: Annotated[
        list[Path] | None, typer.Option("--other-joints", help="Another person's joints CSV (repeat it per person; "
                                        "e.g. joints_P2.csv of `triangulate --people all`): cleared from the mattes.")
    ] = None,
    calibration: CalibrationOpt = None,
    max_memory: MaxMemoryOpt = None,
    overwrite: OverwriteOpt = False,
) -> None:
    """Build a probabilistic visual hull per frame, in a cube centred on the subject."""
    from semvol_cli.pipeline.pvh import BuildPVHRequest, run_build_pvh

    request = BuildPVHRequest.from_options(
        capture=capture, mattes=mattes, output=output, cams=cams, start_view=start_view, views=views, size=size,
        resolution=resolution, combine=combine, outside=outside, frames=frames, search_box=search_box,
        grid_like=grid_like, labels=labels, semantic=semantic, semantic_combine=semantic_combine,
        calibration=calibration, overwrite=overwrite, max_memory=max_memory, subject_joints=subject_joints,
        other_joints=other_joints or [])
    run_build_pvh(request, progress=progress_bar)
