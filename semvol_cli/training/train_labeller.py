"""``semvol train-labeller``: train the built-in ``cpm`` joint detector on synthetic captures.

Data: capture folders with 2D ground truth (``ground_truth/joints2d/<cam>.csv``, what ``semvol
synth`` writes), given directly, as a ``semvol synth dataset`` folder (its ``train`` split), or as
any folder holding such captures or datasets (searched recursively).  Every camera and frame with
at least 4 joints in the image is a sample.

Each sample is cropped around the box of its projected 2D joints (hidden ones included), as
:class:`~semvol_cli.detectors.cpm.CPMPredictor` crops around a matte at inference, with
augmentation:

* **scale** of the box x U(0.85, 1.35) log-uniform (a matte's box is larger than the joints'),
  or, with probability ``zoom_out`` (0.2), x U(1.35, 3) so that the whole-image first pass of
  the detector finds the person;
* **shift** of the centre by U(-0.1, 0.1) of the box side per axis, **rotation** U(-12, 12) deg;
* **horizontal flip** (p = 0.5) with the left and right joints swapped;
* **colour**: per-channel gain U(0.8, 1.2), brightness x U(0.7, 1.3), contrast x U(0.7, 1.3),
  grey (p = 0.1), Gaussian blur (p = 0.2, sigma U(0.3, 1.2) px) and noise (sigma U(0, 6) levels).

Targets: :func:`~semvol_cli.imaging.joint_maps.belief_maps` of the crop's joints (confidence 1,
sigma ``CPMConfig.sigma_px`` crop pixels, half-bone ridges) on the output grid, and ``1 - max``
as the background.  Adam, cosine learning-rate decay after a short warm-up, the loss of every
stage (intermediate supervision).  After each epoch the model is written atomically to the output
(so an interrupted run leaves the last complete epoch), with ``<stem>.json`` (configuration,
data, per-epoch metrics) and ``<stem>.csv`` (training curves) beside it.  Validation: whole
captures held out (``val_fraction``; the last frames of each capture when there are too few),
cropped around their joints without augmentation; PCK@0.1 of the joints' box diagonal over the
visible joints is logged.
"""

from __future__ import annotations

import csv
import json
import logging
import math
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from semvol_cli.detectors.cpm import WeightsError, crop_transform, load_cpm, save_cpm, square_box
from semvol_cli.detectors.cpm_model import (
    CPM,
    FLIP_PERMUTATION,
    STRIDE,
    CPMConfig,
    cpm_loss,
    decode_peaks,
    image_sides,
    normalise_images,
)
from semvol_cli.errors import CaptureError, ConfigError, check_distinct
from semvol_cli.evaluation.evaluate_labeller import pck
from semvol_cli.imaging.joint_maps import belief_maps
from semvol_cli.imaging.side_peaks import separate_merged_sides
from semvol_cli.io.atomic import atomic_file, write_text
from semvol_cli.io.capture import load_capture
from semvol_cli.io.joints2d_csv import read_joints2d_csv
from semvol_cli.io.stores import check_output_path
from semvol_cli.joints import N_JOINTS

__all__ = [
    "Sample", "TrainLabellerConfig", "TrainLabellerResult", "find_captures", "load_samples", "make_example",
    "check_outputs", "train_labeller",
]

log = logging.getLogger(__name__)

#: samples need at least this many joints inside the image
MIN_JOINTS = 4
#: validation crops use the joints' box grown by this factor (a matte's box is larger)
VAL_BOX_SCALE = 1.08


