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
network ``σ_net`` off it. By default (``prior_weight="auto"``) it is estimated per take from
the take itself (:func:`estimate_prior_weight`): ``σ_ray`` from how far the agreeing rays miss
their own triangulation, ``σ_net`` from how far the network's joints are from it, less the
triangulation's own spread; so a detector better than the network (OpenPose on real video)
is trusted more, and one worse less. docs/model.md, "Fusing with the 2D detections", has the
measurements.

:func:`smooth_joints` then low-pass filters each joint's track with a Gaussian in time
(centred: the tool is offline), over each run of frames with a subject on its own.

Where a joint has no agreeing rays in a frame (two views that disagree, or only one view that
sees it) the network's joint alone is a poor answer, but the same joint a few frames away
usually had agreeing rays, and the network's error changes slowly. :func:`correct_prior` adds to
the network's joint the fusion's offset (fused minus network) interpolated in time from those
frames, and :func:`lone_ray_weights` lets the one usable ray nearest that corrected joint count
there when it passes close to it, before those joint-frames are fused again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from semvol_cli.errors import ParameterError, check_shape
from semvol_cli.geometry.joint_filters import fill_gaps as fill_gaps_within
from semvol_cli.geometry.joint_filters import runs as segments
from semvol_cli.joints import SIDE_CHAINS

__all__ = ["AUTO", "FUSION_SIDES", "PRIOR_SIDE_CHAINS", "FusionConfig", "PriorWeightEstimate", "consistent_rays",
           "correct_prior", "estimate_prior_weight", "fill_gaps", "fuse_joints", "gaussian_nearest", "lone_ray_weights",
           "ray_distances", "segments", "smooth_joints", "trusted_joints", "usable_rays"]

#: ``FusionConfig.prior_weight`` meaning "estimate it per take" (:func:`estimate_prior_weight`)
AUTO = "auto"
#: upper bounds of the fusion's options (a longer smoothing flattens any motion; beyond them the
#: kernels grow with the value)
MAX_SMOOTH_S = 10.0
MAX_GAP_FILL_S = 60.0
MAX_DISTANCE_M = 10.0
#: the estimate is clipped to this range (per m², relative to a confidence-1 ray)
AUTO_RANGE = (1e-4, 10.0)
#: with fewer joint-frames of 2+ counted rays than this, ``"auto"`` falls back to :data:`FALLBACK_WEIGHT`
AUTO_MIN_SAMPLES = 20
#: the ``FusionConfig.sides`` choices
FUSION_SIDES = ("prior", "labels")
#: the limb chains that ``sides="prior"`` decides: the arms, which 2 views resolve worst by
#: themselves; the legs' own resolution (knees and feet give the body's facing) beat the network's
#: joints on the held-out captures (docs/model.md, "Which limb is which")
PRIOR_SIDE_CHAINS = ("arms",)
#: the fixed weight measured best on the held-out synthetic captures (docs/model.md)
FALLBACK_WEIGHT = 0.1
#: the gap fill corrects a joint only where at least this share of its frames had 2 agreeing
#: rays (:func:`trusted_joints`): a detector that fails on the footage leaves few, and their
#: offsets would spread its errors over the take (docs/model.md, "Joint-frames without agreeing rays")
GAP_FILL_MIN_SHARE = 0.5


