"""``semvol train``: synthetic captures -> training pairs -> a trained volumetric model (run folder)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import OverwriteOpt, console, handle_errors, progress_bar


def register(app: typer.Typer) -> None:
    app.command("train")(train)


@handle_errors
def train(
    data: Annotated[Path | None, typer.Argument(help="A `semvol synth dataset` folder, a capture folder, a folder "
                                                     "of captures, or a folder of pair stores (not with --stream).")
                    ] = None,
    output: Annotated[Path, typer.Option("--output", "-o", help="Run folder (checkpoints, config, curves).")] = ...,
    stream: Annotated[bool, typer.Option("--stream", help="Train on samples made on the fly from mocap clips, "
                                                          "random bodies, rigs, mattes and detections (no DATA; "
                                                          "docs/training.md).")] = False,
    mocap: Annotated[list[Path] | None, typer.Option("--mocap", help="--stream: a folder of BVH clips (repeat "
                                                                     "for more).")] = None,
    max_minutes: Annotated[float, typer.Option("--max-minutes", help="--stream: wall-clock budget of this call; "
                                                                     "--resume goes on.")] = 150.0,
    windows: Annotated[int, typer.Option("--windows", help="--stream: windows of T frames per batch.")] = 4,
    stream_json: Annotated[Path | None, typer.Option(
        "--stream-json", help="--stream: JSON of StreamConfig fields that replace the defaults (e.g. "
                              "{\"cams\": [2, 2, 4], \"leg_swap\": 0.1}); with --resume, they replace the run's "
                              "recorded ones.")] = None,
    validate_every: Annotated[int, typer.Option("--validate-every", help="--stream: steps between held-out "
                                                                         "validations.")] = 250,
    preset: Annotated[str, typer.Option("--preset", help="Model size: cpu or paper.")] = "cpu",
    model_json: Annotated[Path | None, typer.Option("--model-json", help="JSON of model config fields that "
                                                                         "override the preset.")] = None,
    epochs: Annotated[str, typer.Option("--epochs", help="Epochs per phase: N, or ENCODER,GAN,LSTM.")] = "5,20,5",
    batch: Annotated[int | None, typer.Option("--batch", help="Batch size (default: the preset's).")] = None,
    phase: Annotated[str, typer.Option("--phase", help="all, encoder, gan or lstm (or a comma list).")] = "all",
    cams: Annotated[str, typer.Option("--cams", help="Input camera counts, e.g. 2,4.")] = "2,4",
    starts: Annotated[int, typer.Option("--starts", help="Start views per camera count in the pairs.")] = 4,
    pairs: Annotated[Path | None, typer.Option("--pairs", help="Pair-store cache folder (default RUN/pairs; "
                                                               "complete stores are reused).")] = None,
    semantic: Annotated[str | None, typer.Option(
        "--semantic", help="Semantic channels of the pairs after occupancy: none, dual (one joint-label channel) "
                           "or parts (one per body part). Default: parts (a resumed run: its own).")] = None,
    semantic_combine: Annotated[str | None, typer.Option(
        "--semantic-combine", help="How views combine the semantic channels: mean or product. Default: mean.")] = None,
    labels_detector: Annotated[str | None, typer.Option(
        "--labels-detector", help="Labeller of the semantic channels: cpm (packaged weights) or truth (the "
                                  "synthetic 2D ground truth, an upper bound). Default: cpm.")] = None,
    steps_per_epoch: Annotated[int | None, typer.Option("--steps-per-epoch", help="Cap batches per epoch.")] = None,
    seed: Annotated[int, typer.Option("--seed", help="Seed of weights, sample order and rotations.")] = 0,
    resume: Annotated[bool, typer.Option("--resume", help="Continue the run in --output from its checkpoint.")] = False,
    device: Annotated[str, typer.Option("--device", help="auto (CUDA when present), cpu or cuda.")] = "auto",
    lr_schedule: Annotated[str, typer.Option("--lr-schedule", help="cosine (decays within each phase) or "
                                                                   "constant.")] = "cosine",
    shift: Annotated[int, typer.Option("--shift", help="Random translation of each sample by up to this many "
                                                       "voxels per axis (encoder and gan phases).")] = 3,
    init_from: Annotated[Path | None, typer.Option(
        "--init-from", help="Start from the weights of another run (its folder or model.pt): fine-tuning. "
                            "Fresh optimisers; ignored with --resume.")] = None,
    joint_head: Annotated[str | None, typer.Option(
        "--joint-head", help="How the encoder reads the joints: linear (the paper's) or soft_argmax (score maps); "
                             "with --init-from it replaces the init model's head. Default: the preset's "
                             "(linear) or the init model's.")] = None,
    pairs_memory: Annotated[float, typer.Option(
        "--pairs-memory", help="GiB of pair volumes read into memory; larger sets are read from the stores per "
                               "batch (slower).")] = 4.0,
    workers: Annotated[int, typer.Option("--workers", help="Processes that build missing pair stores (one thread "
                                                           "each).")] = 1,
    overwrite: OverwriteOpt = False,
) -> None:
    """Train the dual-loss GAN on PVH pairs (encoder, then encoder-decoder + discriminator, then LSTM),
    or with --stream on samples made on the fly."""
    from semvol_cli.errors import ConfigError

    if stream:
        from semvol_cli.cli.train_stream import run_stream

        if data is not None:
            raise ConfigError("--stream makes its own samples: give no DATA (use --mocap for the clips)")
        return run_stream(output=output, mocap=mocap, preset=preset, model_json=model_json, minutes=max_minutes,
                          windows=windows, workers=workers, validate_every=validate_every, seed=seed, resume=resume,
                          overwrite=overwrite, init_from=init_from, device=device, adversarial=True,
                          stream_json=stream_json)
    from semvol_cli.training.train_request import TrainRequest, run_train_request

    request = TrainRequest.from_options(
        data=data, output=output, preset=preset, model_json=model_json, epochs=epochs, batch=batch, phase=phase,
        cams=cams, starts=starts, pairs=pairs, semantic=semantic, semantic_combine=semantic_combine,
        labels_detector=labels_detector, steps_per_epoch=steps_per_epoch, seed=seed, resume=resume, device=device,
        lr_schedule=lr_schedule, shift=shift, init_from=init_from, joint_head=joint_head, pairs_memory=pairs_memory,
        workers=workers, overwrite=overwrite)
    outcome = run_train_request(request, progress=progress_bar)
    res, model = outcome.result, outcome.model
    if res.new_steps == 0:
        console.print(f"{output} had already trained its phases: nothing left to do (a larger --epochs does not "
                      f"reopen a finished phase: train on with `--init-from {output}` into a new folder); model: "
                      f"{model}", highlight=False)
        return
    console.print(f"trained {res.steps} steps; validation MPJPE {res.final_mpjpe_mm:.1f} mm; model: {model}")
