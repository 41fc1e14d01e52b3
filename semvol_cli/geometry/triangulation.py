"""Triangulation of 2D detections seen by calibrated cameras (pure numpy).

All functions take the detections of ``N`` points in ``C`` cameras as a ``(C, N, 2)`` pixel array,
with NaN for a point a camera did not see, and optional ``(C, N)`` confidences; a view counts only
where its pixel is finite and its weight is positive.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import combinations

import numpy as np

from semvol_cli.errors import ParameterError, check_shape
from semvol_cli.geometry.camera import Camera

__all__ = ["reprojection_errors", "triangulate_dlt", "triangulate_ransac"]


def _inputs(cameras: Sequence[Camera], pixels: np.ndarray,
            weights: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    pixels = np.asarray(pixels, dtype=np.float64)
    c = len(cameras)
    check_shape("pixels", pixels, (c, None, 2))
    if weights is None:
        weights = np.ones(pixels.shape[:2])
    weights = np.asarray(weights, dtype=np.float64)
    check_shape("weights", weights, pixels.shape[:2])
    valid = np.all(np.isfinite(pixels), axis=-1) & np.isfinite(weights) & (weights > 0)
    return pixels, np.where(valid, weights, 0.0)


def triangulate_dlt(cameras: Sequence[Camera], pixels: np.ndarray,
                    weights: np.ndarray | None = None) -> np.ndarray:
    """Confidence-weighted linear (DLT) triangulation.

    Each view contributes the two rows ``w (x P_3 - P_1)`` and ``w (y P_3 - P_2)`` where
    ``(x, y)`` are the undistorted normalised coordinates of its pixel and ``P = [R | t]``; the
    point is the right singular vector of the smallest singular value.

    Parameters
    ----------
    cameras : sequence of Camera
        ``C`` cameras.
    pixels : (C, N, 2) ndarray
        Detections in pixels; NaN where a camera did not see the point.
    weights : (C, N) ndarray, optional
        Confidences; a view with weight <= 0 (or NaN) is ignored.  All ones by default.

    Returns
    -------
    (N, 3) ndarray
        World points in metres; NaN where fewer than 2 views count or the solution is at
        infinity.
    """
    pixels, w = _inputs(cameras, pixels, weights)
    n = pixels.shape[1]
    rows = np.zeros((n, 2 * len(cameras), 4))
    for i, cam in enumerate(cameras):
        seen = w[i] > 0
        xy = np.zeros((n, 2))
        if np.any(seen):
            xy[seen] = cam.undistort_pixels(pixels[i, seen])
        p = np.hstack([cam.rotation, cam.translation[:, None]])
        rows[:, 2 * i] = w[i, :, None] * (xy[:, :1] * p[2] - p[0])
        rows[:, 2 * i + 1] = w[i, :, None] * (xy[:, 1:] * p[2] - p[1])
    out = np.full((n, 3), np.nan)
    enough = np.count_nonzero(w > 0, axis=0) >= 2
    if np.any(enough):
        _, _, vh = np.linalg.svd(rows[enough])
        x = vh[:, -1]
        finite = np.abs(x[:, 3]) > 1e-12 * np.linalg.norm(x[:, :3], axis=1)
        pts = np.full((x.shape[0], 3), np.nan)
        pts[finite] = x[finite, :3] / x[finite, 3:]
        out[enough] = pts
    return out


def reprojection_errors(cameras: Sequence[Camera], points3d: np.ndarray,
                        pixels: np.ndarray) -> np.ndarray:
    """Distance between detections and the projections of the points, with distortion.

    Parameters
    ----------
    cameras : sequence of Camera
        ``C`` cameras.
    points3d : (N, 3) ndarray
        World points in metres (NaN allowed).
    pixels : (C, N, 2) ndarray
        Detections in pixels (NaN allowed).

    Returns
    -------
    (C, N) ndarray
        Errors in pixels; NaN where the point or the detection is NaN, ``inf`` where the point
        lies behind the camera.
    """
    pts = np.asarray(points3d, dtype=np.float64)
    check_shape("points3d", pts, (None, 3))
    pixels = np.asarray(pixels, dtype=np.float64)
    check_shape("pixels", pixels, (len(cameras), pts.shape[0], 2))
    out = np.full(pixels.shape[:2], np.nan)
    for i, cam in enumerate(cameras):
        uv, depth = cam.project(pts)
        err = np.linalg.norm(uv - pixels[i], axis=-1)
        out[i] = np.where(depth > 0, err, np.inf)
        known = np.all(np.isfinite(pts), axis=1) & np.all(np.isfinite(pixels[i]), axis=1)
        out[i, ~known] = np.nan
    return out


def triangulate_ransac(cameras: Sequence[Camera], pixels: np.ndarray,
                       weights: np.ndarray | None = None, *, threshold_px: float = 15.0,
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Triangulation that rejects views inconsistent with the others.

    For a point seen in more than 2 views every pair of views is triangulated; the pair whose
    point reprojects within ``threshold_px`` in the most views (ties: the smallest total error of
    those views) defines the inliers, and the point is refitted with :func:`triangulate_dlt` on
    them.  A point seen in exactly 2 views is triangulated from both, which cannot be checked.

    Parameters
    ----------
    cameras : sequence of Camera
        ``C`` cameras (exhaustive over pairs: meant for up to about 10).
    pixels : (C, N, 2) ndarray
    weights : (C, N) ndarray, optional
    threshold_px : float
        Largest reprojection error of an inlier view, in pixels.

    Returns
    -------
    points : (N, 3) ndarray
        NaN where fewer than 2 views count or no pair of views agrees.
    inliers : (C, N) bool ndarray
        The views used for each point.
    """
    if not threshold_px > 0:
        raise ParameterError(f"threshold_px must be positive, got {threshold_px}")
    pixels, w = _inputs(cameras, pixels, weights)
    c, n = w.shape
    seen = w > 0
    counts = seen.sum(axis=0)
    best_count = np.zeros(n, dtype=np.int64)
    best_cost = np.full(n, np.inf)
    inliers = np.zeros((c, n), dtype=bool)
    many = counts > 2
    inliers[:, counts == 2] = seen[:, counts == 2]
    if np.any(many):
        px, ww = pixels[:, many], w[:, many]
        best_in = np.zeros((c, px.shape[1]), dtype=bool)
        for i, j in combinations(range(c), 2):
            pair = np.zeros_like(ww)
            pair[[i, j]] = ww[[i, j]]
            pts = triangulate_dlt(cameras, px, pair)
            err = reprojection_errors(cameras, pts, px)
            ok = (ww > 0) & (err < threshold_px)
            count = ok.sum(axis=0)
            cost = np.where(ok, err, 0.0).sum(axis=0)
            better = (count >= 2) & ((count > best_count[many]) |
                                     ((count == best_count[many]) & (cost < best_cost[many])))
            idx = np.flatnonzero(many)[better]
            best_count[idx] = count[better]
            best_cost[idx] = cost[better]
            best_in[:, better] = ok[:, better]
        inliers[:, many] = best_in
    points = triangulate_dlt(cameras, pixels, np.where(inliers, w, 0.0))
    inliers &= np.all(np.isfinite(points), axis=1)[None, :]
    return points, inliers
