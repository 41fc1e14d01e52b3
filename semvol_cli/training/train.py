"""The ``train`` stage: pair stores -> a run folder with checkpoints, config and curves (paper Sec. 4).

Schedule (``phases``, in this order):

1. ``encoder`` -- the encoder alone as a pose regressor on the joint loss
   (:func:`~semvol_cli.models.encoder_pretrain_step`);
2. ``gan`` -- the whole generator on the dual loss, alternating with the discriminator
   (:func:`~semvol_cli.models.train_step`), the encoder initialised by phase 1;
3. ``lstm`` -- the temporal LSTM on windows of ``T`` frames of raw joints from the fixed generator
   (:func:`~semvol_cli.models.temporal_step`).

Each phase starts with fresh Adam optimisers. Every sample is rotated by a random angle about the
vertical axis (a window by one angle, its grid offsets with it). Run folder::

    RUN/
      config.json       model config, training options, data, grid (written at the start)
      checkpoint.pt     everything to resume: weights, optimisers, RNG, phase, epoch, history
      model.pt          weights + config + grid, what `semvol infer --model RUN` reads
      history.csv       one row per epoch: losses, validation MPJPE (mm), volume MSE, seconds
      curves.png        loss and validation MPJPE per epoch

Both ``.pt`` files are written at the end of every epoch under a temporary name and renamed, so a
run killed at any moment leaves the last finished epoch. Determinism: the order of the samples and
the rotation angles of epoch ``e`` of phase ``p`` come from a generator seeded by
``(seed, p, e)``, so a resumed run repeats exactly the epochs the uninterrupted run would have.

Under ``torchrun`` (:mod:`~semvol_cli.training.distributed`) every process runs :func:`train`:
``batch_size`` is per rank (global batch = ``world_size x batch_size``), each rank takes its
strided share of every global batch of the epoch's order, the networks of the phase are wrapped
in ``DistributedDataParallel``, and rank 0 alone checks and writes the run folder and validates
(the other ranks receive its validation figures, so every rank returns the same history).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from semvol_cli.errors import ConfigError, ModelFileError, OutputExistsError, StoreError
from semvol_cli.io.model_file import (
    CHECKPOINT,
    MODEL_FILE,
    ModelFile,
    TrainingRecord,
    model_file_in,
    read_checkpoint,
    read_model_file,
    write_checkpoint,
    write_model_file,
)
from semvol_cli.io.stores import open_typed
from semvol_cli.models import (
    JOINT_HEADS,
    ModelConfig,
    build_model,
    encoder_pretrain_step,
    make_optimizers,
    mpjpe_mm,
    shift_to_reference,
    switch_joint_head,
    temporal_step,
    train_step,
    volume_mse,
)
from semvol_cli.models.augment import random_shifts, shift_joints, shift_volume
from semvol_cli.training.curves import write_curves_png, write_history_csv
from semvol_cli.training.distributed import (
    DistContext,
    global_batches,
    main_first,
    prepare_model,
    resolve_device,
    setup,
    shutdown,
    wrap_for_phase,
)
from semvol_cli.training.pair_dataset import (
    MEMORY_BUDGET,
    PairDataset,
    SequenceDataset,
    StoreData,
    load_pairs,
    random_angles,
    rotate_batch,
)

__all__ = ["PHASES", "CHECKPOINT", "MODEL_FILE", "TrainOptions", "TrainResult", "check_init_model", "resolve_device",
           "train"]

log = logging.getLogger(__name__)

PHASES = ("encoder", "gan", "lstm")
#: validation groups: the dataset's held-out splits, or "val" for a held-out fraction
VAL_SPLITS = ("test_seen", "test_unseen")
LR_SCHEDULES = ("cosine", "constant")


@dataclass(frozen=True, kw_only=True)
class TrainOptions:
    """How to train (the network's sizes are the :class:`~semvol_cli.models.ModelConfig`).

    Parameters
    ----------
    phases : tuple of str
        Phases to run, a subsequence of :data:`PHASES`.
    epochs : tuple of int
        Epochs of ``encoder``, ``gan`` and ``lstm``.
    batch_size : int, optional
        ``config.batch_size`` by default.
    cams : tuple of int
        Input camera counts to train on (variants of the pair stores).
    seed : int
    device : str
        ``auto`` (CUDA when present), ``cpu`` or ``cuda``.
    steps_per_epoch : int, optional
        Cap on the batches of an epoch (an epoch is one pass over the samples by default).
    val_fraction : float
        Without a dataset split: the share of captures (or, with one capture, of its last frames)
        held out for validation.
    val_max : int
        At most this many validation samples (evenly spaced), to keep validation cheap.
    rotate : bool
        Random rotation about the vertical axis.
    adversarial : bool
        The discriminator in phase ``gan`` (False: dual loss alone).
    lr_schedule : str
        ``cosine`` (default): within each phase the learning rate falls from the preset's along a
        half cosine to ``lr_floor`` times it at the phase's last step; ``constant``: the preset's
        throughout. The rate of a step depends only on (phase, epoch, batch), so resuming repeats it.
    lr_floor : float
        Final fraction of the learning rate of the ``cosine`` schedule.
    shift_voxels : int
        Random translation of each sample (input, target and joints together) by up to this many
        whole voxels per axis in phases ``encoder`` and ``gan`` (0: none). At inference the cube is
        centred on the few views' hull, 0.1-0.3 m from the all-view grids the pairs share
        (:mod:`semvol_cli.models.augment`); 3 voxels of a 2.2 m, 32³ cube are 0.21 m.
    channels : tuple of str, optional
        Names of the pairs' channels that the network reads and reconstructs (input and target
        alike), e.g. the semantic channels alone; all of them by default. The run records them
        as ``grid.channel_names``, and ``infer`` feeds the same channels of a PVH store.
    init_from : str, optional
        A run folder or ``model.pt`` whose weights and network sizes start this run (fine-tuning
        on other pairs, or with other loss weights); the phases run from there with fresh
        optimisers, and the losses and optimiser settings (:data:`~semvol_cli.models.TRAINING_FIELDS`)
        are this run's ``config``'s. Not used when resuming from a checkpoint.
    joint_head : str, optional
        With ``init_from``: give the network this joint head
        (:data:`~semvol_cli.models.JOINT_HEADS`) instead of the init model's; its new weights start
        fresh and every other weight is the init model's
        (:func:`~semvol_cli.models.switch_joint_head`). Without ``init_from`` the run's ``config``
        says the head.
    pairs_memory_gib : float
        Pair volumes up to this many GiB (uint8, all stores together) are read into memory, larger
        sets from the stores per batch (:func:`~semvol_cli.training.pair_dataset.load_pairs`), which
        is slower (docs/training.md gives the GAN step times measured both ways).
    """

    phases: tuple[str, ...] = PHASES
    epochs: tuple[int, int, int] = (5, 20, 5)
    batch_size: int | None = None
    cams: tuple[int, ...] = (2, 4)
    seed: int = 0
    device: str = "auto"
    steps_per_epoch: int | None = None
    val_fraction: float = 0.2
    val_max: int = 256
    rotate: bool = True
    adversarial: bool = True
    lr_schedule: str = "cosine"
    lr_floor: float = 0.05
    shift_voxels: int = 3
    channels: tuple[str, ...] | None = None
    init_from: str | None = None
    joint_head: str | None = None
    pairs_memory_gib: float = MEMORY_BUDGET / 2**30

    def __post_init__(self) -> None:
        object.__setattr__(self, "phases", tuple(self.phases))
        if self.channels is not None:
            object.__setattr__(self, "channels", tuple(str(c) for c in self.channels))
            if not self.channels or len(set(self.channels)) != len(self.channels):
                raise ConfigError(f"channels {list(self.channels)}: give one or more distinct channel names")
        if self.init_from is not None:
            object.__setattr__(self, "init_from", str(self.init_from))
        if self.joint_head is not None and self.joint_head not in JOINT_HEADS:
            raise ConfigError(f"--joint-head {self.joint_head!r}: choose {' or '.join(JOINT_HEADS)}")
        object.__setattr__(self, "epochs", tuple(int(e) for e in self.epochs))
        object.__setattr__(self, "cams", tuple(int(c) for c in self.cams))
        bad = [p for p in self.phases if p not in PHASES]
        if bad or not self.phases:
            raise ConfigError(f"--phase {','.join(self.phases)}: choose all or one of {', '.join(PHASES)}")
        if list(self.phases) != [p for p in PHASES if p in self.phases]:
            raise ConfigError(f"phases must run in the order {', '.join(PHASES)}")
        if len(self.epochs) != 3 or min(self.epochs) < 0:
            raise ConfigError(f"--epochs: give one count >= 0 or three (encoder,gan,lstm), got {list(self.epochs)}")
        if not any(self.epochs_of(p) for p in self.phases):
            raise ConfigError(f"--epochs {','.join(map(str, self.epochs))}: the phases {', '.join(self.phases)} get no "
                              "epoch, so there is nothing to train; give at least one epoch to a phase")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"--seed {self.seed}: give an integer >= 0")
        if self.steps_per_epoch is not None and self.steps_per_epoch < 1:
            raise ConfigError(f"--steps-per-epoch {self.steps_per_epoch}: give 1 or more batches (leave it out for "
                              "whole epochs)")
        if self.batch_size is not None and self.batch_size < 1:
            raise ConfigError(f"--batch must be >= 1, got {self.batch_size}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ConfigError(f"--device {self.device!r}: choose auto, cpu or cuda")
        if not 0.0 < self.val_fraction < 1.0:
            raise ConfigError(f"val_fraction must be in (0, 1), got {self.val_fraction}")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ConfigError(f"--lr-schedule {self.lr_schedule!r}: choose {' or '.join(LR_SCHEDULES)}")
        if self.shift_voxels < 0:
            raise ConfigError(f"--shift must be >= 0 voxels, got {self.shift_voxels}")
        if not (math.isfinite(self.pairs_memory_gib) and self.pairs_memory_gib >= 0):
            raise ConfigError(f"--pairs-memory must be >= 0 GiB, got {self.pairs_memory_gib}")
        if not 0.0 <= self.lr_floor <= 1.0:
            raise ConfigError(f"lr_floor must be in [0, 1], got {self.lr_floor}")

    def lr_factor(self, progress: float) -> float:
        """Learning-rate multiplier at ``progress`` in [0, 1) through a phase."""
        if self.lr_schedule == "constant":
            return 1.0
        return self.lr_floor + (1.0 - self.lr_floor) * 0.5 * (1.0 + math.cos(math.pi * min(max(progress, 0.0), 1.0)))

    def epochs_of(self, phase: str) -> int:
        return self.epochs[PHASES.index(phase)]

    def to_dict(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


@dataclass(frozen=True, kw_only=True)
class TrainResult:
    run_dir: Path
    history: list[dict[str, Any]] = field(default_factory=list)
    steps: int = 0
    resumed_from: tuple[str, int] | None = None
    new_steps: int = 0  # the steps of this call (``steps`` counts a resumed run's earlier ones too)

    @property
    def final_mpjpe_mm(self) -> float:
        vals = [r["val_mpjpe_mm"] for r in self.history if r.get("val_mpjpe_mm") is not None]
        return float(vals[-1]) if vals else math.nan


def _split(stores: Sequence[StoreData], fraction: float) -> tuple[list[tuple[int, int]], dict[str, list]]:
    """Training frames and validation groups ``{name: [(store, t)]}``."""
    frames = {si: [(si, t) for t in range(len(s.present))] for si, s in enumerate(stores)}
    held = [si for si, s in enumerate(stores) if s.split in VAL_SPLITS]
    if held:
        train = [f for si, s in enumerate(stores) if s.split == "train" for f in frames[si]]
        groups = {name: [f for si in held if stores[si].split == name for f in frames[si]] for name in VAL_SPLITS}
        return train, {k: v for k, v in groups.items() if v}
    if len(stores) >= 2:
        k = max(1, round(fraction * len(stores)))
        val = [f for si in range(len(stores) - k, len(stores)) for f in frames[si]]
        train = [f for si in range(len(stores) - k) for f in frames[si]]
        return train, {"val": val}
    n = len(stores[0].present)
    cut = n - max(1, round(fraction * n))
    return frames[0][:cut], {"val": frames[0][cut:]}


def _epoch_generator(seed: int, phase: str, epoch: int) -> torch.Generator:
    g = torch.Generator()
    g.manual_seed(int(np.random.SeedSequence([seed, PHASES.index(phase), epoch]).generate_state(1)[0]))
    return g


def _subsample(n: int, cap: int) -> list[int]:
    return list(range(n)) if n <= cap else [int(i) for i in np.linspace(0, n - 1, cap).round()]


@torch.no_grad()
def _validate(model, phase: str, groups: dict[str, Any], *, unit_m: float, device, batch: int,
              cap: int) -> dict[str, float]:
    """Validation MPJPE (mm) per group and overall (frame-weighted), the volume MSE and the IoU of
    the refined occupancy with the target's (both at 0.5, pooled over the samples)."""
    model.eval()
    out: dict[str, float] = {}
    tot_err = tot_raw = tot_vol = 0.0
    tot_n = inter = union = 0
    for name, ds in groups.items():
        idx = _subsample(len(ds), cap)
        err = raw_err = vol = 0.0
        n = 0
        for b0 in range(0, len(idx), batch):
            items = idx[b0:b0 + batch]
            if phase == "lstm":
                x, j, off = (t.to(device) for t in ds.batch(items))
                b, t = x.shape[:2]
                raw = model.generator.joints(x.reshape(b * t, *x.shape[2:])).reshape(b, t, -1, 3)
                raw, j = shift_to_reference(raw, off), shift_to_reference(j, off)
                smooth = model.temporal(raw)
                err += float(mpjpe_mm(smooth, j, unit_m=unit_m)) * len(items)
                raw_err += float(mpjpe_mm(raw, j, unit_m=unit_m)) * len(items)
            else:
                x, y, j = (t.to(device) for t in ds.batch(items))
                if phase == "encoder":
                    pred = model.generator.joints(x)
                else:
                    res = model.generator(x)
                    pred = res.joints
                    vol += float(volume_mse(res.volume, y)) * len(items)
                    a, b_ = res.volume[:, 0] >= 0.5, y[:, 0] >= 0.5
                    inter += int((a & b_).sum())
                    union += int((a | b_).sum())
                err += float(mpjpe_mm(pred, j, unit_m=unit_m)) * len(items)
            n += len(items)
        if n:
            out[f"val_{name}_mpjpe_mm"] = err / n
            tot_err, tot_raw, tot_vol, tot_n = tot_err + err, tot_raw + raw_err, tot_vol + vol, tot_n + n
    if tot_n:
        out["val_mpjpe_mm"] = tot_err / tot_n
        if phase == "lstm":
            out["val_raw_mpjpe_mm"] = tot_raw / tot_n
        if phase == "gan":
            out["val_volume_mse"] = tot_vol / tot_n
            out["val_volume_iou"] = inter / union if union else math.nan
    if len(groups) == 1:
        out.pop(f"val_{next(iter(groups))}_mpjpe_mm", None)
    return out


