"""Left and right limbs made consistent across views, and the body's handedness (pure numpy).

2D detectors swap the performer's left and right limbs in some views (a back view looks like a
mirrored front view; our ``cpm`` on small figures cannot tell them apart at all and only
separates the two limbs, :mod:`semvol_cli.imaging.side_peaks`).  A swapped view poisons a
triangulation and every semantic channel built from it.  Geometry can repair it:

1. **Consistency across views.**  For every frame, limb chain (:data:`~semvol_cli.joints.SIDE_CHAINS`:
   legs, arms) and pair of views ``(a, b)``, the chain's joints are triangulated from the two
   views twice, with ``b``'s left and right chains as detected and swapped; the cost of each
   hypothesis is the reprojection error in both views, relative to the person's size in the
   view (the diagonal of its keypoints' box) and clipped at ``clip`` per joint (a joint a view
   misses costs ``clip / 2``).  The per-view swaps minimising the summed cost over all pairs
   are found exhaustively (up to :data:`MAX_EXHAUSTIVE` views; greedily beyond).  This fixes
   the views *relative to each other*.
2. **Handedness in 3D.**  The chains, triangulated from all views after step 1, tell left from
   right by the body's own frame: ``up`` runs from the Hips to the Neck, ``forward`` is where the
   feet point (Foot -> ToeBase) plus where the knees bend (the knee against the hip-ankle line),
   and the performer's left is ``up x forward`` (a right-handed frame).  The score of a chain
   is how far its left joints lie on that side of its right ones (hips and knees for the legs,
   shoulders and upper arms for the arms), in metres.
3. **Over time.**  A frame's absolute choice (swap every view or not) is a two-state Viterbi
   path over the frames: staying with the previous frame's choice costs nothing when the
   chain's 3D joints move continuously and ``(jump / scale)`` otherwise, and each frame pays
   its handedness score against it, so frames with no clear facing direction (straight legs,
   feet hidden) follow their neighbours.

With 2 views, step 1 can only see a swap that moves a joint off the epipolar line: two cameras
at the same height see left and right hips at the same height and cannot tell a swap there
(the handedness and the temporal path still apply).  A 3D estimate of the joints, such as the
volumetric network's, can see it: :func:`prior_swaps` chooses, per frame and chain, the
assignment of the views whose triangulation lies nearest that estimate.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import combinations, product

import numpy as np

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.triangulation import reprojection_errors, triangulate_dlt, triangulate_ransac
from semvol_cli.joints import JOINT_NAMES, N_JOINTS, SIDE_CHAINS

__all__ = ["MAX_EXHAUSTIVE", "MAX_PRIOR_VIEWS", "SideResolution", "apply_swaps", "handedness", "prior_swaps",
           "resolve_sides", "view_swaps"]

#: views searched exhaustively (2^(C-1) assignments per frame and chain); greedy beyond
MAX_EXHAUSTIVE = 12
#: views up to which :func:`prior_swaps` tries every assignment (2^C per frame and chain)
MAX_PRIOR_VIEWS = 2
#: frames triangulated at once by :func:`view_swaps` and :func:`resolve_sides`: with 2 views, resolve_sides took
#: 16 kB a frame in one pass (64 MB for 4000 frames), 3.9 kB in blocks of 256 (16 MB: the take's own arrays)
SIDES_BLOCK = 256
_J = {n: i for i, n in enumerate(JOINT_NAMES)}
#: joints whose left-right offset scores each chain's handedness
_SCORE_PARTS = {"legs": ("UpLeg", "Leg"), "arms": ("Shoulder", "Arm")}


@dataclass(frozen=True, kw_only=True)
class SideResolution:
    """Result of :func:`resolve_sides`.

    Attributes
    ----------
    keypoints : (T, C, 26, 3) ndarray
        The detections with the chosen chains swapped.
    swaps : (T, C, K) bool ndarray
        Whether chain ``k`` (in :data:`~semvol_cli.joints.SIDE_CHAINS` order) of view ``c`` was
        swapped in frame ``t``.
    handedness : (T, K) ndarray
        Step 2's score after the swaps, metres (positive: left on the left; NaN: unknown).
    chains : tuple of str
    """

    keypoints: np.ndarray
    swaps: np.ndarray
    handedness: np.ndarray
    chains: tuple[str, ...]


def _check(cameras: Sequence[Camera], keypoints: np.ndarray) -> np.ndarray:
    kp = np.asarray(keypoints, dtype=np.float64)
    c = len(cameras)
    if kp.ndim != 4 or kp.shape[1:] != (c, N_JOINTS, 3):
        raise ShapeError(f"keypoints: expected (T, {c}, {N_JOINTS}, 3), got {kp.shape}")
    if c < 1:
        raise ParameterError("side resolution needs at least one view")
    return kp


def _person_scale(kp: np.ndarray, min_conf: float) -> np.ndarray:
    """(T, C) diagonal of the box of each view's confident keypoints, pixels (NaN: none)."""
    ok = (kp[..., 2] >= min_conf) & np.isfinite(kp[..., :2]).all(-1)
    xy = np.where(ok[..., None], kp[..., :2], np.nan)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN views
        span = np.nanmax(xy, axis=2) - np.nanmin(xy, axis=2)
    return np.maximum(np.linalg.norm(span, axis=-1), 1.0)


