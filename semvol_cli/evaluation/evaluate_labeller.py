"""Accuracy of a 2D joint detector on synthetic captures: PCK and per-pixel label accuracy.

* **PCK@alpha** (0.1): a visible joint is correct when its detected keypoint lies within
  ``alpha`` times the diagonal of the person's box of its ground-truth position; the box is that
  of the ground-truth 2D joints in the image (hidden ones included), which is smaller than the
  silhouette's, so the test is a little stricter than with a silhouette box.  A visible joint
  the detector misses counts as wrong.
* **Label accuracy inside the matte**: the Eq. 1 labels of the detection
  (:func:`~semvol_cli.imaging.joint_maps.labels_from_beliefs` of its belief maps, or
  :func:`~semvol_cli.imaging.joint_maps.labels_from_keypoints` when it returns keypoints only)
  against the labels of the ground-truth joints
  (:func:`~semvol_cli.imaging.joint_maps.labels_from_keypoints`, every joint in the image with
  confidence 1, sigma ``sigma_rel`` x the joints' box), both gated by the true silhouette
  (``ground_truth/masks``), counted over the silhouette's pixels.  Needs captures with masks.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.errors import ConfigError, check_shape
from semvol_cli.geometry.sides import resolve_sides
from semvol_cli.imaging.joint_maps import (
    DEFAULT_MIN_BELIEF,
    DEFAULT_SIGMA_REL,
    belief_peaks,
    labels_from_beliefs,
    labels_from_keypoints,
    person_scale_px,
)
from semvol_cli.io.capture import load_capture
from semvol_cli.io.joints2d_csv import read_joints2d_csv
from semvol_cli.joints import JOINT_NAMES, MIRROR, N_JOINTS, SIDE_CHAINS
from semvol_cli.pipeline.label import SIDES_MODES, swap_permutation

__all__ = ["LabellerEvaluation", "evaluate_labeller", "ground_truth_labels", "pck"]

log = logging.getLogger(__name__)


def pck(keypoints: np.ndarray, uv: np.ndarray, visible: np.ndarray, *, alpha: float = 0.1,
        ) -> tuple[np.ndarray, np.ndarray, float]:
    """Percentage of correct keypoints of one image.

    Parameters
    ----------
    keypoints : (26, 2+) ndarray
        Detected ``x, y`` (full-frame pixels; NaN where missing).
    uv : (26, 2) ndarray
        Ground-truth joints (NaN where not projected).
    visible : (26,) bool ndarray
        Joints that count.
    alpha : float
        Threshold as a fraction of the diagonal of the box of the finite ground-truth joints.

    Returns
    -------
    correct : (26,) bool ndarray
    counted : (26,) bool ndarray
        ``visible`` and finite ground truth.
    threshold : float
        Pixels.
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    gt = np.asarray(uv, dtype=np.float64)
    check_shape("keypoints", kp, (N_JOINTS, None))
    check_shape("uv", gt, (N_JOINTS, 2))
    fin = np.isfinite(gt).all(axis=1)
    counted = np.asarray(visible, dtype=bool) & fin
    if fin.sum() < 2:
        return np.zeros(N_JOINTS, dtype=bool), counted, float("nan")
    thr = alpha * float(np.linalg.norm(gt[fin].max(axis=0) - gt[fin].min(axis=0)))
    with np.errstate(invalid="ignore"):
        d = np.linalg.norm(kp[:, :2] - gt, axis=1)
    correct = counted & np.isfinite(d) & (d <= thr)
    return correct, counted, thr


