"""``semvol evaluate``: result stores + ground truth -> metrics.json, summary.md and plots."""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import OverwriteOpt, console, handle_errors, progress_bar
from semvol_cli.pipeline.selection import parse_frames


class Resample(StrEnum):
    nearest = "nearest"
    trilinear = "trilinear"


def register(app: typer.Typer) -> None:
    app.command("evaluate")(evaluate)


def _numbers(text: str | None, option: str, kind: type) -> tuple | None:
    from semvol_cli.errors import ConfigError

    if text is None:
        return None
    try:
        vals = tuple(kind(t) for t in text.split(",") if t.strip())
    except ValueError:
        raise ConfigError(f"{option} {text!r}: give comma-separated numbers, e.g. {option} "
                          f"{'50,100,150' if kind is float else '0,10,20'}") from None
    if not vals:
        raise ConfigError(f"{option} {text!r}: give at least one number")
    return vals


def _render_frames(text: str | None, stores: list[Path]) -> tuple[int, ...] | range | None:
    """``--frames``: comma-separated take frames, or ``START:STOP[:STEP]`` or ``all`` (:func:`parse_frames`)
    over the take frames up to the last one the stores hold; a range renders each store's frames inside it."""
    if text is None or (":" not in text and text.strip() != "all"):
        return _numbers(text, "--frames", int)
    from semvol_cli.io.stores import open_store

    held = [open_store(s, stage="result")["frame_index"][:] for s in stores]
    return parse_frames(text, max((int(f.max()) + 1 for f in held if f.size), default=0))


@handle_errors
def evaluate(
    stores: Annotated[list[Path], typer.Argument(help="Result stores from `semvol infer`.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Folder for metrics.json, summary.md and the plots.")],
    truth: Annotated[list[str] | None, typer.Option(
        "--truth", help="Ground-truth capture folder (default: the capture recorded in each store). Once for all "
                        "stores, once per store in order, or STORE=CAPTURE.")] = None,
    reference_pvh: Annotated[list[str] | None, typer.Option(
        "--reference-pvh", help="All-camera PVH store on the result's grids, for the volume MSE (matched to the "
                                "stores like --truth).")] = None,
    reference: Annotated[bool | None, typer.Option(
        "--reference/--no-reference", help="Build the all-camera reference PVH from the capture when none is given "
                                           "(default: when the capture has a calibration and frames).")] = None,
    keep_reference: Annotated[bool, typer.Option(
        "--keep-reference", help="Keep a built reference as OUTPUT/<store>/reference_pvh.zarr.")] = False,
    pck: Annotated[str, typer.Option("--pck", help="PCK thresholds in mm.")] = "50,100,150",
    resample: Annotated[Resample, typer.Option(
        "--resample", help="Sampling of the true occupancy onto the result grids.")] = Resample.trilinear,
    frames: Annotated[str | None, typer.Option(
        "--frames", help="Take frames to render, e.g. 0,15,29, or the store's frames in START:STOP[:STEP], e.g. "
                         "0:30:10 (default: three spread over the frames with a subject).")] = None,
    camera: Annotated[str | None, typer.Option(
        "--camera", help="Camera for the joint reprojection (default: the store's first input camera).")] = None,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="Write the PNG plots.")] = True,
    overwrite: OverwriteOpt = False,
) -> None:
    """Score estimated joints and volumes against ground truth (MPJPE, PA-MPJPE, PCK, volume MSE, IoU)."""
    from semvol_cli.evaluation.evaluate import EvaluateOptions, pair_inputs
    from semvol_cli.evaluation.evaluate import evaluate as run
    from semvol_cli.io.stores import check_output_path

    check_output_path(output, overwrite=overwrite, folder=True, replaces="report", inputs=stores)
    inputs = pair_inputs(stores, truths=truth or (), references=reference_pvh or ())
    options = EvaluateOptions(thresholds_mm=_numbers(pck, "--pck", float), reference=reference,
                              resample=resample.value, frames=_render_frames(frames, stores), camera=camera,
                              plots=plots, keep_reference=keep_reference)
    res = run(inputs, output, options=options, overwrite=overwrite, progress=progress_bar)
    o = res.metrics["overall"]

    def fmt(v, spec: str) -> str:
        return "n/a" if v is None else format(v, spec)

    console.print(f"{len(inputs)} store(s), {o['frames_scored']} frames: MPJPE {fmt(o['joints']['mpjpe_mm'], '.1f')} "
                  f"mm, PA-MPJPE {fmt(o['joints']['pa_mpjpe_mm'], '.1f')} mm, volume MSE x1e-3 "
                  f"{fmt(o['volume']['mse_x1e3'], '.3f')}, IoU {fmt(o['volume']['iou'], '.3f')}", highlight=False)
    console.print(f"wrote {res.path / 'summary.md'} and {res.path / 'metrics.json'}", highlight=False)
