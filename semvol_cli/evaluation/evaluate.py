"""The ``evaluate`` stage: result stores (`semvol infer`) + ground truth -> metrics, tables and plots.

For each result store:

* **Ground truth** is the capture the store was made from — the ``capture`` recorded in its
  attributes (copied from its PVH store), else in its source PVH store — or the capture given
  with ``--truth``. The capture must hold ``joints3d.csv`` (CONTRACT §3) with a row for every
  frame of the store; ``ground_truth/occupancy.zarr`` (synthetic captures) adds the IoU.
* **Pose**: MPJPE, PA-MPJPE and PCK (:mod:`semvol_cli.metrics.pose`) of ``joints`` (the final
  ones: fused with the 2D detections, :mod:`semvol_cli.pipeline.fuse`), ``joints_lstm`` (the
  network's after the LSTM; ``joints`` in a store made before the fusion) and ``joints_raw``
  over the frames where the store found the subject (``present``); frames without a subject
  are counted, not scored.
* **Volume MSE** of the refined occupancy (channel 0) against a *reference*: the all-camera PVH
  on the same per-frame grids, given (``reference_pvh``) or built from the capture with all its
  cameras (:func:`~semvol_cli.pipeline.pvh.build_pvh_store` with the store's grids and PVH
  options). The input PVH (the store's ``source_pvh`` when it still exists, else rebuilt with
  the store's cameras from the mattes made for the reference) is scored the same way, for
  comparison.
* **IoU** of the refined occupancy (``>= 0.5``) against the true occupancy resampled onto each
  frame's grid (:func:`~semvol_cli.metrics.volume.resample_volume`, trilinear by default) and
  taken at 0.5.

Output folder (written under ``.OUT.partial`` and renamed when complete)::

    OUT/
      metrics.json                 everything: inputs, options, per store per frame / per joint /
                                   overall for joints, joints_lstm and joints_raw, volume metrics, pooled totals
      summary.md                   Markdown tables: one row per store + all frames pooled
      <store>/per_frame_error.png  MPJPE per frame (joints and joints_raw)
      <store>/per_joint_error.png  MPJPE per joint
      <store>/volumes_f<frame>.png input PVH / refined / truth (/ reference) MIPs, front and side
      <store>/joints_f<frame>_<camera>.png
                                   true and estimated joints reprojected on the camera image
      <store>/reference_pvh.zarr   the built reference (only with keep_reference)

This module reads the stores and the ground truth, builds the references and computes the
metrics; :mod:`semvol_cli.evaluation.evaluate_report` writes ``summary.md`` and the plots.
docs/evaluation.md describes the metrics and files.
"""

from __future__ import annotations

import logging
import math
import shutil
import time
from collections.abc import Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli import __version__
from semvol_cli.errors import ConfigError, StoreError, check_distinct, frame_list
from semvol_cli.evaluation.evaluate_inputs import (
    Truth,
    Volumes,
    build_pvhs,
    check_same_grids,
    find_truth,
    load_capture_or_skip,
)
from semvol_cli.evaluation.evaluate_report import Progress, summary_markdown, write_plots, write_report
from semvol_cli.io.atomic import atomic_dir
from semvol_cli.io.schema import ResultMeta
from semvol_cli.io.stores import check_output_path, lstm_joints_name, open_typed
from semvol_cli.joints import JOINT_NAMES
from semvol_cli.metrics.pose import DEFAULT_PCK_MM, PoseSummary, summarize_pose
from semvol_cli.metrics.volume import ResampleMethod, iou, resample_volume, volume_mse
from semvol_cli.progress import no_progress

__all__ = ["EvaluateOptions", "EvaluationInput", "EvaluationResult", "evaluate", "pair_inputs", "unique_names"]

log = logging.getLogger(__name__)

RESULT_ARRAYS = ("volume", "joints", "joints_raw", "origin", "present", "frame_index")
#: frames rendered when none are chosen
DEFAULT_RENDERS = 3