def ground_truth_labels(uv: np.ndarray, size: tuple[int, int], *, matte: np.ndarray | None,
                        sigma_rel: float = DEFAULT_SIGMA_REL, min_belief: float = DEFAULT_MIN_BELIEF,
                        ) -> np.ndarray:
    """Eq. 1 labels ``(H, W) uint8`` of ground-truth joints ``(26, 2)`` (module docstring)."""
    w, h = size
    gt = np.asarray(uv, dtype=np.float64)
    inside = np.isfinite(gt).all(axis=1) & (gt[:, 0] >= -0.5) & (gt[:, 0] <= w - 0.5) & (gt[:, 1] >= -0.5) & (
        gt[:, 1] <= h - 0.5)
    kp = np.column_stack([np.where(inside[:, None], gt, np.nan), inside.astype(np.float64)])
    sigma = max(1.0, sigma_rel * person_scale_px(kp))
    return labels_from_keypoints(kp, size, sigma_px=sigma, min_belief=min_belief, matte=matte)


@dataclass(frozen=True, kw_only=True)
class LabellerEvaluation:
    """Result of :func:`evaluate_labeller`.

    Attributes
    ----------
    images : int
    pck : float
        Over all counted visible joints, in [0, 1].
    pck_per_joint : dict
        ``{joint name: PCK}`` (NaN where never visible).
    joints : int
        Visible joints counted.
    label_accuracy : float or None
        Fraction of silhouette pixels whose label matches (None without masks).
    label_pixels : int
    seconds : float
        Detection time (``detect`` calls only, no decoding).
    images_per_s : float
    alpha : float
    use_matte : bool
    captures : list of str
    pck_any_side : float
        PCK where a joint also counts as correct at its mirror joint's truth (left/right
        identity ignored): how well the detector localises, whatever the side.
    sides_resolved : bool
        The left/right limbs were made consistent across views before scoring.
    error_px_median, error_px_p90 : float
        Pixel distance of the counted visible joints that were detected from their truth (the
        precision PCK hides: at 0.1 of a 150-px box PCK forgives 21 px).
    error_px_median_per_joint : dict
        ``{joint name: median px}`` (NaN where never detected while visible).
    """

    images: int
    pck: float
    pck_per_joint: dict[str, float]
    joints: int
    label_accuracy: float | None
    label_pixels: int
    seconds: float
    images_per_s: float
    alpha: float = 0.1
    use_matte: bool = True
    captures: list[str] = field(default_factory=list)
    pck_any_side: float = float("nan")
    sides_resolved: bool = False
    error_px_median: float = float("nan")
    error_px_p90: float = float("nan")
    error_px_median_per_joint: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def _read_mask(root: Path, camera: str, frame: int, size: tuple[int, int]) -> np.ndarray | None:
    import cv2

    folder = root / "ground_truth" / "masks" / camera
    for ext in (".png", ".jpg"):
        p = folder / f"{frame:04d}{ext}"
        if p.is_file():
            m = cv2.imread(str(p), cv2.IMREAD_GRAYSCALE)
            if m is not None and m.shape[::-1] == tuple(size):
                return m.astype(np.float32) / 255.0
    return None


@dataclass(kw_only=True)
class _Tally:
    """What the images scored so far add up to."""

    correct: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS, dtype=np.int64))
    counted: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS, dtype=np.int64))
    any_side: np.ndarray = field(default_factory=lambda: np.zeros(N_JOINTS, dtype=np.int64))
    lab_ok: int = 0
    lab_n: int = 0
    errors: list[np.ndarray] = field(default_factory=list)  # (26,) px per counted image, NaN where not counted
    have_masks: bool = True
    images: int = 0
    seconds: float = 0.0
    resolved_any: bool = False


def _image_labels(det: Any, kp: np.ndarray, size: tuple[int, int], mask: np.ndarray, *, sigma_rel: float,
                  min_belief: float) -> np.ndarray:
    """The labels of one detection inside the true silhouette ``mask``."""
    if det.beliefs is not None:
        return labels_from_beliefs(det.beliefs, min_belief=min_belief, matte=mask, size=size)
    k3 = np.asarray(kp, dtype=np.float64)
    return labels_from_keypoints(k3, size, sigma_px=max(1.0, sigma_rel * person_scale_px(k3)),
                                 min_belief=min_belief, matte=mask)


