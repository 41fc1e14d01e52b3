"""``semvol train-refiner``: the joint refiner trained on samples made on the fly (mocap clips only)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import console, handle_errors, progress_bar
from semvol_cli.errors import ConfigError


def register(app: typer.Typer) -> None:
    app.command("train-refiner")(train_refiner)


@handle_errors
def train_refiner(
    output: Annotated[Path, typer.Option("--output", "-o", help="Run folder: refiner.pt, checkpoint.pt, "
                                         "history.csv, curves.png.")],
    mocap: Annotated[list[Path] | None, typer.Option("--mocap", help="A folder of BVH clips (repeat it; default: "
                                                     "the packaged clip only).")] = None,
    minutes: Annotated[float, typer.Option("--minutes", help="Wall-clock budget of this call.")] = 60.0,
    batch: Annotated[int, typer.Option("--batch", help="Samples per step.")] = 8,
    window: Annotated[int, typer.Option("--window", help="Frames per sample.")] = 4,
    lr: Annotated[float, typer.Option("--lr", help="Adam learning rate (halved after each quarter of "
                                      "--total-frames).")] = 2e-3,
    total_frames: Annotated[int, typer.Option("--total-frames", help="Frames of the learning-rate "
                                              "schedule.")] = 120_000,
    seed: Annotated[int, typer.Option("--seed", help="Seeds the weights and the samples.")] = 0,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the run in --output (also after a "
                                         "kill).")] = False,
    init_from: Annotated[Path | None, typer.Option("--init-from", help="Start from these refiner "
                                                   "weights.")] = None,
    val_windows: Annotated[int, typer.Option("--val-windows", help="Held-out windows validated on (half from 2 "
                                             "views, half from 4).")] = 48,
    threads: Annotated[int | None, typer.Option("--threads", help="torch CPU threads (default: torch's).")] = None,
) -> None:
    """Train the joint refiner that `semvol infer` runs after the network (docs/model.md, "The joint refiner")."""
    import torch

    from semvol_cli.cli.train_stream import PACKAGED_MOTION  # the same packaged clip as train --stream
    from semvol_cli.io.refiner_file import load_refiner
    from semvol_cli.training.refine_train import RefineTrainOptions
    from semvol_cli.training.refine_train import train_refiner as run

    if resume and init_from is not None:
        raise ConfigError("--resume continues the run in --output and --init-from starts a new one: give one")
    if not resume and (output / "checkpoint.pt").exists():
        raise ConfigError(f"{output} already holds a run: add --resume to continue it, or give another --output")
    if init_from is not None:
        load_refiner(init_from)
    if threads is not None:
        if threads < 1:
            raise ConfigError(f"--threads {threads}: give 1 or more")
        torch.set_num_threads(threads)
    if not mocap:
        console.print(f"no --mocap folder: training on the packaged clip only ({PACKAGED_MOTION}); give the "
                      "CMU folders for a useful refiner", highlight=False)
    options = RefineTrainOptions(out=output, mocap=tuple(mocap or [PACKAGED_MOTION]), minutes=minutes, batch=batch,
                                 window=window, lr=lr, total_frames=total_frames, seed=seed, resume=resume,
                                 init_from=init_from, val_windows=val_windows)
    with progress_bar("train-refiner (frames)", None) as advance:
        path = run(options, advance=advance)
    _, meta = load_refiner(path)
    last = meta.get("last") or {}
    figures = ", ".join(f"{k} {v:.1f}" for k, v in last.items() if k.startswith("val"))
    console.print(f"trained to {meta['steps']} steps ({meta['frames_seen']} frames); {figures or 'no validation yet'}; "
                  f"refiner: {path}", highlight=False)
