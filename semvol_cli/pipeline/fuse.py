"""The joints ``semvol infer`` writes last: the network's fused with the views' 2D detections.

:func:`fuse_with_labels` reads a ``labels`` store's keypoints of the result's views, turns them
into rays with the capture's calibration and solves :func:`~semvol_cli.geometry.fusion.fuse_joints`
around the network's LSTM joints, then smooths the tracks in time
(:func:`~semvol_cli.geometry.fusion.smooth_joints`). :func:`labels_for_fusion` finds the labels
store a PVH store was made from (its semantic channels record it).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from semvol_cli.errors import StoreError, check_shape, frame_list
from semvol_cli.geometry.fusion import (
    AUTO,
    GAP_FILL_MIN_SHARE,
    FusionConfig,
    correct_prior,
    estimate_prior_weight,
    fuse_joints,
    lone_ray_weights,
    smooth_joints,
    trusted_joints,
    usable_rays,
)
from semvol_cli.geometry.sides import apply_swaps, prior_swaps
from semvol_cli.io.schema import LabelsMeta, PVHMeta, check_same_rig
from semvol_cli.io.stores import open_typed, recorded_path
from semvol_cli.joints import JOINT_NAMES, N_JOINTS, SIDE_CHAINS

if TYPE_CHECKING:
    from semvol_cli.geometry.rig import Rig

__all__ = ["LOW_AGREEMENT_SHARE", "DetectionRays", "FusionResult", "check_labels_views", "detection_rays",
           "frame_step", "fuse_with_labels", "labels_for_fusion", "sided_rays"]

log = logging.getLogger(__name__)

#: frame rate assumed for ``smooth_s`` when neither the capture nor the store has one
ASSUMED_FPS = 30.0

#: below this share of the joint-frames with 2+ agreeing rays the detections are probably wrong
#: for the footage and :func:`fuse_with_labels` warns. Measured (docs/model.md, "When the views'
#: detections disagree"): 0.88-0.99 for the packaged cpm on 2 views of the synthetic held-out
#: captures and 0.90-0.95 for OpenPose on 2 views of the real Pose2Sim take, 0.05-0.11 for the
#: packaged cpm on the same pairs.
LOW_AGREEMENT_SHARE = 0.5


@dataclass(frozen=True, kw_only=True)
class FusionResult:
    joints: np.ndarray  # (T, 26, 3) world metres
    record: dict[str, Any]  # what the result store's attrs keep under "fusion"


def frame_step(frames: np.ndarray) -> int:
    """The take's frames between consecutive entries of ``frames`` (the median spacing, at least 1):
    3 for a result of ``--frames 0:300:3``."""
    d = np.diff(np.asarray(frames, dtype=np.int64))
    d = d[d > 0]
    return max(int(np.median(d)), 1) if d.size else 1


def labels_for_fusion(meta: PVHMeta) -> Path | None:
    """The labels store a PVH store's semantic channels were made from, if it still exists."""
    path = meta.semantic.get("labels")
    if not path:
        return None
    path = Path(path)
    return path if (path / "zarr.json").is_file() else None


def check_labels_views(labels: Path, views: Sequence[str], *, stored: LabelsMeta | None = None) -> list[str]:
    """The ``views`` a labels store has (a :class:`StoreError` naming them if it has none).

    ``stored``: the store's block when the caller has already opened it.
    """
    meta = open_typed(labels, "labels")[1] if stored is None else stored
    return check_same_rig(dict.fromkeys(views), meta, path=labels, against="the result's views", any_of=True,
                          fix="pass the labels store of those views")


@dataclass(frozen=True, kw_only=True)
class DetectionRays:
    """The rays of a labels store's detections (:func:`detection_rays`)."""

    views: list[str]  # the views used, in the caller's order
    keypoints: np.ndarray  # (T, V, 26, 3) pixels x, y and confidence; NaN rows for frames the store lacks
    centres: np.ndarray  # (V, 3) camera centres, world metres
    directions: np.ndarray  # (T, V, 26, 3) unit world directions through the (undistorted) detections; NaN where none
    meta: LabelsMeta  # the store's semvol block


