"""Per-joint belief maps, the per-pixel joint labels of Eq. 1, and person selection (pure numpy).

Belief map of joint ``j`` with keypoint ``k_j`` (pixels) and confidence ``c_j``::

    m_j(p) = c_j * max( G(|p - k_j|),  max_b  G(d_b(p)) * (1 - LIMB_FALLOFF * t_b(p)) )
    G(d)   = exp(-d^2 / (2 sigma^2))

where ``b`` runs over the bones of :data:`~semvol_cli.imaging.joint_sets.BONES26` at ``j`` whose
other end is known, ``d_b(p)`` is the distance from ``p`` to the half of bone ``b`` nearest to
``k_j`` (from ``k_j`` to the bone's midpoint) and ``t_b(p)`` in [0, 1] is how far along that half
the nearest point lies.  The point term alone is the classic keypoint heat map; the half-bone
ridges make every joint's map cover the half of each adjacent bone nearest to it, so that the
argmax labels tile the limbs and the trunk instead of marking isolated dots, as the paper's CPM
belief labels do.  The ridge falls from ``c_j`` at the joint to ``(1 - LIMB_FALLOFF) c_j`` at
the midpoint, so each map still peaks at its keypoint, and two joints of equal confidence meet
exactly at the bone's midpoint.

Labels (Eq. 1): ``M(p) = 1 + argmax_j m_j(p)``, and 0 (background) where ``max_j m_j(p)`` is below
``min_belief`` or, given a matte, where the matte is below 0.5.

Pixel coordinates: x right, y down, the centre of the top-left pixel at ``(0, 0)``.  A map at
``scale`` s has pixel centres at full-frame ``(i + 0.5) / s - 0.5``.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from semvol_cli.errors import ParameterError, check_shape
from semvol_cli.imaging.joint_sets import BONES26
from semvol_cli.joints import N_JOINTS

__all__ = [
    "DEFAULT_MIN_BELIEF",
    "DEFAULT_SIGMA_REL",
    "LIMB_FALLOFF",
    "PersonChoice",
    "belief_maps",
    "belief_peaks",
    "labels_from_beliefs",
    "labels_from_keypoints",
    "person_scale_px",
    "select_person",
    "size_score",
]

#: relative drop of a half-bone ridge from the joint (1) to the bone's midpoint
LIMB_FALLOFF = 0.5
#: maps are computed within this many sigmas of a joint's point and half-bones (zero beyond)
TRUNCATE = 3.5
#: default Gaussian sigma as a fraction of the person's size in the image (see person_scale_px)
DEFAULT_SIGMA_REL = 0.03
#: default smallest best belief of a labelled pixel
DEFAULT_MIN_BELIEF = 0.05

_NEIGHBOURS: tuple[tuple[int, ...], ...] = tuple(
    tuple(b if a == j else a for a, b in BONES26 if j in (a, b)) for j in range(N_JOINTS)
)


def _check_keypoints(keypoints: np.ndarray) -> np.ndarray:
    kp = np.asarray(keypoints, dtype=np.float64)
    check_shape("keypoints", kp, (N_JOINTS, 3))
    return kp


def _check_size(size: tuple[int, int]) -> tuple[int, int]:
    w, h = (int(v) for v in size)
    if w < 1 or h < 1:
        raise ParameterError(f"image size must be positive, got {size}")
    return w, h


def _scaled_shape(size: tuple[int, int], scale: float) -> tuple[int, int]:
    if not scale > 0:
        raise ParameterError(f"scale must be positive, got {scale}")
    w, h = size
    return max(1, round(h * scale)), max(1, round(w * scale))


def _joint_windows(kp: np.ndarray, shape: tuple[int, int], sxy: tuple[float, float],
                   sigma_px: float, limbs: bool) -> Iterator[tuple[int, slice, slice, np.ndarray]]:
    """Yield ``(joint, rows, cols, values)`` with the map of each known joint over its window.

    ``kp`` is in full-frame pixels; ``shape`` ``(h, w)`` and ``sxy`` the scale of the output grid.
    """
    h, w = shape
    sx, sy = sxy
    sigma = sigma_px * 0.5 * (sx + sy)
    if not sigma > 0:
        raise ParameterError(f"sigma_px must be positive, got {sigma_px}")
    xy = np.empty((N_JOINTS, 2))
    xy[:, 0] = (kp[:, 0] + 0.5) * sx - 0.5
    xy[:, 1] = (kp[:, 1] + 0.5) * sy - 0.5
    known = np.isfinite(xy).all(axis=1) & (kp[:, 2] > 0)
    inv = np.float32(-0.5 / sigma**2)
    reach = TRUNCATE * sigma
    for j in np.flatnonzero(known):
        p = xy[j]
        mids = [0.5 * (p + xy[n]) for n in _NEIGHBOURS[j] if limbs and known[n]]
        pts = np.array([p, *mids])
        x0 = max(int(np.floor(pts[:, 0].min() - reach)), 0)
        x1 = min(int(np.ceil(pts[:, 0].max() + reach)) + 1, w)
        y0 = max(int(np.floor(pts[:, 1].min() - reach)), 0)
        y1 = min(int(np.ceil(pts[:, 1].max() + reach)) + 1, h)
        if x0 >= x1 or y0 >= y1:
            continue
        gx = (np.arange(x0, x1, dtype=np.float32) - np.float32(p[0]))[None, :]
        gy = (np.arange(y0, y1, dtype=np.float32) - np.float32(p[1]))[:, None]
        val = np.exp((gx * gx + gy * gy) * inv)
        for m in mids:
            vx, vy = np.float32(m[0] - p[0]), np.float32(m[1] - p[1])
            length2 = vx * vx + vy * vy
            if length2 < 1e-6:
                continue
            t = np.clip((gx * vx + gy * vy) / length2, 0.0, 1.0)
            dx, dy = gx - t * vx, gy - t * vy
            ridge = np.exp((dx * dx + dy * dy) * inv) * (1.0 - np.float32(LIMB_FALLOFF) * t)
            np.maximum(val, ridge, out=val)
        val *= np.float32(kp[j, 2])
        yield int(j), slice(y0, y1), slice(x0, x1), val


def belief_maps(keypoints: np.ndarray, size: tuple[int, int], *, sigma_px: float,
                limbs: bool = True, scale: float = 1.0) -> np.ndarray:
    """Dense belief maps of the 26 joints from keypoints.

    Parameters
    ----------
    keypoints : (26, 3) ndarray
        ``x, y`` in full-frame pixels and confidence in [0, 1]; a joint with NaN or confidence 0
        has an all-zero map (and contributes no bone ridges).
    size : (int, int)
        Full frame width and height in pixels.
    sigma_px : float
        Gaussian sigma (point and ridge width) in full-frame pixels.
    limbs : bool
        Add the half-bone ridges (see the module docstring); only point Gaussians otherwise.
    scale : float
        Resolution of the maps relative to the frame: ``h = round(H scale)``, ``w = round(W
        scale)``.

    Returns
    -------
    (26, h, w) float32 ndarray
        ``m_j`` in [0, c_j]; zero farther than 3.5 sigma from a joint's point and half-bones.
    """
    kp = _check_keypoints(keypoints)
    w, h = _check_size(size)
    hs, ws = _scaled_shape((w, h), scale)
    out = np.zeros((N_JOINTS, hs, ws), dtype=np.float32)
    for j, rows, cols, val in _joint_windows(kp, (hs, ws), (ws / w, hs / h), sigma_px, limbs):
        out[j, rows, cols] = val
    return out


def _gate(labels: np.ndarray, best: np.ndarray, min_belief: float, matte: np.ndarray | None,
          ) -> np.ndarray:
    labels[best < min_belief] = 0
    if matte is not None:
        check_shape("matte", matte, labels.shape)
        labels[np.asarray(matte) < 0.5] = 0
    return labels


def labels_from_keypoints(keypoints: np.ndarray, size: tuple[int, int], *, sigma_px: float,
                          limbs: bool = True, min_belief: float = DEFAULT_MIN_BELIEF,
                          matte: np.ndarray | None = None) -> np.ndarray:
    """Eq. 1 labels at full resolution, without materialising the 26 maps.

    Identical to ``labels_from_beliefs(belief_maps(keypoints, size, sigma_px=sigma_px,
    limbs=limbs), min_belief=min_belief, matte=matte)`` but with memory ``O(H W)``.

    Parameters
    ----------
    keypoints : (26, 3) ndarray
    size : (int, int)
        Frame width and height in pixels.
    sigma_px : float
    limbs : bool
    min_belief : float
        Pixels whose best belief is below this are background.
    matte : (H, W) ndarray, optional
        Occupancy in [0, 1]; pixels below 0.5 are background.

    Returns
    -------
    (H, W) uint8 ndarray
        0 = background, ``j + 1`` = joint ``j`` of :data:`~semvol_cli.joints.JOINT_NAMES`.
    """
    kp = _check_keypoints(keypoints)
    w, h = _check_size(size)
    best = np.zeros((h, w), dtype=np.float32)
    labels = np.zeros((h, w), dtype=np.uint8)
    for j, rows, cols, val in _joint_windows(kp, (h, w), (1.0, 1.0), sigma_px, limbs):
        win = best[rows, cols]
        better = val > win
        win[better] = val[better]
        labels[rows, cols][better] = j + 1
    return _gate(labels, best, min_belief, matte)


#: smallest Gaussian sigma of keypoint labels, pixels
MIN_SIGMA_PX = 1.0


def keypoint_labels(keypoints: np.ndarray, size: tuple[int, int], *, sigma_rel: float = DEFAULT_SIGMA_REL,
                    limbs: bool = True, min_belief: float = DEFAULT_MIN_BELIEF,
                    matte: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Eq. 1 labels of one image from a detector's keypoints, the belief width set by the person's size.

    What ``semvol label`` does with imported keypoints, and what the streamed training samples
    do with their simulated detections (:mod:`semvol_cli.training.stream`): one code path, so
    that the network sees the same channels in training and at inference.

    Parameters
    ----------
    keypoints : (26, 3) ndarray
        ``x, y`` in pixels and confidence.
    size : (int, int)
        Frame width and height in pixels.
    sigma_rel : float
        Belief sigma as a fraction of :func:`person_scale_px` (at least :data:`MIN_SIGMA_PX`).
    limbs, min_belief, matte
        As for :func:`labels_from_keypoints`.

    Returns
    -------
    labels : (H, W) uint8 ndarray
    sigma_px : float
        The sigma used.
    """
    sigma = max(MIN_SIGMA_PX, sigma_rel * person_scale_px(keypoints))
    return labels_from_keypoints(keypoints, size, sigma_px=sigma, limbs=limbs, min_belief=min_belief,
                                 matte=matte), sigma


