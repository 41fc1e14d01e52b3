"""Volume metrics: MSE against a reference volume, IoU against a true occupancy, and resampling
of one voxel grid onto another (pure numpy).

Volumes are ``(..., Z, Y, X)`` arrays of occupancy probability in [0, 1] (uint8 volumes are
probability x 255: :func:`to_probability`), on :class:`~semvol_cli.volume.grid.VoxelGrid` axes:
voxel ``[k, j, i]`` has its centre at ``origin + voxel_size * (i, j, k)`` in world metres.

* **Volume MSE** (:func:`volume_mse`): the mean over the voxels of a frame of the squared
  difference of two probability volumes on the same grid (the paper's volume error, reported
  x 10^-3 by ``semvol evaluate``). Dimensionless.
* **IoU** (:func:`iou`): ``|A & B| / |A | B|`` of the voxels where the prediction is at least
  the threshold (0.5) and the voxels of the true occupancy (a boolean volume, or a probability
  or voxel-fraction volume taken at the same threshold). NaN when both are empty.
* **Resampling** (:func:`resample_volume`): the value of a volume at the voxel centres of
  another grid, by nearest-voxel or trilinear sampling (see there).
"""

from __future__ import annotations

from enum import StrEnum

import numpy as np

from semvol_cli.errors import ParameterError, ShapeError, check_shape
from semvol_cli.volume.grid import VoxelGrid

__all__ = ["ResampleMethod", "iou", "resample_volume", "to_probability", "volume_mse"]


class ResampleMethod(StrEnum):
    """How :func:`resample_volume` samples the source at a target voxel centre."""

    NEAREST = "nearest"
    TRILINEAR = "trilinear"


def to_probability(volume: np.ndarray) -> np.ndarray:
    """A volume as float32 probability: uint8 is divided by 255, bool becomes 0/1, floats are kept.

    Parameters
    ----------
    volume : ndarray
        Any shape.

    Returns
    -------
    float32 ndarray
        Same shape.
    """
    v = np.asarray(volume)
    if v.dtype == np.uint8:
        return v.astype(np.float32) / np.float32(255.0)
    if v.dtype == np.bool_ or np.issubdtype(v.dtype, np.floating):
        return v.astype(np.float32, copy=False)
    raise ShapeError(f"volume: expected uint8, bool or float voxels, got {v.dtype}")


def _same_volumes(a: np.ndarray, b: np.ndarray, names: tuple[str, str]) -> None:
    if a.ndim < 3:
        raise ShapeError(f"{names[0]}: expected a (..., Z, Y, X) volume, got shape {a.shape}")
    check_shape(names[1], b, a.shape)


def volume_mse(pred: np.ndarray, reference: np.ndarray) -> np.ndarray | float:
    """Mean squared difference of two probability volumes, per volume.

    Parameters
    ----------
    pred, reference : (..., Z, Y, X) ndarray
        Probabilities in [0, 1] on the same grid (uint8 is read as x 255, see
        :func:`to_probability`).

    Returns
    -------
    float or (...,) float64 ndarray
        The mean over the last three axes (dimensionless; the paper reports it x 10^-3).
    """
    p = to_probability(pred)
    r = to_probability(reference)
    _same_volumes(p, r, ("pred", "reference"))
    d = p.astype(np.float64) - r.astype(np.float64)
    out = np.mean(d * d, axis=(-3, -2, -1))
    return float(out) if np.ndim(out) == 0 else out