@dataclass(frozen=True, kw_only=True)
class TrainLabellerConfig:
    """Optimisation and augmentation settings of :func:`train_labeller`.

    Parameters
    ----------
    epochs, batch : int
    lr : float
        Peak Adam learning rate (cosine decay to 2 % of it; linear warm-up over the first 3 % of
        the steps).
    seed : int
        Seeds the weights, the split, the order and the augmentation.
    val_fraction : float
        Fraction of the captures held out for validation (0: none).
    val_images : int
        At most this many validation images are scored per epoch (evenly spread).
    zoom_out : float
        Probability of a zoomed-out crop (module docstring).
    max_minutes : float or None
        Stop once this much time has passed (the learning rate decays over whichever of the
        steps and the time runs out first; None: run all epochs).
    """

    epochs: int = 10
    batch: int = 32
    lr: float = 2e-3
    seed: int = 0
    val_fraction: float = 0.1
    val_images: int = 256
    zoom_out: float = 0.2
    max_minutes: float | None = None

    def __post_init__(self) -> None:
        for option, value in (("--epochs", self.epochs), ("--batch", self.batch)):
            if value < 1:
                raise ConfigError(f"{option} {value}: give 1 or more")
        if not (math.isfinite(self.lr) and 0 < self.lr <= 1):
            raise ConfigError(f"--lr {self.lr}: give a learning rate in (0, 1] (2e-3 by default)")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"--seed {self.seed}: give an integer >= 0")
        if self.max_minutes is not None and not (math.isfinite(self.max_minutes) and self.max_minutes > 0):
            raise ConfigError(f"--max-minutes {self.max_minutes}: give a positive number of minutes (or leave it "
                              "out)")
        if not 0 <= self.val_fraction < 1:
            raise ConfigError(f"--val-fraction {self.val_fraction} must lie in [0, 1)")
        if not 0 <= self.zoom_out <= 1:
            raise ConfigError(f"zoom_out {self.zoom_out} must lie in [0, 1]")


@dataclass(frozen=True, kw_only=True)
class Sample:
    """One camera image with its 2D ground truth.

    Attributes
    ----------
    capture : int
        Index into the list of captures.
    camera : str
    frame : int
    uv : (26, 2) ndarray
        Projected joints, full-frame pixels (NaN where not projected).
    visible : (26,) bool ndarray
    """

    capture: int
    camera: str
    frame: int
    uv: np.ndarray
    visible: np.ndarray


@dataclass(frozen=True, kw_only=True)
class TrainLabellerResult:
    """What :func:`train_labeller` did."""

    path: Path
    epochs: int
    steps: int
    seconds: float
    train_samples: int
    val_samples: int
    history: list[dict[str, float]] = field(default_factory=list)

    @property
    def val_pck(self) -> float | None:
        return self.history[-1].get("val_pck") if self.history else None


# ------------------------------------------------------------------------------------ data
def _is_capture(p: Path) -> bool:
    return (p / "ground_truth" / "joints2d").is_dir()


def find_captures(paths: Sequence[Path], *, split: str = "train") -> list[Path]:
    """Capture folders with 2D ground truth among ``paths``.

    Parameters
    ----------
    paths : sequence of Path
        Capture folders, ``semvol synth dataset`` folders (``dataset.toml``; their ``split``
        captures are taken) or folders holding either (searched recursively).
    split : str
        ``"train"``, ``"test_seen"`` or ``"test_unseen"`` for datasets.

    Raises
    ------
    CaptureError
        A path that does not exist or holds no such capture.
    """
    found: list[Path] = []

    def walk(p: Path, depth: int) -> None:
        if (p / "dataset.toml").is_file():
            try:
                meta = tomllib.loads((p / "dataset.toml").read_text(encoding="utf-8"))
            except (OSError, tomllib.TOMLDecodeError) as exc:
                raise CaptureError(f"{p / 'dataset.toml'}: unreadable ({exc}); regenerate the dataset") from None
            if not meta.get("complete", False):
                raise CaptureError(f"{p / 'dataset.toml'} says the dataset is incomplete; finish it with `semvol "
                                   "synth dataset` (the same command resumes it)")
            for rel in meta.get("split", {}).get(split, []):
                if _is_capture(p / rel):
                    found.append(p / rel)
            return
        if _is_capture(p):
            found.append(p)
            return
        if depth < 4:
            for sub in sorted(q for q in p.iterdir() if q.is_dir() and not q.name.startswith(".")):
                walk(sub, depth + 1)

    check_distinct(paths, what="capture or dataset", error=CaptureError)
    for path in paths:
        path = Path(path)
        if not path.is_dir():
            raise CaptureError(f"{path}: no such folder; give capture folders or a `semvol synth dataset` folder")
        before = len(found)
        walk(path, 0)
        got, earlier = found[before:], {q.resolve() for q in found[:before]}
        found[before:] = [q for q in got if q.resolve() not in earlier]  # a capture also inside a dataset given
        if not got:
            raise CaptureError(f"{path}: no capture with ground_truth/joints2d/ (split {split!r}) found; make "
                               "one with `semvol synth dataset` or `semvol synth capture`")
    return found