def labels_from_beliefs(beliefs: np.ndarray, *, min_belief: float = DEFAULT_MIN_BELIEF,
                        matte: np.ndarray | None = None, size: tuple[int, int] | None = None,
                        ) -> np.ndarray:
    """Eq. 1: ``M(x, y) = argmax_j m_j(x, y)``, with background.

    Parameters
    ----------
    beliefs : (26, h, w) ndarray
        Belief maps (any non-negative scale; ``min_belief`` is in the same units).
    min_belief : float
        Pixels whose best belief is below this are background (label 0).
    matte : ndarray, optional
        Occupancy in [0, 1] at the output size; pixels below 0.5 are background.
    size : (int, int), optional
        Output width and height; the maps are resized bilinearly one joint at a time (OpenCV's
        pixel-centre convention, the same as :func:`belief_maps`' ``scale``).  ``(w, h)`` of the
        maps by default.

    Returns
    -------
    (H, W) uint8 ndarray
        0 = background, ``j + 1`` = joint ``j``.  Ties go to the lower joint index.
    """
    b = np.asarray(beliefs)
    check_shape("beliefs", b, (N_JOINTS, None, None))
    h, w = b.shape[1:]
    out_w, out_h = (w, h) if size is None else _check_size(size)
    if (out_w, out_h) == (w, h):
        labels = (np.argmax(b, axis=0) + 1).astype(np.uint8)
        return _gate(labels, b.max(axis=0), min_belief, matte)
    import cv2

    best = np.zeros((out_h, out_w), dtype=np.float32)
    labels = np.zeros((out_h, out_w), dtype=np.uint8)
    # the matte gates everything outside the box of its pixels >= 0.5 (or NaN) to background:
    # compare the upsampled maps inside that box only (the same labels, a fraction of the work)
    rows, cols = slice(None), slice(None)
    if matte is not None:
        check_shape("matte", matte, labels.shape)
        keep = ~(np.asarray(matte) < 0.5)
        ys = np.flatnonzero(keep.any(axis=1))
        if ys.size == 0:
            return labels
        xs = np.flatnonzero(keep[ys[0]:ys[-1] + 1].any(axis=0))
        rows, cols = slice(int(ys[0]), int(ys[-1]) + 1), slice(int(xs[0]), int(xs[-1]) + 1)
    win_best, win_labels = best[rows, cols], labels[rows, cols]
    better = np.empty(win_best.shape, dtype=bool)
    for j in range(N_JOINTS):
        up = cv2.resize(np.ascontiguousarray(b[j], dtype=np.float32), (out_w, out_h),
                        interpolation=cv2.INTER_LINEAR)[rows, cols]
        np.greater(up, win_best, out=better)
        np.copyto(win_labels, j + 1, where=better)
        np.fmax(win_best, up, out=win_best)  # = up where better (fmax keeps best over a NaN)
    return _gate(labels, best, min_belief, matte)