@dataclass(frozen=True, kw_only=True)
class EvaluateOptions:
    """Options of :func:`evaluate`.

    Parameters
    ----------
    thresholds_mm : tuple of float
        PCK thresholds in millimetres.
    reference : bool or None
        Build the all-camera reference PVH from the capture when no reference store is given:
        True (the capture must allow it), False (no volume MSE without a given reference), None
        (when the capture has a calibration and frames; the default).
    resample : ResampleMethod
        Sampling of the true occupancy onto the result grids.
    iou_threshold : float
        Occupancy threshold of the refined volume (and of the truth's voxel fractions).
    frames : tuple of int or range, optional
        Take frames (``frame_index`` values) to render: every listed frame must be in each store;
        a range renders each store's frames that lie in it (at least one must). By default three
        spread over the frames with a subject.
    camera : str, optional
        Camera for the joint reprojection (default: the store's first input camera).
    plots : bool
        Write the PNG plots.
    keep_reference : bool
        Keep a built reference PVH in the output (``<store>/reference_pvh.zarr``) for reuse
        with ``--reference-pvh``.
    """

    thresholds_mm: tuple[float, ...] = DEFAULT_PCK_MM
    reference: bool | None = None
    resample: ResampleMethod = ResampleMethod.TRILINEAR
    iou_threshold: float = 0.5
    frames: tuple[int, ...] | range | None = None
    camera: str | None = None
    plots: bool = True
    keep_reference: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "resample", ResampleMethod(self.resample))
        if not self.thresholds_mm or any(not (t > 0 and math.isfinite(t)) for t in self.thresholds_mm):
            raise ConfigError(f"--pck {list(self.thresholds_mm)}: give positive thresholds in mm, e.g. 50,100,150")
        if not 0.0 < self.iou_threshold <= 1.0:
            raise ConfigError(f"IoU threshold {self.iou_threshold} must lie in (0, 1]")

    def to_dict(self) -> dict[str, Any]:
        frames: str | list[int] | None = None  # a range as "START:STOP:STEP"
        if isinstance(self.frames, range):
            frames = _range_text(self.frames)
        elif self.frames is not None:
            frames = list(self.frames)
        return {"thresholds_mm": list(self.thresholds_mm), "reference": self.reference,
                "resample": self.resample.value, "iou_threshold": self.iou_threshold,
                "frames": frames, "camera": self.camera,
                "plots": self.plots, "keep_reference": self.keep_reference}


@dataclass(frozen=True, kw_only=True)
class EvaluationInput:
    """One store to evaluate, with its ground truth and reference (None: found / built)."""

    result: Path
    truth: Path | None = None
    reference_pvh: Path | None = None


@dataclass(frozen=True, kw_only=True)
class EvaluationResult:
    """What :func:`evaluate` wrote."""

    path: Path
    metrics: dict[str, Any]
    written: tuple[Path, ...] = field(default_factory=tuple)


# ------------------------------------------------------------------------------ input pairing
def _assign(values: Sequence[str], results: Sequence[Path], option: str) -> list[Path | None]:
    """Spread ``--truth``/``--reference-pvh`` values over the stores (module notes of pair_inputs)."""
    n = len(results)
    if not values:
        return [None] * n
    keys = {Path(r).resolve(): i for i, r in enumerate(results)}
    mapped: dict[int, Path] = {}
    plain: list[Path] = []
    for v in values:
        left, sep, right = v.partition("=")
        idx = keys.get(Path(left).resolve()) if sep and left else None
        if sep and idx is None and not Path(v).exists():
            raise ConfigError(f"{option} {v}: {left or '(nothing)'} is not one of the stores given "
                              f"({', '.join(str(r) for r in results)}); give STORE=PATH with one of them")
        if idx is not None:
            if idx in mapped:
                raise ConfigError(f"{option} names {left} twice; give one {option} per store")
            mapped[idx] = Path(right)
        else:
            plain.append(Path(v))
    if mapped and plain:
        raise ConfigError(f"{option}: give every value as STORE=PATH or none of them (got {', '.join(values)})")
    if mapped:
        return [mapped.get(i) for i in range(n)]
    if len(plain) == 1:
        return [plain[0]] * n
    if len(plain) == n:
        return list(plain)
    raise ConfigError(f"{option} given {len(plain)} times for {n} stores: give one for all, one per store in "
                      f"order, or STORE=PATH pairs")


def pair_inputs(results: Sequence[Path], *, truths: Sequence[str] = (), references: Sequence[str] = (),
                ) -> list[EvaluationInput]:
    """Match ``--truth`` captures and ``--reference-pvh`` stores to result stores.

    Each option may be absent (truth: the capture recorded in the store; reference: built),
    given once (for every store), given once per store (in the order of the stores), or given
    as ``STORE=PATH`` pairs (stores not named keep the default).
    """
    if not results:
        raise ConfigError("give at least one result store (from `semvol infer`)")
    check_distinct(results, what="result store")
    t = _assign(truths, results, "--truth")
    r = _assign(references, results, "--reference-pvh")
    return [EvaluationInput(result=Path(res), truth=t[i], reference_pvh=r[i]) for i, res in enumerate(results)]