def load_samples(captures: Sequence[Path], *, frame_step: int = 1) -> tuple[list[Any], list[Sample]]:
    """Open the captures and list their samples (cameras x frames with >= 4 joints in the image).

    Returns
    -------
    opened : list of Capture
        In the order of ``captures`` (close them when done).
    samples : list of Sample
    """
    opened, samples = [], []
    for ci, root in enumerate(captures):
        cap = load_capture(Path(root))
        opened.append(cap)
        frames = set(cap.frames)
        for name in cap.names:
            csv_path = Path(root) / "ground_truth" / "joints2d" / f"{name}.csv"
            if not csv_path.is_file():
                raise CaptureError(f"{csv_path}: missing; every camera needs its 2D ground truth "
                                   "(regenerate the capture with `semvol synth`)")
            w, h = cap.source(name).size
            fr, uv, vis = read_joints2d_csv(csv_path)
            for k in range(0, len(fr), frame_step):
                f = int(fr[k])
                if f not in frames:
                    continue
                u = uv[k]
                inside = np.isfinite(u).all(axis=1) & (u[:, 0] >= 0) & (u[:, 0] <= w - 1) & (u[:, 1] >= 0) & (
                    u[:, 1] <= h - 1)
                if inside.sum() >= MIN_JOINTS:
                    samples.append(Sample(capture=ci, camera=name, frame=f, uv=u, visible=vis[k] & inside))
    return opened, samples


def joint_box(uv: np.ndarray) -> tuple[float, float, float, float]:
    """Box ``(x0, y0, x1, y1)`` of the finite joints of ``(26, 2)`` ``uv``."""
    ok = np.isfinite(uv).all(axis=1)
    lo, hi = uv[ok].min(axis=0), uv[ok].max(axis=0)
    return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])


