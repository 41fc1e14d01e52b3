"""A vectorised triangle rasterizer with a z-buffer (pure numpy, no Python loop over triangles).

Conventions follow :class:`~semvol_cli.geometry.camera.Camera`: world metres, pixel ``(0, 0)`` is
the centre of the top-left pixel, so pixel centres sit at integer coordinates; image x to the
right, image y down.  Depth is the distance along the optical axis in metres (what
:meth:`Camera.project` returns).

How it works
------------
1. Every vertex is projected with :meth:`Camera.project`, lens distortion included.  A triangle
   is then drawn as the straight-edged triangle between its three distorted vertex images.  This
   is exact without distortion and a good approximation with it as long as triangles are small
   on screen (a few pixels, as for a body mesh): the error is the bow of a distorted straight
   edge over one triangle, far below a pixel.  (Like :meth:`Camera.project` itself, it trusts
   the distortion polynomial wherever a vertex lies; far outside the calibrated field of view a
   strong polynomial can fold points back into the image.)
2. Triangles with a vertex closer than ``near`` (or behind the camera) are dropped whole (there is
   no clipping), and so are triangles with a vertex image more than 16384 pixels from the image
   origin; unless asked otherwise, back faces are culled: a front face is one whose
   vertices run counter-clockwise on the screen (y down), i.e. whose outward (right-hand rule)
   normal faces the camera.
3. Vertex images are snapped to a fixed-point grid of 1/256 pixel, so every edge function below is
   an integer computed exactly in float64 (all terms stay below 2**53).  A pixel centre on an
   edge belongs to the triangle for which that edge is a *top* or *left* edge (the top-left fill
   rule), so a pixel on an edge shared by two triangles is drawn exactly once and a closed mesh
   has neither cracks nor doubly covered pixels.
4. Triangles are grouped by the size of their pixel bounding box (sizes rounded up on a short
   ladder, large boxes cut into 32 x 32 tiles); within a group the candidate pixels of every
   triangle are enumerated at once by broadcasting, and the three edge functions decide which are
   inside.
5. Depth is interpolated perspective-correctly (``1/z`` is linear in screen space), and so are the
   barycentric coordinates returned.  The nearest fragment of each pixel is found with one
   argsort of an int64 key ``(pixel << 36) | quantised depth``.  :file:`benchmarks/bench_render.py`
   times the alternatives on the same fragments: ``np.minimum.at`` into a depth buffer is about
   as fast (0.9 against 1.3 ms for 66 000 fragments) but yields only the depth, and picking the
   winning fragment with ties settled needs a second ``minimum.at`` pass, which evens it out;
   ``np.lexsort`` and an argsort by depth followed by ``np.unique`` are 3 to 5 times slower.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from semvol_cli.errors import ParameterError, ShapeError, check_shape
from semvol_cli.geometry.camera import Camera

__all__ = ["Fragments", "SUBPIXEL_STEPS", "rasterize"]

#: vertex images are snapped to multiples of 1 / SUBPIXEL_STEPS pixel
SUBPIXEL_STEPS = 256
#: vertices farther than this from the image origin (pixels) drop their triangles: it keeps every
#: edge function an exact integer in float64
_MAX_PX = 16384.0
#: candidate blocks are at most _TILE x _TILE pixels; larger triangles are cut into tiles
_TILE = 32
#: rounded-up block sides
_LADDER = np.array([1, 2, 3, 4, 6, 8, 12, 16, 24, 32])


@dataclass(frozen=True, kw_only=True, eq=False)
class Fragments:
    """What a camera sees of a triangle mesh: the nearest surface at every pixel centre.

    Parameters
    ----------
    depth : (H, W) float64 ndarray
        Depth of the nearest surface along the optical axis in metres; ``inf`` where no triangle
        covers the pixel centre.
    face : (H, W) int32 ndarray
        Index into ``faces`` of the nearest triangle; -1 where none.
    bary : (H, W, 3) float32 ndarray
        Perspective-correct barycentric coordinates of the pixel centre in that triangle, in the
        order of ``faces[face]`` (they sum to 1); zeros where ``face`` is -1.
    faces : (F, 3) int64 ndarray
        The triangles that were rasterized (vertex indices).
    """

    depth: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    faces: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        """``(H, W)`` in pixels."""
        return self.face.shape  # type: ignore[return-value]

    @property
    def mask(self) -> np.ndarray:
        """(H, W) bool: pixel centres covered by some triangle."""
        return self.face >= 0

    def pixels(self) -> np.ndarray:
        """(N,) int64 flat indices (``y * W + x``) of the covered pixels, ascending."""
        return np.flatnonzero(self.face.reshape(-1) >= 0)

    def interpolate(self, attributes: np.ndarray, pixels: np.ndarray | None = None) -> np.ndarray:
        """Per-vertex attributes interpolated at covered pixels (perspective-correct).

        Parameters
        ----------
        attributes : (V, C) or (V,) ndarray
            One value (row) per mesh vertex.
        pixels : (N,) int ndarray, optional
            Flat pixel indices, all covered; :meth:`pixels` by default.

        Returns
        -------
        (N, C) or (N,) float64 ndarray
        """
        a = np.asarray(attributes, dtype=np.float64)
        pix = self.pixels() if pixels is None else np.asarray(pixels)
        tri = self.faces[self.face.reshape(-1)[pix]]
        b = self.bary.reshape(-1, 3)[pix].astype(np.float64)
        if a.ndim == 1:
            return np.einsum("nk,nk->n", a[tri], b)
        return np.einsum("nkc,nk->nc", a[tri], b)


def _bucket(n: np.ndarray) -> np.ndarray:
    """Smallest ladder entry >= n (n in 1.._TILE)."""
    return _LADDER[np.searchsorted(_LADDER, n)]


def _tasks(nx: np.ndarray, ny: np.ndarray):
    """Cut pixel boxes of ``nx`` x ``ny`` pixel centres larger than a tile into tiles.

    Returns ``(owner, x0, y0, tnx, tny)``: the box each task belongs to, the task's offset in
    that box (float64 pixels) and its size in pixels.
    """
    tx = -(-nx // _TILE)
    ty = -(-ny // _TILE)
    count = tx * ty
    if np.all(count == 1):
        zero = np.zeros(nx.size)
        return np.arange(nx.size), zero, zero, nx, ny
    owner = np.repeat(np.arange(nx.size), count)
    start = np.cumsum(count) - count
    k = np.arange(owner.size) - start[owner]
    ix, iy = k % tx[owner], k // tx[owner]
    tnx = np.minimum(nx[owner] - ix * _TILE, _TILE)
    tny = np.minimum(ny[owner] - iy * _TILE, _TILE)
    return owner, (ix * _TILE).astype(np.float64), (iy * _TILE).astype(np.float64), tnx, tny


class _Candidates(NamedTuple):
    """Every (triangle, covered pixel centre) pair, before the depth test."""

    face: np.ndarray  # (N,) int64 index into the faces
    pixel: np.ndarray  # (N,) int64 flat pixel index
    depth: np.ndarray  # (N,) float64 metres
    weights: np.ndarray  # (3, N) barycentrics times 1/z (unnormalised), corner order
    flipped: np.ndarray | None  # (N,) bool: corners 1 and 2 swapped (back faces drawn)


def _scan_edges(e_origin: np.ndarray, a_coef: np.ndarray, b_coef: np.ndarray, bias: np.ndarray, *,
                nx: np.ndarray, ny: np.ndarray, xmin: np.ndarray, ymin: np.ndarray,
                width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The pixels inside each triangle's bounding box, scanned in tasks of like-sized tiles.

    ``e_origin``, ``a_coef``, ``b_coef``, ``bias`` (3, n): the three edge functions at each
    box's origin pixel, their steps per pixel in x and y, and the top-left rule's bias; ``nx``,
    ``ny``, ``xmin``, ``ymin`` (n,): the boxes in pixels. Returns the fragments' triangle (N,),
    flat pixel index (N,) int64 and unbiased edge functions (3, N), or None when there are none.
    """
    owner, ox0, oy0, tnx, tny = _tasks(nx, ny)
    kx, ky = _bucket(tnx), _bucket(tny)
    key = kx * 64 + ky
    order = np.argsort(key, kind="stable")
    bounds = np.flatnonzero(np.diff(key[order])) + 1
    frag_t, frag_p, frag_w = [], [], []
    for grp in np.split(order, bounds):
        gx, gy = int(kx[grp[0]]), int(ky[grp[0]])
        t = owner[grp]
        # (g, k) candidate pixel offsets from the bounding-box origin
        px = ox0[grp, None] + np.tile(np.arange(gx, dtype=np.float64), gy)
        py = oy0[grp, None] + np.repeat(np.arange(gy, dtype=np.float64), gx)
        inside = (px < nx[t, None]) & (py < ny[t, None])
        es = []
        for i in range(3):
            e = e_origin[i, t, None] + a_coef[i, t, None] * px + b_coef[i, t, None] * py
            inside &= e >= 0
            es.append(e)
        r, c = np.nonzero(inside)
        if r.size == 0:
            continue
        tt = t[r]
        frag_t.append(tt)
        frag_p.append((ymin[tt] + py[r, c]) * width + (xmin[tt] + px[r, c]))
        frag_w.append(np.stack([es[i][r, c] - bias[i, tt] for i in range(3)]))
    if not frag_t:
        return None
    ft = np.concatenate(frag_t)
    fp = np.concatenate(frag_p).astype(np.int64)
    fw = np.concatenate(frag_w, axis=1)  # (3, N) unbiased edge functions: scaled barycentrics
    return ft, fp, fw


