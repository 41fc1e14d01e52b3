"""Finding the subject in the capture volume, per frame, from the mattes (pure computation).

The paper leaves this to "an external process (e.g. a person tracker)". semvol builds a coarse
visual hull of the whole search box (about 100 000 voxels of 5-12 cm) from the same views and
mattes. Each matte is first shrunk to about 4 pixels per coarse voxel (a shrunk pixel is
foreground where a tenth of its area has probability >= 0.5) and dilated by about the footprint
of a coarse voxel, so that a coarse voxel counts when any part of it is foreground (this also
bridges holes left by dark clothes). The 26-connected component of occupied voxels (probability >= ``threshold``) with
the largest probability mass is the subject, and its probability-weighted centroid the centre. A
component smaller than ``min_volume_m3`` means that no subject is in view.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from semvol_cli.errors import ParameterError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.rig import Rig
from semvol_cli.volume.grid import VoxelGrid
from semvol_cli.volume.pvh import PVHBuilder, PVHConfig

__all__ = ["SearchBox", "SubjectLocator", "label_26"]


@dataclass(frozen=True, kw_only=True)
class SearchBox:
    """Axis-aligned box of world space where the subject may be, metres.

    Parameters
    ----------
    lo, hi : (3,) ndarray
        Minimum and maximum corners ``(x, y, z)``.
    """

    lo: np.ndarray
    hi: np.ndarray

    def __post_init__(self) -> None:
        lo = np.asarray(self.lo, dtype=np.float64).reshape(3)
        hi = np.asarray(self.hi, dtype=np.float64).reshape(3)
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
            raise ParameterError(f"search box must have finite corners with hi > lo, got {lo} .. {hi}")
        object.__setattr__(self, "lo", lo)
        object.__setattr__(self, "hi", hi)

    @classmethod
    def parse(cls, text: str) -> SearchBox:
        """From ``"xmin,ymin,zmin,xmax,ymax,zmax"`` in metres."""
        try:
            v = [float(p) for p in text.split(",")]
        except ValueError:
            v = []
        if len(v) != 6:
            raise ParameterError(f"search_box={text!r}: give six numbers xmin,ymin,zmin,xmax,ymax,zmax (m)",
                                 "search_box")
        return cls(lo=np.array(v[:3]), hi=np.array(v[3:]))

    @classmethod
    def around_rig(cls, rig: Rig, *, height: float = 2.5) -> SearchBox:
        """The floor area spanned by the cameras (at least 2 m square) from z = 0 to ``height``."""
        c = rig.centers
        target = rig.look_at_point()
        lo = np.minimum(c[:, :2].min(axis=0), target[:2] - 1.0)
        hi = np.maximum(c[:, :2].max(axis=0), target[:2] + 1.0)
        return cls(lo=np.array([lo[0], lo[1], 0.0]), hi=np.array([hi[0], hi[1], height]))

    def to_list(self) -> list[float]:
        return [*map(float, self.lo), *map(float, self.hi)]


class SubjectLocator:
    """Per-frame subject centre from a coarse hull of the search box.

    Parameters
    ----------
    cameras : sequence of Camera
    box : SearchBox
    max_voxels : int
        Budget of the coarse grid; sets its voxel size (never below 5 cm).
    threshold : float
        Occupancy probability for a coarse voxel to count.
    min_volume_m3 : float
        Smallest component that counts as a subject (an adult is about 0.07 m^3).
    config : PVHConfig, optional
        Combination options (shared with the fine PVH).
    """

    def __init__(self, cameras: Sequence[Camera], box: SearchBox, *, max_voxels: int = 100_000,
                 threshold: float = 0.5, min_volume_m3: float = 0.01,
                 config: PVHConfig | None = None) -> None:
        extent = box.hi - box.lo
        voxel = max(float(np.cbrt(np.prod(extent) / max_voxels)), 0.05)
        lo = np.floor(box.lo / voxel) * voxel  # on the lattice: projections are cached once
        nx, ny, nz = (int(np.ceil(e / voxel)) + 1 for e in box.hi - lo)
        self.grid = VoxelGrid(origin=lo, voxel_size=voxel, shape=(nz, ny, nx))
        self.threshold = threshold
        self.min_volume_m3 = min_volume_m3
        self.box = box
        centre = (box.lo + box.hi) / 2
        # Mattes are shrunk so that a coarse voxel still spans about 4 pixels (a shrunk pixel is
        # foreground where a tenth of its area is), then dilated by 3/4 of a coarse voxel's
        # footprint: cheap, and a coarse voxel counts when any part of it is foreground.
        small_cams, self._sizes, self.kernels = [], [], []
        for cam in cameras:
            dist = max(float(np.linalg.norm(cam.center - centre)), 0.5)
            footprint = cam.matrix[0, 0] * voxel / dist
            shrink = max(1, int(footprint // 4))
            w, h = max(1, round(cam.width / shrink)), max(1, round(cam.height / shrink))
            small = cam.scaled(w / cam.width, h / cam.height)
            small_cams.append(small)
            self._sizes.append(None if shrink == 1 else (w, h))
            k = int(max(1, round(0.75 * footprint / shrink))) | 1
            self.kernels.append(np.ones((k, k), np.uint8) if k > 1 else None)
        self.builder = PVHBuilder(small_cams, config)

    def locate(self, images: Sequence[np.ndarray]) -> np.ndarray | None:
        """World centre (3,) of the subject, or None where no subject is in view.

        Parameters
        ----------
        images : sequence of (H, W) ndarray
            One occupancy matte per camera (uint8 x 255 or float32).
        """
        import cv2

        first = [im if im.ndim == 2 else np.ascontiguousarray(im[..., 0]) for im in images]
        small = []
        for im, sz in zip(first, self._sizes, strict=True):
            if sz is not None:
                # a shrunk pixel is foreground when over a tenth of its pixels are foreground
                # (p >= 0.5; the area mean of the soft matte itself would count a background
                # of p = 0.1-0.25, common with noisy plates, as foreground everywhere)
                full = 255 if im.dtype == np.uint8 else 1.0
                fg = (im >= 0.5 * full).astype(np.float32)
                share = cv2.resize(fg, sz, interpolation=cv2.INTER_AREA)
                im = np.where(share > 0.1, full, 0).astype(im.dtype)
            small.append(im)
        grown = [im if k is None else cv2.dilate(im, k) for im, k in zip(small, self.kernels, strict=True)]
        occ = self.builder.build(self.grid, grown)[0]
        mask = occ >= self.threshold
        if not mask.any():
            return None
        labels, n = label_26(mask)
        mass = np.bincount(labels.ravel(), weights=occ.ravel(), minlength=n + 1)
        mass[0] = 0.0
        best = int(np.argmax(mass))
        if mass[best] * self.grid.voxel_size**3 < self.min_volume_m3:
            return None
        k, j, i = np.nonzero(labels == best)
        w = occ[k, j, i].astype(np.float64)
        idx = np.stack([i, j, k], axis=1).astype(np.float64)
        centre_idx = (idx * w[:, None]).sum(axis=0) / w.sum()
        return self.grid.origin + centre_idx * self.grid.voxel_size


def label_26(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """The 26-connected components of a 3-d mask, numbered as ``skimage.measure.label(mask, connectivity=3)``
    numbers them (1, 2, ... in the raster order of each one's first voxel; 0 outside the mask).

    Within the box of the mask's voxels, each z slice's 8-connected regions come from OpenCV and the
    regions of neighbouring slices that touch (a voxel and one of the 9 below it) are joined (minimum
    label over the touching pairs, pointer jumping): no scikit-image, whose ``measure.label`` imports
    scipy.ndimage and scipy.spatial (0.23 s CPU). The same labels as scikit-image's (tested).

    Parameters
    ----------
    mask : (nz, ny, nx) bool ndarray

    Returns
    -------
    labels : (nz, ny, nx) int32 ndarray
    count : int
    """
    mask = np.asarray(mask, dtype=bool)
    out = np.zeros(mask.shape, dtype=np.int32)
    if not mask.any():
        return out, 0
    # the box of the mask's voxels (raster order within it is the whole array's)
    box = tuple(slice(int(np.flatnonzero(a)[0]), int(np.flatnonzero(a)[-1]) + 1)
                for a in (mask.any(axis=(1, 2)), mask.any(axis=(0, 2)), mask.any(axis=(0, 1))))
    out[box], count = _label_box(np.ascontiguousarray(mask[box]))
    return out, count


def _label_box(mask: np.ndarray) -> tuple[np.ndarray, int]:
    """:func:`label_26` of a mask with at least one voxel."""
    import cv2

    nz, ny, nx = mask.shape
    lab = np.zeros(mask.shape, dtype=np.int32)
    count = 0
    for z in range(nz):
        n, plane = cv2.connectedComponents(mask[z].view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
        lab[z] = np.where(plane > 0, plane + count, 0)
        count += n - 1
    below = np.pad(lab[1:], ((0, 0), (1, 1), (1, 1)))
    pairs = []
    for dy in range(3):
        for dx in range(3):
            a, b = lab[:-1], below[:, dy:dy + ny, dx:dx + nx]
            touch = (a > 0) & (b > 0)
            pairs.append(np.stack([a[touch], b[touch]]))
    roots = _join(count, np.unique(np.concatenate(pairs, axis=1), axis=1))
    flat = roots[lab].ravel()
    inside = np.flatnonzero(flat)
    uniq, first = np.unique(flat[inside], return_index=True)
    number = np.zeros(count + 1, dtype=np.int32)
    number[uniq[np.argsort(first)]] = np.arange(1, len(uniq) + 1, dtype=np.int32)
    return number[roots][lab], len(uniq)


def _join(count: int, pairs: np.ndarray) -> np.ndarray:
    """Root (the smallest member) of each of the labels 0..count, where the ``(2, P)`` pairs join labels:
    minimum propagation over the pairs and pointer jumping until nothing changes."""
    root = np.arange(count + 1)
    i, j = pairs
    while True:
        low = np.minimum(root[i], root[j])
        new = root.copy()
        np.minimum.at(new, i, low)
        np.minimum.at(new, j, low)
        new = new[new]
        while not np.array_equal(new, new[new]):
            new = new[new]
        if np.array_equal(new, root):
            return root
        root = new