def _rng_state() -> dict[str, Any]:
    state: dict[str, Any] = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def _set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def _check_run_dir(run_dir: Path, resume: bool, overwrite: bool) -> ModelFile | None:
    ckpt = run_dir / CHECKPOINT
    if resume:
        if ckpt.exists():
            return read_checkpoint(ckpt, fix="pass --overwrite instead of --resume to start the run again")
        log.info("%s: no checkpoint yet; starting from the beginning", run_dir)
        return None
    if (run_dir / "config.json").exists() and not (run_dir / CHECKPOINT).exists() \
            and not (run_dir / MODEL_FILE).exists():
        log.info("%s holds a run that never finished an epoch; starting it again", run_dir)
    elif any((run_dir / n).exists() for n in (CHECKPOINT, "config.json")) and not overwrite:
        raise OutputExistsError(f"{run_dir} already holds a run; pass --resume to continue it or --overwrite "
                                "to start again")
    for name in (CHECKPOINT, MODEL_FILE, "history.csv", "curves.png", "config.json"):
        (run_dir / name).unlink(missing_ok=True)
    return None


def train(pairs: Sequence[Path], run_dir: Path, *, config: ModelConfig, options: TrainOptions,
          resume: bool = False, overwrite: bool = False, data_info: dict[str, Any] | None = None,
          stop_after_steps: int | None = None, advance: Callable[[str, int, int], None] | None = None,
          ) -> TrainResult:
    """Train the volumetric model on pair stores (module notes).

    Parameters
    ----------
    pairs : sequence of Path
        ``pairs`` stores (:func:`~semvol_cli.training.pairs.build_pairs`); their ``split`` attribute
        (from ``dataset.toml``) picks the validation data, else ``options.val_fraction``.
    run_dir : Path
    config : ModelConfig
        ``grid`` must equal the pairs' resolution; the channel counts follow the pairs.
    options : TrainOptions
    resume : bool
        Continue from ``run_dir/checkpoint.pt`` (its model config wins; the phases and epochs may
        be extended).
    overwrite : bool
        Start again in a ``run_dir`` that holds a run.
    data_info : dict, optional
        Recorded in ``config.json`` (e.g. the dataset folder).
    stop_after_steps : int, optional
        Raise :class:`KeyboardInterrupt` after this many optimiser steps of this call, as a kill
        would (for tests of resuming).
    advance : callable, optional
        ``advance(phase, epoch, epochs)`` after each epoch.

    Returns
    -------
    TrainResult

    Notes
    -----
    Under ``torchrun`` every rank calls this with the same arguments; ``options.batch_size`` is
    the batch of one rank. The process group is joined here (or before, by
    :func:`~semvol_cli.training.distributed.main_first`) and destroyed on return.
    """
    ctx = setup(options.device)
    try:
        result = _train(ctx, Path(run_dir), pairs, config=config, options=options, resume=resume,
                        overwrite=overwrite, data_info=data_info, stop_after_steps=stop_after_steps, advance=advance)
        ctx.barrier()  # every rank returns once rank 0 has written the run folder
        return result
    finally:
        shutdown()