def _candidates(camera: Camera, v: np.ndarray, f: np.ndarray, near: float,
                cull_backfaces: bool) -> _Candidates | None:
    """All fragments of the mesh; None when there are none."""
    w, h = camera.size
    uv, z = camera.project(v)
    u, vv = uv[:, 0], uv[:, 1]
    good = (z > near) & (np.abs(u) < _MAX_PX) & (np.abs(vv) < _MAX_PX)  # False for NaN
    s = float(SUBPIXEL_STEPS)
    qx = np.rint(np.where(good, u, 0.0) * s)  # exact integers (fixed point)
    qy = np.rint(np.where(good, vv, 0.0) * s)
    ft = f.T  # (3, F): per-corner rows keep every operation below contiguous
    idx = np.flatnonzero(good[ft[0]] & good[ft[1]] & good[ft[2]])
    tri = ft[:, idx]
    x, y = qx[tri], qy[tri]  # (3, n) fixed point
    # E(a, b, p) = (b.y - a.y)(p.x - a.x) - (b.x - a.x)(p.y - a.y) is positive inside a front face
    area = (y[1] - y[0]) * (x[2] - x[0]) - (x[1] - x[0]) * (y[2] - y[0])
    flip = None
    if cull_backfaces:
        sel = area > 0
    else:
        sel = area != 0
        flip = area < 0
        # swap corners 1 and 2 of back faces so that every kept triangle is positive
        for arr in (x, y, tri):
            arr[1, flip], arr[2, flip] = arr[2, flip], arr[1, flip]
        area = np.abs(area)
    lo_x = np.minimum(np.minimum(x[0], x[1]), x[2])
    hi_x = np.maximum(np.maximum(x[0], x[1]), x[2])
    lo_y = np.minimum(np.minimum(y[0], y[1]), y[2])
    hi_y = np.maximum(np.maximum(y[0], y[1]), y[2])
    xmin = np.maximum(np.ceil(lo_x / s), 0.0)
    xmax = np.minimum(np.floor(hi_x / s), w - 1.0)
    ymin = np.maximum(np.ceil(lo_y / s), 0.0)
    ymax = np.minimum(np.floor(hi_y / s), h - 1.0)
    sel &= (xmax >= xmin) & (ymax >= ymin)
    keep = np.flatnonzero(sel)
    if keep.size == 0:
        return None
    idx, tri, x, y, area = idx[keep], tri[:, keep], x[:, keep], y[:, keep], area[keep]
    xmin, ymin = xmin[keep], ymin[keep]
    nx = (xmax[keep] - xmin).astype(np.int64) + 1
    ny = (ymax[keep] - ymin).astype(np.int64) + 1
    if flip is not None:
        flip = flip[keep]

    # edge i is opposite corner i: (1, 2), (2, 0), (0, 1); E_i(X, Y) = a X + b Y + c at pixel X, Y
    ia, ib = [1, 2, 0], [2, 0, 1]
    dy = y[ib] - y[ia]
    dx = x[ib] - x[ia]
    a_coef = dy * s
    b_coef = -dx * s
    # top-left rule: an edge owns its points when it runs down the screen, or left along it
    owns = (dy > 0) | ((dy == 0) & (dx < 0))
    bias = np.where(owns, 0.0, -1.0)  # E is an integer: E > 0  <=>  E - 1 >= 0
    e_origin = a_coef * xmin + b_coef * ymin + (dx * y[ia] - dy * x[ia]) + bias  # (3, n)

    frags = _scan_edges(e_origin, a_coef, b_coef, bias, nx=nx, ny=ny, xmin=xmin, ymin=ymin, width=w)
    if frags is None:
        return None
    ft, fp, fw = frags

    # perspective-correct interpolation: 1/z is linear in screen space
    wz = fw / z[tri[:, ft]]
    sum_wz = wz[0] + wz[1] + wz[2]
    depth = area[ft] / sum_wz
    return _Candidates(face=idx[ft], pixel=fp, depth=depth, weights=wz,
                       flipped=None if flip is None else flip[ft])


