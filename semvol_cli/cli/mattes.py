"""``semvol mattes``: capture folder -> soft foreground occupancy mattes store."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import CalibrationOpt, CaptureArg, MaxMemoryOpt, OverwriteOpt, handle_errors, progress_bar


def register(app: typer.Typer) -> None:
    app.command("mattes")(mattes)


@handle_errors
def mattes(
    capture: CaptureArg,
    output: Annotated[Path, typer.Option("--output", "-o", help="Mattes store to write (e.g. mattes.zarr).")],
    threshold: Annotated[float, typer.Option("--threshold", help="HSV distance at which occupancy is 0.5.")] = 0.15,
    softness: Annotated[float, typer.Option("--softness", help="Width of the soft ramp around the threshold.")] = 0.03,
    value_weight: Annotated[
        float,
        typer.Option("--value-weight", help="Weight of brightness against colour differences (<1: fewer shadows)."),
    ] = 1.0,
    shadow_weight: Annotated[
        float, typer.Option("--shadow-weight", help="Extra factor on darkening (shadows), in [0, 1].")
    ] = 0.7,
    clean_radius: Annotated[
        int, typer.Option("--clean-radius", help="Morphological opening+closing radius, px (0 = off; at most 10 and a "
                     "quarter of the images' short side).")
    ] = 2,
    min_area: Annotated[
        int, typer.Option("--min-area", help="Erase foreground specks smaller than this many px (0 = off).")
    ] = 0,
    views: Annotated[str | None, typer.Option("--views", help="Only these cameras: a,b,c (default: all).")] = None,
    frames: Annotated[str | None, typer.Option("--frames", help="START:STOP[:STEP] frames of the take.")] = None,
    plate_labels: Annotated[
        Path | None,
        typer.Option("--plate-labels", help="A labels store of the performer's detections "
                     "(`semvol label --keypoints`): "
                     "a camera without a clean plate has it estimated with the performer left out of the median."),
    ] = None,
    calibration: CalibrationOpt = None,
    max_memory: MaxMemoryOpt = None,
    overwrite: OverwriteOpt = False,
) -> None:
    """Soft foreground occupancy per camera and frame, from clean-plate differences in HSV."""
    from semvol_cli.imaging.mattes import MatteConfig
    from semvol_cli.pipeline.mattes import run_mattes

    cfg = MatteConfig(threshold=threshold, softness=softness, value_weight=value_weight, shadow_weight=shadow_weight,
                      clean_radius=clean_radius, min_area=min_area)
    run_mattes(capture, output, progress=progress_bar, config=cfg, views=views, frames=frames,
               calibration=calibration, max_memory=max_memory, overwrite=overwrite, plate_labels=plate_labels)
