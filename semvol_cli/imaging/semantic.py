"""Per-view semantic feature planes of the PVH from an Eq. 1 label image (pure numpy + OpenCV).

Two forms (docs/pvh.md, "Semantic channels"):

* **parts** -- one plane per joint group (:data:`~semvol_cli.joints.JOINT_GROUPS`): the
  indicator that a pixel's label belongs to the group, smoothed by a Gaussian of ``sigma_px``
  (an anti-aliasing prefilter matched to the footprint of a voxel, so that the bilinear sample
  at a voxel's centre approximates the fraction of its footprint labelled with the group), then
  multiplied by the matte::

      s_g(p) = (G_sigma * [group(M(p)) = g])(p) * matte(p)

  Every plane is at most the matte and, the groups being disjoint, so is their sum
  (``sum_g s_g = (G_sigma * [M > 0]) * matte``): the product over views of a part channel never
  exceeds the occupancy.
* **dual** -- the paper's single semantic channel: the label itself, kept where the matte is at
  least 0.5 (0 elsewhere). It is categorical, so it is sampled by nearest neighbour, never
  interpolated (see :func:`semvol_cli.volume.semantic.combine_codes`).

Labels: ``(H, W)`` uint8, 0 background, ``j + 1`` joint ``j`` of
:data:`~semvol_cli.joints.JOINT_NAMES`. Mattes: ``(H, W)`` uint8 (probability x 255) or float in
[0, 1]; planes come back in the matte's type (uint8 or float32).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from semvol_cli.errors import ParameterError, ShapeError, check_shape
from semvol_cli.joints import JOINT_GROUPS, JOINT_NAMES, N_JOINTS

__all__ = ["blur_radius_px", "gate_labels", "group_lookup", "part_planes"]

Groups = Sequence[tuple[str, Sequence[str]]]


def group_lookup(groups: Groups = JOINT_GROUPS) -> np.ndarray:
    """Label -> group index table.

    Parameters
    ----------
    groups : sequence of (name, joint names)
        Disjoint groups of :data:`~semvol_cli.joints.JOINT_NAMES`; joints in no group count as
        unlabelled.

    Returns
    -------
    (27,) int16 ndarray
        ``lut[label]`` is the group of that label, -1 for background and ungrouped joints.

    Raises
    ------
    ParameterError
        An unknown joint name, a joint in two groups, or two groups of the same name.
    """
    lut = np.full(N_JOINTS + 1, -1, dtype=np.int16)
    names = [g[0] for g in groups]
    if len(set(names)) != len(names):
        raise ParameterError(f"joint groups must have distinct names, got {names}")
    for gi, (name, joints) in enumerate(groups):
        for joint in joints:
            if joint not in JOINT_NAMES:
                raise ParameterError(f"joint group {name!r}: unknown joint {joint!r}; joints are "
                                     f"{', '.join(JOINT_NAMES)}")
            j = JOINT_NAMES.index(joint) + 1
            if lut[j] >= 0:
                raise ParameterError(f"joint {joint!r} is in groups {names[lut[j]]!r} and {name!r}")
            lut[j] = gi
    return lut


def _check(labels: np.ndarray, matte: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    lab = np.asarray(labels)
    if lab.ndim != 2 or lab.dtype != np.uint8:
        raise ShapeError(f"labels: expected an (H, W) uint8 image, got {lab.shape} {lab.dtype}")
    m = np.asarray(matte)
    check_shape("matte", m, lab.shape)
    if m.dtype != np.uint8:
        m = m.astype(np.float32, copy=False)
    return lab, m


def gate_labels(labels: np.ndarray, matte: np.ndarray) -> np.ndarray:
    """The dual form's plane: labels where the matte is at least 0.5, 0 elsewhere.

    Parameters
    ----------
    labels : (H, W) uint8 ndarray
    matte : (H, W) uint8 or float ndarray

    Returns
    -------
    (H, W) uint8 ndarray
        Contiguous, values 0 .. 26.
    """
    lab, m = _check(labels, matte)
    keep = m >= (128 if m.dtype == np.uint8 else 0.5)
    return np.ascontiguousarray(np.where(keep, lab, 0).astype(np.uint8))


def blur_radius_px(sigma_px: float) -> int:
    """Half-width of the Gaussian kernel :func:`part_planes` uses (3 sigma, 0 for no blur)."""
    return int(np.ceil(3.0 * sigma_px)) if sigma_px > 0 else 0


def part_planes(labels: np.ndarray, matte: np.ndarray, *, groups: Groups = JOINT_GROUPS,
                sigma_px: float = 0.0, lut: np.ndarray | None = None) -> list[np.ndarray]:
    """The parts form's planes: per group, the smoothed label indicator times the matte.

    Only each group's box (grown by the kernel's half-width) is computed; the result equals the
    whole-image computation.

    Parameters
    ----------
    labels : (H, W) uint8 ndarray
        Eq. 1 labels.
    matte : (H, W) uint8 or float ndarray
        Occupancy (x 255 if uint8).
    groups : sequence of (name, joint names)
        :data:`~semvol_cli.joints.JOINT_GROUPS` by default.
    sigma_px : float
        Gaussian sigma in pixels (0: no smoothing); the kernel is cut at 3 sigma.
    lut : (27,) ndarray, optional
        :func:`group_lookup` of ``groups``, if already computed.

    Returns
    -------
    list of G (H, W) ndarray
        uint8 (x 255, rounded) for a uint8 matte, else float32; every plane ``<=`` the matte.
    """
    import cv2

    lab, m = _check(labels, matte)
    if not np.isfinite(sigma_px) or sigma_px < 0:
        raise ParameterError(f"sigma_px must be >= 0, got {sigma_px}")
    lut = group_lookup(groups) if lut is None else lut
    h, w = lab.shape
    dtype = np.uint8 if m.dtype == np.uint8 else np.float32
    planes = [np.zeros((h, w), dtype=dtype) for _ in groups]
    rows = np.flatnonzero(lab.any(axis=1))
    if rows.size == 0:
        return planes
    cols = np.flatnonzero(lab[rows[0]:rows[-1] + 1].any(axis=0))
    y0, x0 = int(rows[0]), int(cols[0])
    gidx = lut[lab[y0:rows[-1] + 1, x0:cols[-1] + 1]]
    r = blur_radius_px(sigma_px)
    for g in range(len(groups)):
        mask = gidx == g
        gr = np.flatnonzero(mask.any(axis=1))
        if gr.size == 0:
            continue
        gc = np.flatnonzero(mask[gr[0]:gr[-1] + 1].any(axis=0))
        # the group's box, grown by the kernel's half-width (+1): exact, as beyond it all is 0
        a0, a1 = max(y0 + gr[0] - r - 1, 0), min(y0 + gr[-1] + r + 2, h)
        b0, b1 = max(x0 + gc[0] - r - 1, 0), min(x0 + gc[-1] + r + 2, w)
        ind = (lut[lab[a0:a1, b0:b1]] == g).astype(np.float32)
        if r:
            ind = cv2.GaussianBlur(ind, (2 * r + 1, 2 * r + 1), sigma_px, sigmaY=sigma_px,
                                   borderType=cv2.BORDER_REPLICATE)
        mc = m[a0:a1, b0:b1]
        ind *= mc
        if dtype == np.uint8:
            planes[g][a0:a1, b0:b1] = np.minimum(np.rint(ind), mc).astype(np.uint8)
        else:
            planes[g][a0:a1, b0:b1] = np.minimum(ind, mc)
    return planes
