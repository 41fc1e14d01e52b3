"""What ``semvol train`` asks (without ``--stream``), parsed and checked, and its one run: the training
pairs (built or found), then :func:`~semvol_cli.training.train.train`.

:meth:`TrainRequest.from_options` turns the command's option values into the model config, the
training options and the pairs config, refusing a bad value in one line that names its flag;
:func:`run_train_request` checks the run folder, builds the missing pair stores and trains.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from dataclasses import dataclass
from pathlib import Path

from semvol_cli.errors import ConfigError, OutputPathError
from semvol_cli.io.stores import check_output_path
from semvol_cli.models import ModelConfig, get_preset
from semvol_cli.training.distributed import main_first
from semvol_cli.training.pairs import PairsConfig, build_pairs, find_sources
from semvol_cli.training.train import (
    MODEL_FILE,
    PHASES,
    TrainOptions,
    TrainResult,
    _check_run_dir,
    check_init_model,
    train,
)
from semvol_cli.volume.semantic import SemanticConfig, SemanticForm

__all__ = ["DEFAULT_TRAIN_SEMANTIC", "TrainOutcome", "TrainRequest", "check_run_folders", "parse_ints",
           "run_semantic", "run_train_request", "with_model_json"]

#: the semantic form of a new run's pairs: ``parts`` gives better joints than occupancy alone at
#: equal training (docs/results.md, "Which semantic channels"), and the shipped model reads it
DEFAULT_TRAIN_SEMANTIC = "parts"

#: ``progress(description, total)`` -> a context manager giving ``advance(n)``
Progress = Callable[[str, int], AbstractContextManager[Callable[[int], None]]]


def parse_ints(flag: str, text: str) -> tuple[int, ...]:
    """The integers of a comma list given to ``flag`` (``"2,4"``)."""
    try:
        out = tuple(int(t) for t in text.split(","))
    except ValueError:
        raise ConfigError(f"{flag} {text!r}: give integers separated by commas, e.g. {flag} 2,4") from None
    return out


def with_model_json(config: ModelConfig, model_json: Path | None) -> ModelConfig:
    """``config`` with the fields of the ``--model-json`` file (a JSON object) over it."""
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


def run_semantic(output: Path, resume: bool, combine: str | None,
                 detector: str | None) -> tuple[str, str | None, str | None]:
    """``(semantic, combine, detector)`` when ``--semantic`` is not given: the resumed run's own
    (from its ``config.json``), else :data:`DEFAULT_TRAIN_SEMANTIC`."""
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


def check_run_folders(output: Path, pairs: Path | None) -> None:
    """Refuse a run folder or pairs cache that is a file, lies inside one, or is a capture or dataset."""
    for option, path in (("--output", output), ("--pairs", pairs)):
        if path is None:
            continue
        check_output_path(path, overwrite=True, folder=True)
        marker = next((n for n in ("calibration.toml", "capture.toml", "dataset.toml") if (path / n).exists()), None)
        if marker is not None:
            raise OutputPathError(f"{option} {path} is a capture or dataset folder (it holds {marker}); train writes "
                                  "its own files there: choose another folder")


def _epochs(text: str) -> tuple[int, ...]:
    """``--epochs``: one count for every phase, or one per phase."""
    ep = parse_ints("--epochs", text)
    if len(ep) == 1:
        ep = ep * 3
    if len(ep) != 3:
        raise ConfigError(f"--epochs {text!r}: give N or ENCODER,GAN,LSTM")
    return ep


def _cam_counts(text: str) -> tuple[int, ...]:
    """``--cams``: distinct camera counts."""
    cam_counts = parse_ints("--cams", text)
    if len(set(cam_counts)) != len(cam_counts):
        raise ConfigError(f"--cams {text!r}: give each camera count once")
    return cam_counts


def _pairs_semantic(output: Path, resume: bool, semantic: str | None, combine: str | None,
                    detector: str | None) -> tuple[dict[str, str], tuple[str, ...]]:
    """The semantic fields of the pairs config, and the semantic flags that were given."""
    semantic_opts = {"--semantic": semantic, "--semantic-combine": combine, "--labels-detector": detector}
    given = tuple(flag for flag, v in semantic_opts.items() if v is not None)
    if semantic is None:  # a resumed run keeps its own channels; a new one gets the default form
        semantic, combine, detector = run_semantic(output, resume, combine, detector)
    extra = [f for f in given if f != "--semantic"]
    if semantic == "none" and extra:
        raise ConfigError(f"{' and '.join(extra)} {'applies' if len(extra) == 1 else 'apply'} to the semantic "
                          "channels; add --semantic parts or --semantic dual")
    sem = {k: v for k, v in (("semantic", semantic), ("semantic_combine", combine), ("detector", detector))
           if v is not None}
    return sem, given


@dataclass(frozen=True, kw_only=True)
class TrainRequest:
    """A checked ``semvol train`` request (pairs from ``data``, then training into ``output``).

    Attributes
    ----------
    data : Path
        A dataset folder, a capture, a folder of captures, or a folder of pair stores.
    output : Path
        The run folder.
    pairs_cache : Path, optional
        Where the pair stores are built (``output/pairs`` by default).
    config, options, pairs_config
        The model config, the training options and the pairs config.
    semantic_flags : tuple of str
        The semantic options given (they apply only to building pairs).
    resume, overwrite : bool
    workers : int
        Processes that build missing pair stores.
    """

    data: Path
    output: Path
    pairs_cache: Path | None
    config: ModelConfig
    options: TrainOptions
    pairs_config: PairsConfig
    semantic_flags: tuple[str, ...]
    resume: bool
    overwrite: bool
    workers: int

    @classmethod
    def from_options(cls, *, data: Path | None, output: Path, preset: str, model_json: Path | None, epochs: str,
                     batch: int | None, phase: str, cams: str, starts: int, pairs: Path | None,
                     semantic: str | None, semantic_combine: str | None, labels_detector: str | None,
                     steps_per_epoch: int | None, seed: int, resume: bool, device: str, lr_schedule: str,
                     shift: int, init_from: Path | None, joint_head: str | None, pairs_memory: float,
                     workers: int, overwrite: bool) -> TrainRequest:
        """Parse and check the option values of ``semvol train`` (each error names its flag)."""
        if data is None:
            raise ConfigError("give DATA (a dataset, captures or pair stores), or --stream")
        if Path(output).resolve() == Path.cwd().resolve():
            raise ConfigError(f"--output {str(output)!r} is the current folder; give the run a folder of its own")
        check_run_folders(output, pairs)
        if resume and overwrite:
            raise ConfigError("--resume continues the run in --output and --overwrite starts it again: give one")
        config = with_model_json(get_preset(preset), model_json)
        if joint_head is not None:
            config = config.replace(joint_head=joint_head)
        ep = _epochs(epochs)
        phases = PHASES if phase.strip() == "all" else tuple(p.strip() for p in phase.split(","))
        options = TrainOptions(phases=phases, epochs=ep, batch_size=batch, cams=_cam_counts(cams), seed=seed,
                               device=device, steps_per_epoch=steps_per_epoch, lr_schedule=lr_schedule,
                               shift_voxels=shift, init_from=init_from, joint_head=joint_head,
                               pairs_memory_gib=pairs_memory)
        sem, given = _pairs_semantic(output, resume, semantic, semantic_combine, labels_detector)
        pcfg = PairsConfig(cams=options.cams, starts=starts, resolution=config.grid, **sem)
        return cls(data=data, output=output, pairs_cache=pairs, config=config, options=options, pairs_config=pcfg,
                   semantic_flags=given, resume=resume, overwrite=overwrite, workers=workers)


@dataclass(frozen=True, kw_only=True)
class TrainOutcome:
    """What :func:`run_train_request` did: the training result and the model file."""

    result: TrainResult
    model: Path


def _given_stores(data: Path) -> list[Path]:
    """The pair stores ``data`` is a folder of (none where it is a dataset or captures to build pairs from)."""
    stores = sorted(data.glob("*.zarr")) if data.is_dir() else []
    if stores and not (data / "dataset.toml").exists() and not (data / "calibration.toml").exists():
        return stores
    return []


def _check_init(request: TrainRequest) -> None:
    """``--init-from``, before any pair is built or run folder touched: it loads and fits the pairs' grid (and,
    for pairs this run builds, their channels)."""
    if request.options.init_from is None or request.resume:
        return
    channels = None
    if not _given_stores(request.data):
        channels = ["occupancy", *request.pairs_config.semantic_config().channel_names()]
    check_init_model(Path(request.options.init_from), grid=request.pairs_config.resolution, channel_names=channels)


def _pair_stores(request: TrainRequest, progress: Progress) -> Sequence[Path]:
    """The pair stores of ``request.data``: given as stores, or built (rank 0) into the pairs cache."""
    data, given = request.data, request.semantic_flags
    stores = _given_stores(data)
    if stores:
        if given:
            raise ConfigError(f"{', '.join(given)} {'applies' if len(given) == 1 else 'apply'} to building pairs; "
                              f"the pair stores in {data} already have their channels (give the dataset folder "
                              "to build others)")
        return stores
    cache = request.pairs_cache or request.output / "pairs"
    n = len(find_sources(data))
    with main_first(request.options.device), progress("training pairs", n) as advance:  # rank 0 builds them
        return list(build_pairs(data, cache, config=request.pairs_config, advance=advance,
                                workers=request.workers).stores)


def run_train_request(request: TrainRequest, *, progress: Progress) -> TrainOutcome:
    """Check the run folder, find or build the pairs and train (:func:`~semvol_cli.training.train.train`).

    Raises
    ------
    ConfigError
        When no step was trained and no model was written (phases without epochs).
    """
    output, options = request.output, request.options
    _check_init(request)
    if not request.resume:
        _check_run_dir(output, request.resume, request.overwrite)
    pair_paths = _pair_stores(request, progress)
    total = sum(options.epochs_of(p) for p in options.phases)
    with progress("train (epochs)", total) as advance:
        res = train(pair_paths, output, config=request.config, options=options, resume=request.resume,
                    overwrite=request.overwrite, data_info={"data": str(request.data)},
                    advance=lambda *_: advance(1))
    model = output / MODEL_FILE
    if res.new_steps == 0 and not model.is_file():
        raise ConfigError(f"{output}: no step was trained and no model written; check --epochs and --phase")
    return TrainOutcome(result=res, model=model)
