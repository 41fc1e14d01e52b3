"""The triangulation baseline: labels store keypoints + calibration -> joints CSV (CONTRACT §3).

Each joint of each frame is triangulated from the views where its confidence is at least
``min_conf``: confidence-weighted DLT from 2 views, and from more than 2 the RANSAC of
:func:`~semvol_cli.geometry.triangulation.triangulate_ransac` (every pair of views proposes a
point; the pair that most views agree with within ``threshold_px`` defines the inliers, which
are refitted).  This is what Pose2Sim or anipose do with the same detections; their bounds, gap
filling and temporal filtering are :mod:`~semvol_cli.pipeline.joint_cleanup` (by default only
joints behind a camera or outside the capture volume are rejected).  It is the reference that the
volumetric network has to beat.

Beside the CSV, ``<csv>.json`` holds the per-joint reprojection errors (pixels, over the views
used) and how many frames and views each joint got.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.errors import ConfigError, ParameterError, ShapeError, StoreError
from semvol_cli.geometry.rig import Rig
from semvol_cli.geometry.sides import resolve_sides as resolve_sides_of
from semvol_cli.geometry.triangulation import (
    reprojection_errors,
    triangulate_dlt,
    triangulate_ransac,
)
from semvol_cli.io.atomic import write_text
from semvol_cli.io.joints_csv import write_joints_csv
from semvol_cli.io.schema import check_same_rig
from semvol_cli.io.stores import Provenance, check_output_path, open_typed, recorded_path
from semvol_cli.joints import JOINT_NAMES, N_JOINTS
from semvol_cli.pipeline.joint_cleanup import CleanupConfig, clean_joints

__all__ = ["TriangulationResult", "check_triangulation_options", "summary_path", "triangulate_keypoints",
           "triangulate_and_write", "triangulate_label_store"]

log = logging.getLogger(__name__)

#: frames triangulated together (memory: BLOCK x 26 x views x 8 floats per pair of views)
BLOCK = 512


@dataclass(frozen=True, kw_only=True)
class TriangulationResult:
    path: Path
    summary_path: Path
    frames: int
    views: tuple[str, ...]
    summary: dict[str, Any]


def summary_path(csv_path: Path) -> Path:
    """``joints.csv`` -> ``joints.csv.json``."""
    csv_path = Path(csv_path)
    return csv_path.with_name(csv_path.name + ".json")


def check_triangulation_options(*, min_conf: float, threshold_px: float) -> None:
    """Refuse a confidence outside [0, 1] or a non-positive RANSAC threshold, naming the parameter
    (``min_conf=2.0``; the CLI words it as its option, :func:`~semvol_cli.errors.word_options`).

    Raises
    ------
    ParameterError
        Naming ``min_conf`` or ``threshold_px``.
    """
    if not (math.isfinite(min_conf) and 0 <= min_conf <= 1):
        raise ParameterError(f"min_conf={min_conf}: give a confidence in [0, 1]", "min_conf")
    if not (math.isfinite(threshold_px) and threshold_px > 0):
        raise ParameterError(f"threshold_px={threshold_px}: give a reprojection error in pixels > 0", "threshold_px")


def triangulate_keypoints(rig: Rig, keypoints: np.ndarray, *, min_conf: float = 0.3,
                          threshold_px: float = 15.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Triangulate the 26 joints of every frame from every camera of ``rig``.

    Parameters
    ----------
    rig : Rig
        ``C`` cameras, in the order of the keypoints' camera axis.
    keypoints : (T, C, 26, 3) ndarray
        ``x, y`` in pixels and confidence; NaN where missing.
    min_conf : float
        Views below this confidence are not used.
    threshold_px : float
        RANSAC inlier threshold (used with more than 2 views).

    Returns
    -------
    joints : (T, 26, 3) ndarray
        World positions in metres; NaN where fewer than 2 views agree.
    errors : (T, C, 26) ndarray
        Reprojection error of each view used, pixels; NaN for views not used.
    used : (T, C, 26) bool ndarray
        The views each joint was triangulated from.
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    cams = list(rig)
    c = len(cams)
    if kp.ndim != 4 or kp.shape[1:] != (c, N_JOINTS, 3):
        raise ShapeError(f"keypoints: expected (T, {c}, {N_JOINTS}, 3), got {kp.shape}")
    if c < 2:
        raise ConfigError(f"triangulation needs at least 2 views, got {c}")
    check_triangulation_options(min_conf=min_conf, threshold_px=threshold_px)
    t_count = kp.shape[0]
    joints = np.full((t_count, N_JOINTS, 3), np.nan)
    errors = np.full((t_count, c, N_JOINTS), np.nan)
    used = np.zeros((t_count, c, N_JOINTS), dtype=bool)
    for t0 in range(0, t_count, BLOCK):
        block = kp[t0:t0 + BLOCK]
        n = block.shape[0] * N_JOINTS
        pixels = block[..., :2].transpose(1, 0, 2, 3).reshape(c, n, 2)
        conf = block[..., 2].transpose(1, 0, 2).reshape(c, n)
        weights = np.where((conf >= min_conf) & (conf > 0) & np.isfinite(pixels).all(-1), conf, 0)
        if c > 2:
            pts, inliers = triangulate_ransac(cams, pixels, weights, threshold_px=threshold_px)
        else:
            pts = triangulate_dlt(cams, pixels, weights)
            inliers = (weights > 0) & np.isfinite(pts).all(axis=1)[None, :]
        err = np.where(inliers, reprojection_errors(cams, pts, pixels), np.nan)
        m = block.shape[0]
        joints[t0:t0 + m] = pts.reshape(m, N_JOINTS, 3)
        errors[t0:t0 + m] = err.reshape(c, m, N_JOINTS).transpose(1, 0, 2)
        used[t0:t0 + m] = inliers.reshape(c, m, N_JOINTS).transpose(1, 0, 2)
    return joints, errors, used


def _stats(values: np.ndarray) -> dict[str, float | None]:
    v = values[np.isfinite(values)]
    if v.size == 0:
        return {"median_px": None, "p90_px": None, "mean_px": None}
    return {"median_px": round(float(np.median(v)), 3), "p90_px": round(float(np.percentile(v, 90)), 3),
            "mean_px": round(float(v.mean()), 3)}


def _summary(joints: np.ndarray, errors: np.ndarray, used: np.ndarray) -> dict[str, Any]:
    per_joint = {}
    for j, name in enumerate(JOINT_NAMES):
        ok = np.isfinite(joints[:, j]).all(axis=1)
        views = used[:, :, j].sum(axis=1)
        per_joint[name] = {"frames": int(ok.sum()),
                           "views_mean": round(float(views[ok].mean()), 3) if ok.any() else None,
                           **_stats(errors[:, :, j])}
    ok = np.isfinite(joints).all(axis=-1)
    return {"overall": {"joint_frames": int(ok.sum()), "of": int(ok.size), **_stats(errors)},
            "per_joint": per_joint}


def triangulate_label_store(rig: Rig, labels: Path, out: Path, *, views: Sequence[str] | None = None,
                            min_conf: float = 0.3, threshold_px: float = 15.0,
                            positions: Sequence[int] | None = None, overwrite: bool = False,
                            resolve_sides: bool = False, made_from: Provenance | None = None,
                            cleanup: CleanupConfig | None = None) -> TriangulationResult:
    """Triangulate a labels store's keypoints and write a joints CSV and its summary.

    Parameters
    ----------
    rig : Rig
        The capture's calibration (cameras named as in the store, sized as the frames).
    labels : Path
        A ``labels`` store (``semvol label``).
    out : Path
        The joints CSV to write; the summary goes to :func:`summary_path`.
    views : sequence of str, optional
        Cameras to use (all of the store's by default); at least 2.
    min_conf, threshold_px : float
        See :func:`triangulate_keypoints`.
    positions : sequence of int, optional
        Entries ``t`` of the store to triangulate (all by default).
    overwrite : bool
    resolve_sides : bool
        First make the left and right limbs consistent across the chosen views and with the body
        (:func:`~semvol_cli.geometry.sides.resolve_sides`), for detections that swap them in some
        views (OpenPose on back views; a store labelled with ``--sides keep``).
    made_from : Provenance, optional
        The capture of ``rig``, which the labels store must come from.
    cleanup : CleanupConfig, optional
        Bounds, gap filling and filtering of the joints (:mod:`~semvol_cli.pipeline.joint_cleanup`).

    Raises
    ------
    StoreError
        If the store lacks a view, was made on frames of another size or from another capture.
    """
    check_triangulation_options(min_conf=min_conf, threshold_px=threshold_px)
    out = Path(out)
    check_output_path(out, overwrite=overwrite, folder=False, replaces=(".csv",))
    check_output_path(summary_path(out), overwrite=overwrite, folder=False, replaces=(".json",))
    g, meta = open_typed(labels, "labels", made_from=made_from)
    check_output_path(out, overwrite=overwrite, folder=False, replaces=(".csv",), within=[meta.capture])
    stored = list(meta.cameras)
    chosen = list(stored if views is None else views)
    if len(chosen) < 2:
        raise ConfigError(f"triangulation needs at least 2 views, got {', '.join(chosen) or 'none'}")
    check_same_rig(dict.fromkeys(chosen), meta, path=labels, against="the views to triangulate",
                   fix="label them with `semvol label`")
    unknown = [v for v in chosen if v not in rig.names]
    if unknown:
        raise StoreError(f"{labels}: its view(s) {', '.join(unknown)} are not cameras of the calibration "
                         f"({', '.join(rig.names)}); pass the labels store of this capture, or --views")
    sub = rig.subset(chosen)
    check_same_rig({c.name: tuple(c.size) for c in sub}, meta, path=labels, against="the calibration",
                   fix="label this capture again")
    cols = [stored.index(v) for v in chosen]
    t_all = g["frame_index"].shape[0]
    pos = list(range(t_all)) if positions is None else list(positions)
    kp = np.asarray(g["keypoints"][:], dtype=np.float64)[pos][:, cols]
    frame_index = np.asarray(g["frame_index"][:])[pos]
    confident = np.isfinite(kp[..., :2]).all(axis=-1) & (kp[..., 2] >= min_conf)  # (T, V, 26)
    if not (confident.sum(axis=1) >= 2).any():
        raise StoreError(f"{labels}: no joint has detections of confidence >= {min_conf:g} in 2 of the views "
                         f"{', '.join(chosen)} in any frame, so there is nothing to triangulate; check the detections "
                         "(`semvol label --preview DIR`) or lower --min-conf")
    head = {"labels": recorded_path(labels), "detector": meta.detector.get("name"),
            "sides": {"store": meta.sides or None}}
    return triangulate_and_write(sub, kp, frame_index, out, head=head, min_conf=min_conf,
                                 threshold_px=threshold_px, resolve_sides=resolve_sides, cleanup=cleanup)


def triangulate_and_write(rig: Rig, keypoints: np.ndarray, frame_index: np.ndarray, out: Path, *,
                          head: dict[str, Any], min_conf: float = 0.3, threshold_px: float = 15.0,
                          resolve_sides: bool = False, cleanup: CleanupConfig | None = None,
                          ) -> TriangulationResult:
    """Triangulate keypoints, clean the joints up and write the CSV and its summary.

    Parameters
    ----------
    rig : Rig
        The ``C`` cameras used, in the keypoints' order.
    keypoints : (T, C, 26, 3) ndarray
    frame_index : (T,) int ndarray
        The take's frame index of each row.
    out : Path
    head : dict
        Where the keypoints come from, for the summary.
    cleanup : CleanupConfig, optional
        The default rejects joints behind a camera or outside the capture volume only.
    """
    cleanup = cleanup or CleanupConfig()
    chosen = list(rig.names)
    swapped = None
    kp = keypoints
    if resolve_sides:
        res = resolve_sides_of(list(rig), kp, min_conf=min_conf, threshold_px=threshold_px)
        kp = res.keypoints
        swapped = {k: round(float(res.swaps[..., i].mean()), 4) for i, k in enumerate(res.chains)}
        log.info("triangulate: sides resolved over %d views; swapped %s of the view-frames", len(chosen),
                 ", ".join(f"{k} {100 * v:.0f} %" for k, v in swapped.items()))
    joints, errors, used = triangulate_keypoints(rig, kp, min_conf=min_conf, threshold_px=threshold_px)
    joints, report = clean_joints(joints, errors, list(rig), cleanup)
    summary = {
        **head, "views": chosen, "min_conf": min_conf, "threshold_px": threshold_px,
        "method": "ransac" if len(chosen) > 2 else "dlt", "frames": len(frame_index),
        "sides": {**head.get("sides", {}), "resolved_here": resolve_sides, "swapped_view_frames": swapped},
        "cleanup": {"config": cleanup.to_dict(), **report},
        **_summary(joints, errors, used),
    }
    write_joints_csv(out, frame_index, joints)
    spath = summary_path(out)
    write_text(spath, json.dumps(summary, indent=1) + "\n")
    _log_summary(summary)
    return TriangulationResult(path=out, summary_path=spath, frames=len(frame_index), views=tuple(chosen),
                               summary=summary)


def _log_summary(summary: dict[str, Any]) -> None:
    o = summary["overall"]
    log.info("triangulated %d of %d joint-frames from %s (%s); reprojection median %s px, "
             "90th percentile %s px", o["joint_frames"], o["of"], ", ".join(summary["views"]),
             summary["method"], o["median_px"], o["p90_px"])
    c = summary["cleanup"]
    log.info("clean-up: rejected %d joint-frame(s) behind a camera or beyond --max-error-px, %d outside the capture "
             "volume, %d by bone length; filled %d; filter %s (jitter %s -> %s mm)", c["rejected_reprojection"],
             c["rejected_outside_volume"], c["rejected_bone_length"], c["filled"], c["filter"],
             c["jitter_before_mm"], c["jitter_mm"])
    medians = ", ".join(f"{name} {s['median_px']}" for name, s in summary["per_joint"].items()
                        if s["median_px"] is not None)
    log.info("median reprojection per joint (px): %s", medians or "none")