def apply_swaps(keypoints: np.ndarray, swaps: np.ndarray) -> np.ndarray:
    """Swap the left and right chains of the flagged views.

    Parameters
    ----------
    keypoints : (T, C, 26, ...) ndarray
    swaps : (T, C, K) bool ndarray
        Per chain of :data:`~semvol_cli.joints.SIDE_CHAINS`, in its order.

    Returns
    -------
    ndarray
        A copy of ``keypoints`` with the flagged chains exchanged.
    """
    kp = np.array(keypoints, copy=True)
    sw = np.asarray(swaps, dtype=bool)
    if sw.shape != kp.shape[:2] + (len(SIDE_CHAINS),):
        raise ShapeError(f"swaps: expected {kp.shape[:2] + (len(SIDE_CHAINS),)}, got {sw.shape}")
    for k, (lefts, rights) in enumerate(SIDE_CHAINS.values()):
        t, c = np.nonzero(sw[..., k])
        if t.size:
            lo, ro = list(lefts), list(rights)
            left = kp[t, c][:, lo].copy()
            kp[t[:, None], c[:, None], lo] = kp[t, c][:, ro]
            kp[t[:, None], c[:, None], ro] = left
    return kp


def _pair_costs(cameras: Sequence[Camera], kp: np.ndarray, scale: np.ndarray, chain: tuple[tuple[int, ...],
                tuple[int, ...]], *, min_conf: float, clip: float) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Per pair of views, the cost of keeping and of swapping the second view's chain: (T, P, 2)."""
    lefts, rights = (list(x) for x in chain)
    t_count, c = kp.shape[:2]
    pairs = list(combinations(range(c), 2))
    costs = np.zeros((t_count, len(pairs), 2))
    valid = (kp[..., 2] >= min_conf) & np.isfinite(kp[..., :2]).all(-1)
    for p, (a, b) in enumerate(pairs):
        cams = [cameras[a], cameras[b]]
        for s in (0, 1):
            b_l, b_r = (lefts, rights) if s == 0 else (rights, lefts)
            pix = np.stack([kp[:, a][:, lefts + rights, :2], kp[:, b][:, b_l + b_r, :2]])  # (2, T, 2n, 2)
            ok = np.stack([valid[:, a][:, lefts + rights], valid[:, b][:, b_l + b_r]])
            n = pix.shape[2]
            flat = pix.reshape(2, -1, 2)
            w = ok.reshape(2, -1).astype(np.float64)
            pts = triangulate_dlt(cams, np.where(w[..., None] > 0, flat, np.nan), w)
            err = reprojection_errors(cams, pts, np.where(w[..., None] > 0, flat, np.nan))  # (2, T*2n)
            rel = err.reshape(2, t_count, n) / scale[:, [a, b]].T[:, :, None]
            both = np.isfinite(rel).all(axis=0)
            cost = np.where(both, np.minimum(rel.sum(axis=0), clip), 0.5 * clip)
            costs[:, p, s] = cost.sum(axis=1)
    return pairs, costs


