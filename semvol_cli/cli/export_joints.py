"""``semvol export-joints``: result store -> joints CSV (CONTRACT §3), OpenSim TRC, C3D or BVH."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import Markers, MarkersOpt, OverwriteOpt, handle_errors


def register(app: typer.Typer) -> None:
    app.command("export-joints")(export_joints)


@handle_errors
def export_joints(
    store: Annotated[Path, typer.Argument(help="A result store from `semvol infer`.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="File to write (joints.csv, .trc, .c3d or .bvh).")],
    joints: Annotated[str, typer.Option("--joints", help="final (fused with the 2D detections, the default), refined "
                                        "(the network's after the LSTM and the joint refiner), lstm (after the "
                                        "LSTM) or raw (per frame, before the LSTM).")] = "final",
    raw: Annotated[bool, typer.Option("--raw", help="Same as --joints raw.")] = False,
    format: Annotated[str | None, typer.Option("--format", "-f", help="csv (CONTRACT §3), trc (OpenSim, Y up), c3d "
                                               "or bvh (skeleton rotations); default: the file's suffix.")] = None,
    fps: Annotated[float | None, typer.Option("--fps", help="Frame rate for TRC, C3D, BVH (default: the "
                                              "capture's).")] = None,
    markers: MarkersOpt = Markers.semvol26,
    overwrite: OverwriteOpt = False,
) -> None:
    """Write the estimated 3D joints (world metres) as CSV, TRC, C3D or BVH."""
    from semvol_cli.pipeline.export_joints import export_joints as run

    run(store, output, which="raw" if raw else joints, format=format, fps=fps, markers=markers.value,
        overwrite=overwrite)
