"""``semvol infer``: capture folder or PVH store + trained model -> result store (volume, joints)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import (
    CalibrationOpt,
    CamsOpt,
    OverwriteOpt,
    StartViewOpt,
    ViewsOpt,
    choose_views,
    handle_errors,
    progress_bar,
)


def register(app: typer.Typer) -> None:
    app.command("infer")(infer)


@handle_errors
def infer(
    input: Annotated[Path, typer.Argument(help="A capture folder (mattes, labels for a model with semantic "
                                               "channels, and PVH are made for the chosen views) or a PVH store "
                                               "from `semvol build-pvh`.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Result store to write (e.g. result.zarr).")],
    model: Annotated[Path | None, typer.Option("--model", help="A `semvol train` run folder or its model.pt.")] = None,
    cams: CamsOpt = None,
    start_view: StartViewOpt = None,
    views: ViewsOpt = None,
    device: Annotated[str, typer.Option("--device", help="auto, cpu or cuda.")] = "auto",
    calibration: CalibrationOpt = None,
    overwrite: OverwriteOpt = False,
) -> None:
    """Refine the PVH and estimate the 26 joints of every frame with a trained model.

    From a capture, the PVH is made as the model's training pairs were: its PVH options and, for a
    model trained with semantic channels, labels of the chosen views by the same labeller.
    """
    import tempfile

    from semvol_cli.errors import ConfigError
    from semvol_cli.io.stores import check_output_path, open_store
    from semvol_cli.stages.infer import build_capture_pvh, infer_store, load_trained

    check_output_path(output, overwrite=overwrite)
    loaded = load_trained(model, device=device)
    is_store = (input / "zarr.json").is_file()
    if is_store:
        if cams is not None or views is not None:
            raise ConfigError("--cams/--views apply to a capture folder; a PVH store already has its views")
        n = open_store(input, stage="pvh")["frame_index"].shape[0]
        with progress_bar("infer", n) as advance:
            infer_store(input, output, loaded=loaded, overwrite=overwrite, advance=advance)
        return
    from semvol_cli.io.capture import load_capture

    with load_capture(input, calibration=calibration) as cap:
        fps, n = cap.fps, len(cap.frames)
        chosen = choose_views(cap.rig, cams, start_view, views, default=2)
        output.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=".semvol-infer-", dir=output.parent) as tmp:
            pvh = build_capture_pvh(cap, chosen, Path(tmp), loaded=loaded, progress=progress_bar)
            with progress_bar("infer", n) as advance:
                infer_store(pvh, output, loaded=loaded, overwrite=overwrite, fps=fps, advance=advance)