def view_swaps(cameras: Sequence[Camera], keypoints: np.ndarray, *, min_conf: float = 0.3,
               clip: float = 0.2, block: int = SIDES_BLOCK) -> np.ndarray:
    """Step 1 (module docstring): per frame, the view swaps that make each chain consistent.

    Parameters
    ----------
    cameras : sequence of Camera
        ``C`` cameras in the order of the keypoints' view axis.
    keypoints : (T, C, 26, 3) ndarray
        Pixels and confidence (NaN where missing).
    min_conf : float
        Detections below this confidence are ignored.
    clip : float
        Largest cost of one joint in a pair of views, as a fraction of the person's size.
    block : int
        Frames whose pairs of views are triangulated at once (each frame on its own: any block gives
        the same swaps).

    Returns
    -------
    (T, C, K) bool ndarray
        Swaps relative to the first view (which is never swapped).
    """
    kp = _check(cameras, keypoints)
    _check_block(block)
    t_count, c = kp.shape[:2]
    out = np.zeros((t_count, c, len(SIDE_CHAINS)), dtype=bool)
    if c < 2:
        return out
    scale = _person_scale(kp, min_conf)
    pairs = list(combinations(range(c), 2))
    for k, chain in enumerate(SIDE_CHAINS.values()):
        costs = np.concatenate([_pair_costs(cameras, kp[t0:t0 + block], scale[t0:t0 + block], chain,
                                            min_conf=min_conf, clip=clip)[1]
                                for t0 in range(0, max(t_count, 1), block)])
        if c <= MAX_EXHAUSTIVE:
            bits = np.array([(0,) + b for b in product((0, 1), repeat=c - 1)], dtype=np.int64)  # (A, C)
            xor = np.stack([bits[:, a] ^ bits[:, b] for a, b in pairs], axis=1)  # (A, P)
            total = costs[:, :, 0] @ (1 - xor).T + costs[:, :, 1] @ xor.T  # (T, A)
            out[:, :, k] = bits[np.argmin(total, axis=1)].astype(bool)
        else:
            index = {pq: i for i, pq in enumerate(pairs)}
            chosen = np.zeros((t_count, c), dtype=np.int64)
            for v in range(1, c):
                cost = np.zeros((t_count, 2))
                for u in range(v):
                    pc = costs[:, index[(u, v)]]
                    for bit in (0, 1):
                        cost[:, bit] += np.where(chosen[:, u] ^ bit, pc[:, 1], pc[:, 0])
                chosen[:, v] = np.argmin(cost, axis=1)
            out[:, :, k] = chosen.astype(bool)
    return out


