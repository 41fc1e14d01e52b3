"""Training the joint refiner (:mod:`semvol_cli.models.refiner`) from :mod:`.refine_samples`.

A run writes, in its folder ``OUT``:

* ``refiner.pt`` — the weights (:func:`save_refiner`), replaced every ``checkpoint_minutes`` and at
  the end; ``checkpoint.pt`` — the same with the optimiser and the next sample, from which
  ``--resume`` continues (also after ``kill -9``: both are written under a temporary name and renamed);
* ``history.csv`` / ``curves.png`` — training loss and validation error (mm, the estimate given and
  each stage's answer) against frames seen.

The loss is the mean Euclidean distance of every stage's joints to the truth (metres), the last
stage weighted twice. Validation: a fixed set of windows of the library's held-out clips, 2 and 4
neighbouring views.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from semvol_cli.errors import ParameterError
from semvol_cli.io.atomic import atomic_file
from semvol_cli.io.refiner_file import KIND, load_refiner, save_refiner
from semvol_cli.io.torch_files import read_torch_file
from semvol_cli.models.refiner import JointRefiner, RefinerConfig
from semvol_cli.synth.random_rig import RigRanges
from semvol_cli.training.curves import write_curves_png, write_history_csv
from semvol_cli.training.motion_library import MotionLibrary
from semvol_cli.training.refine_samples import EstimateNoise, RefineSampleMaker, collate_refine
from semvol_cli.training.stream import StreamConfig

log = logging.getLogger(__name__)

__all__ = ["RefineTrainOptions", "train_refiner"]

@dataclass(frozen=True, kw_only=True)
class RefineTrainOptions:
    """A refiner training run.

    Parameters
    ----------
    out : Path
        Run folder.
    mocap : tuple of Path
        Folders of BVH clips.
    minutes : float
        Wall-clock budget of this run.
    batch : int
        Samples per step (each ``window`` frames).
    window : int
        Frames per sample.
    lr : float
        Adam learning rate (halved after each quarter of ``total_frames``).
    total_frames : int
        Frames of the learning-rate schedule.
    seed : int
    resume : bool
        Continue ``out / checkpoint.pt``.
    init_from : Path, optional
        Start from these refiner weights.
    checkpoint_minutes : float
    max_steps : int, optional
        Stop after this many steps in all (also before ``minutes``).
    val_every : int
        Steps between validations (a row of ``history.csv``).
    val_windows : int
    config : RefinerConfig
    estimate : EstimateNoise
    """

    out: Path
    mocap: tuple[Path, ...]
    minutes: float = 60.0
    batch: int = 8
    window: int = 4
    lr: float = 2e-3
    total_frames: int = 400_000
    seed: int = 0
    resume: bool = False
    init_from: Path | None = None
    checkpoint_minutes: float = 5.0
    max_steps: int | None = None
    val_every: int = 100
    val_windows: int = 48
    config: RefinerConfig = field(default_factory=RefinerConfig)
    estimate: EstimateNoise = field(default_factory=EstimateNoise)

    def __post_init__(self) -> None:
        if not self.mocap:
            raise ParameterError("train-refiner: mocap=(): give at least one folder of BVH clips", "mocap")
        if self.minutes <= 0 or self.batch < 1 or self.window < 1 or self.lr <= 0 or self.val_every < 1 \
                or self.val_windows < 2:
            raise ParameterError(f"train-refiner: minutes={self.minutes}, batch={self.batch}, window={self.window}"
                                 f", lr={self.lr} and val_every={self.val_every} must be > 0, val_windows="
                                 f"{self.val_windows} >= 2", "minutes")


def _tensors(batch: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    return {k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in batch.items()}


def _loss(outs: Sequence[torch.Tensor], truth: torch.Tensor) -> torch.Tensor:
    w = [1.0] * (len(outs) - 1) + [2.0]
    return sum(wi * (o - truth).norm(dim=-1).mean() for wi, o in zip(w, outs, strict=True)) / sum(w)


def _validation(options: RefineTrainOptions, library: MotionLibrary) -> list[dict[str, torch.Tensor]]:
    split = "test" if library.split("test") else "train"
    out = []
    for cams in (2, 4):
        cfg = StreamConfig(window=options.window, cams=(cams,), neighbours=1.0, split=split,
                           rig=RigRanges(cameras=(max(cams, 4), 12)))
        maker = RefineSampleMaker(cfg, library, seed=20_000 + options.seed, estimate=options.estimate)
        samples = [maker.refine_sample(k) for k in range(options.val_windows // 2)]
        out.append({"cams": cams, **_tensors(collate_refine(samples))})
    return out


@torch.no_grad()
def _validate(model: JointRefiner, val: list[dict[str, Any]]) -> dict[str, float]:
    model.eval()
    row: dict[str, float] = {}
    for v in val:
        outs = model(v["estimate"], v["centres"], v["directions"], v["conf"])
        row[f"val{v['cams']}_given_mm"] = float((v["estimate"] - v["truth"]).norm(dim=-1).mean()) * 1000
        row[f"val{v['cams']}_mm"] = float((outs[-1] - v["truth"]).norm(dim=-1).mean()) * 1000
    model.train()
    return row


def train_refiner(options: RefineTrainOptions, *, advance: Callable[[int], None] | None = None) -> Path:
    """Run (or continue) a refiner training run; returns ``out / "refiner.pt"``."""
    out = Path(options.out)
    out.mkdir(parents=True, exist_ok=True)
    torch.manual_seed(options.seed)
    library = MotionLibrary(list(options.mocap))
    stream = StreamConfig(window=options.window, split="train")
    maker = RefineSampleMaker(stream, library, seed=options.seed, estimate=options.estimate)
    model = JointRefiner(options.config)
    opt = torch.optim.Adam(model.parameters(), lr=options.lr)
    state = {"next_sample": 0, "frames_seen": 0, "steps": 0, "history": []}
    ckpt = out / "checkpoint.pt"
    if options.resume:
        data = read_torch_file(ckpt, kinds=(KIND + "-checkpoint",), what="a refiner checkpoint",
                               fix="start without --resume, or give the run folder of `semvol train-refiner`")
        model = JointRefiner(RefinerConfig.from_dict(data["config"]))
        model.load_state_dict(data["state_dict"])
        opt = torch.optim.Adam(model.parameters(), lr=options.lr)
        opt.load_state_dict(data["optimizer"])
        state = dict(data["state"])
        log.info("resumed %s at %d frames", ckpt, state["frames_seen"])
    elif options.init_from is not None:
        init, _ = load_refiner(options.init_from)
        model = init
        opt = torch.optim.Adam(model.parameters(), lr=options.lr)
        log.info("initialised from %s", options.init_from)
    model.train()
    val = _validation(options, library)

    def save(final: bool = False) -> None:
        meta = {"frames_seen": state["frames_seen"], "steps": state["steps"], "final": final,
                "estimate_noise": dict(options.estimate.__dict__),
                "last": state["history"][-1] if state["history"] else {}}
        save_refiner(out / "refiner.pt", model, meta=meta)
        data = {"format": 1, "kind": KIND + "-checkpoint", "config": model.config.to_dict(),
                "state_dict": model.state_dict(), "optimizer": opt.state_dict(), "state": state}
        with atomic_file(ckpt) as tmp:
            torch.save(data, tmp)
        write_history_csv(out / "history.csv", state["history"])
        if len(state["history"]) >= 2:
            write_curves_png(out / "curves.png", state["history"])

    start = last_save = time.monotonic()
    losses: list[float] = []
    while time.monotonic() - start < options.minutes * 60 and (options.max_steps is None
                                                                or state["steps"] < options.max_steps):
        k0 = state["next_sample"]
        batch = _tensors(collate_refine([maker.refine_sample(k) for k in range(k0, k0 + options.batch)]))
        state["next_sample"] = k0 + options.batch
        quarter = max(1, options.total_frames // 4)
        for g in opt.param_groups:
            g["lr"] = options.lr * 0.5 ** min(3, state["frames_seen"] // quarter)
        outs = model(batch["estimate"], batch["centres"], batch["directions"], batch["conf"])
        loss = _loss(outs, batch["truth"])
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
        n = int(batch["truth"].shape[0])
        state["frames_seen"] += n
        state["steps"] += 1
        if advance:
            advance(n)
        if state["steps"] % options.val_every == 0:
            row = {"step": state["steps"], "frames_seen": state["frames_seen"],
                   "loss_mm": float(np.mean(losses)) * 1000, **_validate(model, val)}
            losses.clear()
            state["history"].append(row)
            log.info("step %d: %s", state["steps"], ", ".join(f"{k} {v:.1f}" for k, v in row.items()
                                                               if k not in ("step", "frames_seen")))
        if time.monotonic() - last_save > options.checkpoint_minutes * 60:
            save()
            last_save = time.monotonic()
    save(final=True)
    log.info("wrote %s (%d steps, %d frames seen)", out / "refiner.pt", state["steps"], state["frames_seen"])
    return out / "refiner.pt"