# --------------------------------------------------------------------------------- helpers
def _clean(obj: Any) -> Any:
    """JSON-ready: NaN/inf -> None, numpy scalars -> Python, Paths -> str."""
    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(float(obj)) else None
    if isinstance(obj, Path):
        return str(obj)
    return obj


def _mean(values: Sequence[float] | np.ndarray) -> float:
    v = np.asarray(values, dtype=np.float64)
    v = v[np.isfinite(v)]
    return float(v.mean()) if v.size else math.nan


def _range_text(frames: range) -> str:
    return f"{frames.start}:{frames.stop}:{frames.step}"


# ---------------------------------------------------------------------------------- one store
@dataclass(kw_only=True)
class _StoreEval:
    name: str
    record: dict[str, Any]
    pose: dict[str, PoseSummary]
    volume_errors: dict[str, np.ndarray]  # per scored frame: "mse", "iou"
    written: list[Path]


def _choose_render_frames(result: Volumes, scored: np.ndarray, options: EvaluateOptions, store: Path) -> list[int]:
    if isinstance(options.frames, range):
        inside = [int(f) for f in result.frames if int(f) in options.frames]
        if not inside:
            raise ConfigError(f"--frames {_range_text(options.frames)}: {store} holds none of these frames (it holds "
                              f"{frame_list(result.frames)})")
        return inside
    if options.frames is not None:
        missing = [f for f in options.frames if f not in result.index]
        if missing:
            raise ConfigError(f"--frames {','.join(map(str, missing))}: {store} has no such frame (it holds "
                              f"{frame_list(result.frames)})")
        return list(options.frames)
    pool = result.frames[scored] if scored.any() else result.frames
    if not len(pool):
        return []
    idx = np.unique(np.round(np.linspace(0, len(pool) - 1, min(DEFAULT_RENDERS, len(pool)))).astype(int))
    return [int(pool[i]) for i in idx]


def _score_volumes(name: str, result: Volumes, occ: Volumes | None, reference: Volumes | None,
                   source_pvh: Volumes | None, render: Sequence[int], options: EvaluateOptions, progress: Progress,
                   ) -> tuple[dict[str, np.ndarray], dict[int, np.ndarray]]:
    """Per frame of the result: volume MSE and IoU of the refined and input volumes, IoU of the reference;
    the resampled truth of the rendered frames."""
    per: dict[str, np.ndarray] = {k: np.full(len(result.frames), np.nan) for k in
                                  ("mse", "iou", "input_mse", "input_iou", "reference_iou")}
    truth_vols: dict[int, np.ndarray] = {}
    with progress(f"volumes {name}", len(result.frames)) as advance:
        for t, f in enumerate(result.frames):
            f = int(f)
            grid = result.grid(f)
            if grid is None:
                advance(1)
                continue
            vol = result.read(f)
            true = None
            if occ is not None and occ.grid(f) is not None:
                true = resample_volume(occ.read(f), occ.grid(f), grid, method=options.resample)
                per["iou"][t] = iou(vol, true, threshold=options.iou_threshold)
                if f in render:
                    truth_vols[f] = true
            ref = reference.read(f) if reference is not None and reference.grid(f) is not None else None
            if ref is not None:
                per["mse"][t] = volume_mse(vol, ref)
                if true is not None:
                    per["reference_iou"][t] = iou(ref, true, threshold=options.iou_threshold)
            if source_pvh is not None and source_pvh.grid(f) is not None:
                inp_vol = source_pvh.read(f)
                if ref is not None:
                    per["input_mse"][t] = volume_mse(inp_vol, ref)
                if true is not None:
                    per["input_iou"][t] = iou(inp_vol, true, threshold=options.iou_threshold)
            advance(1)
    return per, truth_vols


@dataclass(kw_only=True)
class _Scoring:
    """One result store being scored: what it holds, its truth, and the volumes it is compared with."""

    store: Path
    block: ResultMeta
    result: Volumes
    truth: Truth
    estimates: dict[str, np.ndarray]
    scored: np.ndarray  # per frame: a subject and a truth
    pose: dict[str, PoseSummary]
    occ: Volumes | None = None
    reference: Volumes | None = None
    ref_source: str | None = None  # "given", "built" or None
    source_pvh: Volumes | None = None