@dataclass(frozen=True, kw_only=True)
class FusionConfig:
    """How ``semvol infer`` fuses the network's joints with the 2D detections.

    Parameters
    ----------
    prior_weight : float or "auto"
        ``λ`` of the module docstring (per m², relative to a confidence-1 ray); larger trusts the
        network more. ``"auto"`` (the default) estimates it per take
        (:func:`estimate_prior_weight`). Measured in docs/model.md.
    min_confidence : float
        Detections below this confidence are not used (the triangulation baseline's threshold).
    agree_m : float
        A ray counts only where it passes within this many metres of at least half of the
        joint's other rays (:func:`consistent_rays`); 0 switches the check off.
    smooth_s : float
        Standard deviation in seconds of the Gaussian smoothing of each joint's track after the
        fusion; 0 switches it off.
    sides : {"prior", "labels"}
        ``"prior"``: before the fusion, each frame's left and right arms of the views are
        exchanged where that brings their triangulation clearly nearer the network's joints
        (:func:`~semvol_cli.geometry.sides.prior_swaps` over :data:`PRIOR_SIDE_CHAINS`; with 2
        views every assignment, with more only left and right in 3D), for labels whose sides
        are image-ordered (the cpm's; a detector's own body sides are kept); ``"labels"``: the
        labels store's sides as they are.
    side_chains : tuple of str
        The limb chains (:data:`~semvol_cli.joints.SIDE_CHAINS` names) that ``sides="prior"``
        decides (default :data:`PRIOR_SIDE_CHAINS`).
    gap_fill_s : float
        Joint-frames with fewer than 2 agreeing rays are fused again around the network's joint
        corrected by the fusion's offset in the nearest frames that had them
        (:func:`correct_prior`), up to this many seconds away; 0 switches it off.
    lone_ray_m : float
        In those joint-frames, where no ray counts, the usable ray nearest the corrected joint
        counts if it passes within this many metres of it (:func:`lone_ray_weights`); 0
        switches it off.
    """

    prior_weight: float | str = AUTO
    min_confidence: float = 0.3
    agree_m: float = 0.1
    smooth_s: float = 0.067
    sides: str = "prior"
    side_chains: tuple[str, ...] = PRIOR_SIDE_CHAINS
    gap_fill_s: float = 1.0
    lone_ray_m: float = 0.3

    def __post_init__(self) -> None:
        w = self.prior_weight
        if isinstance(w, str):
            if w != AUTO:
                raise ParameterError(f"prior_weight={w!r}: give a number > 0 (per m²) or {AUTO}", "prior_weight")
        elif isinstance(w, bool) or not np.isfinite(w) or w <= 0:
            raise ParameterError(f"prior_weight={w}: give a number > 0 (per m²) or {AUTO}", "prior_weight")
        if not 0 <= self.min_confidence <= 1:
            raise ParameterError(f"fusion min_confidence {self.min_confidence}: give a confidence in [0, 1]")
        # (parameter, unit, upper bound): the bounds keep the smoothing kernels and searches finite
        for name, unit, most in (("agree_m", "metres", MAX_DISTANCE_M), ("smooth_s", "seconds", MAX_SMOOTH_S),
                                 ("gap_fill_s", "seconds", MAX_GAP_FILL_S), ("lone_ray_m", "metres", MAX_DISTANCE_M)):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0 <= value <= most):
                raise ParameterError(f"{name}={value}: give {unit} from 0 (off) to {most:g}", name)
        if self.sides not in FUSION_SIDES:
            raise ParameterError(f"sides={self.sides!r}: choose {' or '.join(FUSION_SIDES)}", "sides")
        bad = [k for k in self.side_chains if k not in SIDE_CHAINS]
        if bad or not self.side_chains:
            raise ParameterError(f"side_chains={list(self.side_chains)}: choose from {', '.join(SIDE_CHAINS)}",
                                 "side_chains")

    def to_dict(self) -> dict[str, float | str | list[str]]:
        return {"prior_weight": self.prior_weight, "min_confidence": self.min_confidence, "agree_m": self.agree_m,
                "smooth_s": self.smooth_s, "sides": self.sides, "side_chains": list(self.side_chains),
                "gap_fill_s": self.gap_fill_s, "lone_ray_m": self.lone_ray_m}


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