class _ChannelView:
    """Channels ``index`` of a lazily read volume array (axis -4 of what indexing returns)."""

    def __init__(self, array: Any, index: Sequence[int]) -> None:
        self.array, self.index = array, list(index)
        shape = list(array.shape)
        shape[-4] = len(self.index)
        self.shape, self.dtype = tuple(shape), array.dtype

    def __getitem__(self, key: Any) -> np.ndarray:
        return np.asarray(self.array[key])[..., self.index, :, :, :]


def _select_channels(stores: Sequence[StoreData], names: Sequence[str]) -> list[StoreData]:
    """The stores restricted to the channels ``names``, in that order (``TrainOptions.channels``)."""
    out = []
    for s in stores:
        missing = [n for n in names if n not in s.channel_names]
        if missing:
            raise StoreError(f"{s.path} has no channel {', '.join(missing)} (it has {', '.join(s.channel_names)}); "
                             "build the pairs with the --semantic form that makes it")
        idx = [s.channel_names.index(n) for n in names]
        if s.lazy:
            inputs, target = _ChannelView(s.inputs, idx), _ChannelView(s.target, idx)
        else:
            inputs, target = s.inputs[:, :, idx], s.target[:, idx]
        out.append(dataclasses.replace(s, inputs=inputs, target=target, channel_names=tuple(names)))
    return out


