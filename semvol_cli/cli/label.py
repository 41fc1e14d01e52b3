"""``semvol label``: capture folder (+ 2D detections, + mattes) -> semantic joint labels store."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import CalibrationOpt, CaptureArg, MaxMemoryOpt, OverwriteOpt, handle_errors, progress_bar
from semvol_cli.pipeline.selection import parse_frames, parse_names


def register(app: typer.Typer) -> None:
    app.command("label")(label)


@handle_errors
def label(
    capture: CaptureArg,
    output: Annotated[Path, typer.Option("--output", "-o", help="Labels store to write (e.g. labels.zarr).")],
    detector: Annotated[
        str, typer.Option("--detector", help="Backend: 'cpm' is the built-in CNN, 'keypoints' imports existing "
                          "detections, 'mediapipe' is BlazePose (optional extra); 'auto': keypoints when --keypoints "
                          "is given or CAPTURE/pose or CAPTURE/keypoints exists, else cpm.")
    ] = "auto",
    model: Annotated[
        Path | None, typer.Option("--model", help="cpm weights from `semvol train-labeller` (default: packaged).")
    ] = None,
    keypoints: Annotated[
        Path | None,
        typer.Option(
            "--keypoints",
            help="Detections folder: one folder (per-frame JSON) or JSON file per camera "
            "(default CAPTURE/pose, else CAPTURE/keypoints).",
        ),
    ] = None,
    keypoint_format: Annotated[
        str,
        typer.Option(
            "--keypoint-format",
            help="auto|body25|body25b|coco18|coco17|halpe26|semvol26 (auto: from the keypoint count).",
        ),
    ] = "auto",
    mattes: Annotated[
        Path | None,
        typer.Option("--mattes", "-m", help="Mattes store: labels only on the subject, who is chosen by it."),
    ] = None,
    beliefs: Annotated[bool, typer.Option("--beliefs", help="Also store the 26 belief maps (float16).")] = False,
    belief_scale: Annotated[
        float | None,
        typer.Option("--belief-scale", help="Resolution of stored belief maps relative to the frames, > 0 and <= 1 "
                     "(default: longer side 256 px)."),
    ] = None,
    sigma: Annotated[
        float, typer.Option("--sigma", help="Belief Gaussian sigma as a fraction of the person's size (> 0, <= 0.2).")
    ] = 0.03,
    min_belief: Annotated[
        float, typer.Option("--min-belief", help="Pixels with a lower best belief are background (0 to 1).")
    ] = 0.05,
    no_limbs: Annotated[
        bool, typer.Option("--no-limbs", help="Point Gaussians only (no half-bone ridges).")
    ] = False,
    preview: Annotated[
        Path | None, typer.Option("--preview", help="Write overlay PNGs here: <camera>/<frame>.png.")
    ] = None,
    sides: Annotated[
        str, typer.Option("--sides", help="Left/right limbs made consistent across cameras and with the body: "
                          "auto (when the detector orders them by image position, as the built-in cpm), "
                          "resolve (always) or keep.")
    ] = "auto",
    subject: Annotated[
        str | None, typer.Option("--subject", help="Keypoint files with several people: label only this one, "
                                 "followed over views and frames: largest, centre or an ID (docs/labels.md).")
    ] = None,
    subject_joints: Annotated[
        Path | None, typer.Option("--subject-joints", help="The subject's joints CSV: with --other-joints, a detector "
                                  "that looks at the frames (cpm, mediapipe) sees the others painted over by the "
                                  "clean plate (docs/pvh.md, 'Several people').")
    ] = None,
    other_joints: Annotated[
        list[Path] | None, typer.Option("--other-joints", help="Another person's joints CSV (repeat it per person).")
    ] = None,
    views: Annotated[str | None, typer.Option("--views", help="Only these cameras: a,b,c (default: all).")] = None,
    frames: Annotated[str | None, typer.Option("--frames", help="START:STOP[:STEP] frames of the take.")] = None,
    calibration: CalibrationOpt = None,
    max_memory: MaxMemoryOpt = None,
    overwrite: OverwriteOpt = False,
) -> None:
    """Semantic 2D joint labels per camera and frame (Eq. 1), and the 26 keypoints."""
    from semvol_cli.io.capture import load_capture
    from semvol_cli.io.stores import check_output_path
    from semvol_cli.pipeline.label import check_belief_scale, write_label_store
    from semvol_cli.pipeline.labellers import label_detector
    from semvol_cli.pipeline.pvh_people import PeopleExclusion, blank_others
    from semvol_cli.resources import MemoryBudget

    check_output_path(output, overwrite=overwrite, folder=True, replaces="store:labels")
    check_belief_scale(belief_scale)
    MemoryBudget.from_option(max_memory)  # a bad value, before the detector is made
    exclude = PeopleExclusion.from_options(subject_joints, other_joints or [])
    sel = None if frames is None else (lambda n: parse_frames(frames, n))
    backend = label_detector(detector, capture=capture, keypoints=keypoints, keypoint_format=keypoint_format,
                             model=model)
    with load_capture(capture, calibration=calibration, frames=sel) as cap:
        backend = blank_others(backend, exclude, cap)
        with progress_bar("label", len(cap.frames)) as advance:
            write_label_store(
                cap, mattes, output, backend=backend, beliefs=beliefs, belief_scale=belief_scale,
                sigma_rel=sigma, min_belief=min_belief, limbs=not no_limbs, cameras=parse_names(views),
                overwrite=overwrite, advance=advance, preview_dir=preview, sides=sides, max_memory=max_memory,
                subject=subject,
            )