def _read_result(inp: EvaluationInput, options: EvaluateOptions) -> _Scoring:
    """Open the result store and its truth, and score its joints."""
    store = inp.result
    g, block = open_typed(store, "result")
    missing = [a for a in RESULT_ARRAYS if a not in g]
    if missing:
        raise StoreError(f"{store} lacks array(s) {', '.join(missing)}; rerun `semvol infer`")
    result = Volumes(store, "result", "volume")
    frames = result.frames
    truth = find_truth(store, block, frames, inp.truth)
    est = {"joints": np.asarray(g["joints"][:]), "joints_raw": np.asarray(g["joints_raw"][:]),
           "joints_lstm": np.asarray(g[lstm_joints_name(g)][:])}
    has_truth = np.isfinite(truth.joints).all(axis=-1).any(axis=-1) if len(frames) else np.zeros(0, bool)
    scored = result.present & has_truth
    pose = {k: summarize_pose(v[scored], truth.joints[scored], thresholds_mm=options.thresholds_mm)
            for k, v in est.items()}
    log.info("read %s (%d frames, %d with a subject) and %s", store, len(frames), int(result.present.sum()),
             truth.joints_csv)
    return _Scoring(store=store, block=block, result=result, truth=truth, estimates=est, scored=scored, pose=pose)


def _open_occupancy(s: _Scoring) -> None:
    """The true occupancy of the capture, when it has one."""
    if s.truth.occupancy is not None:
        s.occ = Volumes(s.truth.occupancy, "occupancy", "occupancy")
        s.occ.require(s.result.frames, s.store, "regenerate the capture or pass --truth with the store's capture")


def _open_pvhs(s: _Scoring, inp: EvaluationInput) -> None:
    """The given reference PVH (checked), and the result's source PVH where it is still usable."""
    frames, store = s.result.frames, s.store
    if inp.reference_pvh is not None:
        s.reference = Volumes(Path(inp.reference_pvh), "pvh", "pvh")
        fix = "build the reference with `semvol build-pvh --grid-like` on the result's PVH store"
        s.reference.require(frames, store, fix)
        check_same_grids(s.reference, s.result, store, fix)
        s.ref_source = "given"
    src = s.block.source_pvh
    if src and Path(src).exists():
        try:
            s.source_pvh = Volumes(Path(src), "pvh", "pvh")
            s.source_pvh.require(frames, store, "")
            check_same_grids(s.source_pvh, s.result, store, "")
        except StoreError as exc:
            log.warning("%s: its source PVH is not usable (%s)", store, str(exc).splitlines()[0])
            s.source_pvh = None


def _score_with_capture(s: _Scoring, name: str, store_dir: Path, work: Path, options: EvaluateOptions,
                        progress: Progress) -> tuple[dict[str, np.ndarray], list[Path]]:
    """Build the missing reference and input PVHs from the capture, score the volumes and write the plots.

    Returns
    -------
    sel : dict of str to ndarray
        The per-frame volume errors of the scored frames.
    written : list of Path
        The plot files.
    """
    want_ref = s.reference is None and options.reference is not False
    want_input = s.source_pvh is None and want_ref  # from the reference's mattes, at little extra cost
    with ExitStack() as stack:
        cap = None
        if want_ref or want_input or options.plots:
            skipped = [w for w, on in (("the reference PVH", want_ref), ("the input PVH", want_input),
                                       ("the joint reprojection", options.plots)) if on]
            cap = load_capture_or_skip(s.truth.capture, required=s.reference is None and options.reference is True,
                                       what=", ".join(skipped))
            if cap is not None:
                stack.callback(cap.close)
        render = _choose_render_frames(s.result, s.scored, options, s.store) if options.plots else []
        cam_name = _choose_camera(cap, s.block, options) if options.plots else None
        built_ref = store_dir / "reference_pvh.zarr"
        built_input = work / f"{name}_input_pvh.zarr"
        if cap is not None and (want_ref or want_input):
            build_pvhs(cap, s.result, work, built_ref if want_ref else None, built_input if want_input else None,
                       progress)
            if want_ref and built_ref.exists():
                s.reference, s.ref_source = Volumes(built_ref, "pvh", "pvh"), "built"
            if want_input and built_input.exists():
                s.source_pvh = Volumes(built_input, "pvh", "pvh")
        per, truth_vols = _score_volumes(name, s.result, s.occ, s.reference, s.source_pvh, render, options, progress)
        written: list[Path] = []
        if options.plots:
            written += write_plots(store_dir, name, frames=s.result.frames, scored=s.scored, pose=s.pose,
                                   render=render, result=s.result, truth_volumes=truth_vols, reference=s.reference,
                                   source_pvh=s.source_pvh, capture=cap, camera=cam_name, estimates=s.estimates,
                                   truth_joints=s.truth.joints, progress=progress)
    return {k: v[s.scored] for k, v in per.items()}, written