def _load_init(path: Path) -> ModelFile:
    """The weights, config and grid of ``TrainOptions.init_from`` (a run folder or its ``model.pt``)."""
    file = model_file_in(path)
    if not file.is_file():
        raise ModelFileError(f"--init-from {path}: no such model; give a `semvol train` run folder or its "
                             f"{MODEL_FILE}")
    return read_model_file(file, fix=f"give --init-from a `semvol train` run folder or its {MODEL_FILE}")


def check_init_model(path: Path, *, grid: int | None = None,
                     channel_names: Sequence[str] | None = None) -> ModelFile:
    """Check a ``--init-from`` model before any pair is built or sample made: it exists, loads with
    ``weights_only=True`` as a semvol model file, and reads ``grid``³ volumes of ``channel_names`` (where given).

    Returns
    -------
    ModelFile
        The file's contents (:func:`_load_init`).

    Raises
    ------
    ModelFileError
        If the file is missing, unreadable or damaged (one line naming it).
    ModelFileError
        If it does not fit this run (its grid, its channels).
    """
    data = _load_init(Path(path))
    saved = data.config
    if grid is not None and saved.grid != grid:
        raise ModelFileError(f"--init-from {path}: its network reads {saved.grid}³ grids but this run's are {grid}³; "
                             f"give --model-json with grid {saved.grid} (or a model of this grid)")
    names = data.grid.get("channel_names")
    if channel_names is not None and names is not None and list(names) != list(channel_names):
        raise ModelFileError(f"--init-from {path} reads channels {', '.join(names)} but this run's pairs give "
                             f"{', '.join(channel_names)}; build the pairs as the model's were (--semantic)")
    return data