def _checked_rays(prior, centres, directions, confidence, name: str):
    """The four ray arrays as float64, shapes checked: (T, J, 3), (V, 3), (T, V, J, 3), (T, V, J)."""
    prior = np.asarray(prior, dtype=np.float64)
    check_shape("prior", prior, (None, None, 3))
    t, j = prior.shape[:2]
    centres = np.asarray(centres, dtype=np.float64)
    check_shape("centres", centres, (None, 3))
    v = centres.shape[0]
    directions = np.asarray(directions, dtype=np.float64)
    check_shape("directions", directions, (t, v, j, 3))
    confidence = np.asarray(confidence, dtype=np.float64)
    check_shape(name, confidence, (t, v, j))
    return prior, centres, directions, confidence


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
    prior, centres, directions, confidence = _checked_rays(prior, centres, directions, confidence, "confidence")
    t, j = prior.shape[:2]
    v = centres.shape[0]
    if not np.isfinite(prior_weight) or prior_weight <= 0:
        raise ParameterError(f"prior_weight must be > 0 (got {prior_weight})")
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


def correct_prior(prior: np.ndarray, fused: np.ndarray, good: np.ndarray, *, max_gap_frames: float) -> np.ndarray:
    """The network's joints plus the fusion's offset, interpolated in time from the good frames.

    For each joint the offset ``fused − prior`` of the frames where ``good`` holds is linearly
    interpolated over the others (and held beyond the first and last good frame); a frame more
    than ``max_gap_frames`` from every good frame of its joint keeps the prior as it is.

    Parameters
    ----------
    prior : (T, J, 3) ndarray
        The network's joints, metres; NaN where absent (NaN in the output too).
    fused : (T, J, 3) ndarray
        The fused joints of the same frames, metres.
    good : (T, J) bool ndarray
        The joint-frames whose offset is trusted (2 or more agreeing rays).
    max_gap_frames : float
        Frames (>= 0).

    Returns
    -------
    (T, J, 3) ndarray
        Metres; equal to ``fused`` where ``good`` holds.
    """
    prior = np.asarray(prior, dtype=np.float64)
    check_shape("prior", prior, (None, None, 3))
    t, j = prior.shape[:2]
    fused = np.asarray(fused, dtype=np.float64)
    check_shape("fused", fused, (t, j, 3))
    good = np.asarray(good, dtype=bool)
    check_shape("good", good, (t, j))
    if not np.isfinite(max_gap_frames) or max_gap_frames < 0:
        raise ParameterError(f"max_gap_frames must be >= 0 (got {max_gap_frames})")
    delta = fused - prior
    good = good & np.all(np.isfinite(delta), axis=-1)
    out = prior.copy()
    frames = np.arange(t)
    for k in range(j):
        at = np.flatnonzero(good[:, k])
        if at.size == 0:
            continue
        offset = np.stack([np.interp(frames, at, delta[at, k, c]) for c in range(3)], axis=-1)
        nxt = np.minimum(np.searchsorted(at, frames), at.size - 1)  # the first good frame at or after
        prev = np.maximum(nxt - 1, 0)
        nearest = np.minimum(np.abs(at[nxt] - frames), np.abs(frames - at[prev]))  # O(T log T), long takes too
        out[:, k] += np.where((nearest <= max_gap_frames)[:, None], offset, 0.0)
    return out


def trusted_joints(good: np.ndarray, known: np.ndarray, *, min_share: float = GAP_FILL_MIN_SHARE) -> np.ndarray:
    """The joints whose fusion offset :func:`correct_prior` may spread, ``(J,)`` bool.

    A joint is trusted where ``good`` holds in at least ``min_share`` of the frames where it is
    ``known`` (and in one at least).

    Parameters
    ----------
    good, known : (T, J) bool ndarray
    min_share : float
        In [0, 1].
    """
    good, known = np.asarray(good, dtype=bool), np.asarray(known, dtype=bool)
    check_shape("good", good, (None, None))
    check_shape("known", known, good.shape)
    if not 0 <= min_share <= 1:
        raise ParameterError(f"min_share must be in [0, 1] (got {min_share})")
    n_good = (good & known).sum(axis=0)
    return (n_good > 0) & (n_good >= min_share * known.sum(axis=0))


