"""Simple charts and volume renders drawn with OpenCV into BGR images (no plotting dependency, no I/O).

* :func:`line_chart` — one or more series against a shared x axis (NaN breaks a line);
* :func:`bar_chart` — horizontal grouped bars with a label per row (joint names fit);
* :func:`volume_mip` — maximum-intensity projection of a ``(Z, Y, X)`` volume, Z up;
* :func:`draw_skeleton` — the 26-joint skeleton over an image in one colour;
* :func:`titled`, :func:`legend`, :func:`tile` — captions and layout.

Colours are BGR tuples. Every function returns a new ``uint8`` image.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import cv2
import numpy as np

from semvol_cli.errors import ShapeError, check_shape
from semvol_cli.imaging.joint_sets import BONES26
from semvol_cli.joints import N_JOINTS

__all__ = ["PALETTE", "bar_chart", "draw_skeleton", "legend", "line_chart", "tile", "titled", "volume_mip"]

#: distinct BGR colours for series
PALETTE: tuple[tuple[int, int, int], ...] = ((200, 110, 0), (0, 110, 230), (40, 160, 40), (40, 40, 210),
                                             (160, 60, 160), (90, 90, 90))
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_INK = (0, 0, 0)
_GREY = (110, 110, 110)
_GRID = (225, 225, 225)

Series = tuple[str, np.ndarray, tuple[int, int, int]]


def _text(img: np.ndarray, text: str, org: tuple[int, int], scale: float = 0.4, colour=_INK) -> None:
    cv2.putText(img, text, (int(org[0]), int(org[1])), _FONT, scale, colour, 1, cv2.LINE_AA)


def _text_width(text: str, scale: float = 0.4) -> int:
    return cv2.getTextSize(text, _FONT, scale, 1)[0][0]


def _nice_ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    """Round tick values covering ``[lo, hi]`` (about ``n`` of them)."""
    span = hi - lo
    if not math.isfinite(span) or span <= 0:
        return np.array([lo])
    raw = span / max(n - 1, 1)
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    return np.arange(math.ceil(lo / step - 1e-9) * step, hi + step * 1e-9, step)


def _fmt(v: float) -> str:
    return f"{v:.4g}"


def legend(img: np.ndarray, entries: Sequence[tuple[str, tuple[int, int, int]]], *, x: int, y: int) -> np.ndarray:
    """Draw ``(label, colour)`` entries in a row starting at ``(x, y)`` (baseline), in place; returns ``img``."""
    for name, colour in entries:
        cv2.rectangle(img, (x, y - 9), (x + 14, y + 1), colour, -1)
        _text(img, name, (x + 18, y))
        x += 30 + _text_width(name)
    return img


def line_chart(x: np.ndarray, series: Sequence[Series], *, title: str = "", xlabel: str = "", ylabel: str = "",
               size: tuple[int, int] = (720, 360), y_from_zero: bool = True) -> np.ndarray:
    """Lines of ``(name, y, colour)`` series against ``x``.

    Parameters
    ----------
    x : (N,) ndarray
        Shared abscissa (e.g. frame index).
    series : sequence of (str, (N,) ndarray, BGR tuple)
        Values; a non-finite value breaks its line (isolated points are drawn as dots).
    title, xlabel, ylabel : str
    size : (width, height)
        Pixels.
    y_from_zero : bool
        Start the y axis at 0 (errors) rather than at the smallest value.

    Returns
    -------
    (height, width, 3) uint8 ndarray
    """
    xs = np.asarray(x, dtype=np.float64).reshape(-1)
    for name, y, _ in series:
        check_shape(f"series {name!r}", np.asarray(y), (len(xs),))
    w, h = size
    img = np.full((h, w, 3), 255, dtype=np.uint8)
    left, right, top, bottom = 62, 15, 34, 42
    _text(img, title, (left, 20), 0.5)
    if series:
        legend(img, [(n, c) for n, _, c in series], x=max(left + _text_width(title, 0.5) + 25, w // 2), y=20)
    vals = np.concatenate([np.asarray(y, dtype=np.float64) for _, y, _ in series]) if series else np.zeros(0)
    vals = vals[np.isfinite(vals)]
    lo = 0.0 if y_from_zero or not vals.size else float(vals.min())
    hi = float(vals.max()) if vals.size else 1.0
    if hi - lo < 1e-12:
        hi = lo + (abs(lo) if lo else 1.0)
    hi += 0.05 * (hi - lo)  # headroom: the largest value stays off the frame
    x0, x1 = (float(xs.min()), float(xs.max())) if xs.size else (0.0, 1.0)
    if x1 - x0 < 1e-12:
        x0, x1 = x0 - 0.5, x1 + 0.5

    def px(xv, yv):
        return (left + (w - left - right) * (xv - x0) / (x1 - x0),
                h - bottom - (h - top - bottom) * (yv - lo) / (hi - lo))

    for t in _nice_ticks(lo, hi):
        _, yy = px(x0, t)
        cv2.line(img, (left, int(round(yy))), (w - right, int(round(yy))), _GRID, 1)
        _text(img, _fmt(t), (left - 6 - _text_width(_fmt(t), 0.35), yy + 4), 0.35, _GREY)
    for t in _nice_ticks(x0, x1, 8):
        xx, _ = px(t, lo)
        cv2.line(img, (int(round(xx)), h - bottom), (int(round(xx)), h - bottom + 4), _INK, 1)
        _text(img, _fmt(t), (xx - _text_width(_fmt(t), 0.35) / 2, h - bottom + 16), 0.35, _GREY)
    cv2.rectangle(img, (left, top), (w - right, h - bottom), _INK, 1)
    for _, y, colour in series:
        yv = np.asarray(y, dtype=np.float64)
        ok = np.isfinite(yv)
        pts = np.array([px(a, b) for a, b in zip(xs, np.where(ok, yv, lo), strict=True)])
        for i in range(len(xs)):
            if not ok[i]:
                continue
            p = (int(round(pts[i][0])), int(round(pts[i][1])))
            if i + 1 < len(xs) and ok[i + 1]:
                q = (int(round(pts[i + 1][0])), int(round(pts[i + 1][1])))
                cv2.line(img, p, q, colour, 2, cv2.LINE_AA)
            elif i == 0 or not ok[i - 1]:
                cv2.circle(img, p, 2, colour, -1, cv2.LINE_AA)
    _text(img, xlabel, ((w - _text_width(xlabel)) // 2, h - 10))
    _text(img, ylabel, (4, top - 8), 0.35, _GREY)
    return img


def bar_chart(labels: Sequence[str], series: Sequence[Series], *, title: str = "", xlabel: str = "",
              width: int = 720, bar_px: int = 7) -> np.ndarray:
    """Horizontal bars: one row per label, one bar per series in each row.

    Parameters
    ----------
    labels : sequence of str
        Row labels, top to bottom (e.g. joint names).
    series : sequence of (str, (len(labels),) ndarray, BGR tuple)
        Bar lengths (>= 0; non-finite values draw no bar and print ``n/a``).
    title, xlabel : str
    width : int
        Image width in pixels; the height follows from the rows.
    bar_px : int
        Thickness of one bar.

    Returns
    -------
    (H, width, 3) uint8 ndarray
    """
    for name, v in ((n, np.asarray(v)) for n, v, _ in series):
        check_shape(f"series {name!r}", v, (len(labels),))
    row = max(1, len(series)) * bar_px + 6
    label_w = max([_text_width(s) for s in labels] + [40]) + 12
    top, bottom, right = 34, 40, 50
    h = top + bottom + row * len(labels)
    img = np.full((h, width, 3), 255, dtype=np.uint8)
    _text(img, title, (8, 20), 0.5)
    legend(img, [(n, c) for n, _, c in series], x=max(16 + _text_width(title, 0.5) + 25, width // 2), y=20)
    vals = np.concatenate([np.asarray(v, dtype=np.float64) for _, v, _ in series]) if series else np.zeros(0)
    vals = vals[np.isfinite(vals)]
    hi = float(vals.max()) if vals.size and vals.max() > 0 else 1.0
    x0, x1 = label_w, width - right

    def bx(v: float) -> int:
        return int(round(x0 + (x1 - x0) * max(v, 0.0) / hi))

    for t in _nice_ticks(0.0, hi):
        xx = bx(t)
        cv2.line(img, (xx, top), (xx, h - bottom), _GRID, 1)
        _text(img, _fmt(t), (xx - _text_width(_fmt(t), 0.35) / 2, h - bottom + 14), 0.35, _GREY)
    for r, lab in enumerate(labels):
        y = top + r * row + 3
        _text(img, lab, (label_w - 8 - _text_width(lab), y + row / 2 + 1), 0.4)
        for s, (_, v, colour) in enumerate(series):
            val = float(np.asarray(v, dtype=np.float64)[r])
            yy = y + s * bar_px
            if math.isfinite(val):
                cv2.rectangle(img, (x0, yy), (max(bx(val), x0 + 1), yy + bar_px - 2), colour, -1)
            else:
                _text(img, "n/a", (x0 + 3, yy + bar_px), 0.3, _GREY)
    cv2.line(img, (x0, top), (x0, h - bottom), _INK, 1)
    _text(img, xlabel, ((x0 + x1 - _text_width(xlabel)) // 2, h - 10))
    return img


def volume_mip(volume: np.ndarray, *, axis: str = "y", px: int = 192, vmax: float = 1.0,
               colormap: int = cv2.COLORMAP_INFERNO) -> np.ndarray:
    """Maximum-intensity projection of a volume, coloured, with world Z pointing up.

    Parameters
    ----------
    volume : (Z, Y, X) ndarray
        Values in ``[0, vmax]`` (e.g. occupancy probability).
    axis : "y", "x" or "z"
        Projection direction: ``y`` a front view (X to the right), ``x`` a side view (Y to the
        right), ``z`` a top view (X to the right, Y up).
    px : int
        Size of the longer side of the result (nearest-neighbour upscaling: voxels stay square).
    vmax : float
        Value drawn at the top of the colour map.
    colormap : int
        An OpenCV colour map.

    Returns
    -------
    (H, W, 3) uint8 ndarray
    """
    v = np.asarray(volume, dtype=np.float32)
    if v.ndim != 3:
        raise ShapeError(f"volume: expected a (Z, Y, X) volume, got shape {v.shape}")
    if axis == "y":
        img = v.max(axis=1)[::-1]  # (Z, X), Z up
    elif axis == "x":
        img = v.max(axis=2)[::-1]  # (Z, Y)
    elif axis == "z":
        img = v.max(axis=0)[::-1]  # (Y, X), Y up
    else:
        raise ShapeError(f"axis {axis!r}: choose y (front), x (side) or z (top)")
    g = np.clip(np.nan_to_num(img) / max(vmax, 1e-12), 0.0, 1.0)
    col = cv2.applyColorMap(np.rint(g * 255).astype(np.uint8), colormap)
    scale = max(1, int(px) // max(col.shape[:2]))
    return cv2.resize(col, (col.shape[1] * scale, col.shape[0] * scale), interpolation=cv2.INTER_NEAREST)


def titled(img: np.ndarray, title: str, *, band: int = 22) -> np.ndarray:
    """``img`` with a white caption band above it."""
    out = np.full((img.shape[0] + band, img.shape[1], 3), 255, dtype=np.uint8)
    out[band:] = img
    _text(out, title, (4, band - 7), 0.42)
    return out


def tile(rows: Sequence[Sequence[np.ndarray]], *, gap: int = 6) -> np.ndarray:
    """Images in a grid, row by row, on white (each cell as large as the largest image)."""
    cells = [im for r in rows for im in r]
    if not cells:
        raise ShapeError("tile of no images")
    ch = max(im.shape[0] for im in cells)
    cw = max(im.shape[1] for im in cells)
    ncol = max(len(r) for r in rows)
    out = np.full((len(rows) * (ch + gap) + gap, ncol * (cw + gap) + gap, 3), 255, dtype=np.uint8)
    for i, r in enumerate(rows):
        for j, im in enumerate(r):
            y, x = gap + i * (ch + gap), gap + j * (cw + gap)
            out[y:y + im.shape[0], x:x + im.shape[1]] = im
    return out


def draw_skeleton(image: np.ndarray, uv: np.ndarray, colour: tuple[int, int, int], *, thickness: int | None = None,
                  marker: str = "dot") -> np.ndarray:
    """The 26-joint skeleton (bones of :data:`~semvol_cli.imaging.joint_sets.BONES26`) over an image.

    Parameters
    ----------
    image : (H, W, 3) uint8 ndarray
        BGR image (not modified).
    uv : (26, 2) ndarray
        Pixel positions; joints with non-finite positions are left out with their bones.
    colour : BGR tuple
    thickness : int, optional
        Line width (about 1/300 of the image's longer side by default).
    marker : "dot" or "cross"
        Joint marker (two skeletons stay apart when one uses crosses).

    Returns
    -------
    (H, W, 3) uint8 ndarray
    """
    check_shape("image", image, (None, None, 3))
    p = np.asarray(uv, dtype=np.float64)
    check_shape("uv", p, (N_JOINTS, 2))
    out = image.copy()
    h, w = out.shape[:2]
    t = thickness or max(1, round(max(h, w) / 300))
    ok = np.isfinite(p).all(axis=1) & (np.abs(p) < 1e6).all(axis=1)
    q = np.round(p[ok]).astype(np.int64) if ok.any() else np.zeros((0, 2), np.int64)
    pts = np.zeros((N_JOINTS, 2), dtype=np.int64)
    pts[ok] = q
    for a, b in BONES26:
        if ok[a] and ok[b]:
            cv2.line(out, tuple(map(int, pts[a])), tuple(map(int, pts[b])), colour, t, cv2.LINE_AA)
    r = t + 2
    for j in np.flatnonzero(ok):
        c = tuple(map(int, pts[j]))
        if marker == "cross":
            cv2.drawMarker(out, c, colour, cv2.MARKER_CROSS, 2 * r + 2, t, cv2.LINE_AA)
        else:
            cv2.circle(out, c, r, colour, -1, cv2.LINE_AA)
    return out