def _resume_point(ckpt: ModelFile | None) -> tuple | None:
    return None if ckpt is None else (ckpt.training.phase, ckpt.training.epoch, ckpt.training.steps)


@dataclass(frozen=True, kw_only=True)
class _Data:
    """The datasets of one run: training frames and windows, and the validation groups of each."""

    frames: PairDataset
    val_pairs: dict[str, PairDataset]
    windows: SequenceDataset
    val_windows: dict[str, SequenceDataset]


@dataclass(kw_only=True)
class _Session:
    """One call of :func:`_train`: what it trains with, and how far it has come (``history`` on)."""

    ctx: DistContext
    run_dir: Path
    config: ModelConfig
    options: TrainOptions
    data: _Data
    grid_info: dict[str, Any]
    pvh_info: dict[str, Any]
    unit_m: float
    stop_after_steps: int | None
    advance: Callable[[str, int, int], None] | None
    history: list[dict[str, Any]] = field(default_factory=list)
    done: list[str] = field(default_factory=list)
    steps: int = 0
    this_call: int = 0
    model: Any = None  # built after config.json is written

    @property
    def batch(self) -> int:
        """Samples per batch of one rank."""
        return self.options.batch_size or self.config.batch_size


def _open_run_dir(ctx: DistContext, run_dir: Path, *, device: str, resume: bool,
                  overwrite: bool) -> ModelFile | None:
    """Check the run folder (rank 0 first) and return its checkpoint when resuming.

    Raises
    ------
    ConfigError
        When a rank sees another checkpoint than rank 0's (a run folder that the nodes do not share).
    """
    with main_first(device):
        ckpt = _check_run_dir(run_dir, resume, overwrite) if ctx.is_main else None
    if not ctx.is_main and resume:
        ckpt = _check_run_dir(run_dir, resume, overwrite)
    point = ctx.broadcast(_resume_point(ckpt))
    if _resume_point(ckpt) != point:
        raise ConfigError(f"rank {ctx.rank} finds the checkpoint of {run_dir} at {_resume_point(ckpt)}, rank 0 at "
                          f"{point}: put the run folder on a file system that every node shares")
    return ckpt


def _read_stores(pairs: Sequence[Path], options: TrainOptions) -> list[StoreData]:
    """The pair stores, restricted to ``options.channels``; refuses an empty list."""
    stores = load_pairs(pairs, memory_budget=int(options.pairs_memory_gib * 2**30))
    if not stores:
        raise ConfigError("no training pairs; give a dataset folder or captures")
    if options.channels is not None:
        stores = _select_channels(stores, options.channels)
    return stores


def _run_config(config: ModelConfig, *, ckpt: ModelFile | None, init: ModelFile | None,
                options: TrainOptions, ref: StoreData, run_dir: Path) -> ModelConfig:
    """The model config the run trains: a checkpoint's, else the init model's network with this run's
    training fields, else ``config`` with the pairs' channel counts; checked against the pairs' grid."""
    grid, nch = ref.target.shape[-1], ref.target.shape[1]
    if ckpt is not None:
        saved = ckpt.config
        asked = config.replace(in_channels=saved.in_channels, out_channels=saved.out_channels)
        differ = [k for k, v in asked.to_dict().items() if saved.to_dict().get(k) != v]
        if differ:
            log.warning("%s: a resumed run keeps its own model config; ignoring the asked %s", run_dir,
                        ", ".join(f"{k} {asked.to_dict()[k]} (the run's: {saved.to_dict().get(k)})" for k in differ))
        config = saved
    elif init is not None:  # the init model's network, this run's losses and optimiser settings
        config = init.config.with_training_fields_of(config)
        if options.joint_head is not None:
            config = config.replace(joint_head=options.joint_head)
        names = init.grid.get("channel_names")
        if config.in_channels != nch or (names is not None and list(names) != list(ref.channel_names)):
            raise ModelFileError(f"--init-from {options.init_from} reads channels {', '.join(names or ['?'])} but the "
                                 f"pairs give {', '.join(ref.channel_names)}; build the pairs as the model's were")
    elif config.in_channels != nch or config.out_channels != nch:
        config = config.replace(in_channels=nch, out_channels=nch)
    if config.grid != grid:
        raise ConfigError(f"the model's grid is {config.grid}³ but the pairs are {grid}³; build the pairs with "
                          f"--resolution {config.grid}")
    return config