def _detect_capture(cap: Any, root: Path, names: Sequence[str], rows: Sequence[int], truth: dict, detector: Any,
                    tally: _Tally, *, use_matte: bool, sigma_rel: float, min_belief: float,
                    advance: Callable[[int], None] | None) -> tuple[np.ndarray, dict]:
    """Run the detector on the ground-truth rows of every camera of one capture.

    Returns
    -------
    kps : (rows, cameras, 26, 3) ndarray
    labs : dict
        ``{(row, camera): (labels, mask)}`` where the capture has a true silhouette.
    """
    kps = np.full((len(rows), len(names), N_JOINTS, 3), np.nan)
    labs: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    for i, k in enumerate(rows):
        for c, name in enumerate(names):
            size = cap.source(name).size
            f = int(truth[name][0][k])
            image = cap.read(name, f)
            mask = _read_mask(root, name, f, size)
            tally.have_masks &= mask is not None
            t = time.perf_counter()
            det = detector.detect(image, camera=name, index=f, matte=mask if use_matte else None)
            tally.seconds += time.perf_counter() - t
            kp = det.keypoints
            if kp is None:
                kp = belief_peaks(det.beliefs, size=size)
            kps[i, c] = kp
            if mask is not None:
                labs[(i, c)] = (_image_labels(det, kp, size, mask, sigma_rel=sigma_rel, min_belief=min_belief), mask)
            tally.images += 1
            if advance:
                advance(1)
    return kps, labs


def _score_capture(cap: Any, names: Sequence[str], rows: Sequence[int], truth: dict, kps: np.ndarray,
                   labs: dict, swaps: np.ndarray, tally: _Tally, *, alpha: float, sigma_rel: float,
                   min_belief: float) -> None:
    """Add one capture's PCK, pixel errors and label accuracy to ``tally``."""
    mirror = list(MIRROR)
    for i, k in enumerate(rows):
        for c, name in enumerate(names):
            uv, vis = truth[name][1][k], truth[name][2][k]
            ok, cnt, thr = pck(kps[i, c], uv, vis, alpha=alpha)
            tally.correct += ok
            tally.counted += cnt
            ok_m, _, _ = pck(kps[i, c][mirror], uv, vis, alpha=alpha)
            tally.any_side += ok | ok_m
            dist = np.linalg.norm(kps[i, c, :, :2] - uv, axis=-1)
            tally.errors.append(np.where(cnt.astype(bool) & np.isfinite(dist), dist, np.nan))
            if (i, c) in labs:
                lab, mask = labs[(i, c)]
                if swaps[i, c].any():
                    lut = np.arange(256, dtype=np.uint8)
                    lut[1:N_JOINTS + 1] = swap_permutation(swaps[i, c]) + 1
                    lab = lut[lab]
                gt_lab = ground_truth_labels(uv, cap.source(name).size, matte=mask, sigma_rel=sigma_rel,
                                             min_belief=min_belief)
                inside = mask >= 0.5
                tally.lab_ok += int((lab[inside] == gt_lab[inside]).sum())
                tally.lab_n += int(inside.sum())


def _evaluation(tally: _Tally, *, alpha: float, use_matte: bool, captures: Sequence[Path]) -> LabellerEvaluation:
    """The figures of ``tally``."""
    with np.errstate(invalid="ignore", divide="ignore"):
        per = tally.correct / tally.counted
    err = np.array(tally.errors).reshape(-1, N_JOINTS)
    found = np.isfinite(err)
    correct, counted, n_img, seconds = tally.correct, tally.counted, tally.images, tally.seconds

    def _median(values: np.ndarray) -> float:
        return float(np.median(values)) if values.size else float("nan")
    return LabellerEvaluation(
        images=n_img, pck=float(correct.sum() / max(1, counted.sum())),
        pck_per_joint={n: float(v) for n, v in zip(JOINT_NAMES, per, strict=True)}, joints=int(counted.sum()),
        label_accuracy=(tally.lab_ok / tally.lab_n) if (tally.have_masks and tally.lab_n) else None,
        label_pixels=tally.lab_n,
        seconds=seconds, images_per_s=n_img / seconds if seconds > 0 else float("nan"), alpha=alpha,
        use_matte=use_matte, captures=[str(c) for c in captures],
        pck_any_side=float(tally.any_side.sum() / max(1, counted.sum())), sides_resolved=tally.resolved_any,
        error_px_median=_median(err[found]),
        error_px_p90=float(np.percentile(err[found], 90)) if found.any() else float("nan"),
        error_px_median_per_joint={n: _median(err[:, j][found[:, j]]) for j, n in enumerate(JOINT_NAMES)},
    )


