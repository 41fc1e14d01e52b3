"""``semvol evaluate-2d``: result stores scored against 2D detections (takes without 3D truth)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import CalibrationOpt, OverwriteOpt, console, handle_errors, progress_bar


def register(app: typer.Typer) -> None:
    app.command("evaluate-2d")(evaluate_2d)


@handle_errors
def evaluate_2d(
    stores: Annotated[list[Path], typer.Argument(help="Result stores from `semvol infer`.")],
    output: Annotated[Path, typer.Option("--output", "-o", help="Folder for metrics.json, summary.md and the "
                                                                "overlays.")],
    labels: Annotated[Path | None, typer.Option(
        "--labels", "-l", help="Labels store of the take, best of all its cameras (`semvol label`; default: the "
                               "one each result was fused with).")] = None,
    capture: Annotated[Path | None, typer.Option(
        "--capture", help="Capture folder, for its calibration and images (default: the one each result "
                          "records).")] = None,
    calibration: CalibrationOpt = None,
    min_conf: Annotated[float, typer.Option("--min-conf", help="Score and triangulate only detections above this "
                                                               "confidence.")] = 0.3,
    threshold_px: Annotated[float, typer.Option(
        "--threshold-px", help="RANSAC inlier reprojection error of the triangulations, px.")] = 15.0,
    within_px: Annotated[float, typer.Option(
        "--within-px", help="Report the share of errors within this many pixels.")] = 15.0,
    all_joints: Annotated[bool, typer.Option(
        "--all-joints", help="Score all 26 joints, also those the detector does not measure directly.")] = False,
    overlay_frame: Annotated[int | None, typer.Option(
        "--overlay-frame", help="Take frame of the overlays (default: the middle frame with a subject).")] = None,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="Write the PNG overlays and charts.")] = True,
    overwrite: OverwriteOpt = False,
) -> None:
    """Score joints without 3D ground truth: reprojection error in held-out views, agreement with a triangulation."""
    from semvol_cli.evaluation.evaluate_2d import Evaluate2DOptions
    from semvol_cli.evaluation.evaluate_2d import evaluate_2d as run
    from semvol_cli.io.stores import check_output_path

    check_output_path(output, overwrite=overwrite, folder=True, replaces="report",
                      inputs=[*stores, *(p for p in (labels, capture, calibration) if p is not None)])
    options = Evaluate2DOptions(min_conf=min_conf, threshold_px=threshold_px, within_px=within_px,
                                all_joints=all_joints, overlay_frame=overlay_frame, plots=plots)
    with progress_bar("evaluate-2d", len(stores)) as advance:
        res = run(stores, output, labels=labels, capture=capture, calibration=calibration, options=options,
                  overwrite=overwrite, advance=advance)

    def fmt(v) -> str:
        return "n/a" if v is None else f"{v:.1f}"

    for s in res.metrics["stores"]:
        e = s["estimates"]["joints"]
        rep = e["reprojection"]
        where = ("held-out" if s["held_out_views"] else "input") + " views"
        med = rep["held_out"]["median_px"] if s["held_out_views"] else rep["input_views"]["median_px"]
        agree = (e.get("agreement") or {}).get("mpjpe_mm")
        base = s["estimates"].get("baseline")
        base_txt = ""
        if base is not None:
            b = base["reprojection"]["held_out" if s["held_out_views"] else "input_views"]["median_px"]
            base_txt = f" (triangulating the input views: {fmt(b)} px)"
        console.print(f"{s['name']}: median reprojection error {fmt(med)} px in the {where}{base_txt}; "
                      f"{fmt(agree)} mm from the all-camera triangulation", highlight=False)
    console.print(f"wrote {res.path / 'summary.md'} and {res.path / 'metrics.json'}", highlight=False)