def _make_data(stores: Sequence[StoreData], *, config: ModelConfig, options: TrainOptions,
               world_size: int) -> _Data:
    """Training and validation datasets of ``options.cams`` cameras; refuses too few training frames."""
    train_frames, val_frames = _split(stores, options.val_fraction)
    cams = options.cams
    data = _Data(frames=PairDataset(stores, cams=cams, frames=train_frames),
                 val_pairs={k: PairDataset(stores, cams=cams, frames=v) for k, v in val_frames.items()},
                 windows=SequenceDataset(stores, window=config.window, cams=cams, frames=train_frames),
                 val_windows={k: SequenceDataset(stores, window=config.window, cams=cams, frames=v)
                              for k, v in val_frames.items()})
    if len(data.frames) == 0:
        raise ConfigError(f"no training frames with {'/'.join(map(str, cams))} cameras in the pairs; check --cams")
    if len(data.frames) < world_size:
        raise ConfigError(f"{len(data.frames)} training samples for {world_size} processes: start fewer processes")
    return data


def _check_trainable(config: ModelConfig, options: TrainOptions, ref: StoreData, data: _Data,
                     ckpt: ModelFile | None) -> None:
    """Refuse shifts beyond half the grid, a joint count other than the pairs', and an ``lstm`` phase
    alone without a training window."""
    grid = ref.target.shape[-1]
    if options.shift_voxels * 2 >= grid:
        raise ConfigError(f"--shift {options.shift_voxels}: shifts of up to half the {grid}-voxel grid move the body "
                          f"out of it; give fewer voxels (3 by default)")
    if config.n_joints != ref.joints.shape[-2]:
        raise ConfigError(f"model config: n_joints {config.n_joints} but the pairs hold {ref.joints.shape[-2]} joints "
                          "per frame; leave n_joints out")
    left = [p for p in options.phases if options.epochs_of(p) and p not in (ckpt.training.phases_done if ckpt else ())]
    if ckpt is None and left == ["lstm"] and len(data.windows) == 0:
        raise ConfigError(f"--phase lstm: the pairs have no window of {config.window} consecutive training frames, "
                          "so there is nothing to train; give sequences of at least that many frames")


def _write_config_json(run: _Session, pairs: Sequence[Path], data_info: dict[str, Any] | None) -> None:
    """``RUN/config.json``: model config, training options, grid, PVH settings, data (rank 0)."""
    ctx, data = run.ctx, run.data
    run.run_dir.mkdir(parents=True, exist_ok=True)
    meta = {"model": run.config.to_dict(), "train": run.options.to_dict(), "grid": run.grid_info, "pvh": run.pvh_info,
            "data": (data_info or {}) | {"pairs": [str(p) for p in pairs], "train_samples": len(data.frames),
                                          "val_samples": {k: len(v) for k, v in data.val_pairs.items()}},
            "device": str(ctx.device), "torch": torch.__version__}
    if ctx.distributed:
        meta["distributed"] = ctx.info() | {"batch_per_rank": run.batch, "global_batch": run.batch * ctx.world_size}
    tmp = run.run_dir / ".config.json.partial"
    tmp.write_text(json.dumps(meta, indent=2))
    os.replace(tmp, run.run_dir / "config.json")


def _start_weights(run: _Session, *, ckpt: ModelFile | None,
                   init: ModelFile | None) -> tuple[tuple[str, int] | None, Any]:
    """Load a checkpoint's state into ``run`` (weights, history, RNG) or an init model's weights.

    Returns
    -------
    resumed : (phase, epoch) or None
        Where the checkpoint stopped.
    opt_state : dict or None
        The checkpoint's optimiser states.
    """
    model = run.model
    if ckpt is not None:
        t = ckpt.training
        model.load_state_dict(ckpt.weights)
        run.history, run.done = [dict(r) for r in t.history], list(t.phases_done)
        run.steps = t.steps
        _set_rng_state(ckpt.extra["rng"])
        log.info("resuming %s after epoch %d of phase %s", run.run_dir, t.epoch, t.phase)
        return (t.phase, t.epoch), ckpt.extra["optimizers"]
    if init is not None:
        state, init_config = dict(init.weights), init.config
        if run.config.joint_head != init_config.joint_head:
            state = switch_joint_head(state, source=init_config, fresh=model.state_dict())
            log.info("%s: the joint head is %s (the init model's: %s)", run.run_dir, run.config.joint_head,
                     init_config.joint_head)
        model.load_state_dict(state)
        log.info("%s starts from the weights of %s", run.run_dir, run.options.init_from)
    return None, None


