"""Pull apart the left and right belief maps of a detector that merged them (pure numpy).

A 2D detector that cannot tell the performer's front from the back (ours on small synthetic
figures; any detector on a back view) learns, under left/right flip augmentation, to hedge: the
map of the left knee shows *both* knees, and so does the map of the right knee.  Each map's
argmax then lands on the same knee, and one of the two knees is lost: the triangulated
shoulders of such detections were measured 2 mm apart instead of 337 mm.

:func:`separate_merged_sides` repairs the maps before decoding.  For every mirrored pair
(:data:`~semvol_cli.joints.SIDE_PAIRS`) whose two peaks lie within ``merge_cells`` of each other:

1. the second mode ``q`` is the highest local maximum (3 x 3) of ``m_left + m_right`` farther
   than ``suppress_cells`` from the shared peak ``p``, kept when it reaches ``min_ratio`` of the
   sum at ``p`` (one knee hidden behind the other has no second mode: the pair stays merged);
2. which of the two joints takes ``q``: along each limb chain
   (:data:`~semvol_cli.joints.SIDE_CHAINS`, root first) the assignment that keeps the chain
   continuous -- the sum of the distances to the previous pair's left and right positions --
   and, at a chain's root or where the previous pair is unknown, the joint whose map rises more
   from ``p`` to ``q``;
3. each map is then weighted by how much nearer a cell is to its own mode than to the other's,
   ``w = sigmoid((d_other - d_own) / softness)``, so that its argmax (the keypoint) and the
   argmax labels of Eq. 1 follow the assignment.

The result tells the two limbs apart but not which one is the performer's left: that needs
other views (:mod:`semvol_cli.geometry.sides`).  Maps whose pairs are already apart are
returned unchanged.  Coordinates are map cells: ``(x, y) = (column, row)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from semvol_cli.errors import ParameterError, check_shape
from semvol_cli.joints import N_JOINTS, SIDE_CHAINS, SIDE_PAIRS

__all__ = ["MergedSides", "separate_merged_sides"]


@dataclass(frozen=True, kw_only=True)
class MergedSides:
    """What :func:`separate_merged_sides` did.

    Attributes
    ----------
    maps : (26, h, w) float32 ndarray
        The repaired maps.
    separated : (26,) bool ndarray
        Joints of the pairs that were pulled apart (both members marked).
    merged : (26,) bool ndarray
        Joints of pairs whose peaks coincide and had no second mode (left as they were).
    """

    maps: np.ndarray
    separated: np.ndarray
    merged: np.ndarray


def _local_maxima(a: np.ndarray) -> np.ndarray:
    p = np.pad(a, 1, mode="constant", constant_values=-np.inf)
    h, w = a.shape
    keep = a > 0
    for dy in (0, 1, 2):
        for dx in (0, 1, 2):
            if dy == 1 and dx == 1:
                continue
            keep &= a >= p[dy:dy + h, dx:dx + w]
    return keep


def _argmax_xy(a: np.ndarray) -> np.ndarray:
    i = int(np.argmax(a))
    y, x = divmod(i, a.shape[1])
    return np.array([x, y], dtype=np.float64)


def separate_merged_sides(maps: np.ndarray, *, merge_cells: float = 1.5, suppress_cells: float = 1.5,
                          min_ratio: float = 0.25, softness: float = 0.5) -> MergedSides:
    """Separate mirrored joint maps that peak at the same place (module docstring).

    Parameters
    ----------
    maps : (26, h, w) ndarray
        Belief maps of the 26 joints on one grid, non-negative.
    merge_cells : float
        Two peaks this close (cells) count as merged.
    suppress_cells : float
        The second mode lies farther than this from the first (cells).
    min_ratio : float
        The second mode's summed belief, relative to the first's, needed to separate.
    softness : float
        Width of the weighting between the two modes, cells.

    Returns
    -------
    MergedSides
    """
    b = np.asarray(maps, dtype=np.float32)
    check_shape("maps", b, (N_JOINTS, None, None))
    if not (merge_cells >= 0 and suppress_cells > 0 and 0 < min_ratio <= 1 and softness > 0):
        raise ParameterError("separate_merged_sides: merge_cells >= 0, suppress_cells > 0, 0 < min_ratio <= 1 "
                             "and softness > 0 are required")
    _, h, w = b.shape
    peak = np.stack([_argmax_xy(b[j]) for j in range(N_JOINTS)])
    alive = b.reshape(N_JOINTS, -1).max(axis=1) > 0
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    # candidate modes of the merged pairs: pair -> (p, q)
    modes: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
    merged = np.zeros(N_JOINTS, dtype=bool)
    for left, right in SIDE_PAIRS:
        if not (alive[left] and alive[right]) or np.linalg.norm(peak[left] - peak[right]) > merge_cells:
            continue
        s = b[left] + b[right]
        p = _argmax_xy(s)
        far = (xx - p[0]) ** 2 + (yy - p[1]) ** 2 > suppress_cells ** 2
        cand = _local_maxima(s) & far
        if not cand.any() or s[cand].max() < min_ratio * s[int(p[1]), int(p[0])]:
            merged[[left, right]] = True
            continue
        q = _argmax_xy(np.where(cand, s, -np.inf))
        modes[(left, right)] = (p, q)
    out = b.copy()
    separated = np.zeros(N_JOINTS, dtype=bool)
    if not modes:
        return MergedSides(maps=out, separated=separated, merged=merged)
    pos = peak.copy()
    pos[~alive] = np.nan
    for lefts, rights in SIDE_CHAINS.values():
        prev: tuple[int, int] | None = None
        for left, right in zip(lefts, rights, strict=True):
            if (left, right) in modes:
                p, q = modes[(left, right)]
                ok_prev = prev is not None and np.isfinite(pos[list(prev)]).all()
                if ok_prev:
                    pl, pr = pos[prev[0]], pos[prev[1]]
                    keep = np.linalg.norm(p - pl) + np.linalg.norm(q - pr)
                    swap = np.linalg.norm(q - pl) + np.linalg.norm(p - pr)
                    left_at_p = keep <= swap
                else:
                    rise_l = b[left][int(q[1]), int(q[0])] - b[left][int(p[1]), int(p[0])]
                    rise_r = b[right][int(q[1]), int(q[0])] - b[right][int(p[1]), int(p[0])]
                    left_at_p = rise_r >= rise_l
                own_l, own_r = (p, q) if left_at_p else (q, p)
                d_l = np.hypot(xx - own_l[0], yy - own_l[1])
                d_r = np.hypot(xx - own_r[0], yy - own_r[1])
                wl = 1.0 / (1.0 + np.exp(-np.clip((d_r - d_l) / softness, -50, 50)))
                out[left] = b[left] * wl.astype(np.float32)
                out[right] = b[right] * (1.0 - wl).astype(np.float32)
                pos[left], pos[right] = own_l, own_r
                separated[[left, right]] = True
            prev = (left, right)
    return MergedSides(maps=out, separated=separated, merged=merged)
