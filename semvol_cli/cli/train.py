"""``semvol train``: synthetic captures -> training pairs -> a trained volumetric model (run folder)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from semvol_cli.cli._common import OverwriteOpt, console, handle_errors, progress_bar


def register(app: typer.Typer) -> None:
    app.command("train")(train)


def _ints(flag: str, text: str) -> tuple[int, ...]:
    from semvol_cli.errors import ConfigError

    try:
        out = tuple(int(t) for t in text.split(","))
    except ValueError:
        raise ConfigError(f"{flag} {text!r}: give integers separated by commas, e.g. {flag} 2,4") from None
    return out


#: the semantic form of a new run's pairs: ``parts`` gives better joints than occupancy alone at
#: equal training (docs/results.md, "Which semantic channels"), and the shipped model reads it
DEFAULT_TRAIN_SEMANTIC = "parts"


def _run_semantic(output: Path, resume: bool, combine: str | None,
                  detector: str | None) -> tuple[str, str | None, str | None]:
    """``(semantic, combine, detector)`` when ``--semantic`` is not given: the resumed run's own
    (from its ``config.json``), else :data:`DEFAULT_TRAIN_SEMANTIC`."""
    import json

    from semvol_cli.errors import ConfigError
    from semvol_cli.volume.semantic import SemanticConfig, SemanticForm

    meta_path = output / "config.json"
    if not (resume and meta_path.is_file()):
        return DEFAULT_TRAIN_SEMANTIC, combine, detector
    try:
        pvh = json.loads(meta_path.read_text(encoding="utf-8")).get("pvh") or {}
        sem = SemanticConfig.from_dict(pvh.get("semantic") or {"form": "none"})  # as infer reads a model's
    except (OSError, ValueError, TypeError, AttributeError) as exc:
        raise ConfigError(f"{meta_path}: cannot read the run's config ({exc}); give --semantic") from None
    if sem.form is SemanticForm.NONE:
        return sem.form.value, combine, detector
    return (sem.form.value, combine or sem.combine.value,
            detector or (pvh.get("labels") or {}).get("detector"))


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
                          overwrite=overwrite, init_from=init_from, device=device, adversarial=True)
    if data is None:
        raise ConfigError("give DATA (a dataset, captures or pair stores), or --stream")

    from semvol_cli.errors import ConfigError
    from semvol_cli.models import get_preset
    from semvol_cli.training.pairs import PairsConfig, build_pairs
    from semvol_cli.training.train import PHASES, TrainOptions, _check_run_dir
    from semvol_cli.training.train import train as run_train

    if Path(output).resolve() == Path.cwd().resolve():
        raise ConfigError(f"--output {str(output)!r} is the current folder; give the run a folder of its own")
    _check_run_folders(output, pairs)
    if resume and overwrite:
        raise ConfigError("--resume continues the run in --output and --overwrite starts it again: give one")
    config = with_model_json(get_preset(preset), model_json)
    if joint_head is not None:
        config = config.replace(joint_head=joint_head)
    ep = _ints("--epochs", epochs)
    if len(ep) == 1:
        ep = ep * 3
    if len(ep) != 3:
        raise ConfigError(f"--epochs {epochs!r}: give N or ENCODER,GAN,LSTM")
    phases = PHASES if phase.strip() == "all" else tuple(p.strip() for p in phase.split(","))
    cam_counts = _ints("--cams", cams)
    if len(set(cam_counts)) != len(cam_counts):
        raise ConfigError(f"--cams {cams!r}: give each camera count once")
    options = TrainOptions(phases=phases, epochs=ep, batch_size=batch, cams=cam_counts, seed=seed,
                           device=device, steps_per_epoch=steps_per_epoch, lr_schedule=lr_schedule,
                           shift_voxels=shift, init_from=init_from, joint_head=joint_head,
                           pairs_memory_gib=pairs_memory)
    semantic_opts = {"--semantic": semantic, "--semantic-combine": semantic_combine,
                     "--labels-detector": labels_detector}
    given = [flag for flag, v in semantic_opts.items() if v is not None]
    if semantic is None:  # a resumed run keeps its own channels; a new one gets the default form
        semantic, semantic_combine, labels_detector = _run_semantic(output, resume, semantic_combine,
                                                                    labels_detector)
    extra = [f for f in given if f != "--semantic"]
    if semantic == "none" and extra:
        raise ConfigError(f"{' and '.join(extra)} {'applies' if len(extra) == 1 else 'apply'} to the semantic "
                          "channels; add --semantic parts or --semantic dual")
    sem = {k: v for k, v in (("semantic", semantic), ("semantic_combine", semantic_combine),
                             ("detector", labels_detector)) if v is not None}
    pcfg = PairsConfig(cams=options.cams, starts=starts, resolution=config.grid, **sem)
    if not resume:
        _check_run_dir(output, resume, overwrite)
    stores = sorted(data.glob("*.zarr")) if data.is_dir() else []
    if stores and not (data / "dataset.toml").exists() and not (data / "calibration.toml").exists():
        if given:
            raise ConfigError(f"{', '.join(given)} {'applies' if len(given) == 1 else 'apply'} to building pairs; "
                              f"the pair stores in {data} already have their channels (give the dataset folder "
                              "to build others)")
        pair_paths = stores
    else:
        cache = pairs or output / "pairs"
        from semvol_cli.training.distributed import main_first
        from semvol_cli.training.pairs import find_sources

        n = len(find_sources(data))
        with main_first(options.device), progress_bar("training pairs", n) as advance:  # rank 0 builds them
            pair_paths = list(build_pairs(data, cache, config=pcfg, advance=advance, workers=workers).stores)
    total = sum(options.epochs_of(p) for p in options.phases)
    with progress_bar("train (epochs)", total) as advance:
        res = run_train(pair_paths, output, config=config, options=options, resume=resume, overwrite=overwrite,
                        data_info={"data": str(data)}, advance=lambda *_: advance(1))
    model = output / "model.pt"
    if res.new_steps == 0:
        if not model.is_file():
            raise ConfigError(f"{output}: no step was trained and no model written; check --epochs and --phase")
        console.print(f"{output} had already trained its phases: nothing left to do (a larger --epochs does not "
                      f"reopen a finished phase: train on with `--init-from {output}` into a new folder); model: "
                      f"{model}", highlight=False)
        return
    console.print(f"trained {res.steps} steps; validation MPJPE {res.final_mpjpe_mm:.1f} mm; model: {model}")


def with_model_json(config, model_json: Path | None):
    """``config`` with the fields of the ``--model-json`` file (a JSON object) over it."""
    import json

    from semvol_cli.errors import ConfigError
    from semvol_cli.models import ModelConfig

    if model_json is None:
        return config
    try:
        extra = json.loads(Path(model_json).read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(f"--model-json {model_json}: cannot read a JSON object ({exc})") from None
    if not isinstance(extra, dict):
        raise ConfigError(f"--model-json {model_json}: give a JSON object of model fields, e.g. "
                          '{"latent": 100}, not a JSON ' + type(extra).__name__)
    return ModelConfig.from_dict(config.to_dict() | extra)


def _check_run_folders(output: Path, pairs: Path | None) -> None:
    """Refuse a run folder or pairs cache that is a file, lies inside one, or is a capture or dataset."""
    from semvol_cli.errors import OutputPathError
    from semvol_cli.io.stores import check_output_path

    for option, path in (("--output", output), ("--pairs", pairs)):
        if path is None:
            continue
        check_output_path(path, overwrite=True, folder=True)
        marker = next((n for n in ("calibration.toml", "capture.toml", "dataset.toml") if (path / n).exists()), None)
        if marker is not None:
            raise OutputPathError(f"{option} {path} is a capture or dataset folder (it holds {marker}); train writes "
                                  "its own files there: choose another folder")
