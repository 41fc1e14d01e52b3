"""The probabilistic visual hull (PVH) of Sec. 3.2, Eq. 2-4 (pure numpy + OpenCV, no file I/O).

Every voxel centre is projected into each camera through its calibration (lens distortion
included), each feature channel of the camera's image is sampled bilinearly there, and the
per-view values are combined across cameras.

Speed comes from what a static rig allows to precompute, without changing the result:

* the projection is linear in the voxel indices up to the perspective divide, so the three
  homogeneous image coordinates of all voxels are two broadcast additions of per-axis terms
  precomputed per camera and grid shape;
* lens distortion, a smooth function of the undistorted normalised coordinates, is tabulated
  once per camera (one entry every ``table_step`` pixels) and read back by a bilinear lookup; the
  table's affine index mapping is folded into the projection rows;
* both lookups and the feature sampling use ``cv2.remap`` (bilinear, vectorised, threaded).

:func:`reference_pvh` is the straightforward dense version used to check this one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.geometry.camera import Camera
from semvol_cli.volume.grid import VoxelGrid

__all__ = [
    "Combine",
    "Outside",
    "PVHConfig",
    "CameraSampler",
    "PVHBuilder",
    "as_planes",
    "combine_views",
    "reference_pvh",
    "reference_samples",
]

_FAR = -1.0e5  # pixel coordinate written for points outside a camera's distortion table
_SUBSET_COLS = 1024  # cv2.remap wants maps narrower than 32767: subsets are laid out in rows
_REMAP_SIDE = 32766  # the most rows (and columns) of a map cv2.remap takes (below SHRT_MAX)


def _remap(src: np.ndarray, map1: np.ndarray, map2: np.ndarray | None, **options) -> np.ndarray:
    """``cv2.remap`` for maps of any number of rows: a map of more than :data:`_REMAP_SIDE` rows or columns (a
    grid above 144³ with its cached block, ``nz * ny`` rows) is refolded into rows of :data:`_SUBSET_COLS` and
    looked up in pieces of at most :data:`_REMAP_SIDE` rows; each output entry is its map entry's, so the result
    is the same as one call's.

    Parameters
    ----------
    src : (H, W[, C]) ndarray
    map1 : (R, N, 2) or (R, N) float32 ndarray
        ``(x, y)`` pairs, or ``x`` with ``map2`` the ``y``.
    map2 : (R, N) float32 ndarray or None

    Returns
    -------
    (R, N[, C]) ndarray
    """
    import cv2

    rows, cols = map1.shape[:2]
    if rows <= _REMAP_SIDE and cols <= _REMAP_SIDE:
        return cv2.remap(src, map1, map2, **options)
    m = rows * cols
    flat1 = map1.reshape(m, *map1.shape[2:])
    flat2 = None if map2 is None else map2.reshape(m)
    pieces = []
    for s in range(0, m, _REMAP_SIDE * _SUBSET_COLS):
        n = min(m - s, _REMAP_SIDE * _SUBSET_COLS)
        r = -(-n // _SUBSET_COLS)
        out = cv2.remap(src, _fold(flat1[s:s + n], r), None if flat2 is None else _fold(flat2[s:s + n], r),
                        **options)
        pieces.append(out.reshape(r * _SUBSET_COLS, *out.shape[2:])[:n])
    return np.concatenate(pieces).reshape(rows, cols, *pieces[0].shape[1:])


def _fold(flat: np.ndarray, rows: int) -> np.ndarray:
    """``flat`` (n, ...) zero-padded to ``rows`` rows of :data:`_SUBSET_COLS` entries."""
    part = np.zeros((rows * _SUBSET_COLS, *flat.shape[1:]), dtype=flat.dtype)
    part[:len(flat)] = flat
    return part.reshape(rows, _SUBSET_COLS, *flat.shape[1:])


class Combine(StrEnum):
    """How per-view probabilities are combined into one voxel value.

    ``product``
        The standard PVH: ``prod_c p_c`` (a voxel is occupied only if every view sees
        foreground there); 0 where any view sees background, 1 where all see foreground.
    ``paper``
        Eq. 4 of the paper exactly as printed: ``prod_c 1 / (1 + exp(-p_c))``. As the logistic of
        a probability in [0, 1] lies in [0.5, 0.731], the result lies in [0.5**C, 0.731**C]:
        it never reaches 0 or 1, and its range depends on the number of cameras C.
    """

    PRODUCT = "product"
    PAPER = "paper"


class Outside(StrEnum):
    """What a view contributes for a voxel that projects outside its image (or behind it).

    ``empty``
        Background: the classic visual hull, which only keeps what every camera sees.
    ``ignore``
        No evidence: that view is left out of the voxel's product.
    """

    EMPTY = "empty"
    IGNORE = "ignore"


@dataclass(frozen=True, kw_only=True)
class PVHConfig:
    """Options of the PVH.

    Parameters
    ----------
    combine : Combine
    outside : Outside
    table_step : float
        Spacing of the distortion table in pixels (1 to 8); bilinear table lookup is accurate to
        a few hundredths of a pixel at the default of 2.
    """

    combine: Combine = Combine.PRODUCT
    outside: Outside = Outside.EMPTY
    table_step: float = 2.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "combine", Combine(self.combine))
        object.__setattr__(self, "outside", Outside(self.outside))
        if not 0.5 <= self.table_step <= 8:
            raise ParameterError(f"table_step {self.table_step} px is outside 0.5-8")

    def to_dict(self) -> dict[str, object]:
        return {"combine": self.combine.value, "outside": self.outside.value,
                "table_step": self.table_step}

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> PVHConfig:
        return cls(combine=Combine(data["combine"]), outside=Outside(data["outside"]),
                   table_step=float(data.get("table_step", 2.0)))  # type: ignore[arg-type]


def combine_views(values: np.ndarray, valid: np.ndarray | None, combine: Combine) -> np.ndarray:
    """Combine per-view probabilities along axis 0.

    Parameters
    ----------
    values : (C, ...) ndarray
        Per-view probabilities in [0, 1].
    valid : (C, ...) bool ndarray or None
        Where a view has evidence; views without it are left out of the product.
    combine : Combine

    Returns
    -------
    (...) ndarray
    """
    v = np.asarray(values, dtype=np.float32)
    f = v if combine is Combine.PRODUCT else 1.0 / (1.0 + np.exp(-v))
    if valid is not None:
        f = np.where(valid, f, np.float32(1.0))
    return np.prod(f, axis=0, dtype=np.float32)


class CameraSampler:
    """Precomputed projection of voxel grids into one camera.

    Parameters
    ----------
    camera : Camera
    table_step : float
        Spacing of the distortion table in pixels.
    cache_blocks : bool
        Cache the pixel map of a block around lattice-aligned grids (memory: the block's voxels
        x 8 bytes, 4 MB for a 64^3 grid).
    """

    def __init__(self, camera: Camera, table_step: float = 2.0, *, cache_blocks: bool = True) -> None:
        import cv2  # noqa: F401  (fail early if OpenCV is missing)

        self.camera = camera
        w, h = camera.size
        # Bounds of the image in undistorted normalised coordinates, from a dense border walk.
        n = 256
        border = np.concatenate([
            np.stack([np.linspace(-0.5, w - 0.5, n), np.full(n, -0.5)], 1),
            np.stack([np.linspace(-0.5, w - 0.5, n), np.full(n, h - 0.5)], 1),
            np.stack([np.full(n, -0.5), np.linspace(-0.5, h - 0.5, n)], 1),
            np.stack([np.full(n, w - 0.5), np.linspace(-0.5, h - 0.5, n)], 1),
        ])
        und = camera.undistort_pixels(border)
        lo, hi = und.min(axis=0), und.max(axis=0)
        margin = 0.02 * (hi - lo)
        lo, hi = lo - margin, hi + margin
        tw = int(np.ceil(w * (hi[0] - lo[0]) / max(float(np.ptp(und[:, 0])), 1e-9) / table_step)) + 2
        th = int(np.ceil(h * (hi[1] - lo[1]) / max(float(np.ptp(und[:, 1])), 1e-9) / table_step)) + 2
        tw, th = min(max(tw, 8), 32000), min(max(th, 8), 32000)
        xs = np.linspace(lo[0], hi[0], tw)
        ys = np.linspace(lo[1], hi[1], th)
        xx, yy = np.meshgrid(xs, ys)
        table = camera.normalized_to_pixels(np.stack([xx, yy], axis=-1)).astype(np.float32)
        self._table = np.ascontiguousarray(table)  # (th, tw, 2) distorted pixel coordinates
        dx = (hi[0] - lo[0]) / (tw - 1)
        dy = (hi[1] - lo[1]) / (th - 1)
        r, t = camera.rotation, camera.translation
        # rows of the folded projection: table column U/W, table row V/W, depth W
        self._rows = np.stack([(r[0] - lo[0] * r[2]) / dx, (r[1] - lo[1] * r[2]) / dy, r[2]])
        self._offs = np.array([(t[0] - lo[0] * t[2]) / dx, (t[1] - lo[1] * t[2]) / dy, t[2]])
        self._cache: dict[tuple[tuple[int, int, int], float], tuple[np.ndarray, np.ndarray]] = {}
        self._block: tuple[tuple[np.ndarray, float], np.ndarray] | None = None
        self._lut: tuple[tuple, np.ndarray] | None = None
        self.cache_blocks = cache_blocks

    def _axis_terms(self, shape: tuple[int, int, int], voxel: float):
        key = (shape, voxel)
        if key not in self._cache:
            nz, ny, nx = shape
            rows = self._rows * voxel  # (3 outputs, 3 world axes)
            zy = (rows[:, 2, None, None] * np.arange(nz)[None, :, None]
                  + rows[:, 1, None, None] * np.arange(ny)[None, None, :])  # (3, nz, ny)
            xt = rows[:, 0, None] * np.arange(nx)[None, :]  # (3, nx)
            self._cache = {key: (zy.astype(np.float64), xt.astype(np.float32))}
        return self._cache[key]

    def pixel_map(self, grid: VoxelGrid) -> np.ndarray:
        """Distorted pixel coordinates of every voxel centre.

        Grids whose origin lies on the world lattice of their voxel size (as
        :meth:`GridConfig.grid_at` makes them) are cut out of a cached map of a slightly larger
        block, which is recomputed only when the subject leaves it.

        Parameters
        ----------
        grid : VoxelGrid

        Returns
        -------
        (nz * ny, nx, 2) float32 ndarray
            ``(x, y)`` pixels; voxels behind the camera or far outside its view get -1e5.
        """
        nz, ny, nx = grid.shape
        off = self._block_offset(grid)
        if off is None:
            return self._dense_map(grid)
        k, j, i = off
        part = self._block[1][k:k + nz, j:j + ny, i:i + nx]
        return np.ascontiguousarray(part).reshape(nz * ny, nx, 2)

    def _block_offset(self, grid: VoxelGrid) -> tuple[int, int, int] | None:
        """Offset of ``grid`` in the cached block (computing the block if needed), or None."""
        if not self.cache_blocks:
            return None
        lat = grid.origin / grid.voxel_size
        if np.abs(lat - np.round(lat)).max() > 1e-6:
            return None
        start = np.round(lat).astype(np.int64)[::-1]  # (k, j, i)
        shape = np.array(grid.shape)
        margin = max(4, int(shape.max()) // 8)
        lead = np.zeros(3, dtype=np.int64)
        if self._block is not None:
            (b_start, b_voxel), b_map = self._block
            rel = start - b_start
            if b_voxel == grid.voxel_size and (rel >= 0).all() and (rel + shape <= b_map.shape[:3]).all():
                return tuple(int(r) for r in rel)
            if b_voxel == grid.voxel_size:
                # the subject left the block: leave more room on the side it is moving to
                lead = np.where(rel + shape > b_map.shape[:3], margin // 2, np.where(rel < 0, -(margin // 2), 0))
        b_start = start - margin + lead
        b_shape = tuple(int(v) for v in shape + 2 * margin)
        block = VoxelGrid(origin=b_start[::-1] * grid.voxel_size, voxel_size=grid.voxel_size, shape=b_shape)
        self._block = ((b_start, grid.voxel_size), self._dense_map(block).reshape(b_shape + (2,)))
        return tuple(int(v) for v in start - b_start)

    def _dense_map(self, grid: VoxelGrid) -> np.ndarray:
        nz, ny, nx = grid.shape
        zy, xt = self._axis_terms(grid.shape, grid.voxel_size)
        base = self._rows @ grid.origin + self._offs  # (3,)
        hom = np.empty((3, nz * ny, nx), dtype=np.float32)
        for a in range(3):
            col = (zy[a] + base[a]).astype(np.float32).reshape(nz * ny, 1)
            np.add(col, xt[a][None, :], out=hom[a])
        # depth is affine in the voxel indices, so its minimum over the grid is at a corner
        all_in_front = base[2] + zy[2].min() + xt[2].min() > 1e-6
        return self._lookup(hom, all_in_front)

    def pixel_map_at(self, grid: VoxelGrid, index: np.ndarray) -> np.ndarray:
        """Distorted pixel coordinates of some voxel centres.

        Parameters
        ----------
        grid : VoxelGrid
        index : (M,) int ndarray
            Flat indices into ``grid.shape``.

        Returns
        -------
        (R, 1024, 2) float32 ndarray
            Entry ``i`` of the flattened first two axes belongs to ``index[i]``; entries past
            ``M`` are padding.
        """
        nz, ny, nx = grid.shape
        off = self._block_offset(grid)
        m = len(index)
        cols = _SUBSET_COLS
        rows = max(1, -(-m // cols))
        if off is not None:
            bmap = self._block[1]
            bz, by, bx = bmap.shape[:3]
            key = (grid.shape, (bz, by, bx))
            if self._lut is None or self._lut[0] != key:
                k, j, i = np.meshgrid(np.arange(nz), np.arange(ny), np.arange(nx), indexing="ij")
                self._lut = (key, (k * (by * bx) + j * bx + i).reshape(-1).astype(np.int64))
            start = off[0] * (by * bx) + off[1] * bx + off[2]
            flat = bmap.reshape(-1, 2).view(np.int64).reshape(-1)  # one 8-byte (x, y) pair each
            out = np.zeros(rows * cols, dtype=np.int64)
            np.take(flat, self._lut[1][index] + start, out=out[:m])
            return out.view(np.float32).reshape(rows, cols, 2)
        zy, xt = self._axis_terms(grid.shape, grid.voxel_size)
        base = self._rows @ grid.origin + self._offs
        cols = _SUBSET_COLS
        rows = max(1, -(-m // cols))
        row_i, col_i = np.divmod(index, nx)
        hom = np.zeros((3, rows * cols), dtype=np.float32)
        hom[2, m:] = 1.0  # padding: harmless points in front of the camera
        for a in range(3):
            hom[a, :m] = (zy[a].reshape(-1) + base[a]).astype(np.float32)[row_i] + xt[a][col_i]
        all_in_front = base[2] + zy[2].min() + xt[2].min() > 1e-6
        return self._lookup(hom.reshape(3, rows, cols), all_in_front)

    def _lookup(self, hom: np.ndarray, all_in_front: bool) -> np.ndarray:
        """Perspective divide of folded homogeneous coordinates (3, R, C), then the table."""
        import cv2

        depth = hom[2]
        behind = None
        if not all_in_front:
            behind = depth <= 1e-6
            np.maximum(depth, 1e-6, out=depth)
        np.divide(hom[0], depth, out=hom[0])
        np.divide(hom[1], depth, out=hom[1])
        if behind is not None and behind.any():
            hom[0][behind] = _FAR
        return _remap(self._table, hom[0], hom[1], interpolation=cv2.INTER_LINEAR,
                      borderMode=cv2.BORDER_CONSTANT, borderValue=(_FAR, _FAR, 0, 0))

    def inside(self, pix: np.ndarray) -> np.ndarray:
        """(nz * ny, nx) bool: where a pixel map falls inside the image."""
        w, h = self.camera.size
        x, y = pix[..., 0], pix[..., 1]
        return (x >= -0.5) & (x <= w - 0.5) & (y >= -0.5) & (y <= h - 0.5)

    @staticmethod
    def sample(planes: Sequence[np.ndarray], pix: np.ndarray) -> np.ndarray:
        """Bilinear samples of feature planes at a pixel map (0 outside the image).

        Parameters
        ----------
        planes : sequence of (H, W) uint8 or float32 ndarray
            One plane per feature channel; uint8 planes hold probabilities scaled by 255.
        pix : (M, N, 2) float32 ndarray

        Returns
        -------
        (F, M, N) float32 ndarray
            Probabilities in [0, 1].
        """
        import cv2

        out = np.empty((len(planes),) + pix.shape[:2], dtype=np.float32)
        for k, plane in enumerate(planes):
            s = _remap(plane, pix, None, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                       borderValue=0)
            if plane.dtype == np.uint8:
                np.multiply(s, np.float32(1.0 / 255.0), out=out[k])
            else:
                out[k] = s
        return out

    @staticmethod
    def sample_nearest(plane: np.ndarray, pix: np.ndarray) -> np.ndarray:
        """Nearest-neighbour samples of a categorical plane at a pixel map, values unchanged.

        The pixel nearest to ``(x, y)`` is ``(rint(x), rint(y))`` (halves round to even, as
        ``cv2.remap`` does); points whose nearest pixel is outside the image get 0.

        Parameters
        ----------
        plane : (H, W) uint8 ndarray
            E.g. joint labels.
        pix : (M, N, 2) float32 ndarray

        Returns
        -------
        (M, N) uint8 ndarray
        """
        import cv2

        return _remap(plane, pix, None, interpolation=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                      borderValue=0)


def as_planes(image: np.ndarray | Sequence[np.ndarray]) -> list[np.ndarray]:
    """Feature planes of one camera: ``(H, W)``, ``(H, W, F)`` or a sequence of ``(H, W)``.

    Returns contiguous uint8 or float32 planes (one per channel).
    """
    import cv2

    if isinstance(image, np.ndarray):
        if image.ndim == 2:
            planes = [image]
        elif image.ndim == 3:
            planes = list(cv2.split(image)) if image.shape[2] <= 4 else [image[:, :, k] for k in range(image.shape[2])]
        else:
            raise ShapeError(f"feature image: expected (H, W) or (H, W, F), got {image.shape}")
    else:
        planes = list(image)
    out = []
    for p in planes:
        if p.ndim != 2:
            raise ShapeError(f"feature plane: expected (H, W), got {p.shape}")
        if p.dtype not in (np.uint8, np.float32):
            p = p.astype(np.float32)
        out.append(np.ascontiguousarray(p))
    return out


class PVHBuilder:
    """Builds multi-channel PVHs of a fixed camera set.

    Parameters
    ----------
    cameras : sequence of Camera
        The views to combine (at least one).
    config : PVHConfig
    """

    def __init__(self, cameras: Sequence[Camera], config: PVHConfig | None = None) -> None:
        if not cameras:
            raise ParameterError("a PVH needs at least one camera")
        self.config = config or PVHConfig()
        self.cameras = tuple(cameras)
        self.samplers = [CameraSampler(c, self.config.table_step) for c in self.cameras]

    def build(self, grid: VoxelGrid, images: Sequence[np.ndarray]) -> np.ndarray:
        """The PVH of one frame.

        Parameters
        ----------
        grid : VoxelGrid
            Where to evaluate (shape ``(nz, ny, nx)``).
        images : sequence
            One feature image per camera, in the order of ``cameras``: ``(H, W)``,
            ``(H, W, F)`` or a sequence of F ``(H, W)`` planes (fastest), uint8 (probability x 255)
            or float32 in [0, 1]; ``(W, H)`` must equal the camera's size.

        Returns
        -------
        (F, nz, ny, nx) float32 ndarray
            Combined probability per channel.
        """
        if len(images) != len(self.cameras):
            raise ShapeError(f"expected {len(self.cameras)} images (one per camera), got {len(images)}")
        nz, ny, nx = grid.shape
        paper = self.config.combine is Combine.PAPER
        ignore = self.config.outside is Outside.IGNORE
        planes = [as_planes(img) for img in images]
        channels = len(planes[0])
        for sampler, pl in zip(self.samplers, planes, strict=True):
            w, h = sampler.camera.size
            if pl[0].shape != (h, w):
                raise ShapeError(
                    f"camera {sampler.camera.name!r}: image is {pl[0].shape[1]}x{pl[0].shape[0]}, "
                    f"calibration says {w}x{h}"
                )
            if len(pl) != channels or any(p.shape != pl[0].shape for p in pl):
                raise ShapeError(f"camera {sampler.camera.name!r}: {len(pl)} channels, the first camera has {channels}")
        # The first view is sampled everywhere. With the product rule a voxel that is 0 in every
        # channel stays 0, so later views only sample the voxels still alive (exact, and most
        # of the grid is carved by the first view or two).
        first, rest = self.samplers[0], self.samplers[1:]
        acc = self._values(first, planes[0], first.pixel_map(grid), paper, ignore).reshape(channels, -1)
        if paper:
            for sampler, pl in zip(rest, planes[1:], strict=True):
                acc *= self._values(sampler, pl, sampler.pixel_map(grid), paper, ignore).reshape(channels, -1)
            return acc.reshape(channels, nz, ny, nx)
        # factors are >= 0, so a voxel is carved exactly where the bits of its float are all 0;
        # scanning them as int32 is twice as fast as a float comparison (-0.0 merely stays alive)
        bits = acc.view(np.int32)
        alive = np.flatnonzero(bits[0] if channels == 1 else bits.any(axis=0))
        for sampler, pl in zip(rest, planes[1:], strict=True):
            if alive.size == 0:
                break
            pix = sampler.pixel_map_at(grid, alive)
            val = self._values(sampler, pl, pix, paper, ignore).reshape(channels, -1)[:, : alive.size]
            for c in range(channels):
                row = acc[c]
                row[alive] *= val[c]
            alive = alive[val[0] != 0 if channels == 1 else val.any(axis=0)]
        return acc.reshape(channels, nz, ny, nx)

    @staticmethod
    def _values(sampler: CameraSampler, planes: Sequence[np.ndarray], pix: np.ndarray, paper: bool,
                ignore: bool) -> np.ndarray:
        """Per-view factors (F, R, C) of the combination at a pixel map."""
        val = sampler.sample(planes, pix)
        if paper:
            np.negative(val, out=val)
            np.exp(val, out=val)
            val += 1.0
            np.reciprocal(val, out=val)
        if ignore:
            val[:, ~sampler.inside(pix)] = 1.0
        return val


def _tap(data: np.ndarray, depth: np.ndarray, yy: np.ndarray, xx: np.ndarray) -> np.ndarray:
    h, w = data.shape[:2]
    ok = (xx >= 0) & (xx < w) & (yy >= 0) & (yy < h) & (depth > 0)
    out = np.zeros((len(xx), data.shape[2]))
    out[ok] = data[yy[ok], xx[ok]]
    return out


def reference_samples(camera: Camera, image: np.ndarray, points: np.ndarray, *,
                      nearest: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Straightforward per-view samples: full projection model, explicit interpolation.

    Parameters
    ----------
    camera : Camera
    image : (H, W) or (H, W, F) ndarray
        uint8 (probability x 255) or float.
    points : (N, 3) ndarray
        World points, metres.
    nearest : bool
        Nearest neighbour (``rint`` of the pixel coordinates) and raw values, instead of
        bilinear interpolation of probabilities.

    Returns
    -------
    values : (F, N) float64 ndarray
        Probabilities in [0, 1] (bilinear), or the raw values of the nearest pixel; 0 outside.
    inside : (N,) bool ndarray
        Where the point projects into the image, in front of the camera.
    """
    img3 = image[:, :, None] if image.ndim == 2 else image
    uv, depth = camera.project(points)
    inside = camera.in_image(uv, depth)
    x, y = uv[:, 0], uv[:, 1]
    if nearest:
        return _tap(img3.astype(np.float64), depth, np.rint(y).astype(np.int64),
                    np.rint(x).astype(np.int64)).T, inside
    data = img3.astype(np.float64) / (255.0 if image.dtype == np.uint8 else 1.0)
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    fx, fy = x - x0, y - y0
    s = (_tap(data, depth, y0, x0) * ((1 - fx) * (1 - fy))[:, None]
         + _tap(data, depth, y0, x0 + 1) * (fx * (1 - fy))[:, None]
         + _tap(data, depth, y0 + 1, x0) * ((1 - fx) * fy)[:, None]
         + _tap(data, depth, y0 + 1, x0 + 1) * (fx * fy)[:, None])
    return s.T, inside


def reference_pvh(cameras: Sequence[Camera], images: Sequence[np.ndarray], grid: VoxelGrid,
                  config: PVHConfig | None = None) -> np.ndarray:
    """Straightforward dense PVH: project every voxel, sample bilinearly, combine.

    Same contract as :meth:`PVHBuilder.build`; slow, and the yardstick of the tests.
    """
    config = config or PVHConfig()
    pts = grid.points().reshape(-1, 3)
    per_view = []
    valid = []
    for cam, img in zip(cameras, images, strict=True):
        s, inside = reference_samples(cam, img, pts)
        per_view.append(s)
        valid.append(np.broadcast_to(inside, s.shape))
    values = np.stack(per_view)
    if config.outside is Outside.IGNORE:
        out = combine_views(values, np.stack(valid), config.combine)
    else:
        out = combine_views(values, None, config.combine)
    return out.reshape((-1,) + grid.shape)
