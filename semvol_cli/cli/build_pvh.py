"""``semvol build-pvh``: mattes (+ joint labels) -> multi-channel probabilistic visual hull store."""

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
    choose_views,
    handle_errors,
    parse_frames,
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
    size: Annotated[float, typer.Option("--size", help="Edge of the cube around the subject, metres.")] = 2.2,
    resolution: Annotated[int, typer.Option("--resolution", help="Voxels along each edge.")] = 64,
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
    calibration: CalibrationOpt = None,
    overwrite: OverwriteOpt = False,
) -> None:
    """Build a probabilistic visual hull per frame, in a cube centred on the subject."""
    from semvol_cli.errors import ConfigError
    from semvol_cli.io.capture import load_capture
    from semvol_cli.io.stores import check_output_path, open_store
    from semvol_cli.pipeline.pvh import build_pvh_store
    from semvol_cli.volume.grid import GridConfig
    from semvol_cli.volume.locate import SearchBox
    from semvol_cli.volume.pvh import Combine, Outside, PVHConfig
    from semvol_cli.volume.semantic import (
        DEFAULT_SEMANTIC,
        DEFAULT_SEMANTIC_COMBINE,
        SemanticCombine,
        SemanticConfig,
        SemanticForm,
    )

    check_output_path(output, overwrite=overwrite, folder=True, replaces="store:pvh",
                      inputs=[p for p in (mattes, grid_like, capture) if p is not None])
    try:
        pvh_cfg = PVHConfig(combine=Combine(combine), outside=Outside(outside))
    except ValueError as exc:
        raise ConfigError(f"{exc}; --combine takes product|paper, --outside empty|ignore") from None
    choices = {"--semantic": (semantic, SemanticForm, DEFAULT_SEMANTIC),
               "--semantic-combine": (semantic_combine, SemanticCombine, DEFAULT_SEMANTIC_COMBINE)}
    picked = {}
    for flag, (value, kind, default) in choices.items():
        try:
            picked[flag] = kind(value or default)
        except ValueError:
            raise ConfigError(f"{flag} {value!r}: choose {'|'.join(k.value for k in kind)}") from None
    sem_cfg = SemanticConfig(form=picked["--semantic"], combine=picked["--semantic-combine"])
    if sem_cfg.form is SemanticForm.NONE:
        if labels is not None:
            raise ConfigError(f"--labels {labels} needs --semantic parts or --semantic dual (the default is none)")
        if semantic_combine is not None:
            raise ConfigError("--semantic-combine applies to the semantic channels; add --semantic parts or dual")
    elif labels is None:
        raise ConfigError(f"--semantic {sem_cfg.form.value} needs --labels labels.zarr (from `semvol label`)")
    grid_cfg = GridConfig(size_m=size, resolution=resolution)
    m = open_store(mattes, stage="mattes")
    with load_capture(capture, calibration=calibration, frames=slice(0, None)) as cap:
        rig, provenance = cap.rig, cap.provenance
    chosen = choose_views(rig, cams, start_view, views) or list(rig.names)
    n_frames = m["frame_index"].shape[0]
    positions = parse_frames(frames, n_frames)
    box = SearchBox.parse(search_box) if search_box else None
    with progress_bar("build-pvh", len(positions)) as advance:
        build_pvh_store(
            rig,
            mattes,
            output,
            views=chosen,
            grid_config=grid_cfg,
            pvh_config=pvh_cfg,
            frames=positions,
            search_box=box,
            grid_like=grid_like,
            overwrite=overwrite,
            advance=advance,
            capture_path=str(capture),
            labels_path=labels,
            semantic=sem_cfg,
            made_from=provenance,
        )