def _nearest(pixel: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """Indices of the nearest fragment of each pixel (one per distinct pixel).

    One argsort of the key ``(pixel << 36) | depth quantised to 36 bits``; ties between equal
    depths go to one of them deterministically.
    """
    d_lo, d_hi = depth.min(), depth.max()
    scale = (2.0**36 - 2.0) / (d_hi - d_lo) if d_hi > d_lo else 0.0
    order = np.argsort((pixel << 36) | ((depth - d_lo) * scale).astype(np.int64))
    ps = pixel[order]
    first = np.ones(order.size, dtype=bool)
    first[1:] = ps[1:] != ps[:-1]
    return order[first]


def rasterize(
    camera: Camera,
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    near: float = 0.05,
    cull_backfaces: bool = True,
) -> Fragments:
    """Rasterize a triangle mesh with a z-buffer: every pixel centre keeps the nearest surface.

    Parameters
    ----------
    camera : Camera
        Lens distortion is applied to every vertex (triangles are straight between the
        distorted vertex images; see the module notes).
    vertices : (V, 3) array_like
        World positions in metres.
    faces : (F, 3) array_like of int
        Triangles as vertex indices; a front face runs counter-clockwise seen from outside
        (outward normal by the right-hand rule).
    near : float
        Triangles with any vertex at depth <= ``near`` metres are dropped (no clipping).
    cull_backfaces : bool
        Drop triangles seen from behind.  With False both sides are drawn.

    Returns
    -------
    Fragments

    Raises
    ------
    ShapeError
        If ``vertices`` or ``faces`` have the wrong shape or a face indexes a missing vertex.
    ParameterError
        If ``near`` is not positive.
    """
    v = np.asarray(vertices, dtype=np.float64)
    check_shape("vertices", v, (None, 3))
    f = np.asarray(faces)
    check_shape("faces", f, (None, 3))
    if f.size and not np.issubdtype(f.dtype, np.integer):
        raise ShapeError(f"faces: expected integer vertex indices, got dtype {f.dtype}")
    f = f.astype(np.int64, copy=False)
    if f.size and (f.min() < 0 or f.max() >= v.shape[0]):
        raise ShapeError(
            f"faces: vertex indices must lie in 0..{v.shape[0] - 1}, got {f.min()}..{f.max()}"
        )
    if not near > 0:
        raise ParameterError(f"rasterize: near must be positive metres, got {near}")
    w, h = camera.size
    depth_img = np.full(h * w, np.inf)
    face_img = np.full(h * w, -1, dtype=np.int32)
    bary_img = np.zeros((h * w, 3), dtype=np.float32)
    cand = _candidates(camera, v, f, near, cull_backfaces) if f.shape[0] else None
    if cand is not None:
        win = _nearest(cand.pixel, cand.depth)
        pix = cand.pixel[win]
        depth_img[pix] = cand.depth[win]
        face_img[pix] = cand.face[win]
        wz = cand.weights[:, win]
        b = (wz / (wz[0] + wz[1] + wz[2])).T
        if cand.flipped is not None:
            fl = cand.flipped[win]
            b[fl] = b[fl][:, [0, 2, 1]]
        bary_img[pix] = b
    return Fragments(depth=depth_img.reshape(h, w), face=face_img.reshape(h, w),
                     bary=bary_img.reshape(h, w, 3), faces=f)