def _colour(crop: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    import cv2

    x = crop.astype(np.float32)
    if rng.random() < 0.2:
        x = cv2.GaussianBlur(x, (0, 0), float(rng.uniform(0.3, 1.2)))
    x *= rng.uniform(0.8, 1.2, size=3).astype(np.float32) * np.float32(rng.uniform(0.7, 1.3))
    mean = x.mean()
    x = (x - mean) * np.float32(rng.uniform(0.7, 1.3)) + mean
    if rng.random() < 0.1:
        x[:] = x.mean(axis=2, keepdims=True)
    x += rng.normal(0.0, rng.uniform(0.0, 6.0), size=x.shape).astype(np.float32)
    return np.clip(x, 0, 255).astype(np.uint8)


def make_example(image: np.ndarray, uv: np.ndarray, config: Any, *, rng: np.random.Generator | None = None,
                 zoom_out: float = 0.2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One training crop and its target maps.

    Parameters
    ----------
    image : (H, W, 3) uint8 ndarray
    uv : (26, 2) ndarray
        Full-frame joints (NaN where not projected).
    config : CPMConfig
    rng : numpy Generator, optional
        Augment with it (module docstring); no augmentation (box x 1.08) when None.
    zoom_out : float
        Probability of a zoomed-out crop.

    Returns
    -------
    crop : (S, S, 3) uint8 ndarray
    target : (27, m, m) float32 ndarray
        Joint maps and background, ``m = S / 4``.
    transform : (2, 3) ndarray
        Full-frame -> crop pixels (as flipped, if it was).
    """
    cx, cy, side = square_box(joint_box(uv), margin=config.margin)
    angle, flip = 0.0, False
    if rng is None:
        side *= VAL_BOX_SCALE
    else:
        base = side
        if rng.random() < zoom_out:
            side *= rng.uniform(1.35, 3.0)
        else:
            side *= math.exp(rng.uniform(math.log(0.85), math.log(1.35)))
        cx += rng.uniform(-0.1, 0.1) * base
        cy += rng.uniform(-0.1, 0.1) * base
        angle = float(rng.uniform(-12.0, 12.0))
        flip = bool(rng.random() < 0.5)
    s = config.input_size
    a = crop_transform(cx, cy, side, s, angle_deg=angle, flip=flip)
    import cv2

    crop = cv2.warpAffine(image, a, (s, s), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=(0, 0, 0))
    if rng is not None:
        crop = _colour(crop, rng)
    xy = uv @ a[:, :2].T + a[:, 2]
    if flip:
        xy = xy[list(FLIP_PERMUTATION)]
    if config.sides == "image":
        xy = xy[image_sides(xy[:, 0])]
    kp = np.column_stack([xy, np.isfinite(xy).all(axis=1).astype(np.float64)])
    maps = belief_maps(kp, (s, s), sigma_px=config.sigma_px, limbs=config.limbs, scale=1.0 / STRIDE)
    target = np.concatenate([maps, 1.0 - maps.max(axis=0, keepdims=True)], axis=0)
    return crop, target.astype(np.float32), a


# ------------------------------------------------------------------------------------ training
def _split(samples: list[Sample], n_captures: int, fraction: float, rng: np.random.Generator,
           ) -> tuple[list[Sample], list[Sample]]:
    if fraction <= 0:
        return samples, []
    n_val = round(n_captures * fraction)
    if n_captures >= 2 and n_val >= 1:
        val_caps = set(rng.permutation(n_captures)[:n_val].tolist())
        return ([s for s in samples if s.capture not in val_caps], [s for s in samples if s.capture in val_caps])
    frames = sorted({s.frame for s in samples})
    cut = frames[max(1, int(len(frames) * (1 - fraction)))] if len(frames) > 1 else None
    if cut is None:
        return samples, []
    return [s for s in samples if s.frame < cut], [s for s in samples if s.frame >= cut]


def _evaluate(model: Any, captures: list[Any], val: list[Sample], config: Any, max_images: int,
              ) -> dict[str, float]:
    if not val:
        return {}
    idx = np.linspace(0, len(val) - 1, min(max_images, len(val))).round().astype(int)
    model.eval()
    hits = counted = 0
    losses = []
    with torch.inference_mode():
        for start in range(0, len(idx), 32):
            batch = [val[i] for i in idx[start:start + 32]]
            ex = [make_example(captures[s.capture].read(s.camera, s.frame), s.uv, config) for s in batch]
            x = normalise_images(np.stack([e[0] for e in ex]))
            y = torch.from_numpy(np.stack([e[1] for e in ex]))
            out = model(x)
            losses.append(float(cpm_loss(out[-1:], y)) * len(batch))
            maps = out[-1][:, :N_JOINTS].clamp(0, 1).numpy()
            for s, (_, _, a), m in zip(batch, ex, maps, strict=True):
                kp = decode_peaks(separate_merged_sides(m).maps)
                inv = np.linalg.inv(np.vstack([a, [0, 0, 1]]))[:2]
                pred = np.column_stack([kp[:, :2] @ inv[:, :2].T + inv[:, 2], kp[:, 2]])
                perm = image_sides(s.uv[:, 0]) if config.sides == "image" else np.arange(N_JOINTS)
                ok, cnt, _ = pck(pred, s.uv[perm], s.visible[perm])
                hits += int(ok.sum())
                counted += int(cnt.sum())
    model.train()
    return {"val_loss": sum(losses) / len(idx), "val_pck": hits / counted if counted else float("nan")}


def _lr_at(step: int, total: int, peak: float, progress: float = 0.0) -> float:
    """Warm-up over 3 % of the steps, then cosine decay along ``max(step / total, progress)``."""
    warm = max(1, int(0.03 * total))
    if step < warm:
        return peak * (step + 1) / warm
    t = max((step - warm) / max(1, total - warm), progress)
    return peak * (0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(1.0, t))))


def _time_progress(t0: float, limit: float | None) -> float:
    return 0.0 if limit is None else (time.perf_counter() - t0) / limit


def _write_side_files(out: Path, summary: dict[str, Any], history: list[dict[str, float]]) -> None:
    write_text(out.with_suffix(".json"), json.dumps(summary, indent=2) + "\n")
    keys = ["epoch", "steps", "seconds", "lr", "train_loss", "val_loss", "val_pck"]
    with atomic_file(out.with_suffix(".csv")) as tmp, open(tmp, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(keys)
        for row in history:
            w.writerow([f"{row[k]:.6g}" if isinstance(row.get(k), float) else row.get(k, "") for k in keys])


def check_outputs(out: Path, *, overwrite: bool) -> None:
    """Refuse the weights file ``out`` or the summary (.json) and curve (.csv) written beside it where they
    cannot be written or replaced (:func:`~semvol_cli.io.stores.check_output_path`)."""
    check_output_path(out, overwrite=overwrite, folder=False, replaces=(".pt",))
    for side in (".json", ".csv"):
        check_output_path(out.with_suffix(side), overwrite=overwrite, folder=False, replaces=(side,))


def _initial_model(init: Path | None, model_config: Any, input_size: int | None) -> tuple[Any, dict | None]:
    """A random :class:`~semvol_cli.detectors.cpm_model.CPM` of ``model_config``, or the ``init`` weights
    (resized to ``input_size``), with their metadata."""
    if init is None:
        return CPM(model_config or CPMConfig()), None
    try:
        model, init_meta = load_cpm(init)
    except WeightsError as exc:  # the shared hint says `--model`, label's option
        raise WeightsError(str(exc).replace("pass it with --model", "pass it with --init")) from None
    asked = model_config.stages if model_config is not None else None
    if asked is not None and asked != model.config.stages:
        raise ConfigError(f"--stages {asked}: {init} has {model.config.stages} stages, and fine-tuning keeps "
                          "them; leave --stages out or train from scratch without --init")
    if input_size is not None and input_size != model.config.input_size:
        log.info("train-labeller: fine-tuning %s's %d-px weights at %d px", init, model.config.input_size,
                 input_size)
        model = model.resized(input_size)
    return model, init_meta


@dataclass(kw_only=True)
class _LabellerRun:
    """One :func:`train_labeller` call: what it trains with, and how far it has come."""

    out: Path
    model: Any
    opt: Any
    rng: np.random.Generator
    captures: list[Any]
    train: list[Sample]
    val: list[Sample]
    config: TrainLabellerConfig
    per_epoch: int
    total: int
    t0: float
    limit: float | None
    advance: Callable[[int], None] | None
    summary: dict[str, Any]
    lr: float
    step: int = 0
    history: list[dict[str, float]] = field(default_factory=list)


def _labeller_epoch(run: _LabellerRun, epoch: int) -> dict[str, float]:
    """The optimisation steps of one epoch (fewer once the time limit is reached); its history row."""
    cfg, mcfg = run.config, run.model.config
    order = run.rng.permutation(len(run.train))
    run_loss = 0.0
    for b in range(run.per_epoch):
        batch = [run.train[i] for i in order[b * cfg.batch:(b + 1) * cfg.batch]]
        ex = [make_example(run.captures[s.capture].read(s.camera, s.frame), s.uv, mcfg, rng=run.rng,
                           zoom_out=cfg.zoom_out) for s in batch]
        x = normalise_images(np.stack([e[0] for e in ex]))
        y = torch.from_numpy(np.stack([e[1] for e in ex]))
        run.lr = _lr_at(run.step, run.total, cfg.lr, _time_progress(run.t0, run.limit))
        for g in run.opt.param_groups:
            g["lr"] = run.lr
        loss = cpm_loss(run.model(x), y)
        run.opt.zero_grad(set_to_none=True)
        loss.backward()
        run.opt.step()
        run_loss += float(loss.detach())
        run.step += 1
        if run.advance:
            run.advance(1)
        if _time_progress(run.t0, run.limit) >= 1.0:
            break
    return {"epoch": epoch, "steps": run.step, "seconds": round(time.perf_counter() - run.t0, 1),
            "lr": run.lr, "train_loss": run_loss / max(1, b + 1)}


def _end_epoch(run: _LabellerRun, epoch: int, row: dict[str, float]) -> bool:
    """Refuse a diverged loss, validate, save the weights and side files; True once the time limit is reached."""
    cfg, out = run.config, run.out
    if not math.isfinite(row["train_loss"]):
        kept = f"; {out} keeps epoch {epoch - 1}'s weights" if epoch > 1 else ""
        raise ConfigError(f"training diverged in epoch {epoch} (loss {row['train_loss']}){kept}; lower --lr "
                          f"(it was {cfg.lr:g})")
    row.update(_evaluate(run.model, run.captures, run.val, run.model.config, cfg.val_images))
    run.history.append(row)
    log.info("epoch %d/%d: loss %.4f%s, %.0f s", epoch, cfg.epochs, row["train_loss"],
             f", val PCK@0.1 {100 * row['val_pck']:.1f} %" if "val_pck" in row else "", row["seconds"])
    meta = {"trained": {"epochs": epoch, "steps": run.step, "train_images": len(run.train),
                        "seconds": row["seconds"]}}
    if "val_pck" in row:
        meta["val_pck"] = row["val_pck"]
    save_cpm(out, run.model.eval(), meta=meta)
    run.model.train()
    run.summary["history"] = run.history
    _write_side_files(out, run.summary, run.history)
    if _time_progress(run.t0, run.limit) >= 1.0:
        log.info("train-labeller: --max-minutes %.1f reached after epoch %d", cfg.max_minutes, epoch)
        return True
    return False


def train_labeller(
    inputs: Sequence[Path],
    out: Path,
    *,
    model_config: Any = None,
    config: TrainLabellerConfig | None = None,
    init: Path | None = None,
    input_size: int | None = None,
    overwrite: bool = False,
    advance: Callable[[int], None] | None = None,
) -> TrainLabellerResult:
    """Train a :class:`~semvol_cli.detectors.cpm_model.CPM` on synthetic captures (module notes).

    Parameters
    ----------
    inputs : sequence of Path
        Captures, datasets or folders of them (:func:`find_captures`, ``train`` split).
    out : Path
        Weights file to write (``.pt``); ``<stem>.json`` and ``<stem>.csv`` go beside it.
    model_config : CPMConfig, optional
        Architecture (the default :class:`CPMConfig` when None; ignored with ``init``).
    config : TrainLabellerConfig, optional
    init : Path, optional
        Start from these weights (fine-tuning) instead of a random initialisation.
    input_size : int, optional
        With ``init``: fine-tune at this crop size (:meth:`CPM.resized
        <semvol_cli.detectors.cpm_model.CPM.resized>`) instead of the weights' own.
    overwrite : bool
        Replace an existing ``out``.
    advance : callable, optional
        Called with 1 after each optimisation step.

    Returns
    -------
    TrainLabellerResult

    Raises
    ------
    OutputExistsError
        ``out`` exists and ``overwrite`` is false.
    CaptureError
        No usable captures or samples.
    """
    out = Path(out)
    check_outputs(out, overwrite=overwrite)
    cfg = config or TrainLabellerConfig()
    roots = find_captures(inputs)
    captures, samples = load_samples(roots)
    if not samples:
        raise CaptureError(f"{roots[0]}: no camera image has {MIN_JOINTS} ground-truth joints in view")
    rng = np.random.default_rng(cfg.seed)
    torch.manual_seed(cfg.seed)
    train, val = _split(samples, len(roots), cfg.val_fraction, rng)
    model, init_meta = _initial_model(init, model_config, input_size)
    mcfg = model.config
    model.train()
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    per_epoch = math.ceil(len(train) / cfg.batch)
    total = per_epoch * cfg.epochs
    log.info("train-labeller: %d captures, %d training and %d validation images, %d steps", len(roots),
             len(train), len(val), total)
    summary: dict[str, Any] = {
        "model": str(out), "model_config": mcfg.to_dict(), "train_config": asdict(cfg),
        "init": init_meta and init_meta.get("recorded"), "captures": [str(r) for r in roots],
        "train_images": len(train), "val_images": len(val), "torch_threads": torch.get_num_threads(),
    }
    run = _LabellerRun(out=out, model=model, opt=opt, rng=rng, captures=captures, train=train, val=val, config=cfg,
                       per_epoch=per_epoch, total=total, t0=time.perf_counter(),
                       limit=None if cfg.max_minutes is None else 60.0 * cfg.max_minutes, advance=advance,
                       summary=summary, lr=cfg.lr)
    epoch = 0
    try:
        for epoch in range(1, cfg.epochs + 1):
            if _end_epoch(run, epoch, _labeller_epoch(run, epoch)):
                break
    finally:
        for c in captures:
            c.close()
    return TrainLabellerResult(path=out, epochs=epoch, steps=run.step, seconds=time.perf_counter() - run.t0,
                               train_samples=len(train), val_samples=len(val), history=run.history)


@dataclass(frozen=True, kw_only=True)
class TrainLabellerRequest:
    """A checked ``semvol train-labeller`` request (:meth:`from_options`).

    ``model_config`` is None with ``--init`` and no ``--stages`` (the weights' own architecture).
    """

    inputs: tuple[Path, ...]
    output: Path
    config: TrainLabellerConfig
    model_config: Any
    init: Path | None
    input_size: int | None
    threads: int | None
    overwrite: bool

    @classmethod
    def from_options(cls, *, inputs: Sequence[Path], output: Path, epochs: int, batch: int, lr: float, seed: int,
                     val_fraction: float, max_minutes: float | None, input_size: int | None, stages: int | None,
                     sigma: float | None, sides: str, init: Path | None, threads: int | None,
                     overwrite: bool) -> TrainLabellerRequest:
        """Parse and check the option values (the outputs first; each error names its flag)."""
        check_outputs(output, overwrite=overwrite)
        cfg = TrainLabellerConfig(epochs=epochs, batch=batch, lr=lr, seed=seed, val_fraction=val_fraction,
                                  max_minutes=max_minutes)
        size = 64 if input_size is None else input_size
        model_cfg = CPMConfig(input_size=size, stages=3 if stages is None else stages, sides=sides,
                              sigma_px=sigma if sigma is not None else size / 25.6)
        if init is not None and stages is None:
            model_cfg = None  # the weights' own architecture
        if threads is not None and threads < 1:
            raise ConfigError(f"--threads {threads}: give 1 or more CPU threads (or leave it out)")
        return cls(inputs=tuple(inputs), output=output, config=cfg, model_config=model_cfg, init=init,
                   input_size=input_size, threads=threads, overwrite=overwrite)


def run_train_labeller_request(request: TrainLabellerRequest, *,
                               progress: Callable[[str, int], Any]) -> TrainLabellerResult:
    """Set the torch threads, size the progress bar from the samples and :func:`train_labeller`."""
    if request.threads is not None:
        torch.set_num_threads(request.threads)
    caps, samples = load_samples(find_captures(request.inputs))  # to size the progress bar
    for c in caps:
        c.close()
    cfg = request.config
    total = cfg.epochs * math.ceil(len(samples) * (1 - cfg.val_fraction) / cfg.batch)
    with progress("train-labeller", total) as advance:
        return train_labeller(request.inputs, request.output, model_config=request.model_config, config=cfg,
                              init=request.init, input_size=request.input_size, overwrite=request.overwrite,
                              advance=advance)
