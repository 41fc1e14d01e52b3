"""``semvol train-labeller``: synthetic captures -> weights of the built-in ``cpm`` joint detector."""

from __future__ import annotations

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
    from semvol_cli.training.train_labeller import TrainLabellerRequest, run_train_labeller_request

    request = TrainLabellerRequest.from_options(
        inputs=inputs, output=output, epochs=epochs, batch=batch, lr=lr, seed=seed, val_fraction=val_fraction,
        max_minutes=max_minutes, input_size=input_size, stages=stages, sigma=sigma, sides=sides, init=init,
        threads=threads, overwrite=overwrite)
    res = run_train_labeller_request(request, progress=progress_bar)
    pck = res.val_pck
    console.print(f"{res.path}: {res.epochs} epochs, {res.steps} steps, {res.seconds / 60:.1f} min"
                  + (f", validation PCK@0.1 {100 * pck:.1f} %" if pck is not None else ""), highlight=False)