def detection_rays(labels: Path, *, rig: Rig, views: Sequence[str], frames: np.ndarray) -> DetectionRays:
    """The detections of ``views`` in a labels store at ``frames``, as world rays.

    Raises
    ------
    StoreError
        If the store has none of the views or was labelled on frames of another size.
    """
    g, meta = open_typed(labels, "labels")
    stored = list(meta.cameras)
    used = check_labels_views(labels, views, stored=meta)
    cams = list(rig.subset(used))
    check_same_rig({c.name: tuple(c.size) for c in cams}, meta, path=labels, against="the calibration",
                   fix="label this capture again")
    lookup = {int(f): i for i, f in enumerate(np.asarray(g["frame_index"][:]))}
    rows = np.array([lookup.get(int(f), -1) for f in np.asarray(frames)], dtype=np.int64)
    if len(rows) and not (rows >= 0).any():
        held = np.asarray(g["frame_index"][:])
        raise StoreError(f"{labels} labels frames {frame_list(held) if held.size else 'none'} but this take is "
                         f"frames {frame_list(np.asarray(frames))}: none in common; label these frames (`semvol label "
                         "--frames`) or drop --labels")
    if (rows < 0).any():
        log.warning("%s holds labels of %d of the %d frames; the others are fused without detections", labels,
                    int((rows >= 0).sum()), len(rows))
    kp_all = np.asarray(g["keypoints"][:], dtype=np.float64)[:, [stored.index(v) for v in used]]
    t = len(rows)
    kp = np.full((t, len(used), N_JOINTS, 3), np.nan)
    kp[rows >= 0] = kp_all[rows[rows >= 0]]
    directions = np.stack([cam.keypoint_rays(kp[:, i, :, :2]) for i, cam in enumerate(cams)], axis=1)
    return DetectionRays(views=used, keypoints=kp, centres=np.stack([cam.center for cam in cams]),
                         directions=directions, meta=meta)


def sided_rays(rays: DetectionRays, prior: np.ndarray, *, rig: Rig,
               config: FusionConfig | None = None) -> tuple[DetectionRays, dict[str, Any]]:
    """``rays`` with the limb chains the network's joints ``prior`` (``(T, 26, 3)``, world metres)
    exchange in some views, as the fusion reads them (``FusionConfig.sides``: :func:`_prior_sides`),
    and the record of what was done. The joint refiner reads the same rays (docs/model.md)."""
    config = config or FusionConfig()
    sides, swaps = _prior_sides(config, rays.meta, rig, rays.views, rays.keypoints, prior)
    if swaps is None:
        return rays, sides
    return replace(rays, keypoints=apply_swaps(rays.keypoints, swaps),
                   directions=apply_swaps(rays.directions, swaps)), sides


def _prior_sides(config: FusionConfig, meta: LabelsMeta, rig: Rig, views: Sequence[str],
                 keypoints: np.ndarray, prior: np.ndarray) -> tuple[dict[str, Any], np.ndarray | None]:
    """``FusionConfig.sides == "prior"``: the network's joints choose the views' arms
    (:func:`~semvol_cli.geometry.sides.prior_swaps`) where the labeller cannot tell left from
    right by itself (its sides are image-ordered, the packaged cpm's: ``sides.detector`` of the
    labels store is ``"image"``). A detector that names the performer's own sides (OpenPose,
    MMPose, BlazePose: ``"body"``) is left alone: on real footage it is far more often right than
    a network 30-50 cm off (the Pose2Sim take, docs/model.md, "Which limb is which").

    Returns the record (``mode``, ``applied``, and the reason or the swap counts) and the
    ``(T, V, K)`` swaps to apply, or None.
    """
    record: dict[str, Any] = {"mode": config.sides, "applied": False}
    if config.sides != "prior":
        return record, None
    detector_sides = meta.sides.get("detector", "body")
    if detector_sides != "image":
        record["reason"] = f"the labeller's sides are its own ({detector_sides}), not image-ordered"
        return record, None
    swaps = prior_swaps(list(rig.subset(views)), keypoints, prior, chains=config.side_chains,
                        min_conf=config.min_confidence)
    record |= {"applied": True, "chains": list(SIDE_CHAINS), "decided": list(config.side_chains),
               "swapped_share": [round(float(x), 4) for x in swaps.mean(axis=(0, 1))],
               "frames_changed": [int(x) for x in swaps.any(axis=1).sum(axis=0)]}
    return record, swaps


