"""Training from the streamed samples (:mod:`semvol_cli.training.stream`): compute that accumulates.

``semvol train --stream`` runs this loop for a wall-clock budget (``--max-minutes``), and a later
call with ``--resume`` (after the budget, a kill -9 or a new machine holding only the run folder)
goes on from the last checkpoint: several short sessions add up to one long training run.

Each step takes a batch of ``B`` windows of ``T`` frames from the stream (made in worker
processes), and

1. trains the generator on its ``B T`` frames with the dual loss and the discriminator
   (:func:`~semvol_cli.models.train_step`; phase ``gan`` of the paper's schedule);
2. trains the LSTM on the generator's joints of the same windows (:func:`~semvol_cli.models.temporal_step`).

The learning rate halves every ``lr_half_life`` frames seen (never below ``lr_floor`` times the
base rate), a function of the samples seen alone, so that resuming continues the same schedule.
Sample ``i`` of the stream is a function of ``(seed, i)``: the checkpoint records the next
sample, and a resumed run sees the samples it would have seen. Every ``validate_every`` steps the
network is scored on a fixed set of windows of **held-out** clips (other performers), rigs and
bodies: MPJPE of the raw and smoothed joints for 2 neighbouring views and for 4 and 8 views, and
the refined volume's IoU with the true occupancy.

Run folder::

    RUN/
      checkpoint.pt   weights, optimisers, step, samples seen, next sample, history (resume)
      model.pt        what `semvol infer --model RUN` reads (written with each checkpoint)
      history.csv     one row per validation: samples seen, losses, held-out MPJPE
      curves.png      loss and held-out MPJPE
      config.json     the model, stream and training options
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, IterableDataset, get_worker_info

from semvol_cli.errors import ConfigError, ModelFileError
from semvol_cli.io.atomic import atomic_file
from semvol_cli.io.model_file import (
    CHECKPOINT,
    MODEL_FILE,
    ModelFile,
    TrainingRecord,
    read_checkpoint,
    read_model_file,
    write_checkpoint,
    write_model_file,
)
from semvol_cli.models import ModelConfig, build_model, make_optimizers, temporal_step, train_step
from semvol_cli.models.temporal import shift_to_reference
from semvol_cli.synth.random_rig import RigRanges
from semvol_cli.training.curves import write_curves_png, write_history_csv
from semvol_cli.training.motion_library import MotionLibrary
from semvol_cli.training.stream import SampleMaker, StreamConfig

log = logging.getLogger(__name__)

__all__ = ["StreamTrainOptions", "StreamTrainResult", "model_record", "train_streamed"]



@dataclass(frozen=True, kw_only=True)
class StreamTrainOptions:
    """Options of :func:`train_streamed`.

    Parameters
    ----------
    mocap : tuple of Path
        BVH folders of the motion library.
    max_minutes : float
        Wall-clock budget of this call; the run checkpoints and stops when it is spent.
    windows : int
        Windows per batch (``windows * T`` frames per generator step).
    workers : int
        Sample-making processes.
    checkpoint_minutes : float
        Minutes between checkpoints.
    validate_every : int
        Steps between validations on the held-out windows.
    val_windows : int
        Held-out windows (half with 2 neighbouring views, a quarter each with 4 and 8).
    seed : int
        Stream and weight seed.
    adversarial : bool
        Train the discriminator and add its term (the paper's GAN).
    lr_half_life : float
        Frames seen per halving of the learning rate.
    lr_floor : float
        Smallest learning-rate factor.
    init_from : Path, optional
        A model file (or run folder) whose weights start the run where their shapes fit.
    max_steps : int, optional
        Stop after this many steps of this call (tests).
    max_clips : int, optional
        Read at most this many clips (tests).
    cycle : int, optional
        Use only stream samples ``0 .. cycle - 1``, over and over: a finite training set (to
        check that a model can overfit it).
    """

    mocap: tuple[Path, ...]
    max_minutes: float = 150.0
    windows: int = 4
    workers: int = 1
    checkpoint_minutes: float = 5.0
    validate_every: int = 250
    val_windows: int = 24
    seed: int = 0
    adversarial: bool = True
    lr_half_life: float = 200_000.0
    lr_floor: float = 0.1
    init_from: Path | None = None
    max_steps: int | None = None
    max_clips: int | None = None
    cycle: int | None = None

    def __post_init__(self) -> None:
        if not self.mocap:
            raise ConfigError("--stream needs at least one --mocap folder of BVH clips")
        if not self.max_minutes > 0 or not math.isfinite(self.max_minutes):
            raise ConfigError(f"--max-minutes {self.max_minutes}: give a positive number of minutes")
        for name in ("windows", "validate_every", "val_windows"):
            if getattr(self, name) < 1:
                raise ConfigError(f"stream training: {name} must be at least 1, got {getattr(self, name)}")
        if self.workers < 0:
            raise ConfigError(f"--workers {self.workers}: give 0 (in the training process) or more")
        if not self.lr_half_life > 0 or not 0 < self.lr_floor <= 1:
            raise ConfigError("stream training: lr_half_life must be > 0 and lr_floor in (0, 1]")

    def lr_factor(self, frames_seen: int) -> float:
        """Learning-rate multiplier after ``frames_seen`` training frames."""
        return max(self.lr_floor, 0.5 ** (frames_seen / self.lr_half_life))

    def to_dict(self) -> dict[str, Any]:
        return {k: ([str(p) for p in v] if k == "mocap" else (str(v) if isinstance(v, Path) else v))
                for k, v in vars(self).items()}


@dataclass(frozen=True, kw_only=True)
class StreamTrainResult:
    """What :func:`train_streamed` did in this call."""

    run_dir: Path
    steps: int
    frames_seen: int
    history: list[dict[str, Any]] = field(default_factory=list)

    @property
    def last_val_mpjpe_mm(self) -> float | None:
        rows = [r for r in self.history if r.get("val_mpjpe_mm") is not None]
        return float(rows[-1]["val_mpjpe_mm"]) if rows else None


class _StreamDataset(IterableDataset):
    """Windows ``start, start + 1, ...`` of a stream, split between the loader's workers."""

    def __init__(self, config: StreamConfig, mocap: Sequence[Path], seed: int, start: int,
                 max_clips: int | None, cycle: int | None = None) -> None:
        super().__init__()
        self.config, self.mocap, self.seed, self.start, self.max_clips = config, list(mocap), seed, start, max_clips
        self.cycle = cycle

    def __iter__(self):
        info = get_worker_info()
        wid, n = (0, 1) if info is None else (info.id, info.num_workers)
        torch.set_num_threads(1)
        maker = SampleMaker(self.config, MotionLibrary(self.mocap, max_clips=self.max_clips), seed=self.seed)
        i = self.start + wid
        cache: dict[int, Any] = {}
        while True:
            k = i if self.cycle is None else i % self.cycle
            s = cache.get(k) or maker.sample(k)
            if self.cycle is not None:
                cache[k] = s
            yield {"index": i, "inputs": _to_u8(s.inputs), "target": _to_u8(s.target), "joints": s.joints,
                   "offsets": s.offsets, "views": s.info["views"]}
            i += n


def _to_u8(v: np.ndarray) -> np.ndarray:
    return np.round(np.clip(v, 0.0, 1.0) * 255).astype(np.uint8)


def model_record(stream: StreamConfig) -> tuple[dict[str, Any], dict[str, Any]]:
    """The ``grid`` and ``pvh`` blocks of a model file trained on ``stream`` (what ``semvol infer`` reads).

    The labels block says ``from: keypoints``: the semantic channels are made from a detector's
    keypoints (the built-in cpm's when the user gives no labels store), whichever detector it is.
    """
    grid = {"size_m": stream.size_m, "resolution": stream.grid, "voxel_size_m": stream.grid_config.voxel_size,
            "channel_names": stream.channels}
    pvh = stream.pvh.to_dict() | {"semantic": stream.semantic.to_dict(),
                                  "labels": {"detector": "cpm", "name": "cpm", "from": "keypoints",
                                             "note": "channels from keypoints (joint_maps.keypoint_labels); "
                                                     "any detector's labels store feeds them"}}
    return grid, pvh


def _load_fitting(model, path: Path) -> tuple[int, int, ModelFile]:
    """Load the weights of ``path`` whose names and shapes fit ``model``; returns the counts and the file."""
    data = read_model_file(path, fix="give a `semvol train` run folder or its model.pt to --init-from")
    own = model.state_dict()
    fit = {k: v for k, v in data.weights.items() if k in own and own[k].shape == v.shape}
    own.update(fit)
    model.load_state_dict(own)
    return len(fit), len(own), data


def _continued(data: ModelFile, n_fit: int, n_all: int) -> dict[str, Any]:
    """The run state of a streamed model that ``--init-from`` continues: its frames seen (the
    learning-rate schedule goes on) and its next sample (no sample is seen twice)."""
    t = data.training
    if t.phase != "stream" or n_fit != n_all:
        return {"steps": 0, "frames_seen": 0, "next_sample": 0, "history": []}
    return {"steps": t.steps, "frames_seen": t.frames_seen, "next_sample": t.next_sample,
            "history": [dict(r) for r in t.history]}


def _batch_to(batch: dict[str, Any], device) -> tuple[torch.Tensor, ...]:
    x = batch["inputs"].to(device).float().div_(255.0)
    y = batch["target"].to(device).float().div_(255.0)
    b, t = x.shape[:2]
    return (x.reshape(b * t, *x.shape[2:]), y.reshape(b * t, *y.shape[2:]), batch["joints"].to(device).float(),
            batch["offsets"].to(device).float(), b, t)


def _make_val(stream: StreamConfig, options: StreamTrainOptions) -> list[dict[str, Any]]:
    library = MotionLibrary(list(options.mocap), max_clips=options.max_clips)
    if not library.split("test"):
        log.warning("validation: the mocap library has no held-out clip; validating on training clips")
    out = []
    n = options.val_windows
    plan = [(2, 1.0)] * max(1, n // 2) + [(4, 0.5)] * max(0, n // 4) + [(8, 0.5)] * max(0, n - n // 2 - n // 4)
    split = "test" if library.split("test") else "train"
    makers: dict[tuple[int, float], SampleMaker] = {}  # one per view set: sample k depends on (seed, k) alone
    for k, (cams, neighbours) in enumerate(plan):
        if (cams, neighbours) not in makers:
            cfg = replace(stream, cams=(cams,), neighbours=neighbours, split=split,
                          rig=RigRanges(cameras=(max(cams, 4), 12)))
            makers[cams, neighbours] = SampleMaker(cfg, library, seed=10_000 + options.seed)
        s = makers[cams, neighbours].sample(k)
        out.append({"cams": cams, "inputs": s.inputs, "target": s.target, "joints": s.joints, "offsets": s.offsets})
    return out


@torch.no_grad()
def _validate(model, val: list[dict[str, Any]], device, unit_mm: float) -> dict[str, float]:
    model.eval()
    errs: dict[str, list[float]] = {}
    smooth_errs: dict[str, list[float]] = {}
    ious = []
    for v in val:
        x = torch.from_numpy(v["inputs"]).to(device)
        out = model.generator(x)
        pred = out.joints.cpu()
        truth = torch.from_numpy(v["joints"])
        e = (pred - truth).norm(dim=-1).mean(dim=-1) * unit_mm
        errs.setdefault(str(v["cams"]), []).extend(e.tolist())
        off = torch.from_numpy(v["offsets"])[None]
        raw = shift_to_reference(pred[None], off)
        sm = model.temporal(raw)[0]
        tgt = shift_to_reference(truth[None], off)[0]
        smooth_errs.setdefault(str(v["cams"]), []).append(float((sm[-1] - tgt[-1]).norm(dim=-1).mean()) * unit_mm)
        occ = out.volume[:, 0].cpu() > 0.5
        true = torch.from_numpy(v["target"][:, 0]) > 0.5
        ious.append(float((occ & true).sum() / max(int((occ | true).sum()), 1)))
    row = {f"val_mpjpe_{k}cam_mm": float(np.mean(e)) for k, e in errs.items()}
    row |= {f"val_lstm_{k}cam_mm": float(np.mean(e)) for k, e in smooth_errs.items()}
    row["val_mpjpe_mm"] = row.get("val_mpjpe_2cam_mm", float(np.mean([x for e in errs.values() for x in e])))
    row["val_volume_iou"] = float(np.mean(ious))
    model.train()
    return row


def _save(run_dir: Path, model, opts, *, state: dict[str, Any], config: ModelConfig, stream: StreamConfig,
          options: StreamTrainOptions) -> None:
    grid, pvh = model_record(stream)
    last = [r for r in state["history"] if r.get("val_mpjpe_mm") is not None]
    record = TrainingRecord(phases_done=("encoder", "gan", "lstm"), phase="stream", steps=state["steps"],
                            frames_seen=state["frames_seen"], next_sample=state["next_sample"],
                            cams=tuple(sorted(set(stream.cams))), stream=stream.describe(),
                            history=tuple(state["history"]),
                            val_mpjpe_mm=last[-1]["val_mpjpe_mm"] if last else None)
    file = ModelFile(weights=model.state_dict(), config=config, grid=grid, pvh=pvh, training=record,
                     extra={"options": options.to_dict(),
                            "optimizers": {n: o.state_dict() for n, o in zip(opts._fields, opts, strict=True)}})
    write_checkpoint(run_dir / CHECKPOINT, file)
    write_model_file(run_dir / MODEL_FILE, file)
    write_history_csv(run_dir / "history.csv", state["history"])
    write_curves_png(run_dir / "curves.png", state["history"])


def _record_stream(run_dir: Path, stream: StreamConfig) -> None:
    """A resumed run whose stream was changed (``--stream-json``) records the new one in its
    ``config.json``, so that a later ``--resume`` goes on with it."""
    path = run_dir / "config.json"
    record = json.loads(path.read_text()) if path.is_file() else {}
    old = record.get("stream", {})
    new = stream.describe()
    changed = sorted(k for k in new if old.get(k) != json.loads(json.dumps(new[k])))
    if not changed:
        return
    log.info("stream changed on resume: %s (recorded in %s)", ", ".join(changed), path)
    with atomic_file(path) as tmp:
        Path(tmp).write_text(json.dumps(record | {"stream": new}, indent=2))


def _read_checkpoint(run_dir: Path) -> ModelFile:
    ckpt = read_checkpoint(run_dir / CHECKPOINT, fix="start the run again without --resume")
    if ckpt.training.phase != "stream":
        raise ModelFileError(f"{run_dir}: its checkpoint is of an epoch-based run; resume it without --stream")
    return ckpt


def _resume(run_dir: Path, ckpt: ModelFile, model, opts) -> dict[str, Any]:
    model.load_state_dict(ckpt.weights)
    for name, o in zip(opts._fields, opts, strict=True):
        o.load_state_dict(ckpt.extra["optimizers"][name])
    t = ckpt.training
    log.info("resuming %s at step %d (%d frames seen)", run_dir, t.steps, t.frames_seen)
    return {"steps": t.steps, "frames_seen": t.frames_seen, "next_sample": t.next_sample,
            "history": [dict(r) for r in t.history]}


def _history_row(state: dict[str, Any], acc: list[dict[str, float]], factor: float, seconds: float) -> dict[str, Any]:
    """The training half of a history row: the mean losses since the last validation."""
    row = {"phase": "gan", "epoch": len(state["history"]) + 1, "steps": state["steps"],
           "frames_seen": state["frames_seen"], "lr_factor": factor, "seconds": round(seconds, 1)}
    return row | {f"train_{k}": float(np.mean([a[k] for a in acc])) for k in ("loss", "volume", "joints", "adv",
                                                                              "disc", "lstm")}


def train_streamed(run_dir: Path, *, config: ModelConfig, stream: StreamConfig, options: StreamTrainOptions,
                   resume: bool = False, device: str | torch.device = "cpu",
                   advance: Callable[[int], None] | None = None) -> StreamTrainResult:
    """Train (or go on training) ``config`` on samples of ``stream``; see the module docstring.

    Parameters
    ----------
    run_dir : Path
        The run folder (created; with ``resume``, an existing streamed run).
    config : ModelConfig
        The network; its ``in_channels`` must be the stream's channels and ``out_channels`` 1
        (the target is the true occupancy). Ignored on resume (the checkpoint's is used).
    stream : StreamConfig
    options : StreamTrainOptions
    resume : bool
        Continue the run in ``run_dir`` from its checkpoint.
    device : str or torch.device
    advance : callable, optional
        Called with the number of frames of each step (progress).
    """
    run_dir = Path(run_dir)
    if config.in_channels != len(stream.channels) or config.out_channels != 1:
        raise ConfigError(f"model config: a streamed model reads the stream's {len(stream.channels)} channels "
                          f"and returns the occupancy (1 channel); got in {config.in_channels}, out "
                          f"{config.out_channels}")
    if config.window != stream.window:
        raise ConfigError(f"model window {config.window} differs from the stream's {stream.window}")
    if resume and not (run_dir / CHECKPOINT).is_file():
        raise ConfigError(f"--resume: {run_dir} has no {CHECKPOINT}; start it without --resume")
    run_dir.mkdir(parents=True, exist_ok=True)
    ckpt = _read_checkpoint(run_dir) if resume else None
    if ckpt is not None:
        config = ckpt.config
    model = build_model(config, seed=options.seed).to(device)
    opts = make_optimizers(model)
    base_lr = [[g["lr"] for g in o.param_groups] for o in opts]
    if ckpt is not None:
        state = _resume(run_dir, ckpt, model, opts)
        _record_stream(run_dir, stream)
    else:
        state = {"steps": 0, "frames_seen": 0, "next_sample": 0, "history": []}
        if options.init_from is not None:
            n_fit, n_all, data = _load_fitting(model, options.init_from)
            state = _continued(data, n_fit, n_all)
            log.info("init: %d of %d weight tensors from %s (the others fresh)%s", n_fit, n_all, options.init_from,
                     f"; continuing its {state['frames_seen']} frames seen" if state["frames_seen"] else "")
        with atomic_file(run_dir / "config.json") as tmp:
            Path(tmp).write_text(json.dumps({"model": config.to_dict(), "stream": stream.describe(),
                                             "train": options.to_dict(), "torch": torch.__version__}, indent=2))
    val = _make_val(stream, options)
    unit_mm = stream.size_m / 2 * 1000
    ds = _StreamDataset(stream, options.mocap, options.seed, state["next_sample"], options.max_clips, options.cycle)
    loader = DataLoader(ds, batch_size=options.windows, num_workers=options.workers,
                        prefetch_factor=4 if options.workers else None, persistent_workers=False)
    t0 = time.monotonic()
    last_ckpt = t0
    this_steps, acc = 0, []
    model.train()
    for batch in loader:
        x, y, j, off, b, t = _batch_to(batch, device)
        factor = options.lr_factor(state["frames_seen"])
        for o, lrs in zip(opts, base_lr, strict=True):
            for g, lr in zip(o.param_groups, lrs, strict=True):
                g["lr"] = lr * factor
        outputs: list[torch.Tensor] = []
        losses = train_step(model, opts, x, y, j.reshape(b * t, *j.shape[2:]), adversarial=options.adversarial,
                            outputs=outputs)
        raw = outputs[0].reshape(b, t, *outputs[0].shape[1:])
        losses["lstm"] = temporal_step(model, opts.temporal, raw, j, offsets=off)
        if not all(math.isfinite(v) for v in losses.values()):
            raise ConfigError(f"training diverged at step {state['steps']} (non-finite loss); the last checkpoint "
                              f"in {run_dir} is kept: resume it with a lower learning rate")
        acc.append(losses)
        state["steps"] += 1
        this_steps += 1
        state["frames_seen"] += b * t
        state["next_sample"] = int(batch["index"][-1]) + 1
        if advance:
            advance(b * t)
        if state["steps"] % options.validate_every == 0:
            row = _history_row(state, acc, factor, time.monotonic() - t0) | _validate(model, val, device, unit_mm)
            state["history"].append(row)
            acc = []
            log.info("step %d (%d frames): train joint loss %.0f, held-out 2-cam %.1f mm, volume IoU %.2f",
                     state["steps"], state["frames_seen"], row["train_joints"], row["val_mpjpe_mm"],
                     row["val_volume_iou"])
        elapsed = (time.monotonic() - t0) / 60
        done = elapsed >= options.max_minutes or (options.max_steps is not None and this_steps >= options.max_steps)
        if done or time.monotonic() - last_ckpt >= options.checkpoint_minutes * 60:
            _save(run_dir, model, opts, state=state, config=config, stream=stream, options=options)
            last_ckpt = time.monotonic()
        if done:
            break
    log.info("wrote %s (%d steps in this call, %d frames seen in all)", run_dir, this_steps, state["frames_seen"])
    return StreamTrainResult(run_dir=run_dir, steps=this_steps, frames_seen=state["frames_seen"],
                             history=state["history"])


def default_stream_model(preset: ModelConfig, stream: StreamConfig) -> ModelConfig:
    """``preset`` made for the stream: its channels in, the occupancy out, the dense joint head, and
    the robust joint loss (mean per-joint distance, λ = 0.1: the weight of the squared error's λ = 1e-3
    at about 100 mm) with gradients clipped to a norm of 10, since streamed samples hold gross errors
    (swapped sides, lost limbs) that the squared error lets dominate a batch."""
    return preset.replace(in_channels=len(stream.channels), out_channels=1, joint_head="dense", volume_loss="bce",
                          occupancy_weight=1.0, window=stream.window, joint_loss="mpjpe", lambda_=0.1, grad_clip=10.0)