def _train(ctx: DistContext, run_dir: Path, pairs: Sequence[Path], *, config: ModelConfig, options: TrainOptions,
           resume: bool, overwrite: bool, data_info: dict[str, Any] | None, stop_after_steps: int | None,
           advance: Callable[[str, int, int], None] | None) -> TrainResult:
    ckpt = _open_run_dir(ctx, run_dir, device=options.device, resume=resume, overwrite=overwrite)
    stores = _read_stores(pairs, options)
    ref = stores[0]
    init = _load_init(Path(options.init_from)) if ckpt is None and options.init_from is not None else None
    config = _run_config(config, ckpt=ckpt, init=init, options=options, ref=ref, run_dir=run_dir)
    data = _make_data(stores, config=config, options=options, world_size=ctx.world_size)
    grid_info = {"size_m": ref.grid_size_m, "resolution": ref.target.shape[-1], "voxel_size_m": ref.voxel_size_m,
                 "channel_names": list(ref.channel_names)}
    pvh_info = open_typed(ref.path, "pairs")[1].pvh
    _check_trainable(config, options, ref, data, ckpt)
    run = _Session(ctx=ctx, run_dir=run_dir, config=config, options=options, data=data,
                   grid_info=grid_info, pvh_info=pvh_info, unit_m=ref.grid_size_m / 2.0,
                   stop_after_steps=stop_after_steps, advance=advance)
    if ctx.is_main:
        _write_config_json(run, pairs, data_info)
    run.model = prepare_model(build_model(config, seed=options.seed).to(ctx.device), ctx)
    resumed, opt_state = _start_weights(run, ckpt=ckpt, init=init)
    for phase in options.phases:
        if phase in run.done:
            continue
        at = resumed is not None and phase == resumed[0] and opt_state is not None
        _run_phase(run, phase, start=resumed[1] if at else 0, opt_state=opt_state if at else None)
        run.done.append(phase)
    return TrainResult(run_dir=run_dir, history=run.history, steps=run.steps, resumed_from=resumed,
                       new_steps=run.this_call)


def _run_phase(run: _Session, phase: str, *, start: int, opt_state: dict[str, Any] | None) -> None:
    """Epochs ``start`` on of ``phase`` with fresh optimisers (or the checkpoint's ``opt_state``)."""
    model, ctx = run.model, run.ctx
    opts = make_optimizers(model)
    if opt_state is not None:
        for name, o in zip(opts._fields, opts, strict=True):
            o.load_state_dict(opt_state[name])
    ctx.sync_module(model)  # rank 0's weights and BatchNorm statistics on every rank
    nets = wrap_for_phase(model, phase, ctx, adversarial=run.options.adversarial)
    n_epochs = run.options.epochs_of(phase)
    for epoch in range(start, n_epochs):
        t0 = time.perf_counter()
        gen = _epoch_generator(run.options.seed, phase, epoch)
        ds = run.data.windows if phase == "lstm" else run.data.frames
        if len(ds) == 0:
            log.warning("phase %s: no window of %d consecutive frames; skipped", phase, run.config.window)
            break
        sums, n_batches = _train_epoch(run, phase, epoch, ds, opts, nets, gen)
        _finish_epoch(run, phase, epoch, opts, sums=sums, n_batches=n_batches, t0=t0)
    del nets  # DDP wrappers hold hooks on the parameters: one phase's only


def _train_epoch(run: _Session, phase: str, epoch: int, ds, opts, nets,
                 gen: torch.Generator) -> tuple[dict[str, float], int]:
    """The optimiser steps of one epoch; returns the sums of their losses and the batch count."""
    ctx, options = run.ctx, run.options
    n_epochs = options.epochs_of(phase)
    order = torch.randperm(len(ds), generator=gen).tolist()
    batches = global_batches(order, run.batch, ctx.world_size)
    if options.steps_per_epoch:
        batches = batches[:options.steps_per_epoch]
    sums: dict[str, float] = {}
    per_epoch = max(1, len(batches))
    for bi, group in enumerate(batches):
        factor = options.lr_factor((epoch * per_epoch + bi) / (n_epochs * per_epoch))
        for o in opts:
            for pg in o.param_groups:
                pg["lr"] = run.config.learning_rate * factor
        angles = random_angles(len(group), gen) if options.rotate else torch.zeros(len(group), dtype=torch.float64)
        shifts = None
        if options.shift_voxels and phase != "lstm":
            shifts = random_shifts(len(group), options.shift_voxels, gen)[ctx.rank::ctx.world_size]
        items, angles = ctx.share(group), angles[ctx.rank::ctx.world_size]
        losses = _step(run.model, nets, opts, phase, ds, items, angles, ctx.device, options.adversarial,
                       shifts=shifts)
        for k, v in losses.items():
            sums[k] = sums.get(k, 0.0) + v
        run.steps += 1
        run.this_call += 1
        if run.stop_after_steps is not None and run.this_call >= run.stop_after_steps:
            raise KeyboardInterrupt(f"stopped after {run.this_call} steps (stop_after_steps)")
    return sums, len(batches)


