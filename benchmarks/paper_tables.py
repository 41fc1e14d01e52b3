"""Reproduce the paper's Tables 1-4 on the synthetic TotalCapture-like split (issue 6).

    python benchmarks/paper_tables.py OUT --mocap ../shared/mocap --scale tiny|small|full
        [--tables 1,2,3,4] [--dataset DIR] [--pairs DIR] [--workers N] [--device auto]
        [--epochs E,G,L] [--steps-per-epoch N] [--threads N] [--plots]

Each row of a table is a training run (``OUT/runs/NAME``; an incomplete run is resumed, a complete
one reused), then inference on every held-out capture and ``semvol evaluate``
(``OUT/evals/RUN__DATA__cC/eval``), aggregated per seen (S1-S3) / unseen (S4-S5) subjects x the
held-out Walking / Freestyle / Acting sequences, and over all of them (the mean); the capture's
split and group come from ``dataset.toml``. Rows that read the same model share its run and its
evaluation (GAN 2/4/8 cams are one model fed 2-, 4- and all-camera PVHs, as in the paper).

Runs (``RUNS``): ``enc_occ`` (the encoder phase on occupancy pairs) and ``enc_sem`` (on occupancy +
semantic pairs, ``--semantic``, ``parts`` by default) are trained once; the runs that share their
first phase continue from a copy of its checkpoint (``semvol train --resume`` adds the later
phases): ``enc_lstm`` (+ LSTM: the Encoder row is its per-frame joints, EncoderLSTM its smoothed
ones), ``autoenc`` (+ encoder-decoder without discriminator + LSTM), ``occ_j2d`` (the same on the
semantic pairs), ``gan`` (+ the GAN phase + LSTM: "ours"). ``j2d`` reads the semantic channels
alone (``TrainOptions.channels``) and ``h36m_ft`` fine-tunes ``gan`` (``TrainOptions.init_from``).
Table 4 trains on a second set rendered with the ``h36m4`` rig (other subjects, another studio:
seed 1).

Held-out captures (``OUT/test/DATA_SEMANTIC/NAME``): mattes and cpm labels of every camera, the input PVHs
of 2, 4 and all neighbouring cameras from the calibration's first camera on their own per-frame
grids (what ``semvol infer --cams C`` makes), the all-camera reference PVH on each input's grids,
and the triangulation baseline of the cpm detections from the same views.

Scales (``SCALES``): ``tiny`` (the ``tiny`` dataset preset, a 16³ network, 2 steps per epoch: the CI
check), ``small`` (the ``compact`` preset -- reuse one with ``--dataset`` --, the ``cpu`` network,
22 training captures, 200 steps per epoch; pairs with 2 start views, so that the 11-channel
``parts`` pairs stay within the 4 GiB that ``load_pairs`` reads into memory; with ``--starts 4``
the occupancy pairs of ``--pairs /work/data/pairs`` are reused, read only, and the ``parts`` pairs
are read lazily), ``full`` (the ``medium`` preset, the ``paper`` network, whole epochs: for a GPU).
``--workers 2`` renders, builds pairs and prepares held-out captures in 2 processes of one thread.

Output: ``OUT/tables.md`` (the tables, the paper's numbers in brackets, the targets, machine,
command and times), ``OUT/tables.json`` (every cell, status and detail) and each evaluation's
folder. The ``tiny`` scale is what ``tests/benchmarks/test_paper_tables.py`` runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import math
import os
import platform
import shutil
import sys
import time
import tomllib
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from semvol_cli.errors import ConfigError, SemvolError
from semvol_cli.evaluation import tables as tb
from semvol_cli.training import synth_dataset as sd

log = logging.getLogger("semvol_cli.paper_tables")

PHASES = ("encoder", "gan", "lstm")
MARKER = "paper_tables.json"
CAMS = (2, 4)  # input camera counts of every model's pairs (the paper's 2 -> 8 and 4 -> 8)
ALL = "all"


# ------------------------------------------------------------------------------------ scales
@dataclass(frozen=True, kw_only=True)
class Scale:
    """Data and schedule of one scale.

    ``train_captures`` caps the training captures (every sequence once before a second subject of
    any, the subjects rotating), ``val_captures`` the held-out captures whose pairs give the
    validation curves and ``test_captures`` those that the tables score (both taken in turn from
    seen/unseen x group); None: all. ``epochs`` (encoder, gan, lstm) and ``steps_per_epoch`` are
    every run's; fine-tuning runs ``finetune_epochs``. ``starts``: start views per camera count in
    the pairs.
    """

    name: str
    dataset: str
    h36m: sd.DatasetPreset
    model: str = "cpu"
    model_overrides: dict[str, Any] = field(default_factory=dict)
    epochs: tuple[int, int, int] = (5, 20, 5)
    steps_per_epoch: int | None = None
    finetune_epochs: tuple[int, int, int] = (0, 2, 2)
    train_captures: int | None = None
    val_captures: int | None = None
    test_captures: int | None = None
    starts: int = 4
    val_max: int = 256


SCALES = {
    "tiny": Scale(
        name="tiny", dataset="tiny", h36m=dataclasses.replace(sd.PRESETS["tiny"], name="tiny_h36m4", rig="h36m4"),
        # the CI model of tests/conftest.py: 16^3, 4-8 filters, window 3 (the tiny captures have 4 frames)
        model_overrides={"grid": 16, "enc_filters": (4, 4, 8, 8, 8), "dec_filters": (8, 8, 8, 4, 4), "latent": 8,
                         "lstm_hidden": 16, "disc_filters": (4, 8, 8), "window": 3, "batch_size": 4},
        epochs=(1, 1, 1), steps_per_epoch=2, finetune_epochs=(0, 1, 1), val_captures=1, test_captures=2, starts=2,
        val_max=8),
    "small": Scale(
        name="small", dataset="compact",
        h36m=sd.DatasetPreset(name="small_h36m4", frames=30, rig="h36m4", size=(320, 180), grid_resolution=32,
                              supersample=1, train_sequences=4, test_sequences=3, masks=False),
        # 22 + 2 captures of 11-channel pairs with 2 start views (90 frames, 5 volumes each) are 3.9 GB: within
        # the 4 GiB that `load_pairs` reads into memory (more are read lazily, about twice as slow per step)
        epochs=(4, 4, 2), steps_per_epoch=200, train_captures=22, val_captures=2, starts=2, val_max=64),
    "full": Scale(
        name="full", dataset="medium", h36m=dataclasses.replace(sd.PRESETS["medium"], name="medium_h36m4",
                                                                rig="h36m4"),
        model="paper", epochs=(5, 20, 5)),
}


# ------------------------------------------------------------------------------------ runs and rows
@dataclass(frozen=True, kw_only=True)
class RunSpec:
    """One training run: its data (``main`` or ``h36m``), pairs (``semantic``), phases and options.

    ``branch``: continue from that run's checkpoint (its encoder phase); ``init``: start from that
    run's ``model.pt`` (``TrainOptions.init_from``); ``semantic_only``: train on the semantic
    channels alone (``TrainOptions.channels``).
    """

    data: str
    semantic: bool
    phases: tuple[str, ...]
    adversarial: bool = True
    semantic_only: bool = False
    branch: str | None = None
    init: str | None = None


RUNS = {
    "enc_occ": RunSpec(data="main", semantic=False, phases=("encoder",)),
    "enc_lstm": RunSpec(data="main", semantic=False, phases=("encoder", "lstm"), branch="enc_occ"),
    "autoenc": RunSpec(data="main", semantic=False, phases=PHASES, adversarial=False, branch="enc_occ"),
    "enc_sem": RunSpec(data="main", semantic=True, phases=("encoder",)),
    "occ_j2d": RunSpec(data="main", semantic=True, phases=PHASES, adversarial=False, branch="enc_sem"),
    "gan": RunSpec(data="main", semantic=True, phases=PHASES, branch="enc_sem"),
    "enc_j2d": RunSpec(data="main", semantic=True, phases=("encoder",), semantic_only=True),
    "j2d": RunSpec(data="main", semantic=True, phases=PHASES, adversarial=False, semantic_only=True,
                   branch="enc_j2d"),
    "h36m_only": RunSpec(data="h36m", semantic=True, phases=PHASES),
    "h36m_ft": RunSpec(data="h36m", semantic=True, phases=("gan", "lstm"), init="gan"),
}


@dataclass(frozen=True, kw_only=True)
class Source:
    """Where a row's numbers come from: a run's evaluation (``pose`` / ``volume``) or the triangulation."""

    kind: str  # "pose", "volume" or "tri"
    data: str
    cams: int | str
    run: str | None = None
    key: str = "joints"  # joints / joints_lstm / joints_raw, or a volume.per_frame key
    scale: float = 1.0


def _pose(run: str, cams: int | str, key: str = "joints", data: str = "main") -> Source:
    return Source(kind="pose", run=run, data=data, cams=cams, key=key)


def _vol(key: str, cams: int | str, scale: float = 1.0) -> Source:
    return Source(kind="volume", run="gan", data="main", cams=cams, key=key, scale=scale)


SOURCES: dict[str, Source] = {
    "t1_tri_2": Source(kind="tri", data="main", cams=2),
    "t1_tri_smooth_2": Source(kind="tri", data="main", cams=2, key="smoothed"),
    "t1_tri_all": Source(kind="tri", data="main", cams=ALL),
    "t1_encoder": _pose("enc_lstm", 2, "joints_raw"),
    "t1_ours_net_2": _pose("gan", 2, "joints_lstm"),
    "t1_ours_2": _pose("gan", 2),
    "t1_ours_all": _pose("gan", ALL),
    "t1_ours_net_all": _pose("gan", ALL, "joints_lstm"),
    "t2_encoder": _pose("enc_lstm", 2, "joints_raw"),
    "t2_encoder_lstm": _pose("enc_lstm", 2, "joints_lstm"),
    "t2_autoenc_lstm": _pose("autoenc", 2, "joints_lstm"),
    "t2_joint2d": _pose("j2d", 2, "joints_lstm"),
    "t2_occ_joint2d": _pose("occ_j2d", 2, "joints_lstm"),
    "t2_gan_all": _pose("gan", ALL, "joints_lstm"),
    "t2_gan_4": _pose("gan", 4, "joints_lstm"),
    "t2_gan_2": _pose("gan", 2, "joints_lstm"),
    "t3_input_2": _vol("input_mse", 2, 1e3),
    "t3_input_4": _vol("input_mse", 4, 1e3),
    "t3_ours_2": _vol("mse", 2, 1e3),
    "t3_ours_4": _vol("mse", 4, 1e3),
    "t3b_input_2": _vol("input_iou", 2),
    "t3b_input_4": _vol("input_iou", 4),
    "t3b_ours_2": _vol("iou", 2),
    "t3b_ours_4": _vol("iou", 4),
    "t3b_reference": _vol("reference_iou", 2),
    "t4_h36m_only": _pose("h36m_only", 2, "joints_lstm", data="h36m"),
    "t4_direct": _pose("gan", 2, "joints_lstm", data="h36m"),
    "t4_finetune": _pose("h36m_ft", 2, "joints_lstm", data="h36m"),
}


# ------------------------------------------------------------------------------------ options
@dataclass(frozen=True, kw_only=True)
class Options:
    out: Path
    scale: Scale
    mocap: Path | None = None
    tables: tuple[str, ...] = ("1", "2", "3", "4")
    dataset: Path | None = None
    h36m_dataset: Path | None = None
    pairs: Path | None = None  # read-only cache of occupancy pair stores (e.g. /work/data/pairs)
    semantic: str = "parts"
    workers: int = 1
    device: str = "auto"
    plots: bool = False
    seed: int = 0
    threads: int | None = None  # torch threads for training and inference (None: torch's default)
    #: runs trained elsewhere, used as they are for a row's run (e.g. {"gan": the shipped model's run})
    use_runs: dict[str, Path] = field(default_factory=dict)
    progress: Callable[[str, int], Any] | None = None


def _no_progress(description: str, total: int):
    from contextlib import nullcontext

    return nullcontext(lambda n=1: None)


def _write_json(path: Path, data: Any) -> None:
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(json.dumps(data, indent=1, default=str) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def _in_turn(items: Sequence[Any], key: Callable[[Any], Any], limit: int | None) -> list[Any]:
    """At most ``limit`` items, one from each ``key`` group in turn (groups in order of first appearance)."""
    if limit is None:
        return list(items)
    queues: dict[Any, list[Any]] = {}
    for it in items:
        queues.setdefault(key(it), []).append(it)
    picked: list[Any] = []
    while len(picked) < limit and any(queues.values()):
        for q in queues.values():
            if q and len(picked) < limit:
                picked.append(q.pop(0))
    return [it for it in items if it in picked]


@dataclass(frozen=True, kw_only=True)
class DataSet:
    key: str
    path: Path
    captures: tuple[dict[str, Any], ...]  # dataset.toml `captures`
    n_cams: int
    identity: dict[str, Any]  # preset, seed and captures of dataset.toml: what a run's schedule records

    def place(self, name: str) -> tuple[str, str]:
        c = next(c for c in self.captures if c["path"].replace("/", "__") == name)
        return str(c["split"]), str(c["group"])


# ------------------------------------------------------------------------------------ the bench
class Bench:
    """Everything of one ``paper_tables`` call, made on demand and cached on disk (module notes)."""

    def __init__(self, opts: Options) -> None:
        from semvol_cli.models import get_preset

        self.opts = opts
        self.out = opts.out
        self.model = get_preset(opts.scale.model).replace(**opts.scale.model_overrides)
        self.progress = opts.progress or _no_progress
        self._data: dict[str, DataSet] = {}
        self._pairs: dict[tuple[str, bool], list[Path]] = {}
        self._prep: dict[str, dict[str, dict[str, Any]]] = {}
        self._runs: dict[str, Path] = {}
        self._evals: dict[tuple[str, str, int], tuple[dict[str, Any], dict[str, tuple[str, str]]]] = {}
        self.run_info: dict[str, dict[str, Any]] = {}
        self.needs: dict[str, dict[str, Any]] = {}
        self.times: dict[str, float] = {}
        self._stack: list[str] = []
        self._since = 0.0

    @contextmanager
    def timed(self, step: str) -> Iterator[None]:
        """Count the time inside the block to ``step`` (exclusive: a nested step pauses the outer one)."""
        now = time.perf_counter()
        if self._stack:
            self.times[self._stack[-1]] = self.times.get(self._stack[-1], 0.0) + now - self._since
        self._stack.append(step)
        self._since = now
        try:
            yield
        finally:
            now = time.perf_counter()
            self.times[step] = self.times.get(step, 0.0) + now - self._since
            self._stack.pop()
            self._since = now

    # ----- plan
    def plan(self, rows: Sequence[str]) -> None:
        """What the held-out captures of each data set need for ``rows``: camera counts, labels, semantics."""
        for key in rows:
            s = SOURCES[key]
            need = self.needs.setdefault(s.data, {"cams": set(), "tri": set(), "semantic": False})
            if s.kind == "tri":
                need["tri"].add(s.cams)
            else:
                need["cams"].add(s.cams)
                need["semantic"] |= RUNS[s.run].semantic

    # ----- data
    def dataset(self, key: str) -> DataSet:
        if key in self._data:
            return self._data[key]
        sc = self.opts.scale
        if key == "main":
            given, preset, seed = self.opts.dataset, sc.dataset, self.opts.seed
        else:
            given, preset, seed = self.opts.h36m_dataset, sc.h36m.name, self.opts.seed + 1
            sd.PRESETS[preset] = sc.h36m  # a custom preset, as benchmarks/make_cpm_dataset.py registers its own
        path = Path(given) if given else self.out / "data" / preset
        meta = path / sd.DATASET_TOML
        toml = tomllib.loads(meta.read_text(encoding="utf-8")) if meta.is_file() else {}
        if not toml.get("complete", False):
            if given:
                raise ConfigError(f"{path}: not a complete `semvol synth dataset` folder; finish it or leave out the "
                                  "option to generate one")
            if self.opts.mocap is None:
                raise ConfigError(f"{path} must be generated: give --mocap (a folder of BVH files)")
            plan = sd.plan_dataset(path, self.opts.mocap, preset=preset, seed=seed)
            with self.progress(f"dataset {preset}", plan.total_frames) as advance, tb.single_thread(), \
                    self.timed("data sets"):
                sd.write_dataset(plan, workers=self.opts.workers, advance=advance)
            toml = tomllib.loads(meta.read_text(encoding="utf-8"))
        elif toml.get("preset") != preset:
            log.warning("%s holds the %r preset; the %s scale uses %r", path, toml.get("preset"), sc.name, preset)
        from semvol_cli.io.capture import load_capture

        with load_capture(path / toml["captures"][0]["path"]) as cap:
            n = len(cap.rig)
        self._data[key] = DataSet(key=key, path=path.resolve(), captures=tuple(toml["captures"]), n_cams=n,
                                  identity={"preset": toml.get("preset"), "seed": toml.get("seed"),
                                            "captures": len(toml["captures"])})
        return self._data[key]

    def cams(self, data: str, cams: int | str) -> int:
        n = self.dataset(data).n_cams
        return n if cams == ALL else min(int(cams), n)

    def pairs_config(self, semantic: bool):
        from semvol_cli.training.pairs import PairsConfig

        return PairsConfig(cams=CAMS, starts=self.opts.scale.starts, resolution=self.model.grid,
                           semantic=self.opts.semantic if semantic else "none")

    def pairs(self, data: str, semantic: bool) -> list[Path]:
        """The pair stores of the training captures (and of the validation ones) of ``data``."""
        if (data, semantic) in self._pairs:
            return self._pairs[(data, semantic)]
        from semvol_cli.training.pairs import build_pair_store, find_sources

        ds, sc = self.dataset(data), self.opts.scale
        cfg = self.pairs_config(semantic)
        sources = find_sources(ds.path)
        train = _rotated([s for s in sources if s.split == "train"])[:sc.train_captures]
        val = _in_turn(_interleaved([s for s in sources if s.split != "train"], lambda s: ds.place(s.name)),
                       lambda s: ds.place(s.name), sc.val_captures)
        cache = self.out / "pairs" / f"{data}_{cfg.semantic}"
        cache.mkdir(parents=True, exist_ok=True)
        paths, todo = [], []
        for s in train + val:
            shared = self.opts.pairs / f"{s.name}.zarr" if self.opts.pairs and data == "main" and not semantic \
                else None
            if shared is not None and _pairs_match(shared, cfg):
                paths.append(shared)  # read only
                continue
            own = cache / f"{s.name}.zarr"
            paths.append(own)
            if not _pairs_match(own, cfg):
                todo.append(((s, own), {"config": cfg}))
        if todo:
            log.info("pairs %s/%s: building %d of %d stores in %s", data, cfg.semantic, len(todo), len(paths), cache)
            with self.progress(f"pairs {data} {cfg.semantic}", len(todo)) as advance, self.timed("pairs"):
                tb.run_jobs(build_pair_store, todo, workers=self.opts.workers, advance=advance)
        self._pairs[(data, semantic)] = paths
        return paths

    def test_prep(self, data: str) -> dict[str, dict[str, Any]]:
        """The held-out captures of ``data`` (by store name) and their stores (:func:`tables.prepare_test_capture`)."""
        if data in self._prep:
            return self._prep[data]
        ds = self.dataset(data)
        need = self.needs.get(data, {"cams": set(), "tri": set(), "semantic": False})

        def place(c: dict[str, Any]) -> tuple[str, str]:
            return str(c["split"]), str(c["group"])

        tests = _interleaved([c for c in ds.captures if c["split"] != "train"], place)
        tests = _in_turn(tests, place, self.opts.scale.test_captures)
        pairs = self.pairs_config(bool(need["semantic"])).to_dict()
        labeller = "cpm" if need["semantic"] or need["tri"] else None  # the pairs' labeller (PairsConfig.detector)
        jobs = []
        for c in tests:
            name = c["path"].replace("/", "__")
            jobs.append(((tb.TestCaptureJob(
                capture=ds.path / c["path"], out=self.out / "test" / f"{data}_{pairs['semantic']}" / name,
                cams=tuple(sorted({self.cams(data, k) for k in need["cams"]})),
                triangulate=tuple(sorted({self.cams(data, k) for k in need["tri"]})), pairs=pairs,
                labeller=labeller),), {}))
        with self.progress(f"held-out captures {data}", len(jobs)) as advance, self.timed("held-out captures"):
            made = tb.run_jobs(tb.prepare_test_capture, jobs, workers=self.opts.workers, advance=advance)
        self._prep[data] = {j[0][0].out.name: m | {"capture": j[0][0].capture}
                            for j, m in zip(jobs, made, strict=True)}
        return self._prep[data]

    # ----- runs
    def schedule(self, name: str) -> dict[str, Any]:
        spec, sc = RUNS[name], self.opts.scale
        out: dict[str, Any] = {
            "spec": dataclasses.asdict(spec), "model": self.model.to_dict(),
            "epochs": list(sc.finetune_epochs if spec.init else sc.epochs), "steps_per_epoch": sc.steps_per_epoch,
            "seed": self.opts.seed, "val_max": sc.val_max, "cams": list(CAMS),
            "pairs": self.pairs_config(spec.semantic).to_dict(), "data": self.dataset(spec.data).identity,
            "train_captures": sc.train_captures, "val_captures": sc.val_captures}
        for k in ("branch", "init"):
            if getattr(spec, k):
                out[k] = self.schedule(getattr(spec, k))
        return out

    def run(self, name: str) -> Path:
        """The trained run ``name`` (trained, resumed or reused)."""
        if name in self._runs:
            return self._runs[name]
        from semvol_cli.training.train import CHECKPOINT, MODEL_FILE, TrainOptions, train

        spec, sc = RUNS[name], self.opts.scale
        if name in self.opts.use_runs:
            given = self.opts.use_runs[name]
            if not (given / MODEL_FILE).is_file():
                raise ConfigError(f"--use-run {name}={given}: no {MODEL_FILE} there; give a finished `semvol train` "
                                  "run")
            log.info("run %s: using the run in %s as it is (--use-run)", name, given)
            self._runs[name] = given
            self.run_info[name] = {"given": str(given), "this_call": False}
            return given
        run_dir = self.out / "runs" / name
        marker = run_dir / MARKER
        schedule = json.loads(json.dumps(self.schedule(name), default=str))
        if marker.is_file():
            done = json.loads(marker.read_text(encoding="utf-8"))
            if done.get("schedule") != schedule:
                raise ConfigError(f"{run_dir} was trained with another schedule (scale, epochs, steps, model config "
                                  "or data); delete it to retrain, or use another output folder")
            self._runs[name] = run_dir
            self.run_info[name] = {k: done.get(k) for k in ("steps", "seconds", "finished", "final_mpjpe_mm")} | {
                "this_call": False}
            return run_dir
        extra: dict[str, Any] = {}
        if spec.semantic_only:
            from semvol_cli.volume.semantic import SemanticConfig

            extra["channels"] = tuple(SemanticConfig(form=self.opts.semantic).channel_names())
        if spec.init:
            extra["init_from"] = str(self.run(spec.init) / MODEL_FILE)
        if spec.branch and not (run_dir / CHECKPOINT).exists():
            root = self.run(spec.branch)
            run_dir.mkdir(parents=True, exist_ok=True)
            tmp = run_dir / f".{CHECKPOINT}.partial"
            shutil.copyfile(root / CHECKPOINT, tmp)
            os.replace(tmp, run_dir / CHECKPOINT)
            log.info("run %s continues from the checkpoint of %s", name, spec.branch)
        pairs = self.pairs(spec.data, spec.semantic)
        epochs = sc.finetune_epochs if spec.init else sc.epochs
        options = TrainOptions(phases=spec.phases, epochs=epochs, cams=CAMS, seed=self.opts.seed,
                               device=self.opts.device, steps_per_epoch=sc.steps_per_epoch, val_max=sc.val_max,
                               adversarial=spec.adversarial, **extra)
        t0 = time.perf_counter()
        total = sum(epochs[PHASES.index(p)] for p in spec.phases)
        with self.progress(f"train {name} (epochs)", total) as advance, self.timed("training"):
            res = train(pairs, run_dir, config=self.model, options=options, resume=True,
                        data_info={"data": str(self.dataset(spec.data).path), "paper_tables": name},
                        advance=lambda *_: advance(1))
        seconds = time.perf_counter() - t0
        info = {"steps": res.steps, "seconds": round(seconds, 2), "finished": time.strftime("%Y-%m-%d %H:%M:%S"),
                "final_mpjpe_mm": res.final_mpjpe_mm if math.isfinite(res.final_mpjpe_mm) else None}
        _write_json(marker, {"schedule": schedule} | info)
        log.info("run %s: %d steps in %.0f s, validation MPJPE %s mm", name, res.steps, seconds,
                 info["final_mpjpe_mm"])
        self._runs[name] = run_dir
        self.run_info[name] = info | {"this_call": True}
        return run_dir

    # ----- evaluations
    def evaluation(self, run: str, data: str, cams: int | str) -> tuple[dict[str, Any], dict[str, tuple[str, str]]]:
        """``metrics.json`` of ``run`` on the held-out captures of ``data`` with ``cams`` input cameras, and
        the (split, group) of each result store. Reused while the run's ``model.pt`` is unchanged."""
        from semvol_cli.geometry.fusion import FusionConfig
        from semvol_cli.training.train import MODEL_FILE

        c = self.cams(data, cams)
        if (run, data, c) in self._evals:
            return self._evals[(run, data, c)]
        run_dir = self.run(run)
        ds, prep = self.dataset(data), self.test_prep(data)
        folder = self.out / "evals" / f"{run}__{data}__c{c}"
        st = (run_dir / MODEL_FILE).stat()
        stamp = {"model": str(run_dir / MODEL_FILE), "size": st.st_size, "mtime_ns": st.st_mtime_ns,
                 "captures": sorted(prep), "plots": self.opts.plots,
                 "fusion": FusionConfig().to_dict()}
        done, metrics_path = folder / "done.json", folder / "eval" / "metrics.json"
        results = {name: folder / "results" / f"{name}.zarr" for name in prep}
        if not (done.is_file() and metrics_path.is_file() and json.loads(done.read_text()).get("stamp") == stamp):
            with self.timed("inference and evaluation"):
                t0 = time.perf_counter()
                self._infer_and_evaluate(run_dir, prep, c, results, folder / "eval")
                _write_json(done, {"stamp": stamp, "views": prep[next(iter(prep))].get(f"views_{c}"),
                                   "seconds": round(time.perf_counter() - t0, 2)})
        self._evals[(run, data, c)] = (json.loads(metrics_path.read_text()),
                                       {str(p): ds.place(name) for name, p in results.items()})
        return self._evals[(run, data, c)]

    def _infer_and_evaluate(self, run_dir: Path, prep: dict[str, dict[str, Any]], c: int, results: dict[str, Path],
                            out: Path) -> None:
        """``semvol infer`` of every held-out capture's ``c``-camera PVH, then ``semvol evaluate`` into ``out``."""
        from semvol_cli.evaluation.evaluate import EvaluateOptions, EvaluationInput, evaluate
        from semvol_cli.pipeline.infer import infer_store, load_trained

        loaded = load_trained(run_dir, device=self.opts.device)
        with self.progress(f"infer {run_dir.name}, {c} cams", len(prep)) as advance:
            for name, made in prep.items():
                infer_store(made[f"pvh_{c}"], results[name], loaded=loaded, overwrite=True)
                advance(1)
        inputs = [EvaluationInput(result=results[n], reference_pvh=prep[n][f"ref_{c}"]) for n in prep]
        evaluate(inputs, out, options=EvaluateOptions(plots=self.opts.plots, reference=False), overwrite=True,
                 progress=self.opts.progress)

    # ----- rows
    def row(self, key: str) -> tb.RowResult:
        s = SOURCES[key]
        if s.kind == "tri":
            return self._triangulation_row(key, s)
        metrics, places = self.evaluation(s.run, s.data, s.cams)
        c = self.cams(s.data, s.cams)
        detail = {"run": s.run, "data": s.data, "cams": c, "eval": str(self.out / "evals" / f"{s.run}__{s.data}__c{c}"),
                  "source": s.key}
        if s.kind == "pose":
            contrib = tb.pose_contributions(metrics, places, joints=s.key)
        else:
            contrib = tb.volume_contributions(metrics, places, key=s.key, scale=s.scale)
        vals = tb.cells(contrib)
        return tb.RowResult(key=key, status=tb.OK if vals[tb.MEAN] is not None else "no scored frames", cells=vals,
                            detail=detail | {"captures": len(contrib)})

    def _triangulation_row(self, key: str, s: Source) -> tb.RowResult:
        import numpy as np

        from semvol_cli.geometry.fusion import FusionConfig, fill_gaps, smooth_joints
        from semvol_cli.io.capture import CAPTURE_TOML, read_capture_meta
        from semvol_cli.io.joints_csv import read_joints_csv
        from semvol_cli.pipeline.fuse import ASSUMED_FPS

        ds, prep = self.dataset(s.data), self.test_prep(s.data)
        c = self.cams(s.data, s.cams)
        contrib, cover = [], []
        for name, made in prep.items():
            f_est, est = read_joints_csv(made[f"tri_{c}"])
            if s.key == "smoothed":  # as `semvol infer` smooths the fused joints, scored where triangulated
                fps = read_capture_meta(Path(made["capture"]) / CAPTURE_TOML).fps or ASSUMED_FPS
                est = np.where(np.isfinite(est), smooth_joints(fill_gaps(est), FusionConfig().smooth_s * fps), np.nan)
            f_gt, gt = read_joints_csv(Path(made["capture"]) / "joints3d.csv")
            index = {int(f): i for i, f in enumerate(f_gt)}
            keep = [i for i, f in enumerate(f_est) if int(f) in index]
            split, group = ds.place(name)
            con, info = tb.triangulation_contribution(est[keep], gt[[index[int(f_est[i])] for i in keep]],
                                                      split=split, group=group)
            contrib.append(con)
            cover.append((info["coverage"], con.count))
        vals = tb.cells(contrib)
        total = sum(n for _, n in cover)
        coverage = float(np.average([v for v, _ in cover], weights=[max(n, 1) for _, n in cover])) if cover else None
        return tb.RowResult(key=key, status=tb.OK if vals[tb.MEAN] is not None else "nothing triangulated",
                            cells=vals, detail={"data": s.data, "cams": c, "coverage": coverage, "joints_scored": total,
                                                "captures": len(contrib)})