def ray_distances(points: np.ndarray, centres: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Distance (metres) of each joint from each view's ray, ``(T, V, J)``.

    ``points`` is ``(T, J, 3)``, ``centres`` ``(V, 3)``, ``directions`` ``(T, V, J, 3)`` unit
    vectors; NaN where a direction or a point is.
    """
    w = points[:, None] - centres[None, :, None, :]
    along = np.sum(w * directions, axis=-1, keepdims=True)
    return np.linalg.norm(w - along * directions, axis=-1)


def lone_ray_weights(reference: np.ndarray, centres: np.ndarray, directions: np.ndarray, confidence: np.ndarray,
                     usable: np.ndarray, counted: np.ndarray, *, within_m: float) -> np.ndarray:
    """Ray weights where, in each joint-frame with no counted ray, the usable ray nearest
    ``reference`` counts too if it passes within ``within_m`` metres of it.

    Parameters
    ----------
    reference : (T, J, 3) ndarray
        The joints the rays are judged against (:func:`correct_prior`), metres.
    centres : (V, 3) ndarray
    directions : (T, V, J, 3) ndarray
    confidence : (T, V, J) ndarray
    usable : (T, V, J) bool ndarray
        Rays with a detection of enough confidence (:func:`usable_rays` without ``agree_m``).
    counted : (T, V, J) bool ndarray
        Rays that count already (:func:`usable_rays` with it).
    within_m : float

    Returns
    -------
    (T, V, J) ndarray
        The confidence where a ray counts, else 0.
    """
    reference, centres, directions, confidence = _checked_rays(reference, centres, directions, confidence,
                                                               "confidence")
    check_shape("usable", usable, confidence.shape)
    check_shape("counted", counted, confidence.shape)
    weights = np.where(counted, confidence, 0.0)
    dist = np.where(usable, ray_distances(reference, centres, np.where(usable[..., None], directions, 0.0)), np.inf)
    best = np.argmin(dist, axis=1)  # (T, J)
    best_dist = np.take_along_axis(dist, best[:, None], axis=1)[:, 0]
    lone = ~counted.any(axis=1) & (best_dist <= within_m)
    tt, jj = np.nonzero(lone)
    weights[tt, best[tt, jj], jj] = confidence[tt, best[tt, jj], jj]
    return weights


@dataclass(frozen=True, kw_only=True)
class PriorWeightEstimate:
    """What :func:`estimate_prior_weight` measured on one take.

    Attributes
    ----------
    weight : float
        ``λ = σ_ray² / σ_net²``, clipped to :data:`AUTO_RANGE`; :data:`FALLBACK_WEIGHT` when
        ``samples < AUTO_MIN_SAMPLES``.
    sigma_ray_m, sigma_net_m : float or None
        Metres, per axis: the rays' spread about the joints, the network's (None without samples).
    samples : int
        Joint-frames with 2 or more counted rays.
    fallback : bool
        Too few samples: the weight is :data:`FALLBACK_WEIGHT`.
    """

    weight: float
    sigma_ray_m: float | None
    sigma_net_m: float | None
    samples: int
    fallback: bool

    def to_dict(self) -> dict[str, float | int | bool | None]:
        def r(v: float | None) -> float | None:
            return None if v is None else round(float(v), 6)

        return {"weight": r(self.weight), "sigma_ray_m": r(self.sigma_ray_m), "sigma_net_m": r(self.sigma_net_m),
                "samples": self.samples, "fallback": self.fallback}


def _chi2_3_cdf(x: float) -> float:
    return math.erf(math.sqrt(x / 2.0)) - math.sqrt(2.0 * x / math.pi) * math.exp(-x / 2.0)


def _trimmed_chi2_mean(keep: float) -> float:
    """Mean of a chi-square of 3 degrees of freedom below its ``keep`` quantile (3 for ``keep = 1``)."""
    if keep >= 1.0:
        return 3.0
    lo, hi = 0.0, 100.0
    for _ in range(100):  # the quantile, by bisection
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _chi2_3_cdf(mid) < keep else (lo, mid)
    q = 0.5 * (lo + hi)
    cdf5 = _chi2_3_cdf(q) - (q / 2.0) ** 1.5 * math.exp(-q / 2.0) / math.gamma(2.5)
    return 3.0 * cdf5 / keep  # x f_3(x) = 3 f_5(x)


def estimate_prior_weight(prior: np.ndarray, centres: np.ndarray, directions: np.ndarray, weights: np.ndarray, *,
                          trim: float = 0.9) -> PriorWeightEstimate:
    """``λ`` for one take from the take itself: the rays' spread against the network's.

    Model: each counted ray misses the true joint by a perpendicular offset of ``σ_ray`` per
    axis (scaled by ``1 / sqrt(c)`` for confidence ``c``), the network's joint is off by
    ``σ_net`` per axis. Over the joint-frames with ``n >= 2`` counted rays:

    * the rays' own triangulation ``X_tri`` (the fusion without the prior) leaves a weighted
      residual ``Σ c ‖P (X_tri - o)‖²`` of expectation ``(2n - 3) σ_ray²``, which gives ``σ_ray²``;
    * ``‖X_tri - X_net‖²`` has expectation ``3 σ_net² + σ_ray² tr(A⁻¹)`` (``A = Σ c P``, the
      triangulation's own spread), which gives ``σ_net²`` (the largest ``1 - trim`` of these
      are left out -- a wrong detection that two views share is not the network's error -- and
      the mean of the rest scaled as a chi-square of 3 degrees of freedom would be);

    and ``λ = σ_ray² / σ_net²``, the weight that makes the fusion the maximum-likelihood point.

    Parameters
    ----------
    prior : (T, J, 3) ndarray
        The network's joints, world metres; NaN where absent.
    centres : (V, 3) ndarray
    directions : (T, V, J, 3) ndarray
        Unit ray directions (ignored where ``weights`` is 0).
    weights : (T, V, J) ndarray
        The rays' weights in the fusion (confidence where counted, 0 elsewhere).
    trim : float
        Share of the joint-frames kept for ``σ_net`` (those closest to the network), in (0, 1].

    Returns
    -------
    PriorWeightEstimate
    """
    prior, centres, directions, weights = _checked_rays(prior, centres, directions, weights, "weights")
    if not 0 < trim <= 1:
        raise ParameterError(f"trim must be in (0, 1] (got {trim})")
    w = np.where(np.isfinite(weights) & (weights > 0), weights, 0.0)
    n = (w > 0).sum(axis=1)
    sel = (n >= 2) & np.all(np.isfinite(prior), axis=-1)
    samples = int(sel.sum())
    if samples < AUTO_MIN_SAMPLES:
        return PriorWeightEstimate(weight=FALLBACK_WEIGHT, sigma_ray_m=None, sigma_net_m=None, samples=samples,
                                   fallback=True)
    w, d = w.transpose(1, 0, 2)[:, sel], np.where((w > 0)[..., None], directions, 0.0).transpose(1, 0, 2, 3)[:, sel]
    proj = np.eye(3) - d[..., :, None] * d[..., None, :]  # (V, S, 3, 3)
    a = np.einsum("vs,vsab->sab", w, proj)
    b = np.einsum("vs,vsab,vb->sa", w, proj, centres)
    tri = np.linalg.solve(a, b[..., None])[..., 0]
    miss = np.einsum("vsab,vsb->vsa", proj, tri[None] - centres[:, None])
    rss = np.einsum("vs,vsa,vsa->s", w, miss, miss)
    var_ray = float(rss.sum() / (2 * n[sel] - 3).sum())
    spread = np.trace(np.linalg.inv(a), axis1=-2, axis2=-1)
    gap2 = np.sum((tri - prior[sel]) ** 2, axis=-1)
    keep = gap2 <= np.quantile(gap2, trim)
    # the kept gaps' mean, scaled back to the whole distribution's (as if a scaled chi-square of 3)
    mean_gap2 = gap2[keep].mean() * 3.0 / _trimmed_chi2_mean(trim)
    var_net = float(max((mean_gap2 - var_ray * spread.mean()) / 3.0, 1e-8))
    lo, hi = AUTO_RANGE
    weight = float(np.clip(var_ray / var_net, lo, hi)) if var_ray > 0 else lo
    return PriorWeightEstimate(weight=weight, sigma_ray_m=float(np.sqrt(var_ray)), sigma_net_m=float(np.sqrt(var_net)),
                               samples=samples, fallback=False)


def smooth_joints(joints: np.ndarray, sigma_frames: float, *, ends: str = "hold") -> np.ndarray:
    """Centred Gaussian smoothing of each joint's track, run by run of finite frames.

    Parameters
    ----------
    joints : (T, J, 3) ndarray
        NaN where absent; a frame counts as present where all its joints are finite.
    sigma_frames : float
        Standard deviation in frames (0: a copy).
    ends : {"hold", "line"}
        How a run is continued beyond its ends: ``hold`` repeats the edge values (a run's first and
        last frames keep their level, and a joint moving steadily lags there); ``line`` mirrors the
        track through the edge value (``2 x[0] - x[k]``), so that a steady motion passes unchanged.

    Returns
    -------
    (T, J, 3) ndarray
    """
    joints = np.asarray(joints, dtype=np.float64)
    check_shape("joints", joints, (None, None, 3))
    out = joints.copy()
    if sigma_frames < 0 or not np.isfinite(sigma_frames):
        raise ParameterError(f"sigma_frames must be >= 0 (got {sigma_frames})")
    if sigma_frames == 0:
        return out
    if ends not in ("hold", "line"):
        raise ParameterError(f"ends {ends!r}: choose hold or line")
    present = np.all(np.isfinite(joints), axis=(1, 2))
    half = max(1, int(np.ceil(3.0 * sigma_frames)))
    for s0, s1 in segments(present):
        run = joints[s0:s1]
        if ends == "hold" or len(run) < 2:
            out[s0:s1] = gaussian_nearest(run, float(sigma_frames), half)
            continue
        k = np.minimum(np.arange(1, half + 1), len(run) - 1)
        before, after = 2.0 * run[0] - run[k[::-1]], 2.0 * run[-1] - run[len(run) - 1 - k]
        padded = np.concatenate([before, run, after])
        out[s0:s1] = gaussian_nearest(padded, float(sigma_frames), half)[half:half + len(run)]
    return out


def gaussian_nearest(x: np.ndarray, sigma: float, radius: int) -> np.ndarray:
    """Gaussian low-pass along axis 0 with the edge values repeated beyond the ends.

    What ``scipy.ndimage.gaussian_filter1d(x, sigma, axis=0, mode="nearest", radius=radius)`` computes,
    in numpy (scipy.ndimage costs 0.2 s CPU to import): weights ``exp(-k^2 / (2 sigma^2))`` for
    ``k = -radius..radius``, normalised to sum 1, summed as scipy sums a symmetric kernel (the centre, then
    each pair ``x[t - k] + x[t + k]`` for k = 1, 2, ...), so that the two agree to the last bit or so
    (tests/geometry/test_fusion.py holds them to 1e-12).

    Parameters
    ----------
    x : (T, ...) float64 ndarray
    sigma : float
        Standard deviation, samples (> 0).
    radius : int
        Half-width of the kernel, samples (>= 1).

    Returns
    -------
    (T, ...) float64 ndarray
    """
    x = np.asarray(x, dtype=np.float64)
    k = np.arange(-radius, radius + 1, dtype=np.float64)
    w = np.exp(-0.5 / (sigma * sigma) * k * k)
    w /= w.sum()
    t = x.shape[0]
    idx = np.clip(np.arange(-radius, t + radius), 0, t - 1)
    padded = x[idx]
    out = w[radius] * padded[radius:radius + t]
    for j in range(1, radius + 1):
        out = out + w[radius + j] * (padded[radius + j:radius + j + t] + padded[radius - j:radius - j + t])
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
    return fill_gaps_within(joints, None, hold_edges=True)[0]