def _finish_epoch(run: _Session, phase: str, epoch: int, opts, *, sums: dict[str, float], n_batches: int,
                  t0: float) -> None:
    """Average the losses, refuse a diverged loss, validate, record the row and save the run folder."""
    ctx, n_epochs = run.ctx, run.options.epochs_of(phase)
    row: dict[str, Any] = {"phase": phase, "epoch": epoch + 1, "steps": run.steps}
    row |= {f"train_{k}": v / n_batches for k, v in ctx.mean(sums).items()}
    if not math.isfinite(row.get("train_loss", 0.0)):
        kept = f"; {run.run_dir} keeps its last checkpoint" if (run.run_dir / CHECKPOINT).exists() else ""
        raise ConfigError(f"training diverged in {phase} epoch {epoch + 1} (loss {row['train_loss']}){kept}; "
                          f"lower the learning rate (--model-json '{{\"learning_rate\": ...}}', it was "
                          f"{run.config.learning_rate:g})")
    groups = run.data.val_windows if phase == "lstm" else run.data.val_pairs
    val = _validate(run.model, phase, groups, unit_m=run.unit_m, device=ctx.device, batch=run.batch,
                    cap=run.options.val_max) if ctx.is_main else None
    row |= ctx.broadcast(val)
    row["seconds"] = time.perf_counter() - t0
    run.history.append(row)
    log.info("%s epoch %d/%d: loss %.4g, validation MPJPE %s mm", phase, epoch + 1, n_epochs,
             row.get("train_loss", math.nan), f"{row['val_mpjpe_mm']:.1f}" if "val_mpjpe_mm" in row else "-")
    finished = run.done + [phase] if epoch + 1 == n_epochs else run.done
    if ctx.is_main:
        _save(run.run_dir, run.model, opts, phase=phase, epoch=epoch + 1, done=finished, steps=run.steps,
              history=run.history, config=run.config, options=run.options, grid=run.grid_info, pvh=run.pvh_info)
    if run.advance:
        run.advance(phase, epoch + 1, n_epochs)


def _step(model, nets, opts, phase: str, ds, items, angles, device, adversarial: bool,
          shifts: torch.Tensor | None = None) -> dict[str, float]:
    """One optimiser step of ``phase`` on samples ``items``, rotated by ``angles`` (then moved by
    ``shifts`` voxels, phases ``encoder`` and ``gan``).

    ``model`` sets the modes and runs the fixed generator of phase ``lstm``; the update steps call
    ``nets`` (:func:`~semvol_cli.training.distributed.wrap_for_phase`: ``model`` itself in one process).
    """
    if phase == "lstm":
        x, j, off = ds.batch(items)
        b, t = x.shape[:2]
        rep = angles.repeat_interleave(t)
        xr, jr = rotate_batch(rep, x.reshape(b * t, *x.shape[2:]), j.reshape(b * t, -1, 3))
        (off_r,) = rotate_batch(angles, offsets=off)
        model.generator.eval()
        model.temporal.train()
        with torch.no_grad():
            raw = model.generator.joints(xr.to(device)).reshape(b, t, -1, 3)
        loss = temporal_step(nets, opts.temporal, raw, jr.reshape(b, t, -1, 3).to(device),
                             offsets=off_r.to(device))
        return {"loss": loss, "joints": loss}
    x, y, j = ds.batch(items)
    if phase == "encoder":
        y = None  # the encoder alone reads no target volume: neither rotate nor move it
    x, y, j = rotate_batch(angles, x, y, j)
    if shifts is not None:
        x, j = shift_volume(x, shifts), shift_joints(j, shifts, x.shape[-1])
        y = None if y is None else shift_volume(y, shifts)
    x, j = x.to(device), j.to(device)
    if phase == "encoder":
        model.generator.train()
        loss = encoder_pretrain_step(nets, opts.generator, x, j)
        return {"loss": loss, "joints": loss}
    model.train()
    return train_step(nets, opts, x, y.to(device), j, adversarial=adversarial)


def _save(run_dir: Path, model, opts, *, phase: str, epoch: int, done: list[str], steps: int,
          history: list[dict[str, Any]], config: ModelConfig, options: TrainOptions, grid: dict[str, Any],
          pvh: dict[str, Any]) -> None:
    record = TrainingRecord(phases_done=tuple(done), phase=phase, epoch=epoch, steps=steps, cams=tuple(options.cams),
                            history=tuple(history),
                            val_mpjpe_mm=history[-1].get("val_mpjpe_mm") if history else None)
    file = ModelFile(weights=model.state_dict(), config=config, grid=grid, pvh=pvh, training=record,
                     extra={"optimizers": {n: o.state_dict() for n, o in zip(opts._fields, opts, strict=True)},
                            "rng": _rng_state(), "options": options.to_dict()})
    write_checkpoint(run_dir / CHECKPOINT, file)
    write_model_file(run_dir / MODEL_FILE, file)
    write_history_csv(run_dir / "history.csv", history)
    write_curves_png(run_dir / "curves.png", history)