def _rotated(sources: Sequence[Any]) -> list[Any]:
    """Training captures (``subject``, ``sequence``) ordered so that every sequence comes before a second
    subject of any, the subjects rotating over the sequences: the first N are as many motions as can be."""
    seqs = list(dict.fromkeys(s.sequence for s in sources))
    subjects = sorted({s.subject for s in sources})

    def rank(s: Any) -> tuple[int, int]:
        k = seqs.index(s.sequence)
        return (subjects.index(s.subject) - k) % len(subjects), k

    return sorted(sources, key=rank)


def _interleaved(items: Sequence[Any], place: Callable[[Any], tuple[str, str]]) -> list[Any]:
    """Held-out items (``place``: their split and group) ordered so that taking them in turn alternates
    seen and unseen subjects, group by group (a stable sort: the dataset's order within a cell)."""
    order = {(s, g): i for i, (g, s) in enumerate((g, s) for g in sd.GROUPS for s in ("test_seen", "test_unseen"))}
    return sorted(items, key=lambda it: order.get(place(it), len(order)))


def _pairs_match(path: Path, config: Any) -> bool:
    """Whether ``path`` is a complete pair store of ``config`` (stores are written atomically)."""
    from semvol_cli.io.stores import open_store, semvol_attrs

    if not path.exists():
        return False
    try:
        block = semvol_attrs(open_store(path, stage="pairs"))
    except SemvolError:
        return False
    stored = dict(block.get("pairs") or {})
    stored.setdefault("semantic", "none")
    return stored == config.to_dict()


