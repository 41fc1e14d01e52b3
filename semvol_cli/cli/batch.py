"""``semvol batch``: ``semvol infer`` over every take of a session folder, on Dask (docs/batch.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import CalibrationOpt, console, handle_errors, progress_bar


def register(app: typer.Typer) -> None:
    app.command("batch")(batch)


@handle_errors
def batch(
    session: Annotated[Path, typer.Argument(help="A session folder: capture folders at any depth, or Pose2Sim's "
                                                 "SESSION/PARTICIPANT/TRIAL layout with SESSION/*calibration*/.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Output folder (one sub-folder per take, "
                                         "summary.csv and summary.md); finished takes in it are skipped.")],
    workers: Annotated[int, typer.Option("--workers", help="Worker processes of the local Dask cluster (one "
                                         "thread each).")] = 2,
    scheduler: Annotated[str | None, typer.Option("--scheduler", help="Run on an existing Dask cluster, e.g. "
                                                  "tcp://HOST:8786 (then --workers is not used).")] = None,
    cams: Annotated[int, typer.Option("--cams", help="Neighbouring views from each take's first camera.")] = 2,
    model: Annotated[Path | None, typer.Option("--model", help="A `semvol train` run folder or its model.pt.")] = None,
    frames: Annotated[str | None, typer.Option("--frames", help="START:STOP[:STEP] of every take (default: "
                                               "all).")] = None,
    device: Annotated[str, typer.Option("--device", help="auto, cpu or cuda.")] = "cpu",
    keypoints: Annotated[bool, typer.Option("--keypoints/--no-keypoints", help="Import each take's own 2D "
                                            "detections (pose/ or keypoints/) and fuse with them.")] = True,
    fuse: Annotated[bool, typer.Option("--fuse/--no-fuse", help="Fuse the network's joints with the 2D "
                                       "detections.")] = True,
    matte_side: Annotated[str, typer.Option("--matte-side", help="As `semvol infer --matte-side` (auto: from each "
                                            "take's calibration; 0: mattes at full resolution).")] = "auto",
    calibration: CalibrationOpt = None,
) -> None:
    """Run `semvol infer` on every take of SESSION, one Dask task per take, and write a summary."""
    from semvol_cli.io.session import discover_takes
    from semvol_cli.pipeline.batch import FAILED, BatchConfig, run_batch

    config = BatchConfig(cams=cams, model=model, device=device, frames=frames, keypoints=keypoints,
                         calibration=calibration, fuse=fuse, matte_side=matte_side)
    takes = discover_takes(session)
    with progress_bar("batch (takes)", len(takes)) as advance:
        summary = run_batch(session, output, config=config, workers=workers, scheduler=scheduler, advance=advance)
    counts = ", ".join(f"{n} {s}" for s, n in summary.counts.items() if n)
    console.print(f"{len(summary.results)} take(s): {counts}; {summary.wall_s:.1f} s; summary {summary.markdown}",
                  highlight=False)
    for r in summary.results:
        if r.status == FAILED:
            console.print(f"  failed: {r.take}: {r.error}", highlight=False, soft_wrap=True)
    if summary.counts.get(FAILED):
        raise typer.Exit(1)