def fuse_with_labels(prior: np.ndarray, frames: np.ndarray, *, labels: Path, rig: Rig, views: Sequence[str],
                     config: FusionConfig | None = None, fps: float | None = None,
                     sided: tuple[DetectionRays, dict[str, Any]] | None = None) -> FusionResult:
    """Fuse the network's joints with the detections of ``views`` in a labels store.

    Parameters
    ----------
    prior : (T, 26, 3) ndarray
        The network's joints (after the LSTM) in world metres; NaN where absent.
    frames : (T,) ndarray of int
        Their frame indices; a frame the labels store lacks keeps the network's joints.
    labels : Path
        A ``labels`` store with the views (``semvol label``).
    rig : Rig
        The capture's calibration, sized as the labelled frames.
    views : sequence of str
        The result's cameras; those the store has are used.
    config : FusionConfig, optional
    fps : float, optional
        For ``config.smooth_s`` (default: the labels store's, else :data:`ASSUMED_FPS`).
    sided : (DetectionRays, dict), optional
        The store's rays of ``views`` at ``frames`` already read and sided, :func:`sided_rays` of this
        ``prior`` and ``config`` (``semvol infer`` reads them once for the refiner and the fusion);
        read here when None.

    Raises
    ------
    StoreError
        If the store has none of the views or was labelled on frames of another size.
    """
    config = config or FusionConfig()
    prior = np.asarray(prior, dtype=np.float64)
    check_shape("prior", prior, (None, N_JOINTS, 3))
    frames = np.asarray(frames)
    check_shape("frames", frames, (prior.shape[0],))
    rays, sides = sided or sided_rays(detection_rays(labels, rig=rig, views=views, frames=frames), prior, rig=rig,
                                      config=config)
    used, centres, directions, meta = rays.views, rays.centres, rays.directions, rays.meta
    conf = rays.keypoints[..., 2]
    counted = usable_rays(prior, centres, directions, conf, min_confidence=config.min_confidence,
                          agree_m=config.agree_m)
    weights = np.where(counted, conf, 0.0)
    estimate = estimate_prior_weight(prior, centres, directions, weights) if config.prior_weight == AUTO else None
    weight = estimate.weight if estimate is not None else float(config.prior_weight)
    fused = fuse_joints(prior, centres, directions, weights, prior_weight=weight)
    fps = fps or meta.fps
    rate = float(fps) if fps else ASSUMED_FPS
    step = frame_step(frames)
    rate /= step  # entries per second: a take read every STEP-th frame is smoothed over the same seconds
    n_rays = counted.sum(axis=1)  # (T, J)
    known = np.all(np.isfinite(prior), axis=-1)
    fused, gaps = _fill_gaps(config, fused, prior, good=n_rays >= 2, known=known, rate=rate,
                             rays=_CountedRays(centres=centres, directions=directions, confidence=conf,
                                               counted=counted, weights=weights), prior_weight=weight)
    sigma = config.smooth_s * rate
    fused = smooth_joints(fused, sigma)
    share = {k: round(float(np.mean(n_rays[known] == k)), 4) if known.any() else None
             for k in range(len(used) + 1)}
    moved = np.linalg.norm(fused - prior, axis=-1)[known]
    agreeing = float(np.mean(n_rays[known] >= 2)) if known.any() else None
    low = agreeing is not None and agreeing < LOW_AGREEMENT_SHARE
    record = {"labels": recorded_path(labels), "views": used, "config": config.to_dict(),
              "prior_weight": round(weight, 6),
              "prior_weight_estimate": estimate.to_dict() if estimate is not None else None,
              "fps_for_smoothing": rate * step, "fps_assumed": not fps, "frame_step": step,
              "sigma_frames": round(sigma, 4),
              "detector": meta.detector.get("name"),
              "agreeing_rays_per_joint_share": {str(k): v for k, v in share.items()},
              "low_agreement": low, "sides": sides,
              "gap_fill": gaps,
              "moved_median_m": round(float(np.median(moved)), 4) if moved.size else None}
    log.info("fused the joints with %s detections of %s from %s: %s of the joint-frames had 2+ agreeing rays, "
             "the joints moved a median %.1f mm; smoothed over %.2f frames (sigma)", record["detector"] or "2D",
             ", ".join(used), labels, f"{100 * sum(v or 0 for k, v in share.items() if k >= 2):.0f} %",
             1000 * (record["moved_median_m"] or 0.0), sigma)
    if low:
        log.warning("%s: the detections of %s agree (2+ rays within %g m) for only %.0f %% of the joint-frames "
                    "(on footage they suit, over 90 %%), so they are probably wrong here and the joints are mostly "
                    "the network's: import your own detections (`semvol label --keypoints DIR`) and pass them "
                    "with --labels", labels, ", ".join(used), config.agree_m, 100 * agreeing)
    if estimate is not None:
        if estimate.fallback:
            log.info("fusion weight: %d joint-frames with 2+ agreeing rays are too few to estimate it; used %g",
                     estimate.samples, weight)
        else:
            log.info("fusion weight %.3g estimated from %d joint-frames: the rays' spread %.1f mm, the network's "
                     "%.1f mm (per axis)", weight, estimate.samples, 1000 * estimate.sigma_ray_m,
                     1000 * estimate.sigma_net_m)
    if sides["applied"] and any(sides["frames_changed"]):
        log.info("sides: %s of the frames had limb chains exchanged in some view to agree with the network",
                 ", ".join(f"{k} {n}" for k, n in zip(sides["chains"], sides["frames_changed"], strict=True)))
    if gaps.get("filled_share"):
        log.info("gap fill: %.1f %% of the joint-frames had fewer than 2 agreeing rays and were fused around the "
                 "network's joints corrected by the nearest fused frames; a lone ray counted in %.1f %%",
                 100 * gaps["filled_share"], 100 * gaps["lone_ray_share"])
    if gaps.get("joints_not_trusted"):
        log.info("gap fill: left out %s (fewer than %.0f %% of their frames had 2 agreeing rays)",
                 ", ".join(gaps["joints_not_trusted"]), 100 * GAP_FILL_MIN_SHARE)
    if not fps:
        log.info("no frame rate known: smoothing assumed %g fps", ASSUMED_FPS)
    return FusionResult(joints=fused, record=record)