def handedness(joints: np.ndarray) -> np.ndarray:
    """Step 2 (module docstring): how far each chain's left joints lie on the body's left.

    Parameters
    ----------
    joints : (T, 26, 3) ndarray
        World positions, metres (NaN allowed).

    Returns
    -------
    (T, K) ndarray
        Metres, positive where the left chain is on the performer's left; NaN where the frame
        lacks the joints to say.
    """
    j = np.asarray(joints, dtype=np.float64)
    if j.ndim != 3 or j.shape[1:] != (N_JOINTS, 3):
        raise ShapeError(f"joints: expected (T, {N_JOINTS}, 3), got {j.shape}")
    up = j[:, _J["Neck"]] - j[:, _J["Hips"]]
    length = np.linalg.norm(up, axis=-1, keepdims=True)
    up = np.where(length > 1e-9, up / np.where(length > 1e-9, length, 1.0), np.nan)
    fwd = np.zeros_like(up)
    for side in ("Left", "Right"):
        toe = j[:, _J[side + "ToeBase"]] - j[:, _J[side + "Foot"]]
        knee = j[:, _J[side + "Leg"]] - 0.5 * (j[:, _J[side + "UpLeg"]] + j[:, _J[side + "Foot"]])
        fwd += np.nan_to_num(toe) + np.nan_to_num(knee)
    fwd -= np.sum(fwd * up, axis=-1, keepdims=True) * up
    left = np.cross(up, fwd)
    norm = np.linalg.norm(left, axis=-1, keepdims=True)
    left = np.where(norm > 1e-6, left / np.where(norm > 0, norm, 1), np.nan)
    out = np.full((j.shape[0], len(SIDE_CHAINS)), np.nan)
    for k, name in enumerate(SIDE_CHAINS):
        diff = sum(j[:, _J["Left" + p]] - j[:, _J["Right" + p]] for p in _SCORE_PARTS[name])
        out[:, k] = np.sum(diff * left, axis=-1)
    return out


def _check_block(block: int) -> None:
    if not (isinstance(block, int | np.integer) and block >= 1):
        raise ParameterError(f"block={block!r}: give a number of frames >= 1")


def _triangulate(cameras: Sequence[Camera], kp: np.ndarray, min_conf: float, threshold_px: float,
                 block: int = SIDES_BLOCK) -> np.ndarray:
    """(T, 26, 3) joints of ``(T, C, 26, 3)`` keypoints, ``block`` frames at a time (each point on its own)."""
    if kp.shape[0] > block:
        return np.concatenate([_triangulate(cameras, kp[t0:t0 + block], min_conf, threshold_px, block)
                               for t0 in range(0, kp.shape[0], block)])
    t_count, c = kp.shape[:2]
    pix = kp[..., :2].transpose(1, 0, 2, 3).reshape(c, -1, 2)
    conf = kp[..., 2].transpose(1, 0, 2).reshape(c, -1)
    w = np.where((conf >= min_conf) & np.isfinite(pix).all(-1), conf, 0.0)
    if c > 2:
        pts, _ = triangulate_ransac(list(cameras), pix, w, threshold_px=threshold_px)
    else:
        pts = triangulate_dlt(list(cameras), pix, w)
    return pts.reshape(t_count, N_JOINTS, 3)