def iou(pred: np.ndarray, truth: np.ndarray, *, threshold: float = 0.5) -> np.ndarray | float:
    """Intersection over union of the occupied voxels, per volume.

    Parameters
    ----------
    pred : (..., Z, Y, X) ndarray
        Occupancy probability; a voxel is occupied where ``pred >= threshold``.
    truth : (..., Z, Y, X) ndarray
        True occupancy: a boolean volume, or a probability / voxel-fraction volume (uint8 read
        as x 255) taken as occupied where ``>= threshold``.
    threshold : float
        0.5 by default.

    Returns
    -------
    float or (...,) float64 ndarray
        IoU in [0, 1]; NaN where neither volume has an occupied voxel.
    """
    if not 0.0 < threshold <= 1.0:
        raise ParameterError(f"IoU threshold must lie in (0, 1], got {threshold}")
    p = to_probability(pred) >= threshold
    t = np.asarray(truth)
    t = t if t.dtype == np.bool_ else to_probability(t) >= threshold
    _same_volumes(p, t, ("pred", "truth"))
    inter = np.logical_and(p, t).sum(axis=(-3, -2, -1))
    union = np.logical_or(p, t).sum(axis=(-3, -2, -1))
    out = np.divide(inter, union, out=np.full(np.shape(union), np.nan), where=union > 0)
    return float(out) if np.ndim(out) == 0 else out


def _axis_samples(coords: np.ndarray, origin: float, step: float, n: int, method: ResampleMethod,
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None, np.ndarray | None]:
    """Indices into the source padded by one ``fill`` voxel on each side, and their weights."""
    x = (coords - origin) / step  # continuous source index of each target centre
    if method is ResampleMethod.NEAREST:
        k = np.floor(x + 0.5).astype(np.int64)
        inside = (k >= 0) & (k < n)
        return np.where(inside, k + 1, 0), np.ones_like(x), None, None
    xp = np.clip(x + 1.0, 0.0, n + 1.0)
    i0 = np.minimum(np.floor(xp).astype(np.int64), n)
    w = xp - i0
    return i0, 1.0 - w, i0 + 1, w


def _apply(v: np.ndarray, axis: int, i0, w0, i1, w1) -> np.ndarray:
    shape = [1, 1, 1]
    shape[axis] = -1
    out = np.take(v, i0, axis=axis) * w0.reshape(shape).astype(np.float32)
    if i1 is not None:
        out += np.take(v, i1, axis=axis) * w1.reshape(shape).astype(np.float32)
    return out


def resample_volume(volume: np.ndarray, source: VoxelGrid, target: VoxelGrid, *,
                    method: ResampleMethod | str = ResampleMethod.TRILINEAR, fill: float = 0.0) -> np.ndarray:
    """Sample a volume at the voxel centres of another axis-aligned grid.

    The source is a field of values at its voxel centres. ``nearest`` gives each target voxel the
    value of the source voxel whose cube contains the target centre (ties at a face go to the
    higher index); ``trilinear`` interpolates the eight source centres around it. Outside the
    source the field is ``fill``: nearest sampling returns ``fill`` for centres outside the source
    cube, and trilinear sampling blends towards ``fill`` within one voxel beyond the outermost
    source centres. Both grids are axis-aligned, so the sampling is separable (x, y, z in turn).

    Parameters
    ----------
    volume : (Z, Y, X) ndarray
        Values on ``source`` (uint8 is read as probability x 255, see :func:`to_probability`).
    source : VoxelGrid
        The grid of ``volume`` (its ``shape`` must equal ``volume.shape``).
    target : VoxelGrid
        The grid to sample onto (any origin, voxel size and shape).
    method : "nearest" or "trilinear"
    fill : float
        Value outside the source grid (0: empty space).

    Returns
    -------
    (Z', Y', X') float32 ndarray
        On ``target``.
    """
    try:
        m = ResampleMethod(method)
    except ValueError:
        raise ParameterError(f"resampling {method!r}: choose {' or '.join(x.value for x in ResampleMethod)}") from None
    v = to_probability(volume)
    check_shape("volume", v, tuple(source.shape))
    v = np.pad(v, 1, mode="constant", constant_values=np.float32(fill))
    tx, ty, tz = target.axes
    for axis, coords, c in ((2, tx, 0), (1, ty, 1), (0, tz, 2)):
        v = _apply(v, axis, *_axis_samples(coords, float(source.origin[c]), source.voxel_size,
                                           source.shape[axis], m))
    return np.ascontiguousarray(v, dtype=np.float32)