def _store_record(s: _Scoring, inp: EvaluationInput, name: str, *, ref_cameras: Any, sel: dict[str, np.ndarray],
                  written: Sequence[Path], out_dir: Path, options: EvaluateOptions) -> dict[str, Any]:
    """The ``metrics.json`` entry of one result store."""
    block, truth, result, frames = s.block, s.truth, s.result, s.result.frames
    ref_path = (Path(inp.reference_pvh) if s.ref_source == "given" else
                (Path(name) / "reference_pvh.zarr" if s.ref_source == "built" and options.keep_reference else None))
    src = block.source_pvh
    return {
        "name": name, "result": str(s.store), "sequence": truth.sequence,
        "capture": str(truth.capture), "truth": truth.source, "joints3d": str(truth.joints_csv),
        "occupancy": str(truth.occupancy) if truth.occupancy else None,
        "reference_pvh": {"source": s.ref_source, "path": str(ref_path) if ref_path else None,
                          "cameras": ref_cameras},
        "input_pvh": {"source": None if s.source_pvh is None else
                      ("source_pvh" if src and s.source_pvh.path == Path(src) else "rebuilt"),
                      "cameras": list(block.cameras) or None},
        "cameras": list(block.cameras) or None,
        "model": block.model.get("path"),
        "frames": {"total": len(frames), "present": int(result.present.sum()), "scored": int(s.scored.sum()),
                   "absent": [int(f) for f in frames[~result.present]], "scored_frame_index": frames[s.scored]},
        "joints": s.pose["joints"].to_dict(JOINT_NAMES),
        "joints_raw": s.pose["joints_raw"].to_dict(JOINT_NAMES),
        "joints_lstm": s.pose["joints_lstm"].to_dict(JOINT_NAMES),
        "fusion": block.fusion or None,
        "volume": {
            "channel": (block.channel_names or ("occupancy",))[0],
            "mse": _mean(sel["mse"]), "mse_x1e3": _mean(sel["mse"]) * 1e3, "iou": _mean(sel["iou"]),
            "iou_threshold": options.iou_threshold, "resample": options.resample.value,
            "input_pvh_mse": _mean(sel["input_mse"]), "input_pvh_iou": _mean(sel["input_iou"]),
            "reference_pvh_iou": _mean(sel["reference_iou"]),
            "per_frame": {k: sel[k] for k in sel},
        },
        "plots": [str(p.relative_to(out_dir)) for p in written],
    }


def _evaluate_store(inp: EvaluationInput, name: str, out_dir: Path, work: Path, options: EvaluateOptions,
                    progress: Progress) -> _StoreEval:
    s = _read_result(inp, options)
    _open_occupancy(s)
    store_dir = out_dir / name
    store_dir.mkdir(parents=True, exist_ok=True)
    _open_pvhs(s, inp)
    sel, written = _score_with_capture(s, name, store_dir, work, options, progress)
    ref_cameras = s.reference.block.get("cameras") if s.reference is not None else None
    if s.ref_source == "built" and not options.keep_reference:
        s.reference = None
        shutil.rmtree(store_dir / "reference_pvh.zarr", ignore_errors=True)
    if not any(store_dir.iterdir()):
        store_dir.rmdir()  # no plots, no kept reference
    record = _store_record(s, inp, name, ref_cameras=ref_cameras, sel=sel, written=written, out_dir=out_dir,
                           options=options)
    return _StoreEval(name=name, record=record, pose=s.pose, volume_errors=sel, written=written)


# ------------------------------------------------------------------------------- render choices
def _choose_camera(cap, block: ResultMeta, options: EvaluateOptions) -> str | None:
    """The camera of the joint reprojection: ``--camera``, else the store's first input camera."""
    if cap is None:
        return None
    names = list(cap.rig.names)
    if options.camera is not None:
        if options.camera not in names:
            raise ConfigError(f"--camera {options.camera}: {cap.root} has cameras {', '.join(names)}")
        return options.camera
    return next((c for c in block.cameras if c in names), names[0])


def unique_names(paths: Sequence[Path]) -> list[str]:
    """A name per store for the report (its folder name without ``.zarr``; ``-2``, ``-3`` for repeats)."""
    out: list[str] = []
    for p in paths:
        base = Path(p).name.removesuffix(".zarr") or "result"
        name, k = base, 2
        while name in out:
            name, k = f"{base}-{k}", k + 1
        out.append(name)
    return out