@dataclass(frozen=True, kw_only=True)
class _CountedRays:
    """The rays :func:`fuse_with_labels` fused: ``(V, 3)`` centres, ``(T, V, 26, 3)`` directions,
    ``(T, V, 26)`` confidences, which of them counted (passed the agreement test) and their weights."""

    centres: np.ndarray
    directions: np.ndarray
    confidence: np.ndarray
    counted: np.ndarray
    weights: np.ndarray


def _fill_gaps(config: FusionConfig, fused: np.ndarray, prior: np.ndarray, *, good: np.ndarray, known: np.ndarray,
               rate: float, rays: _CountedRays, prior_weight: float) -> tuple[np.ndarray, dict[str, Any]]:
    """``FusionConfig.gap_fill_s`` and ``lone_ray_m``: re-fuse the joint-frames without 2 agreeing rays
    (``good`` False) of the joints :func:`~semvol_cli.geometry.fusion.trusted_joints` trusts, around
    the network's joints corrected by the fused frames nearby (``rate`` frames per second)."""
    if config.gap_fill_s <= 0:
        return fused, {"applied": False}
    trusted = trusted_joints(good, known)  # (J,)
    gaps = known & ~good & trusted[None, :]
    record = {"applied": True, "filled_share": 0.0, "lone_ray_share": 0.0,
              "joints_not_trusted": [JOINT_NAMES[k] for k in np.flatnonzero(~trusted & known.any(axis=0))]}
    if not gaps.any():
        return fused, record
    reference = correct_prior(prior, fused, good, max_gap_frames=config.gap_fill_s * rate)
    weights = rays.weights
    if config.lone_ray_m > 0:
        usable = usable_rays(prior, rays.centres, rays.directions, rays.confidence,
                             min_confidence=config.min_confidence)
        weights = lone_ray_weights(reference, rays.centres, rays.directions, rays.confidence, usable, rays.counted,
                                   within_m=config.lone_ray_m)
    again = fuse_joints(reference, rays.centres, rays.directions, weights, prior_weight=prior_weight)
    lone = gaps & ~rays.counted.any(axis=1) & (weights > 0).any(axis=1)
    n = max(int(known.sum()), 1)
    record |= {"filled_share": round(float(gaps.sum()) / n, 4), "lone_ray_share": round(float(lone.sum()) / n, 4)}
    return np.where(gaps[..., None], again, fused), record