def belief_peaks(beliefs: np.ndarray, *, size: tuple[int, int] | None = None) -> np.ndarray:
    """Keypoints at the maxima of belief maps, refined to sub-pixel by a parabola per axis.

    Parameters
    ----------
    beliefs : (26, h, w) ndarray
    size : (int, int), optional
        Full frame width and height the maps cover (their own size by default); the peaks are
        returned in full-frame pixels.

    Returns
    -------
    (26, 3) float64 ndarray
        ``x, y, peak value``; ``NaN, NaN, 0`` for an all-zero (or non-positive) map.
    """
    b = np.asarray(beliefs, dtype=np.float64)
    check_shape("beliefs", b, (N_JOINTS, None, None))
    h, w = b.shape[1:]
    fw, fh = (w, h) if size is None else _check_size(size)
    out = np.full((N_JOINTS, 3), np.nan)
    out[:, 2] = 0.0
    for j in range(N_JOINTS):
        i = int(np.argmax(b[j]))
        y, x = divmod(i, w)
        v = b[j, y, x]
        if not v > 0:
            continue
        pos = [float(x), float(y)]
        for axis, (c, n) in enumerate(((x, w), (y, h))):
            if 0 < c < n - 1:
                lo, hi = (b[j, y, x - 1], b[j, y, x + 1]) if axis == 0 else (b[j, y - 1, x],
                                                                            b[j, y + 1, x])
                den = lo - 2 * v + hi
                if den < 0:
                    pos[axis] += float(np.clip(0.5 * (lo - hi) / den, -0.5, 0.5))
        out[j] = ((pos[0] + 0.5) * fw / w - 0.5, (pos[1] + 0.5) * fh / h - 0.5, v)
    return out