def evaluate_labeller(
    captures: Sequence[Path],
    detector: Any,
    *,
    frame_step: int = 1,
    cameras: Sequence[str] | None = None,
    use_matte: bool = True,
    alpha: float = 0.1,
    sigma_rel: float = DEFAULT_SIGMA_REL,
    min_belief: float = DEFAULT_MIN_BELIEF,
    max_images: int | None = None,
    sides: str = "auto",
    advance: Callable[[int], None] | None = None,
) -> LabellerEvaluation:
    """Score a detector backend on captures with 2D ground truth (module docstring).

    Parameters
    ----------
    captures : sequence of Path
        Capture folders (``ground_truth/joints2d``; ``ground_truth/masks`` for label accuracy).
    detector : Detector
        A :mod:`semvol_cli.detectors` backend (e.g. ``create_detector("cpm")``).
    frame_step : int
        Score every ``frame_step``-th frame.
    cameras : sequence of str, optional
        Only these cameras.
    use_matte : bool
        Pass the true silhouette to the detector as its matte (else it gets none).
    alpha : float
        PCK threshold.
    sigma_rel, min_belief : float
        Label rendering of keypoint-only detections and of the ground truth.
    max_images : int, optional
        Stop after this many images (spread over the captures by ``frame_step``).
    sides : {"auto", "resolve", "keep"}
        As the label stage (:func:`~semvol_cli.pipeline.label.write_label_store`): make the left and
        right limbs consistent across each capture's cameras before scoring (``"auto"``: when the
        detector orders them by image position).  What a user's labels store holds.
    advance : callable, optional
        Called with 1 per image.

    Returns
    -------
    LabellerEvaluation
    """
    if sides not in SIDES_MODES:
        raise ConfigError(f"sides {sides!r}: choose one of {', '.join(SIDES_MODES)}")
    tally = _Tally()
    prepared = False
    for root in (Path(c) for c in captures):
        if max_images is not None and tally.images >= max_images:
            break
        with load_capture(root) as cap:
            names = [n for n in cap.names if cameras is None or n in cameras]
            if not prepared:
                detector.prepare(cameras=names, sizes={n: cap.source(n).size for n in names}, frames=list(cap.frames))
                prepared = True
            truth = {n: read_joints2d_csv(root / "ground_truth" / "joints2d" / f"{n}.csv") for n in names}
            rows = list(range(0, len(truth[names[0]][0]), frame_step))
            if max_images is not None:
                rows = rows[:max(0, -(-(max_images - tally.images) // len(names)))]
            kps, labs = _detect_capture(cap, root, names, rows, truth, detector, tally, use_matte=use_matte,
                                        sigma_rel=sigma_rel, min_belief=min_belief, advance=advance)
            swaps = np.zeros((len(rows), len(names), len(SIDE_CHAINS)), dtype=bool)
            if len(names) >= 2 and (sides == "resolve" or (sides == "auto" and getattr(detector, "sides", "body")
                                                          == "image")):
                res = resolve_sides([cap.rig[n] for n in names], kps)
                kps, swaps = res.keypoints, res.swaps
                tally.resolved_any = True
            _score_capture(cap, names, rows, truth, kps, labs, swaps, tally, alpha=alpha, sigma_rel=sigma_rel,
                           min_belief=min_belief)
    return _evaluation(tally, alpha=alpha, use_matte=use_matte, captures=captures)
