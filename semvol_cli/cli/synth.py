"""``semvol synth``: synthetic multi-view captures from real mocap (``capture``, ``dataset``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import console, handle_errors, progress_bar

synth_app = typer.Typer(
    name="synth",
    help="Synthetic multi-view captures of a shaped, dressed body performing real mocap, with ground truth.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

PRESET_NAMES = ("tiny", "small", "compact", "compact-hd", "medium", "large")


def register(app: typer.Typer) -> None:
    app.add_typer(synth_app, name="synth")


def parse_size(text: str | None) -> tuple[int, int] | None:
    """``WIDTHxHEIGHT`` in pixels, e.g. ``640x360``."""
    from semvol_cli.errors import ConfigError

    if text is None:
        return None
    parts = text.lower().replace("*", "x").split("x")
    try:
        w, h = (int(parts[0]), int(parts[1])) if len(parts) == 2 else (0, 0)
    except ValueError:
        w = h = 0
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise ConfigError(f"--size {text!r}: give WIDTHxHEIGHT in pixels, each 16-8192 (e.g. 640x360)")
    return w, h


@synth_app.command("capture")
@handle_errors
def capture(
    bvh: Annotated[
        Path | None, typer.Argument(help="BVH motion file (default: the bundled CMU 02_01 walking clip).")
    ] = None,
    output: Annotated[Path, typer.Option("--output", "-o", help="Capture folder to write.")] = Path("synth_capture"),
    rig: Annotated[
        str, typer.Option("--rig", help="ring8 (TotalCapture-like), h36m4 (Human3.6M-like) or a calibration file.")
    ] = "ring8",
    size: Annotated[
        str | None, typer.Option("--size", help="WIDTHxHEIGHT (default 640x360; a calibration file's own size).")
    ] = None,
    frames: Annotated[int | None, typer.Option("--frames", help="At most N frames (default: the whole clip).")] = None,
    start: Annotated[int, typer.Option("--start", help="First frame of the clip (at --fps).")] = 0,
    fps: Annotated[float, typer.Option("--fps", help="Frame rate of the capture; the clip is resampled.")] = 30.0,
    seed: Annotated[int, typer.Option("--seed", help="Seeds body, clothes, rig, room, lighting and noise.")] = 0,
    jpeg: Annotated[int, typer.Option("--jpeg", help="JPEG quality of the frames, 1-100.")] = 90,
    png: Annotated[bool, typer.Option("--png", help="Write lossless PNG frames instead of JPEG.")] = False,
    distortion: Annotated[
        bool, typer.Option("--distortion/--no-distortion", help="Mild random lens distortion per camera.")
    ] = True,
    masks: Annotated[bool, typer.Option("--masks/--no-masks", help="Also write the true silhouettes.")] = True,
    grid_size: Annotated[
        float, typer.Option("--grid-size", help="Edge of the true-occupancy cube around the hips, metres.")
    ] = 2.2,
    resolution: Annotated[int, typer.Option("--resolution", help="Voxels along each edge of that cube.")] = 64,
    scheme: Annotated[str | None, typer.Option("--scheme", help="BVH naming scheme (default: detected).")] = None,
    bvh_map: Annotated[Path | None, typer.Option("--bvh-map", help="Name-map TOML for other BVH skeletons.")] = None,
    workers: Annotated[int, typer.Option("--workers", help="Processes rendering frames (2 on 2 cores).")] = 1,
    people: Annotated[int, typer.Option("--people", help="1, or 2: a second body passes the subject (docs/synth.md).")
                      ] = 1,
    overwrite: Annotated[bool, typer.Option("--overwrite", help="Replace OUTPUT if it is a capture.")] = False,
) -> None:
    """Render one synthetic capture folder (CONTRACT §1-3) with ground truth."""
    from semvol_cli.errors import ConfigError, MotionError
    from semvol_cli.pipeline.synth import check_capture_dest, write_synth_capture
    from semvol_cli.synth.config import DEFAULT_MOTION, SynthConfig
    from semvol_cli.synth.motion import load_motion

    if bvh is not None and not bvh.is_file():
        raise MotionError(f"{bvh}: no such BVH file; give an existing .bvh file, or none for the bundled walking clip")
    if workers < 1:
        raise ConfigError(f"--workers {workers}: give at least 1")
    if not png and not 1 <= jpeg <= 100:
        raise ConfigError(f"--jpeg {jpeg}: give a JPEG quality of 1-100, or --png for lossless frames")
    cfg = SynthConfig(motion=str(bvh) if bvh else None, scheme=scheme, name_map=str(bvh_map) if bvh_map else None,
                      fps=fps, start=start, max_frames=frames, rig=rig, size=parse_size(size), distortion=distortion,
                      seed=seed, jpeg_quality=None if png else jpeg, masks=masks, grid_size_m=grid_size,
                      grid_resolution=resolution, people=people)
    check_capture_dest(output, overwrite)
    path = bvh or DEFAULT_MOTION
    clip = load_motion(path, scheme=scheme, name_map=bvh_map, fps=fps)
    total = cfg.frame_count(clip.n_frames, source=str(path))
    with progress_bar("synth capture", total) as advance:
        res = write_synth_capture(cfg, output, overwrite=overwrite, advance=advance, workers=workers, clip=clip)
    console.print(f"wrote {res.path}: {len(res.cameras)} cameras x {res.frames} frames in {res.seconds:.1f} s")


@synth_app.command("dataset")
@handle_errors
def dataset(
    output: Annotated[Path, typer.Argument(help="Dataset folder to write (or resume).")],
    mocap: Annotated[
        Path, typer.Option("--mocap", help="Folder of BVH files, optionally with a MANIFEST.csv (file, action).")
    ],
    size_preset: Annotated[
        str, typer.Option("--size-preset", help="tiny (tests), small, compact (the shipped model), compact-hd "
                          "(compact at 640x360), medium or large.")
    ] = "small",
    seed: Annotated[int, typer.Option("--seed", help="Seeds subjects, studio and captures.")] = 0,
    workers: Annotated[int, typer.Option("--workers", help="Captures rendered at once, in separate processes.")] = 1,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="Print the plan (split, captures) and stop.")] = False,
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="Regenerate every capture (and replace another dataset's plan).")
    ] = False,
) -> None:
    """Write a TotalCapture-like set: subjects S1-S5, groups ROM/Walking/Freestyle/Acting, its split."""
    from semvol_cli.errors import ConfigError
    from semvol_cli.training.synth_dataset import plan_dataset, write_dataset

    if size_preset not in PRESET_NAMES:
        raise ConfigError(f"--size-preset {size_preset!r}: use one of {', '.join(PRESET_NAMES)}")
    if workers < 1:
        raise ConfigError(f"--workers {workers}: give at least 1")
    plan = plan_dataset(output, mocap, preset=size_preset, seed=seed)
    split = plan.split()
    console.print(f"{output}: {len(plan.captures)} captures, {plan.total_frames} frames "
                  f"(train {len(split['train'])}, test_seen {len(split['test_seen'])}, "
                  f"test_unseen {len(split['test_unseen'])})")
    if dry_run:
        for c in plan.captures:
            console.print(f"  {c.split:<11} {c.path:<18} {c.clip} from frame {c.start}, {c.frames} frames",
                          highlight=False)
        return
    with progress_bar("synth dataset", plan.total_frames) as advance:
        res = write_dataset(plan, overwrite=overwrite, advance=advance, workers=workers)
    console.print(f"wrote {len(res.written)} captures, skipped {len(res.skipped)} complete ones: {res.path}")