def _viterbi(score: np.ndarray, jump_keep: np.ndarray, jump_swap: np.ndarray, scale: float) -> np.ndarray:
    """Two-state path: state 1 = swap every view in this frame.  Returns (T,) bool."""
    t_count = score.shape[0]
    emit = np.stack([-np.nan_to_num(score), np.nan_to_num(score)], axis=1)  # cost of state 0 / 1
    # transition t-1 -> t: same relative state when the frame-to-frame labels stay continuous
    stay = np.nan_to_num(jump_keep / scale, nan=0.0)
    cross = np.nan_to_num(jump_swap / scale, nan=0.0)
    acc = emit[0].copy()
    back = np.zeros((t_count, 2), dtype=np.int64)
    for t in range(1, t_count):
        # moving from state a to b: labels at t relative to t-1 differ iff a != b
        trans = np.array([[stay[t], cross[t]], [cross[t], stay[t]]])  # [a, b]
        tot = acc[:, None] + trans
        back[t] = np.argmin(tot, axis=0)
        acc = tot[back[t], [0, 1]] + emit[t]
    path = np.zeros(t_count, dtype=np.int64)
    path[-1] = int(np.argmin(acc))
    for t in range(t_count - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path.astype(bool)


def resolve_sides(cameras: Sequence[Camera], keypoints: np.ndarray, *, min_conf: float = 0.3,
                  clip: float = 0.2, threshold_px: float = 15.0, jump_scale_m: float = 0.1,
                  temporal: bool = True, block: int = SIDES_BLOCK) -> SideResolution:
    """Make the left and right limbs consistent across views and with the body (module docstring).

    Parameters
    ----------
    cameras : sequence of Camera
        ``C`` cameras in the order of the keypoints' view axis.
    keypoints : (T, C, 26, 3) ndarray
        Pixels and confidence (NaN where missing), frames in time order.
    min_conf, clip : float
        See :func:`view_swaps`.
    threshold_px : float
        RANSAC inlier threshold of the triangulation behind the handedness (more than 2 views).
    jump_scale_m : float
        Metres of frame-to-frame jump of a chain that cost as much as a metre of handedness.
    temporal : bool
        Choose each frame's handedness along the Viterbi path (step 3); per frame otherwise.
    block : int
        Frames triangulated at once (steps 1 and 2; any block gives the same result, a block bounds
        the memory on a long take).

    Returns
    -------
    SideResolution
    """
    kp = _check(cameras, keypoints)
    swaps = view_swaps(cameras, kp, min_conf=min_conf, clip=clip, block=block)
    fixed = apply_swaps(kp, swaps)
    joints = _triangulate(cameras, fixed, min_conf, threshold_px, block)
    score = handedness(joints)
    flip = np.zeros(score.shape, dtype=bool)
    for k, (lefts, rights) in enumerate(SIDE_CHAINS.values()):
        if not temporal or kp.shape[0] < 2:
            flip[:, k] = np.nan_to_num(score[:, k]) < 0
            continue
        lo, ro = list(lefts[:2]), list(rights[:2])
        a_l, a_r = joints[:-1][:, lo], joints[:-1][:, ro]
        b_l, b_r = joints[1:][:, lo], joints[1:][:, ro]
        keep = np.linalg.norm(b_l - a_l, axis=-1).sum(-1) + np.linalg.norm(b_r - a_r, axis=-1).sum(-1)
        swap = np.linalg.norm(b_l - a_r, axis=-1).sum(-1) + np.linalg.norm(b_r - a_l, axis=-1).sum(-1)
        jk = np.concatenate([[0.0], keep])
        js = np.concatenate([[0.0], swap])
        flip[:, k] = _viterbi(score[:, k], jk, js, jump_scale_m)
    swaps ^= flip[:, None, :]
    out = apply_swaps(kp, swaps)
    score = np.where(flip, -score, score)
    return SideResolution(keypoints=out, swaps=swaps, handedness=score, chains=tuple(SIDE_CHAINS))


def prior_swaps(cameras: Sequence[Camera], keypoints: np.ndarray, prior: np.ndarray, *,
                chains: Sequence[str] | None = None, min_conf: float = 0.3, clip_m: float = 0.3,
                margin_m: float = 0.1, max_views: int = MAX_PRIOR_VIEWS, block: int = SIDES_BLOCK) -> np.ndarray:
    """Per frame and limb chain, the view swaps whose triangulation lies nearest a 3D prior.

    Where the views' own geometry cannot tell a swap (two cameras whose baseline runs along the
    body's left-right axis: module docstring), a 3D estimate of the joints can: a swapped view
    moves the chain's triangulated joints along the epipolar lines, by as far as the limbs are
    apart in depth.  For every frame and chain of :data:`~semvol_cli.joints.SIDE_CHAINS` each
    assignment (which views' left and right chains to exchange) is triangulated
    (confidence-weighted DLT) and costs the sum over the chain's joints of
    ``min(|X - prior|, clip_m)`` (``clip_m / 2`` for a joint it cannot triangulate); the
    cheapest wins, but the detections as they are (already resolved by the views' own geometry)
    win unless another assignment is cheaper by more than ``margin_m``.  Up to ``max_views``
    views every one of the ``2^C`` assignments is tried; with more, the views' agreement among
    themselves (:func:`resolve_sides`) is the better judge of their relative swaps (one wrong
    view of many hardly moves a triangulation), so only exchanging every view or none is tried:
    the chain's left and right in 3D.

    Parameters
    ----------
    cameras : sequence of Camera
        ``C`` cameras in the order of the keypoints' view axis.
    keypoints : (T, C, 26, 3) ndarray
        Pixels and confidence (NaN where missing).
    prior : (T, 26, 3) ndarray
        The 3D estimate (e.g. the volumetric network's joints), world metres; NaN where unknown.
    chains : sequence of str, optional
        The chains to decide (names of :data:`~semvol_cli.joints.SIDE_CHAINS`); all by default.
    min_conf : float
        Detections below this confidence are ignored.
    clip_m : float
        Largest cost of one joint, metres: a wrong detection costs no more than this.
    margin_m : float
        How much cheaper (metres, summed over the chain's joints) another assignment must be
        than the detections as they are.
    max_views : int
        Views up to which every assignment is tried.
    block : int
        Frames triangulated at once (each frame is decided on its own: any block gives the same swaps;
        with 2 views one pass took 6.5 kB a frame, 26 MB for 4000 frames).

    Returns
    -------
    (T, C, K) bool ndarray
        Swaps to apply to ``keypoints`` (:func:`apply_swaps`).
    """
    kp = _check(cameras, keypoints)
    _check_block(block)
    t_count, c = kp.shape[:2]
    prior = np.asarray(prior, dtype=np.float64)
    if prior.shape != (t_count, N_JOINTS, 3):
        raise ShapeError(f"prior: expected ({t_count}, {N_JOINTS}, 3) for keypoints {kp.shape}, got {prior.shape}")
    if not (np.isfinite(clip_m) and clip_m > 0):
        raise ParameterError(f"clip_m must be > 0 metres (got {clip_m})")
    if not (np.isfinite(margin_m) and margin_m >= 0):
        raise ParameterError(f"margin_m must be >= 0 metres (got {margin_m})")
    chosen = tuple(SIDE_CHAINS) if chains is None else tuple(chains)
    unknown = [k for k in chosen if k not in SIDE_CHAINS]
    if unknown:
        raise ParameterError(f"chains: unknown {', '.join(map(repr, unknown))}; choose from {', '.join(SIDE_CHAINS)}")
    out = np.zeros((t_count, c, len(SIDE_CHAINS)), dtype=bool)
    if c < 2 or t_count == 0:
        return out
    if t_count > block:
        return np.concatenate([prior_swaps(cameras, kp[t0:t0 + block], prior[t0:t0 + block], chains=chosen,
                                           min_conf=min_conf, clip_m=clip_m, margin_m=margin_m, max_views=max_views,
                                           block=block) for t0 in range(0, t_count, block)])
    cams = list(cameras)
    hypotheses = list(product((False, True), repeat=c)) if c <= max_views else [(False,) * c, (True,) * c]
    for k, (name, (lefts, rights)) in enumerate(SIDE_CHAINS.items()):
        if name not in chosen:
            continue
        keep, swap = list(lefts) + list(rights), list(rights) + list(lefts)
        for h, bits in enumerate(hypotheses):  # the first: no swap
            pix = np.stack([kp[:, v][:, swap if b else keep] for v, b in enumerate(bits)])  # (C, T, 2n, 3)
            w = np.where((pix[..., 2] >= min_conf) & np.isfinite(pix[..., :2]).all(-1), pix[..., 2], 0.0)
            flat = np.where(w[..., None] > 0, pix[..., :2], np.nan).reshape(c, -1, 2)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)
                pts = triangulate_dlt(cams, flat, w.reshape(c, -1))
            gap = np.linalg.norm(pts.reshape(t_count, len(keep), 3) - prior[:, keep], axis=-1)
            cost = np.where(np.isfinite(gap), np.minimum(gap, clip_m), clip_m / 2).sum(axis=1)
            if h == 0:
                best = cost - margin_m
                continue
            better = cost < best - 1e-12
            best = np.where(better, cost, best)
            out[better, :, k] = bits
    return out
