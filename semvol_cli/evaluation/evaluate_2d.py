"""The ``evaluate-2d`` stage: result stores scored against 2D detections, for takes without 3D truth.

A real capture has no true joints, but it has every camera's detections (a ``labels`` store:
``semvol label``, imported OpenPose/MMPose or the built-in detector). For each result store
(``semvol infer``) this stage measures (:mod:`semvol_cli.metrics.reprojection`):

* the **reprojection error** (pixels) of its joints against the confident detections, per
  camera, pooled over the cameras the result was made from (*input views*) and over the others
  (*held-out views*: the honest check, since an estimate can fit the views it saw and be wrong in
  depth); per joint over the held-out views (over all views when there are none);
* the same for the network's joints before the fusion (``joints_lstm``), the raw joints
  (``joints_raw``) and, as the baseline, the **triangulation of the input views' detections**;
* the **agreement** (mm) of each with the **reference**: the triangulation of the detections of
  all labelled cameras (confidence-weighted DLT with RANSAC over views; only with 3 or more
  cameras, since with 2 it is the baseline itself), whose own reprojection error is the floor.

Only joints that the detector measures directly are scored (a keypoint import derives some of the
26, e.g. the spine from the hips and shoulders: :func:`~semvol_cli.imaging.joint_sets.derived_joints`),
unless ``all_joints``.

Output folder (written under ``.OUT.partial`` and renamed when complete)::

    OUT/
      metrics.json                   inputs, options, and per store every figure above
      summary.md                     one table per store
      <store>/overlay_<camera>.png   detections, reference and our joints on one frame, per camera
      <store>/held_out_per_joint.png median reprojection error per joint (ours and the baseline;
                                     input_views_per_joint.png when no labelled camera is held out)
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli import __version__
from semvol_cli.errors import CaptureError, ConfigError, SemvolError, StoreError, check_distinct, frame_list
from semvol_cli.evaluation.evaluate import unique_names
from semvol_cli.evaluation.evaluate_2d_report import summary_markdown, write_plots
from semvol_cli.evaluation.evaluate_inputs import recorded_capture
from semvol_cli.evaluation.evaluate_report import write_report
from semvol_cli.geometry.rig import Rig
from semvol_cli.imaging.joint_sets import derived_joints
from semvol_cli.io.atomic import atomic_dir
from semvol_cli.io.capture import Capture, load_capture
from semvol_cli.io.schema import LabelsMeta, ResultMeta, check_same_rig
from semvol_cli.io.stores import check_output_path, lstm_joints_name, open_typed
from semvol_cli.joints import JOINT_NAMES
from semvol_cli.metrics.reprojection import agreement_mm, pixel_summary, reprojection_errors_px
from semvol_cli.pipeline.triangulate import triangulate_keypoints

__all__ = ["Evaluate2DOptions", "Evaluate2DResult", "evaluate_2d", "scored_joints"]

log = logging.getLogger(__name__)

#: the estimates scored, in table order: (key in the report, what it is)
ESTIMATES = (("joints", "final joints (fused)"), ("network", "network (LSTM)"), ("raw", "network (raw)"),
             ("baseline", "triangulation of the input views"))


@dataclass(frozen=True, kw_only=True)
class Evaluate2DOptions:
    """Options of :func:`evaluate_2d`.

    Parameters
    ----------
    min_conf : float
        Detections with a confidence at or below this are neither scored nor triangulated.
    threshold_px : float
        RANSAC inlier threshold of the triangulations (pixels).
    within_px : float
        The share of reprojection errors within this many pixels is reported.
    all_joints : bool
        Score all 26 joints, also those the detector does not measure directly.
    overlay_frame : int, optional
        Take frame of the overlays (default: the middle frame the result found the subject in).
    plots : bool
        Write the PNG overlays and charts.
    """

    min_conf: float = 0.3
    threshold_px: float = 15.0
    within_px: float = 15.0
    all_joints: bool = False
    overlay_frame: int | None = None
    plots: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_conf < 1.0:
            raise ConfigError(f"--min-conf {self.min_conf}: give a confidence in [0, 1)")
        for name, v in (("--threshold-px", self.threshold_px), ("--within-px", self.within_px)):
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"{name} {v}: give a positive number of pixels")
        if self.overlay_frame is not None and self.overlay_frame < 0:
            raise ConfigError(f"--overlay-frame {self.overlay_frame}: give a take frame (0 or more)")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True, kw_only=True)
class Evaluate2DResult:
    """What :func:`evaluate_2d` wrote: the folder and its ``metrics.json`` content."""

    path: Path
    metrics: dict[str, Any]


def scored_joints(detector: dict[str, Any], *, all_joints: bool = False) -> list[int]:
    """Indices of the 26 joints a labels store's detector measures directly (all 26 for the
    built-in detectors, or with ``all_joints``)."""
    fmt = detector.get("keypoint_format")
    if all_joints or not fmt or fmt == "auto":
        return list(range(len(JOINT_NAMES)))
    derived = set(derived_joints(fmt))
    return [j for j, name in enumerate(JOINT_NAMES) if name not in derived]


def _labels_of(store: Path, block: ResultMeta, given: Path | None) -> Path:
    if given is not None:
        return Path(given)
    recorded = block.fusion.get("labels") or block.semantic.get("labels")
    if recorded and (Path(recorded) / "zarr.json").is_file():
        return Path(recorded)
    raise StoreError(f"{store} records no labels store that still exists; pass --labels LABELS (from `semvol "
                     "label` of the capture, best of all its cameras)")


def _rig_of(store: Path, block: ResultMeta, capture: Path | None, calibration: Path | None):
    if capture is not None and not Path(capture).is_dir():
        raise CaptureError(f"--capture {capture}: no such capture folder; give the capture {store} was made from")
    root = Path(capture) if capture is not None else recorded_capture(store, block)
    if root is None or not root.is_dir():
        where = f"{root}, which does not exist here" if root is not None else "no capture folder"
        raise CaptureError(f"{store} records {where}; pass --capture CAPTURE_DIR (the capture it was made from)")
    return load_capture(root, calibration=calibration, frames=slice(0, None))


def _recorded_inputs(results: Sequence[Path]) -> list[Path]:
    """The labels stores and captures the result stores record (best effort: unreadable ones are skipped)."""
    out: list[Path] = []
    for store in results:
        try:
            block = open_typed(Path(store), "result")[1]
        except (SemvolError, OSError):
            continue
        for p in (block.fusion.get("labels"), block.semantic.get("labels"),
                  recorded_capture(Path(store), block)):
            if p:
                out.append(Path(p))
    return out


def _positions(frames: np.ndarray, of: np.ndarray, store: Path, labels: Path) -> np.ndarray:
    lookup = {int(f): i for i, f in enumerate(of)}
    missing = [int(f) for f in frames if int(f) not in lookup]
    if missing:
        raise StoreError(f"{labels} has no labels of frame(s) {frame_list(np.array(missing))} of {store}; label "
                         "those frames (`semvol label --frames`) or pass the labels store of the take")
    return np.array([lookup[int(f)] for f in frames], dtype=np.int64)


def _score(rig, names: Sequence[str], views: Sequence[str], est: np.ndarray, kp: np.ndarray, scored: list[int],
           options: Evaluate2DOptions) -> dict[str, Any]:
    """Reprojection figures of one estimate."""
    err = reprojection_errors_px([rig[n] for n in names], est, kp, min_conf=options.min_conf)[:, :, scored]
    inside = [i for i, n in enumerate(names) if n in views]
    held = [i for i, n in enumerate(names) if n not in views]
    within = options.within_px
    out: dict[str, Any] = {"per_camera": {n: pixel_summary(err[:, i], within_px=within) for i, n in enumerate(names)},
                           "input_views": pixel_summary(err[:, inside], within_px=within),
                           "held_out": pixel_summary(err[:, held], within_px=within),
                           "all": pixel_summary(err, within_px=within)}
    pool = err[:, held] if held else err
    out["per_joint_median_px"] = {JOINT_NAMES[j]: pixel_summary(pool[:, :, k])["median_px"]
                                  for k, j in enumerate(scored)}
    return out


def _labelled_rig(cap: Capture, labels: Path, lab_block: LabelsMeta, names: list[str]) -> Rig:
    """The rig of the capture's cameras ``names`` that a labels store labels, checked to be of its take.

    Raises
    ------
    CaptureError
        If the capture lacks a labelled camera.
    StoreError
        If a camera was labelled on frames of another size than its calibration.
    """
    missing = [n for n in names if n not in cap.rig.names]
    if missing:
        raise CaptureError(f"{labels} labels camera(s) {', '.join(missing)} that {cap.root} lacks; pass the "
                           "capture (--capture) and labels of the same take")
    rig = cap.rig.subset(names)
    check_same_rig({c.name: tuple(c.size) for c in rig}, lab_block, path=labels,
                   against=f"the calibration of {cap.root}", fix="labels and capture are of different takes: pass "
                   "the labels and capture (--capture) of the same take")
    labelled_from = lab_block.capture
    if labelled_from and Path(labelled_from).resolve() != Path(cap.root).resolve():
        log.warning("%s was labelled from %s, not %s: check they are the same take", labels, labelled_from,
                    cap.root)
    return rig


def _evaluate_store(store: Path, name: str, out_dir: Path, *, labels: Path | None, capture: Path | None,
                    calibration: Path | None, options: Evaluate2DOptions) -> dict[str, Any]:
    g, block = open_typed(store, "result")
    frames = np.asarray(g["frame_index"][:], dtype=np.int64)
    views = list(block.cameras)
    labels = _labels_of(store, block, labels)
    lab, lab_block = open_typed(labels, "labels")
    names = list(lab_block.cameras)
    pos = _positions(frames, np.asarray(lab["frame_index"][:]), store, labels)
    kp = np.asarray(lab["keypoints"][:], dtype=np.float64)[pos] if len(pos) else np.zeros((0, len(names), 26, 3))
    scored = scored_joints(lab_block.detector, all_joints=options.all_joints)
    estimates = {"joints": np.asarray(g["joints"][:], dtype=np.float64)}
    if lstm_joints_name(g) != "joints":
        estimates["network"] = np.asarray(g[lstm_joints_name(g)][:], dtype=np.float64)
    if "joints_raw" in g:
        estimates["raw"] = np.asarray(g["joints_raw"][:], dtype=np.float64)
    with _rig_of(store, block, capture, calibration) as cap:
        rig = _labelled_rig(cap, labels, lab_block, names)
        if not np.isfinite(estimates["joints"]).any():
            log.warning("%s has no joints in any frame (no subject found): nothing to score", store)
        labelled_views = [v for v in views if v in names]
        tri = dict(min_conf=options.min_conf, threshold_px=options.threshold_px)
        if len(labelled_views) >= 2:
            cols = [names.index(v) for v in labelled_views]
            estimates["baseline"] = triangulate_keypoints(rig.subset(labelled_views), kp[:, cols], **tri)[0]
        else:
            log.warning("%s: %d of its input views (%s) are labelled in %s; no triangulation baseline", store,
                        len(labelled_views), ", ".join(views) or "none", labels)
        reference = None
        if len(names) >= 3:
            reference = triangulate_keypoints(rig, kp, **tri)[0]
        else:
            log.warning("%s labels %d cameras: no reference triangulation independent of the input views (it needs "
                        "3 or more)", labels, len(names))
        record: dict[str, Any] = {
            "store": str(store), "name": name, "labels": str(labels), "capture": str(cap.root),
            "calibration": str(cap.calibration) if cap.calibration else None,
            "detector": lab_block.detector.get("name"), "input_views": views,
            "held_out_views": [n for n in names if n not in views], "frames": int(len(frames)),
            "present": int(np.asarray(g["present"][:]).sum()),
            "scored_joints": [JOINT_NAMES[j] for j in scored],
            "detections_scored": {n: int((kp[:, i][:, scored, 2] > options.min_conf).sum())
                                  for i, n in enumerate(names)},
            "estimates": {}, "plots": [],
        }
        for key, est in estimates.items():
            rep = _score(rig, names, views, est, kp, scored, options)
            entry = {"reprojection": rep}
            if reference is not None:
                entry["agreement"] = agreement_mm(est, reference, joints=scored)
            record["estimates"][key] = entry
        if reference is not None:
            rep = _score(rig, names, views, reference, kp, scored, options)
            known = int(np.isfinite(reference[:, scored]).all(-1).sum())
            record["reference"] = {"what": f"triangulation of the detections of all {len(names)} cameras",
                                   "reprojection": rep, "joint_frames": known}
            if known == 0:
                log.warning("%s: the reference triangulation has no joint (no 2 views agree within --threshold-px "
                            "%g): no agreement figures", labels, options.threshold_px)
        else:
            record["no_reference"] = f"only {len(names)} labelled cameras (the reference needs 3 or more)"
        if not record["held_out_views"]:
            record["no_held_out"] = ("every labelled camera is an input view: the reprojection is on the views the "
                                     "result was made from, and the reference triangulates the detections it was "
                                     "fused with (a consistency check, not an independent one)")
        if options.plots:
            record["plots"] = write_plots(out_dir / name, name, cap, rig=rig, names=names, views=views,
                                          frames=frames, present=np.asarray(g["present"][:], dtype=bool),
                                          keypoints=kp, estimates=estimates, reference=reference,
                                          scored=scored, record=record, options=options)
    return record


def evaluate_2d(results: Sequence[Path], out: Path, *, labels: Path | None = None, capture: Path | None = None,
                calibration: Path | None = None, options: Evaluate2DOptions | None = None,
                overwrite: bool = False, advance=None) -> Evaluate2DResult:
    """Score result stores against 2D detections and write the report folder (module notes).

    Parameters
    ----------
    results : sequence of Path
        Result stores (``semvol infer``).
    out : Path
        Output folder (replaced only with ``overwrite``).
    labels : Path, optional
        The labels store of the take (default: the one each result's fusion recorded).
    capture : Path, optional
        The capture folder, for its calibration and images (default: the one each result records).
    calibration : Path, optional
        A calibration file other than the capture's own.
    options : Evaluate2DOptions, optional
    overwrite : bool
    advance : callable, optional
        Called with 1 after each store (a progress bar's ``advance``).

    Returns
    -------
    Evaluate2DResult

    Raises
    ------
    StoreError, StoreNotFoundError
        A store of another stage, a labels store without the result's frames.
    CaptureError
        No capture to take the calibration from, or cameras it lacks.
    ConfigError, OutputExistsError
    """
    options = options or Evaluate2DOptions()
    out = Path(out)
    if not results:
        raise ConfigError("give at least one result store (from `semvol infer`)")
    check_distinct(results, what="result store")
    check_output_path(out, overwrite=overwrite, folder=True, replaces="report",
                      inputs=[*results, *(p for p in (labels, capture, calibration) if p is not None),
                              *_recorded_inputs(results)])
    with atomic_dir(out) as tmp:
        records = []
        for store, name in zip(results, unique_names(results), strict=True):
            records.append(_evaluate_store(Path(store), name, tmp, labels=labels, capture=capture,
                                           calibration=calibration, options=options))
            if advance is not None:
                advance(1)
        metrics = {"software": f"semvol {__version__}", "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                   "output": str(out), "options": options.to_dict(),
                   "units": {"px": "pixels of the camera's image", "mm": "millimetres",
                             "within": "share of the errors within options.within_px (0-1)"},
                   "estimates": dict(ESTIMATES), "stores": records}
        write_report(tmp, metrics, summary_markdown(metrics))
    log.info("wrote %s: metrics.json, summary.md and %d plots for %d store(s)", out,
             sum(len(r["plots"]) for r in records), len(records))
    return Evaluate2DResult(path=out, metrics=metrics)