def _pool(evals: Sequence[_StoreEval]) -> dict[str, Any]:
    """Totals over all stores: pose and volume metrics of the pooled frames, and the mean of the stores."""
    overall: dict[str, Any] = {"frames_scored": sum(e.record["frames"]["scored"] for e in evals)}
    for key in ("joints", "joints_raw", "joints_lstm"):
        d = PoseSummary.concatenate([e.pose[key] for e in evals]).to_dict(JOINT_NAMES)
        d.pop("per_frame")
        overall[key] = d
    vol = {k: np.concatenate([e.volume_errors[k] for e in evals]) for k in evals[0].volume_errors}
    overall["volume"] = {"mse": _mean(vol["mse"]), "mse_x1e3": _mean(vol["mse"]) * 1e3, "iou": _mean(vol["iou"]),
                         "input_pvh_mse": _mean(vol["input_mse"]), "input_pvh_iou": _mean(vol["input_iou"]),
                         "reference_pvh_iou": _mean(vol["reference_iou"])}
    overall["mean_of_stores"] = {
        "mpjpe_mm": _mean([e.record["joints"]["mpjpe_mm"] for e in evals]),
        "pa_mpjpe_mm": _mean([e.record["joints"]["pa_mpjpe_mm"] for e in evals]),
        "raw_mpjpe_mm": _mean([e.record["joints_raw"]["mpjpe_mm"] for e in evals]),
        "lstm_mpjpe_mm": _mean([e.record["joints_lstm"]["mpjpe_mm"] for e in evals]),
        "volume_mse_x1e3": _mean([e.record["volume"]["mse_x1e3"] for e in evals]),
        "iou": _mean([e.record["volume"]["iou"] for e in evals])}
    return overall


def evaluate(inputs: Sequence[EvaluationInput], out: Path, *, options: EvaluateOptions | None = None,
             overwrite: bool = False, progress: Progress | None = None) -> EvaluationResult:
    """Evaluate result stores against their ground truth and write the report folder (module notes).

    Parameters
    ----------
    inputs : sequence of EvaluationInput
        The stores, with optional ``--truth`` capture and ``--reference-pvh`` store each
        (:func:`pair_inputs`).
    out : Path
        Output folder (created; replaced only with ``overwrite``).
    options : EvaluateOptions, optional
    overwrite : bool
    progress : callable, optional
        ``progress(description, total)`` returning a context manager that yields
        ``advance(n)`` (e.g. :func:`semvol_cli.cli._common.progress_bar`).

    Returns
    -------
    EvaluationResult

    Raises
    ------
    StoreError, StoreNotFoundError
        A store of another stage, incomplete, or on other grids than its reference.
    CaptureError
        Missing ground truth, or frames of the store that the capture lacks.
    ConfigError, OutputExistsError
    """
    options = options or EvaluateOptions()
    progress = progress or no_progress
    out = Path(out)
    check_output_path(out, overwrite=overwrite, folder=True, replaces="report",
                      inputs=[p for i in inputs for p in (i.result, i.truth, i.reference_pvh) if p is not None])
    if not inputs:
        raise ConfigError("give at least one result store (from `semvol infer`)")
    names = unique_names([i.result for i in inputs])
    with atomic_dir(out) as tmp:
        work = tmp / ".work"
        work.mkdir()
        evals = [_evaluate_store(inp, name, tmp, work, options, progress)
                 for inp, name in zip(inputs, names, strict=True)]
        shutil.rmtree(work, ignore_errors=True)
        overall = _pool(evals)
        metrics = _clean({
            "software": f"semvol {__version__}", "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "output": str(out), "options": options.to_dict(),
            "units": {"mpjpe_mm": "millimetres", "pck": "fraction of joints with a known truth (0-1)",
                      "mse": "mean squared occupancy-probability difference per voxel (dimensionless)",
                      "iou": "intersection over union of occupied voxels (0-1)"},
            "stores": [e.record for e in evals], "overall": overall})
        write_report(tmp, metrics, summary_markdown(metrics))
    written = [out / "metrics.json", out / "summary.md"] + [out / p for e in evals for p in e.record["plots"]]
    log.info("wrote %s: metrics.json, summary.md and %d plots for %d store(s)", out, len(written) - 2, len(evals))
    return EvaluationResult(path=out, metrics=metrics, written=tuple(written))
