"""``semvol train-labeller``: synthetic captures -> weights of the built-in ``cpm`` joint detector."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import OverwriteOpt, console, handle_errors, progress_bar


def register(app: typer.Typer) -> None:
    app.command("train-labeller")(train_labeller)


@handle_errors
def train_labeller(
    inputs: Annotated[
        list[Path],
        typer.Argument(help="Synthetic captures with ground_truth/joints2d, `semvol synth dataset` folders "
                       "(their train split) or folders of them."),
    ],
    output: Annotated[Path, typer.Option("--output", "-o", help="Weights file to write (e.g. cpm.pt).")],
    epochs: Annotated[int, typer.Option("--epochs", help="Passes over the training images.")] = 10,
    batch: Annotated[int, typer.Option("--batch", help="Crops per optimisation step.")] = 32,
    lr: Annotated[float, typer.Option("--lr", help="Peak Adam learning rate (cosine decay).")] = 2e-3,
    seed: Annotated[int, typer.Option("--seed", help="Seeds weights, split, order and augmentation.")] = 0,
    val_fraction: Annotated[
        float, typer.Option("--val-fraction", help="Fraction of the captures held out to report PCK@0.1.")
    ] = 0.1,
    max_minutes: Annotated[
        float | None, typer.Option("--max-minutes", help="Stop after this long (the learning rate decays to it).")
    ] = None,
    input_size: Annotated[
        int | None, typer.Option("--input-size", help="Crop side in pixels, a multiple of 4 (default 64; with "
                                 "--init the weights' own, another fine-tunes them at that size).")
    ] = None,
    stages: Annotated[int | None, typer.Option("--stages", help="CPM stages (intermediate supervision on each; "
                                                                "default 3, with --init the weights').")] = None,
    sigma: Annotated[
        float | None, typer.Option("--sigma", help="Target Gaussian sigma in crop pixels (default input size / 25.6).")
    ] = None,
    sides: Annotated[
        str, typer.Option("--sides", help="Meaning of the Left/Right maps: image (per limb, by image x; the "
                          "performer's sides come from several views) or body (the performer's own).")
    ] = "image",
    init: Annotated[
        Path | None, typer.Option("--init", help="Start from these cpm weights (fine-tune) instead of random.")
    ] = None,
    threads: Annotated[int | None, typer.Option("--threads", help="torch CPU threads (default: torch's).")] = None,
    overwrite: OverwriteOpt = False,
) -> None:
    """Train the built-in cpm joint detector (semvol label --detector cpm) on synthetic captures."""
    from semvol_cli.detectors.cpm_model import CPMConfig
    from semvol_cli.errors import ConfigError
    from semvol_cli.training.train_labeller import (
        TrainLabellerConfig,
        check_outputs,
        find_captures,
        load_samples,
    )
    from semvol_cli.training.train_labeller import train_labeller as run

    check_outputs(output, overwrite=overwrite)
    cfg = TrainLabellerConfig(epochs=epochs, batch=batch, lr=lr, seed=seed, val_fraction=val_fraction,
                              max_minutes=max_minutes)
    size = 64 if input_size is None else input_size
    model_cfg = CPMConfig(input_size=size, stages=3 if stages is None else stages, sides=sides,
                          sigma_px=sigma if sigma is not None else size / 25.6)
    if init is not None and stages is None:
        model_cfg = None  # the weights' own architecture
    if threads is not None:
        if threads < 1:
            raise ConfigError(f"--threads {threads}: give 1 or more CPU threads (or leave it out)")
        import torch

        torch.set_num_threads(threads)
    caps, samples = load_samples(find_captures(inputs))  # to size the progress bar
    for c in caps:
        c.close()
    total = epochs * math.ceil(len(samples) * (1 - val_fraction) / batch)
    with progress_bar("train-labeller", total) as advance:
        res = run(inputs, output, model_config=model_cfg, config=cfg, init=init, input_size=input_size,
                  overwrite=overwrite,
                  advance=advance)
    pck = res.val_pck
    console.print(f"{res.path}: {res.epochs} epochs, {res.steps} steps, {res.seconds / 60:.1f} min"
                  + (f", validation PCK@0.1 {100 * pck:.1f} %" if pck is not None else ""), highlight=False)
