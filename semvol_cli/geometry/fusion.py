"""Fusing the network's 3D joints with the 2D detections they were made from (pure numpy).

The volumetric network reads a 32³ grid of ~7 cm voxels: it knows where the body is and which
joint is which, but not to the centimetre. The 2D detector knows each joint's pixel to a few
pixels, but two views leave a joint's depth poorly conditioned where their rays meet at a
narrow angle, and a missed or wrong detection ruins a triangulation. Each joint here is the
point that best agrees with both, in metres:

.. math::

    X^* = \\arg\\min_X \\; \\sum_v c_v \\, \\lVert (I - d_v d_v^\\top)(X - o_v) \\rVert^2
          + \\lambda \\, \\lVert X - X_{net} \\rVert^2

the confidence-weighted squared distances from the rays of the views' detections (camera centre
``o_v``, unit direction ``d_v``) plus ``λ`` times the squared distance from the network's joint.
It is a 3×3 linear system per joint and frame. A ray counts only where it passes within
``agree_m`` of at least half of the joint's other rays (:func:`consistent_rays`): wrong
detections rarely meet, so a detector that fails on some footage (the packaged cpm on real
video) falls back to the network instead of dragging it away. With no detection the joint is the network's;
with one it is moved onto that ray at the network's depth; with two it is near their
triangulation, pulled towards the network where the rays are nearly parallel. ``λ`` is the
ratio of the variances: ``λ = c σ_ray² / σ_net²`` for rays ``σ_ray`` off the true joint and a
network ``σ_net`` off it (docs/model.md, "Fusing with the 2D detections", for the measurement
that chose the default).

:func:`smooth_joints` then low-pass filters each joint's track with a Gaussian in time
(centred: the tool is offline), over each run of frames with a subject on its own.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semvol_cli.errors import ConfigError, check_shape

__all__ = ["FusionConfig", "consistent_rays", "fill_gaps", "fuse_joints", "segments", "smooth_joints",
           "usable_rays"]


@dataclass(frozen=True, kw_only=True)
class FusionConfig:
    """How ``semvol infer`` fuses the network's joints with the 2D detections.

    Parameters
    ----------
    prior_weight : float
        ``λ`` of the module docstring (per m², relative to a confidence-1 ray); larger trusts the
        network more. Measured in docs/model.md.
    min_confidence : float
        Detections below this confidence are not used (the triangulation baseline's threshold).
    agree_m : float
        A ray counts only where it passes within this many metres of at least half of the
        joint's other rays (:func:`consistent_rays`); 0 switches the check off.
    smooth_s : float
        Standard deviation in seconds of the Gaussian smoothing of each joint's track after the
        fusion; 0 switches it off.
    """

    prior_weight: float = 0.1
    min_confidence: float = 0.3
    agree_m: float = 0.1
    smooth_s: float = 0.067

    def __post_init__(self) -> None:
        if not np.isfinite(self.prior_weight) or self.prior_weight <= 0:
            raise ConfigError(f"fusion prior weight must be > 0 (got {self.prior_weight})")
        if not 0 <= self.min_confidence <= 1:
            raise ConfigError(f"fusion min_confidence must be in [0, 1] (got {self.min_confidence})")
        if not np.isfinite(self.agree_m) or self.agree_m < 0:
            raise ConfigError(f"fusion agree_m must be >= 0 metres (got {self.agree_m})")
        if not np.isfinite(self.smooth_s) or self.smooth_s < 0:
            raise ConfigError(f"fusion smooth_s must be >= 0 seconds (got {self.smooth_s})")

    def to_dict(self) -> dict[str, float]:
        return {"prior_weight": self.prior_weight, "min_confidence": self.min_confidence, "agree_m": self.agree_m,
                "smooth_s": self.smooth_s}


def _line_gaps(o1: np.ndarray, d1: np.ndarray, o2: np.ndarray, d2: np.ndarray) -> np.ndarray:
    """Distance between the lines ``o1 + s d1`` and ``o2 + t d2`` (unit ``d``; ``(..., 3)``)."""
    w = o2 - o1
    n = np.cross(d1, d2)
    nn = np.linalg.norm(n, axis=-1)
    skew = np.abs(np.sum(w * n, axis=-1)) / np.maximum(nn, 1e-12)
    parallel = np.linalg.norm(w - np.sum(w * d1, axis=-1, keepdims=True) * d1, axis=-1)
    return np.where(nn > 1e-9, skew, parallel)


def consistent_rays(centres: np.ndarray, directions: np.ndarray, use: np.ndarray, agree_m: float) -> np.ndarray:
    """Which rays pass within ``agree_m`` metres of at least half of the point's other usable rays.

    "Half" is rounded up and at least one: of 2 rays each needs the other, of 4 each needs 2 of
    the other 3, of 8 each needs 4 of 7 — so two wrong detections that happen to meet do not
    outvote the rest, and a ray with no usable partner does not count.

    Parameters
    ----------
    centres : (V, 3) ndarray
    directions : (T, V, J, 3) ndarray
        Unit directions (values where ``use`` is False are ignored).
    use : (T, V, J) bool ndarray
        The usable rays.
    agree_m : float
        Metres; the distance is between the infinite lines.

    Returns
    -------
    (T, V, J) bool ndarray
    """
    d = np.where(use[..., None], directions, 0.0)
    partners = np.zeros(use.shape, dtype=np.int64)
    for a in range(len(centres)):
        for b in range(a + 1, len(centres)):
            meet = use[:, a] & use[:, b] & (_line_gaps(centres[a], d[:, a], centres[b], d[:, b]) <= agree_m)
            partners[:, a] += meet
            partners[:, b] += meet
    others = use.sum(axis=1, keepdims=True) - 1
    return use & (partners >= np.maximum(1, (others + 1) // 2))


def usable_rays(prior: np.ndarray, centres: np.ndarray, directions: np.ndarray, confidence: np.ndarray, *,
                min_confidence: float = 0.0, agree_m: float | None = None) -> np.ndarray:
    """The rays :func:`fuse_joints` counts, ``(T, V, J)`` bool (shapes as there).

    A ray counts where its direction and confidence are finite, the confidence is positive and
    ``>= min_confidence``, the joint's prior is known and, with ``agree_m`` (> 0), it agrees with
    half of the joint's other usable rays (:func:`consistent_rays`).
    """
    known = np.all(np.isfinite(prior), axis=-1)
    use = (np.all(np.isfinite(directions), axis=-1) & np.isfinite(confidence) & (confidence >= min_confidence)
           & (confidence > 0) & known[:, None])
    if agree_m:
        use = consistent_rays(centres, directions, use, float(agree_m))
    return use


def fuse_joints(prior: np.ndarray, centres: np.ndarray, directions: np.ndarray, confidence: np.ndarray, *,
                prior_weight: float = 0.1, min_confidence: float = 0.0, agree_m: float | None = None) -> np.ndarray:
    """The points closest to the detections' rays and to the network's joints (module docstring).

    Parameters
    ----------
    prior : (T, J, 3) ndarray
        The network's joints in world metres; NaN where absent (the output is NaN there too).
    centres : (V, 3) ndarray
        Camera centres in world metres.
    directions : (T, V, J, 3) ndarray
        Unit world directions of the rays through the detections; NaN where a view has none.
    confidence : (T, V, J) ndarray
        Detection confidences; a ray counts with weight ``confidence`` where it is finite and
        ``>= min_confidence`` (and positive).
    prior_weight : float
        ``λ`` (> 0).
    min_confidence : float
    agree_m : float, optional
        When given (> 0), a ray counts only where :func:`consistent_rays` says it agrees with
        half of the others.

    Returns
    -------
    (T, J, 3) ndarray
        Fused joints in world metres.
    """
    prior = np.asarray(prior, dtype=np.float64)
    check_shape("prior", prior, (None, None, 3))
    t, j = prior.shape[:2]
    centres = np.asarray(centres, dtype=np.float64)
    check_shape("centres", centres, (None, 3))
    v = centres.shape[0]
    directions = np.asarray(directions, dtype=np.float64)
    check_shape("directions", directions, (t, v, j, 3))
    confidence = np.asarray(confidence, dtype=np.float64)
    check_shape("confidence", confidence, (t, v, j))
    if not np.isfinite(prior_weight) or prior_weight <= 0:
        raise ConfigError(f"prior_weight must be > 0 (got {prior_weight})")
    known = np.all(np.isfinite(prior), axis=-1)
    use = usable_rays(prior, centres, directions, confidence, min_confidence=min_confidence, agree_m=agree_m)
    a = np.broadcast_to(prior_weight * np.eye(3), (t, j, 3, 3)).copy()
    b = prior_weight * np.where(known[..., None], prior, 0.0)
    for i in range(v):
        w = np.where(use[:, i], confidence[:, i], 0.0)
        d = np.where(use[:, i, ..., None], directions[:, i], 0.0)
        m = np.eye(3) - d[..., :, None] * d[..., None, :]  # projector orthogonal to the ray
        a += w[..., None, None] * m
        b += w[..., None] * (m @ centres[i])
    out = np.linalg.solve(a, b[..., None])[..., 0]
    out[~known] = np.nan
    return out


def segments(present: np.ndarray) -> list[tuple[int, int]]:
    """``[start, stop)`` of each run of True in a ``(T,)`` boolean array."""
    p = np.concatenate([[False], np.asarray(present, dtype=bool), [False]])
    edges = np.flatnonzero(p[1:] != p[:-1])
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _gaussian_kernel(sigma: float) -> np.ndarray:
    half = max(1, int(np.ceil(3.0 * sigma)))
    x = np.arange(-half, half + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


def smooth_joints(joints: np.ndarray, sigma_frames: float) -> np.ndarray:
    """Centred Gaussian smoothing of each joint's track, run by run of finite frames.

    Parameters
    ----------
    joints : (T, J, 3) ndarray
        NaN where absent; a frame counts as present where all its joints are finite.
    sigma_frames : float
        Standard deviation in frames (0: a copy). The ends of a run are padded with their edge
        values, so a run's first and last frames keep their level.

    Returns
    -------
    (T, J, 3) ndarray
    """
    joints = np.asarray(joints, dtype=np.float64)
    check_shape("joints", joints, (None, None, 3))
    out = joints.copy()
    if sigma_frames < 0 or not np.isfinite(sigma_frames):
        raise ConfigError(f"sigma_frames must be >= 0 (got {sigma_frames})")
    if sigma_frames == 0:
        return out
    kernel = _gaussian_kernel(float(sigma_frames))
    half = len(kernel) // 2
    present = np.all(np.isfinite(joints), axis=(1, 2))
    for s0, s1 in segments(present):
        seg = joints[s0:s1]
        padded = np.concatenate([np.repeat(seg[:1], half, axis=0), seg, np.repeat(seg[-1:], half, axis=0)])
        acc = np.zeros_like(seg)
        for k, w in enumerate(kernel):
            acc += w * padded[k:k + len(seg)]
        out[s0:s1] = acc
    return out


def fill_gaps(joints: np.ndarray) -> np.ndarray:
    """Each coordinate's NaN frames linearly interpolated between its finite ones (edges held).

    For smoothing a track with holes (a triangulation's missing joints) as :func:`smooth_joints`
    smooths a complete one. A coordinate finite in no frame stays NaN.

    Parameters
    ----------
    joints : (T, J, 3) ndarray

    Returns
    -------
    (T, J, 3) ndarray
    """
    joints = np.asarray(joints, dtype=np.float64)
    check_shape("joints", joints, (None, None, 3))
    out = joints.copy()
    flat = out.reshape(out.shape[0], -1)
    t = np.arange(flat.shape[0])
    for k in range(flat.shape[1]):
        ok = np.isfinite(flat[:, k])
        if ok.any() and not ok.all():
            flat[~ok, k] = np.interp(t[~ok], t[ok], flat[ok, k])
    return out
