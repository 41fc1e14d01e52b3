"""Training pairs for the volumetric network: synthetic capture -> one ``pairs`` store per capture.

For each capture (a ``semvol synth`` folder with ``joints3d.csv``), :func:`build_pair_store`

1. computes the soft mattes of every camera (:func:`~semvol_cli.pipeline.mattes.write_mattes_store`);
2. with semantic channels (``config.semantic`` ``dual`` or ``parts``), labels every camera once
   (:func:`~semvol_cli.pipeline.label.write_label_store` with the labeller ``config.detector``,
   :mod:`semvol_cli.pipeline.labellers`, gated by the mattes);
3. builds the *target* PVH from all cameras (the high camera count hull, centred per frame), with
   the semantic channels of all cameras' labels;
4. builds the *input* PVHs from ``C`` neighbouring views for each ``C`` in ``config.cams`` and
   several start views, on the SAME per-frame grids as the target (``grid_like``), their
   semantic channels from those views' labels only;
5. normalises the ground-truth joints to each frame's grid
   (:func:`~semvol_cli.models.augment.normalize_joints`),

and stores them together. Store layout (format 1, stage ``"pairs"``)::

    NAME.zarr/
      target       (t, c, z, y, x) uint8     target PVH, probability x 255
      inputs       (v, t, c, z, y, x) uint8  one input PVH per variant (cams, start view), same grids
      joints       (t, 26, 3) float32        ground truth in normalised grid coordinates (NaN: unknown)
      joints_world (t, 26, 3) float64        the same in world metres
      origin       (t, 3) float64            world centre of voxel [0, 0, 0] (NaN where absent)
      present      (t,) bool                 the target found the subject
      frame_index  (t,) int64
      attrs["semvol"]: stage "pairs", variants [{cams, start, views}], cameras (target views),
                       voxel_size_m, grid_size_m, grid_shape, channel_names, pairs (config),
                       pvh {combine, outside, table_step, semantic {form, combine, ...},
                       labels {detector, ...} (semantic forms only)}, capture, split, subject,
                       sequence, fps

The ``pvh`` block is what ``semvol train`` records in the run (``config.json``, ``model.pt``) and
``semvol infer`` builds its PVH with.

:func:`build_pairs` does this for a ``semvol synth dataset`` folder (with its ``dataset.toml``
split) or a list of capture folders, into a cache folder: a store under its final name is
complete (stores are written atomically), so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import hashlib
import logging
import shutil
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from semvol_cli.detectors import cpm
from semvol_cli.errors import CaptureError, ConfigError, StoreError
from semvol_cli.imaging.mattes import MatteConfig
from semvol_cli.io.capture import load_capture
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.stores import create_store, open_store, open_typed, recorded_path, stored_block
from semvol_cli.models.augment import normalize_joints
from semvol_cli.pipeline.jobs import run_jobs
from semvol_cli.pipeline.label import write_label_store
from semvol_cli.pipeline.labellers import check_labeller, make_labeller
from semvol_cli.pipeline.mattes import write_mattes_store
from semvol_cli.pipeline.pvh import PVHStoreConfig, build_pvh_store
from semvol_cli.volume.grid import GridConfig
from semvol_cli.volume.pvh import PVHConfig
from semvol_cli.volume.semantic import SemanticCombine, SemanticConfig, SemanticForm

__all__ = ["PAIRS_STAGE", "PairSource", "PairsConfig", "build_pair_store", "build_pairs", "find_sources"]

log = logging.getLogger(__name__)

PAIRS_STAGE = "pairs"


@dataclass(frozen=True, kw_only=True)
class PairsConfig:
    """What the pair stores hold.

    Parameters
    ----------
    cams : tuple of int
        Camera counts of the input PVHs (2 and 4: the paper's 2 -> 8 and 4 -> 8 models).
        Counts not below the rig's camera count are skipped.
    starts : int
        Start views per camera count, evenly spaced around the ring (capped at the camera count).
    size_m, resolution : float, int
        The per-frame cube: edge in metres and voxels per edge (the network's ``grid``).
    combine, outside : str
        PVH options (``docs/pvh.md``).
    semantic : str
        Semantic channels after ``occupancy``: ``none`` (default), ``dual`` (one joint-label
        channel) or ``parts`` (one channel per joint group of
        :data:`~semvol_cli.joints.JOINT_GROUPS`) (``docs/pvh.md``, "Semantic channels").
    semantic_combine : str
        How the views' semantic evidence combines: ``mean`` (default) or ``product``.
    detector : str
        Labeller of the semantic forms (:mod:`semvol_cli.pipeline.labellers`): ``cpm`` (default,
        the packaged weights) or ``truth`` (the synthetic capture's 2D ground truth, an upper bound).
    """

    cams: tuple[int, ...] = (2, 4)
    starts: int = 4
    size_m: float = 2.2
    resolution: int = 32
    combine: str = "product"
    outside: str = "empty"
    semantic: str = "none"
    semantic_combine: str = "mean"
    detector: str = "cpm"

    def __post_init__(self) -> None:
        object.__setattr__(self, "cams", tuple(int(c) for c in self.cams))
        if not self.cams or min(self.cams) < 1:
            raise ConfigError(f"pairs: --cams needs camera counts >= 1, got {list(self.cams)}")
        if self.starts < 1:
            raise ConfigError(f"pairs: starts must be >= 1, got {self.starts}")
        for flag, name, kind in (("--semantic", "semantic", SemanticForm),
                                 ("--semantic-combine", "semantic_combine", SemanticCombine)):
            try:
                object.__setattr__(self, name, kind(getattr(self, name)).value)
            except ValueError:
                raise ConfigError(f"{flag} {getattr(self, name)!r}: choose {'|'.join(k.value for k in kind)}") from None
        check_labeller(self.detector)

    def semantic_config(self) -> SemanticConfig:
        """The :class:`~semvol_cli.volume.semantic.SemanticConfig` of the PVHs."""
        return SemanticConfig(form=self.semantic, combine=self.semantic_combine)

    def to_dict(self) -> dict[str, Any]:
        """The options that make a pair store (``semantic_combine`` and ``detector`` only with
        semantic channels: they change nothing without)."""
        d: dict[str, Any] = {"cams": list(self.cams), "starts": self.starts, "size_m": self.size_m,
                             "resolution": self.resolution, "combine": self.combine, "outside": self.outside,
                             "semantic": self.semantic}
        if self.semantic != "none":
            d |= {"semantic_combine": self.semantic_combine, "detector": self.detector}
        return d


@dataclass(frozen=True, kw_only=True)
class PairSource:
    """One capture to turn into a pair store: its folder, store name and split."""

    capture: Path
    name: str
    split: str = "train"
    subject: str | None = None
    sequence: str | None = None


@dataclass(frozen=True, kw_only=True)
class PairStores:
    """Result of :func:`build_pairs`: the stores, and how many were built and reused."""

    stores: tuple[Path, ...]
    built: int
    reused: int
    splits: dict[str, list[Path]] = field(default_factory=dict)


def find_sources(data: Path | Sequence[Path]) -> list[PairSource]:
    """The captures of a dataset folder (its ``dataset.toml`` split) or of a list of capture folders.

    A capture folder (with ``calibration.toml``) given alone is one training source; a folder
    without ``dataset.toml`` whose sub-folders are captures gives each of them (split ``train``).
    """
    paths = [Path(data)] if isinstance(data, (str, Path)) else [Path(p) for p in data]
    out: list[PairSource] = []
    for p in paths:
        meta = p / "dataset.toml"
        if meta.is_file():
            toml = tomllib.loads(meta.read_text(encoding="utf-8"))
            if not toml.get("complete", False):
                raise CaptureError(f"{meta} says the dataset is incomplete; finish it with `semvol synth dataset`")
            for c in toml.get("captures", []):
                out.append(PairSource(capture=p / c["path"], name=str(c["path"]).replace("/", "__"),
                                      split=str(c.get("split", "train")), subject=c.get("subject"),
                                      sequence=c.get("sequence")))
        elif (p / "calibration.toml").is_file():
            out.append(PairSource(capture=p, name=p.name))
        elif p.is_dir() and any((q / "calibration.toml").is_file() for q in p.iterdir() if q.is_dir()):
            out.extend(PairSource(capture=q, name=q.name) for q in sorted(p.iterdir())
                       if (q / "calibration.toml").is_file())
        else:
            raise CaptureError(f"{p} is neither a `semvol synth dataset` folder (dataset.toml) nor a capture "
                               "folder (calibration.toml); give one of those")
    names = [s.name for s in out]
    if len(set(names)) != len(names):
        raise ConfigError("pairs: two captures have the same folder name; give captures with distinct names")
    for s in out:
        if not (s.capture / "joints3d.csv").is_file():
            raise CaptureError(f"{s.capture} has no joints3d.csv (ground truth); training needs synthetic "
                               "captures from `semvol synth`")
    return out


def _quantize(v: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(v * 255.0), 0, 255).astype(np.uint8)


#: float32 bytes of PVH volumes quantised at once when copying into a pair store
COPY_BYTES = 1 << 26


def _copy_quantized(src, dst, prefix: tuple[int, ...] = ()) -> None:
    """``dst[prefix + (t,)] = quantize(src[t])`` for every frame ``t``, a bounded block at a time."""
    t = src.shape[0]
    per_frame = max(1, int(np.prod(src.shape[1:])) * 4)
    step = max(1, COPY_BYTES // per_frame)
    for b0 in range(0, t, step):
        b1 = min(t, b0 + step)
        dst[prefix + (slice(b0, b1),)] = _quantize(np.asarray(src[b0:b1]))


def variant_views(rig, config: PairsConfig) -> list[dict[str, Any]]:
    """Input variants ``[{cams, start, views}]`` of a rig: ``starts`` start views per camera count."""
    n = len(rig)
    order = [rig.names[i] for i in rig.ring_order()]
    out = []
    for c in config.cams:
        if c >= n:
            log.warning("pairs: --cams %d is not fewer than the rig's %d cameras; skipped", c, n)
            continue
        k = min(config.starts, n)
        for s in sorted({round(i * n / k) % n for i in range(k)}):
            start = order[s]
            out.append({"cams": c, "start": start, "views": list(rig.neighbours(c, start).names)})
    if not out:
        raise ConfigError(f"pairs: no camera count in {list(config.cams)} is below the rig's {n} cameras")
    return out


def build_pair_store(source: PairSource, out: Path, *, config: PairsConfig, work: Path | None = None,
                     advance: Callable[[int], None] | None = None) -> Path:
    """Build the pair store of one capture (module notes), atomically.

    Parameters
    ----------
    source : PairSource
    out : Path
        The store to write (replaced if it exists).
    config : PairsConfig
    work : Path, optional
        Folder for the intermediate mattes, labels and PVH stores (beside ``out`` by default;
        removed after).
    advance : callable, optional
        Called with 1 per PVH built.
    """
    out = Path(out)
    work = Path(work) if work else out.with_name(f".{out.name}.work")
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    try:
        grid = GridConfig(size_m=config.size_m, resolution=config.resolution)
        pvh_cfg = PVHConfig(combine=config.combine, outside=config.outside)
        semantic = config.semantic_config()
        labels_path, labeller = None, None
        with load_capture(source.capture) as cap:
            rig = cap.rig
            fps = cap.fps
            write_mattes_store(cap, work / "mattes.zarr", config=MatteConfig())
            if semantic.form is not SemanticForm.NONE:
                labels_path = work / "labels.zarr"
                labeller = make_labeller(config.detector, capture_root=source.capture)
                write_label_store(cap, work / "mattes.zarr", labels_path, backend=labeller)
        pvh_info: dict[str, Any] = pvh_cfg.to_dict() | {"semantic": semantic.to_dict()}
        if labeller is not None:
            pvh_info["labels"] = {"detector": config.detector} | labeller.describe()
        pvh_opts = {"grid_config": grid, "pvh_config": pvh_cfg, "labels_path": labels_path, "semantic": semantic}
        target_path = work / "target.zarr"
        build_pvh_store(rig, work / "mattes.zarr", target_path, PVHStoreConfig(views=rig.names, **pvh_opts),
                        capture_path=str(source.capture))
        if advance:
            advance(1)
        variants = variant_views(rig, config)
        tgt, tb = open_typed(target_path, "pvh")
        frames = np.asarray(tgt["frame_index"][:])
        origin = np.asarray(tgt["origin"][:])
        present = np.asarray(tgt["present"][:])
        gt_frames, gt = read_joints_csv(source.capture / "joints3d.csv")
        lookup = {int(f): i for i, f in enumerate(gt_frames)}
        missing = [int(f) for f in frames if int(f) not in lookup]
        if missing:
            raise CaptureError(f"{source.capture / 'joints3d.csv'} has no row for frame(s) {missing[:5]}; "
                               "regenerate the capture")
        world = gt[[lookup[int(f)] for f in frames]]
        norm = normalize_joints(torch.from_numpy(world), torch.from_numpy(origin), grid.voxel_size,
                                grid.resolution).numpy().astype(np.float32)
        norm[~present] = np.nan
        t, g = len(frames), grid.resolution
        nch = len(tb.channel_names)
        attrs = {"variants": variants, "cameras": list(rig.names), "voxel_size_m": grid.voxel_size,
                 "grid_size_m": grid.size_m, "grid_shape": list(grid.shape), "channel_names": list(tb.channel_names),
                 "pairs": config.to_dict(), "pvh": pvh_info, "capture": recorded_path(source.capture),
                 "split": source.split, "subject": source.subject, "sequence": source.sequence, "fps": fps,
                 "encoding": "volumes uint8 probability x 255; joints normalised: (p - centre) / (size / 2)"}
        with create_store(out, stage=PAIRS_STAGE, overwrite=True, attrs=attrs) as grp:
            target = grp.create_array("target", shape=(t, nch, g, g, g), chunks=(1, nch, g, g, g), dtype="uint8",
                                      fill_value=0, dimension_names=("t", "c", "z", "y", "x"))
            _copy_quantized(tgt["pvh"], target)
            inputs = grp.create_array("inputs", shape=(len(variants), t, nch, g, g, g),
                                      chunks=(1, 1, nch, g, g, g), dtype="uint8", fill_value=0,
                                      dimension_names=("v", "t", "c", "z", "y", "x"))
            for vi, var in enumerate(variants):
                p = work / f"input_{vi}.zarr"
                build_pvh_store(rig, work / "mattes.zarr", p,
                                PVHStoreConfig(views=var["views"], grid_like=target_path, **pvh_opts),
                                capture_path=str(source.capture))
                _copy_quantized(open_store(p, stage="pvh")["pvh"], inputs, (vi,))
                shutil.rmtree(p)
                if advance:
                    advance(1)
            for name, data, dims in (("joints", norm, ("t", "joint", "xyz")),
                                     ("joints_world", world, ("t", "joint", "xyz")),
                                     ("origin", origin, ("t", "xyz")), ("present", present, ("t",)),
                                     ("frame_index", frames, ("t",))):
                grp.create_array(name, shape=data.shape, chunks=data.shape if t else (1,) * data.ndim,
                                 dtype=data.dtype, dimension_names=dims)[:] = data
    finally:
        shutil.rmtree(work, ignore_errors=True)
    log.info("wrote pairs %s: %d frames (%d with a subject), %d input variants, channels %s", out, t,
             int(present.sum()), len(variants), ", ".join(tb.channel_names))
    return out


def _stored_options(options: dict[str, Any]) -> dict[str, Any]:
    """The ``pairs`` options a store records (:attr:`~semvol_cli.io.schema.PairsMeta.pairs`) as asked today;
    stores from before the semantic options have none."""
    stored = dict(options)
    stored.setdefault("semantic", "none")
    return stored


def _unfinished_pairs(path: Path) -> bool:
    """Whether ``path`` is a pair store whose build did not finish (its ``complete`` flag unset)."""
    block = stored_block(path)
    return block is not None and block.get("stage") == PAIRS_STAGE and not block.get("complete", False)


def _reusable(path: Path, config: PairsConfig) -> bool:
    if not path.exists():
        return False
    try:
        block = open_typed(path, PAIRS_STAGE)[1]
    except StoreError as exc:
        if _unfinished_pairs(path):
            return False  # an interrupted build of this very store: build it again
        raise StoreError(f"{path} is not a finished pair store ({exc}); semvol will not replace it: move it or "
                         "use another --pairs folder") from None
    stored, wanted = _stored_options(block.pairs), config.to_dict()
    if stored != wanted:
        diff = ", ".join(f"{k} {stored.get(k, '-')} (asked: {wanted.get(k, '-')})"
                         for k in sorted(stored.keys() | wanted.keys()) if stored.get(k) != wanted.get(k))
        raise StoreError(f"{path} holds pairs of other options: {diff}; use another --pairs folder or delete it")
    made_with = (block.pvh.get("labels") or {}).get("sha256")
    if made_with and config.semantic != "none" and config.detector == "cpm":
        weights = cpm.DEFAULT_WEIGHTS  # read at call time: the packaged weights' path
        now = hashlib.sha256(weights.read_bytes()).hexdigest() if weights.is_file() else None
        if now is not None and now != made_with:
            raise StoreError(f"{path} holds pairs labelled by other cpm weights (sha256 {made_with[:12]}, the "
                             f"packaged ones are {now[:12]}); use another --pairs folder or delete it")
        labels = block.pvh.get("labels") or {}
        # stores of a semvol before the flip test and the decoders were labelled without them
        made = labels.get("flip_test", False), labels.get("decoder", "parabola")
        if made != (cpm.DEFAULT_FLIP_TEST, cpm.DEFAULT_DECODER):
            raise StoreError(f"{path} holds pairs labelled by the cpm with flip_test={made[0]}, decoder={made[1]} "
                             f"(the cpm now runs flip_test={cpm.DEFAULT_FLIP_TEST}, decoder={cpm.DEFAULT_DECODER}); "
                             "use another --pairs folder or delete it")
    return True


def build_pairs(data: Path | Sequence[Path], out_dir: Path, *, config: PairsConfig,
                advance: Callable[[int], None] | None = None, workers: int = 1) -> PairStores:
    """Build (or reuse) the pair store of every capture of ``data`` under ``out_dir``.

    Parameters
    ----------
    data : Path or sequence of Path
        A ``semvol synth dataset`` folder, a capture folder, a folder of captures, or a list of them.
    out_dir : Path
        Cache folder: ``out_dir/<name>.zarr`` per capture (``<subject>__<sequence>`` in a dataset).
    config : PairsConfig
    advance : callable, optional
        Called with 1 per capture done (built or reused).
    workers : int
        Captures built at once, each in its own process on one thread (1: in this process).

    Returns
    -------
    PairStores
    """
    if workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    sources = find_sources(data)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stores, todo = [], []
    splits: dict[str, list[Path]] = {}
    for s in sources:
        path = out_dir / f"{s.name}.zarr"
        if _reusable(path, config):
            if advance:
                advance(1)
        else:
            todo.append(((s, path), {"config": config}))
        stores.append(path)
        splits.setdefault(s.split, []).append(path)
    if todo:
        log.info("pairs in %s: building %d of %d stores in %d process(es)", out_dir, len(todo), len(stores),
                 min(workers, len(todo)))
        if workers > 1:
            run_jobs(build_pair_store, todo, workers=workers, advance=advance)
        else:  # in this process, with its own thread settings
            for args, kwargs in todo:
                build_pair_store(*args, **kwargs)
                if advance:
                    advance(1)
    built, reused = len(todo), len(stores) - len(todo)
    log.info("pairs in %s: %d built, %d reused", out_dir, built, reused)
    return PairStores(stores=tuple(stores), built=built, reused=reused, splits=splits)