# ------------------------------------------------------------------------------------ main
def rows_of(tables: Sequence[str]) -> list[str]:
    keys = []
    for t in tb.TABLES:
        if t.key in tables or (t.key == "3b" and "3" in tables):
            keys += [r.key for r in t.rows]
    return keys


def machine() -> dict[str, Any]:
    import torch

    return {"host": platform.node(), "platform": platform.platform(), "processor": platform.processor() or None,
            "cpus": os.cpu_count(), "python": platform.python_version(), "torch": torch.__version__,
            "threads": torch.get_num_threads(),
            "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None}


def run_tables(opts: Options, *, command: str = "") -> dict[str, Any]:
    """Make every row of ``opts.tables`` and write ``tables.md`` and ``tables.json`` in ``opts.out``.

    Returns the ``tables.json`` content.
    """
    import torch

    t0 = time.perf_counter()
    started = time.strftime("%Y-%m-%d %H:%M:%S")
    opts.out.mkdir(parents=True, exist_ok=True)
    threads = torch.get_num_threads()
    if opts.threads:
        torch.set_num_threads(opts.threads)
    try:
        return _run_tables(opts, command, t0, started)
    finally:
        torch.set_num_threads(threads)


def _run_tables(opts: Options, command: str, t0: float, started: str) -> dict[str, Any]:
    bench = Bench(opts)
    keys = rows_of(opts.tables)
    bench.plan(keys)
    results: dict[str, tb.RowResult] = {}
    for key in keys:
        try:
            results[key] = bench.row(key)
        except SemvolError as exc:
            log.error("row %s failed: %s", key, exc)
            results[key] = tb.RowResult(key=key, status=f"failed: {str(exc).splitlines()[0]}")
        r = results[key]
        log.info("%s: %s%s", key, r.status, "" if r.mean is None else f", mean {r.mean:.4g}")
    checks = tb.target_checks(results)
    seconds = time.perf_counter() - t0
    n = bench._data["main"].n_cams if "main" in bench._data else None
    cams = {} if n is None else {ALL: f"{n} (all)"} | {str(c): f"{n} (all)" for c in (*CAMS, 8) if c >= n}
    info = machine()
    sc = opts.scale
    main_set = bench._data["main"].path if "main" in bench._data else "-"
    main_preset = bench._data["main"].identity["preset"] if "main" in bench._data else sc.dataset
    model = sc.model + (f" + {json.dumps(sc.model_overrides)}" if sc.model_overrides else "")
    steps = ", ".join(f"{k} {v:.0f} s" for k, v in bench.times.items()) or "everything reused"
    header = [f"Scale `{sc.name}`: main set `{main_set}` (preset `{main_preset}`), Table 4 set preset "
              f"`{sc.h36m.name}`; model `{model}`; epochs (encoder, gan, lstm) {list(sc.epochs)}, "
              f"{sc.steps_per_epoch or 'all'} steps per epoch, fine-tuning {list(sc.finetune_epochs)}; training "
              f"captures {sc.train_captures or 'all'}, held-out captures scored {sc.test_captures or 'all'}, "
              f"{sc.starts} start views per camera count; semantic channels `{opts.semantic}` (cpm labels).",
              "", f"Command: `{command}`" if command else "",
              f"Machine: {info['host']}, {info['platform']}, {info['cpus']} CPUs, torch {info['torch']} "
              f"({info['threads']} threads), device `{opts.device}`{', ' + info['cuda'] if info['cuda'] else ''}.",
              f"Started {started}; this call took {seconds:.0f} s ({steps})."]
    footer = ["### Runs", "",
              "Training time includes loading the pairs and the validation after every epoch; a branch's steps "
              "include its root's.", "",
              "| Run | Steps | Training time (s) | Validation MPJPE (mm) | Trained |", "|---|---|---|---|---|"]
    for name in RUNS:  # the runs of earlier calls too
        marker = opts.out / "runs" / name / MARKER
        if name not in bench.run_info and marker.is_file():
            done = json.loads(marker.read_text(encoding="utf-8"))
            bench.run_info[name] = {k: done.get(k) for k in ("steps", "seconds", "finished", "final_mpjpe_mm")} | {
                "this_call": False}
    for name, ri in sorted(bench.run_info.items(), key=lambda kv: list(RUNS).index(kv[0])):
        mp = ri.get("final_mpjpe_mm")
        when = "this call" if ri.get("this_call") else ri.get("finished")
        footer.append(f"| {name} | {ri.get('steps')} | {ri.get('seconds')} | {'–' if mp is None else f'{mp:.1f}'} | "
                      f"{when} |")
    md = tb.render_markdown(results, tables=opts.tables, cams=cams, checks=checks, header=header, footer=footer)
    (opts.out / "tables.md").write_text(md, encoding="utf-8")
    out = {"scale": dataclasses.asdict(sc), "tables": list(opts.tables), "command": command, "machine": info,
           "started": started, "seconds": round(seconds, 2),
           "datasets": {k: str(v.path) for k, v in bench._data.items()},
           "times_s": {k: round(v, 2) for k, v in bench.times.items()},
           "rows": {k: r.to_dict() for k, r in results.items()}, "checks": checks, "runs": bench.run_info}
    _write_json(opts.out / "tables.json", out)
    log.info("wrote %s and %s in %.0f s", opts.out / "tables.md", opts.out / "tables.json", seconds)
    return out


def parse_args(argv: Sequence[str] | None = None) -> Options:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="output folder (runs, stores, tables.md, tables.json)")
    ap.add_argument("--scale", choices=sorted(SCALES), default="tiny")
    ap.add_argument("--mocap", type=Path, help="BVH folder for generating the data sets (e.g. ../shared/mocap)")
    ap.add_argument("--tables", default="1,2,3,4", help="comma list of 1, 2, 3, 4")
    ap.add_argument("--dataset", type=Path, help="an existing `semvol synth dataset` folder for Tables 1-3")
    ap.add_argument("--h36m-dataset", type=Path, help="an existing h36m4 dataset folder for Table 4")
    ap.add_argument("--pairs", type=Path, help="read-only folder of occupancy pair stores to reuse when they match")
    ap.add_argument("--semantic", choices=("parts", "dual"), default="parts", help="semantic channels of the pairs")
    ap.add_argument("--workers", type=int, default=1, help="processes for data generation, pairs, held-out captures")
    ap.add_argument("--device", default="auto", choices=("auto", "cpu", "cuda"))
    ap.add_argument("--epochs", help="E,G,L epochs per phase (overrides the scale's)")
    ap.add_argument("--steps-per-epoch", type=int, help="steps per epoch (overrides the scale's; 0: whole epochs)")
    ap.add_argument("--starts", type=int, help="start views per camera count in the pairs (overrides the scale's)")
    ap.add_argument("--threads", type=int, help="torch threads of this process")
    ap.add_argument("--plots", action="store_true", help="write the evaluation plots")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--use-run", action="append", default=[], metavar="NAME=DIR",
                    help="use a finished run for row run NAME instead of training it (e.g. gan=runs/cpu_default)")
    a = ap.parse_args(argv)
    use_runs = {}
    for item in a.use_run:
        name, sep, path = item.partition("=")
        if not sep or name not in RUNS:
            ap.error(f"--use-run {item!r}: give NAME=DIR with NAME one of {', '.join(RUNS)}")
        use_runs[name] = Path(path).resolve()
    scale = SCALES[a.scale]
    changes: dict[str, Any] = {}
    if a.epochs:
        ep = tuple(int(x) for x in a.epochs.split(","))
        changes["epochs"] = ep * 3 if len(ep) == 1 else ep
    if a.starts is not None:
        changes["starts"] = a.starts
    if a.steps_per_epoch is not None:
        changes["steps_per_epoch"] = a.steps_per_epoch or None
    scale = dataclasses.replace(scale, **changes)
    tables = tuple(t.strip() for t in a.tables.split(",") if t.strip())
    bad = [t for t in tables if t not in ("1", "2", "3", "4")]
    if bad:
        ap.error(f"--tables: unknown table(s) {', '.join(bad)}; choose from 1,2,3,4")
    def resolve(p: Path | None) -> Path | None:
        return None if p is None else Path(p).resolve()

    return Options(out=a.out.resolve(), scale=scale, mocap=resolve(a.mocap), tables=tables,
                   dataset=resolve(a.dataset), h36m_dataset=resolve(a.h36m_dataset), pairs=resolve(a.pairs),
                   semantic=a.semantic, workers=a.workers, device=a.device, plots=a.plots, seed=a.seed,
                   threads=a.threads, use_runs=use_runs)


def main(argv: Sequence[str] | None = None) -> int:
    from semvol_cli.cli._common import console, progress_bar, setup_logging

    setup_logging()
    opts = dataclasses.replace(parse_args(argv), progress=progress_bar)
    try:
        run_tables(opts, command=" ".join(["python", *sys.argv]) if argv is None else " ".join(argv))
    except SemvolError as exc:
        console.print(f"error: {exc}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