def person_scale_px(keypoints: np.ndarray, *, min_conf: float = 0.1) -> float:
    """Size of a person in the image: the larger side of the box of its confident keypoints.

    Parameters
    ----------
    keypoints : (K, 3) ndarray
    min_conf : float

    Returns
    -------
    float
        Pixels; 0 when fewer than 2 keypoints are confident.
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    ok = (kp[:, 2] >= min_conf) & np.isfinite(kp[:, :2]).all(axis=1)
    if ok.sum() < 2:
        return 0.0
    span = kp[ok, :2].max(axis=0) - kp[ok, :2].min(axis=0)
    return float(span.max())


@dataclass(frozen=True, kw_only=True)
class PersonChoice:
    """Which detected person is the subject.

    Attributes
    ----------
    index : int or None
        The chosen person; None when there is nobody or nobody matches the matte.
    scores : (P,) ndarray
        Score of every person (the rule depends on ``rule``).
    rule : str
        ``"matte"`` (matte agreement), ``"size"`` (no matte: confidence mass times size),
        ``"none"`` (no person).
    """

    index: int | None
    scores: np.ndarray
    rule: str

    @property
    def dropped(self) -> int:
        """How many detected people were not chosen."""
        return len(self.scores) - (self.index is not None)


def size_score(person: np.ndarray, counted: np.ndarray) -> float:
    """How large and complete one detection is: the sum of the confidences of its ``counted``
    joints times the diagonal of their box, px (0 with fewer than 2): :func:`select_person`'s rule
    without a matte.

    Parameters
    ----------
    person : (K, 3) ndarray
        ``x, y, confidence``.
    counted : (K,) bool ndarray
        The joints that count (confident, finite).
    """
    if counted.sum() < 2:
        return 0.0
    xy = person[counted, :2]
    return float(person[counted, 2].sum() * np.hypot(*(xy.max(axis=0) - xy.min(axis=0))))


def select_person(people: np.ndarray, *, matte: np.ndarray | None = None, min_conf: float = 0.1,
                  min_matte_score: float = 0.25) -> PersonChoice:
    """Pick the subject among the people detected in one image.

    With a matte, person ``p`` scores ``0.5 f_in + 0.5 f_box``: ``f_in`` is the fraction of its
    confident keypoints (``conf >= min_conf``) that fall on matte >= 0.5, ``f_box`` the fraction
    of the matte's foreground inside the box of those keypoints (enlarged by 10 % per side) — a
    bystander outside the matte scores near 0 on both, a false detection on part of the subject
    scores low on ``f_box``.  The best person is kept if it scores at least ``min_matte_score``.
    Without a matte the score is the sum of confidences times the box diagonal: the most
    complete, nearest person.

    Parameters
    ----------
    people : (P, K, 3) ndarray
        ``x, y, confidence`` per person (any joint set).
    matte : (H, W) ndarray, optional
        Occupancy in [0, 1].
    min_conf : float
    min_matte_score : float

    Returns
    -------
    PersonChoice
    """
    people = np.asarray(people, dtype=np.float64)
    check_shape("people", people, (None, None, 3))
    n = people.shape[0]
    scores = np.zeros(n)
    if n == 0:
        return PersonChoice(index=None, scores=scores, rule="none")
    ok = (people[..., 2] >= min_conf) & np.isfinite(people[..., :2]).all(axis=-1)
    if matte is None:
        scores[:] = [size_score(people[p], ok[p]) for p in range(n)]
        best = int(np.argmax(scores))
        return PersonChoice(index=best if scores[best] > 0 else None, scores=scores, rule="size")
    fg = np.asarray(matte) >= 0.5
    h, w = fg.shape
    total = max(int(fg.sum()), 1)
    for p in range(n):
        if not ok[p].any():
            continue
        xy = people[p, ok[p], :2]
        xi = np.clip(np.round(xy[:, 0]).astype(int), 0, w - 1)
        yi = np.clip(np.round(xy[:, 1]).astype(int), 0, h - 1)
        inside = (xy[:, 0] > -0.5) & (xy[:, 0] < w - 0.5) & (xy[:, 1] > -0.5) & (xy[:, 1] < h - 0.5)
        f_in = float(np.mean(inside & fg[yi, xi]))
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        pad = 0.1 * (hi - lo)
        x0, y0 = np.clip(np.floor(lo - pad).astype(int), 0, [w, h])
        x1, y1 = np.clip(np.ceil(hi + pad).astype(int) + 1, 0, [w, h])
        f_box = float(fg[y0:y1, x0:x1].sum()) / total
        scores[p] = 0.5 * f_in + 0.5 * f_box
    best = int(np.argmax(scores))
    return PersonChoice(index=best if scores[best] >= min_matte_score else None, scores=scores,
                        rule="matte")
