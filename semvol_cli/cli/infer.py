"""``semvol infer``: capture folder or PVH store + trained model -> result store (volume, joints)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import (
    CalibrationOpt,
    CamsOpt,
    MaxMemoryOpt,
    OverwriteOpt,
    StartViewOpt,
    ViewsOpt,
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
    frames: Annotated[str | None, typer.Option("--frames", help="START:STOP[:STEP] frames of the take (a capture "
                                               "folder; default: all). The fusion smooths over the same seconds "
                                               "whatever STEP; the LSTM, trained on consecutive frames, sees "
                                               "motion STEP times faster.")] = None,
    device: Annotated[str, typer.Option("--device", help="auto, cpu or cuda.")] = "auto",
    calibration: CalibrationOpt = None,
    fuse: Annotated[bool, typer.Option("--fuse/--no-fuse", help="Fuse the network's joints with the views' 2D "
                                       "detections and smooth them in time (the result's `joints`; "
                                       "`joints_lstm` keeps the network's). docs/model.md, \"Fusing with the 2D "
                                       "detections\".")] = True,
    fuse_weight: Annotated[str, typer.Option("--fuse-weight", help="How much the fusion trusts the network "
                                             "against the detections' rays (per m², > 0), or auto: estimated "
                                             "per take from how well the rays agree.")] = "auto",
    fuse_agree: Annotated[float, typer.Option("--fuse-agree", help="A detection's ray counts only where it "
                                              "passes within this many metres of at least half of the other "
                                              "views' rays (0: no check).")] = 0.1,
    smooth_s: Annotated[float, typer.Option("--smooth-s", help="Gaussian smoothing of the fused joints' "
                                            "tracks, standard deviation in seconds (0: none).")] = 0.067,
    fuse_sides: Annotated[str, typer.Option("--fuse-sides", help="prior: exchange a view's left and right limbs "
                                            "where that brings their triangulation nearer the network's joints; "
                                            "labels: keep the labels store's sides.")] = "prior",
    gap_fill_s: Annotated[float, typer.Option("--gap-fill-s", help="Joint-frames without 2 agreeing rays "
                                              "are fused around the network's joint corrected by the fusion's "
                                              "offset in frames up to this many seconds away (0: off).")] = 1.0,
    lone_ray_m: Annotated[float, typer.Option("--lone-ray-m", help="There, the one detection ray "
                                              "nearest that corrected joint counts if it passes within this many "
                                              "metres of it (0: off).")] = 0.3,
    refine: Annotated[bool, typer.Option("--refine/--no-refine", help="Place the network's joints again on fine "
                                         "local grids from the views' detection rays with the packaged joint "
                                         "refiner (the result's `joints_refined`, the network's best; the fused "
                                         "`joints` do not depend on it). "
                                         "docs/model.md, \"The joint refiner\".")] = True,
    refiner: Annotated[Path | None, typer.Option("--refiner", help="A refiner file of `semvol train-refiner` to "
                                                 "use instead of the packaged one.")] = None,
    tta: Annotated[int, typer.Option("--tta", help="Test-time augmentation: average the network over this many "
                                     "quarter turns of the input about the vertical (1 to 4; N times the "
                                     "network's time).")] = 1,
    labels: Annotated[Path | None, typer.Option("--labels", help="The labels store to fuse with, e.g. your own "
                                                "detections imported by `semvol label --detector openpose` (default: "
                                                "the labels the model's semantic channels are made from).")] = None,
    matte_side: Annotated[str, typer.Option("--matte-side", help="Compute the mattes with the long side of the "
                                            "images reduced to this many pixels, and keep them, and the label "
                                            "images, at that size (0: at full resolution). auto: from the "
                                            "calibration, so that a grid voxel still spans 10 px or more (a "
                                            "1080x1920 take: 640, about 6 times cheaper; small images: full "
                                            "resolution; docs/performance.md).")] = "auto",
    subject_joints: Annotated[Path | None, typer.Option("--subject-joints", help="The subject's joints CSV: with "
                                                        "--other-joints, the others are cleared from the mattes "
                                                        "and painted over by the clean plate in the frames the "
                                                        "detector sees (docs/pvh.md, 'Several people').")] = None,
    other_joints: Annotated[list[Path] | None, typer.Option("--other-joints", help="Another person's joints CSV "
                                                            "(repeat it per person).")] = None,
    people_joints: Annotated[list[Path] | None, typer.Option("--people-joints", help="Every person's joints CSV, "
                                                             "once per person (`semvol triangulate --people all`'s "
                                                             "joints_P1.csv ...): one result store per person, that "
                                                             "person the subject, named after its CSV (-o result.zarr: "
                                                             "result_P1.zarr ...).")] = None,
    max_memory: MaxMemoryOpt = None,
    overwrite: OverwriteOpt = False,
) -> None:
    """Refine the PVH and estimate the 26 joints of every frame with a trained model.

    From a capture, the PVH is made as the model's training pairs were: its PVH options and, for a
    model trained with semantic channels, labels of the chosen views by the same labeller. The
    final joints fuse the network's with those 2D detections (``--no-fuse`` keeps the network's).
    """
    from semvol_cli.pipeline.infer_request import InferRequest, run_infer, run_infer_people

    request = InferRequest.from_options(
        input=input, output=output, model=model, cams=cams, start_view=start_view, views=views, frames=frames,
        device=device, calibration=calibration, fuse=fuse, fuse_weight=fuse_weight, fuse_agree=fuse_agree,
        smooth_s=smooth_s, fuse_sides=fuse_sides, gap_fill_s=gap_fill_s, lone_ray_m=lone_ray_m, tta=tta,
        labels=labels, overwrite=overwrite, matte_side=matte_side, max_memory=max_memory,
        subject_joints=subject_joints, other_joints=other_joints or [], people_joints=people_joints or [],
        refine=refine, refiner=refiner)
    if not people_joints:
        run_infer(request, progress=progress_bar)
        return
    for person, result in zip(people_joints, run_infer_people(request, progress=progress_bar), strict=True):
        typer.echo(f"{result.path}: {person}'s joints ({result.present} of {result.frames} frames with the person)")
