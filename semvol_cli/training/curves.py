"""Training curves: the history as CSV and a PNG drawn with OpenCV (no plotting dependency)."""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.io.atomic import atomic_file

__all__ = ["write_curves_png", "write_history_csv"]

_BASE = ["phase", "epoch", "steps", "train_loss", "train_volume", "train_joints", "train_adv", "train_disc",
         "val_mpjpe_mm", "val_raw_mpjpe_mm", "val_volume_mse", "val_volume_iou", "seconds"]
_COLOURS = {"encoder": (200, 120, 0), "gan": (0, 140, 0), "lstm": (0, 0, 200)}


def _columns(rows: Sequence[dict[str, Any]]) -> list[str]:
    extra = sorted({k for r in rows for k in r} - set(_BASE))
    return _BASE + extra


def write_history_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """One row per epoch (columns :data:`_BASE` then any per-split columns), atomically."""
    cols = _columns(rows)
    with atomic_file(Path(path)) as tmp, open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            vals = []
            for c in cols:
                v = r.get(c)
                vals.append("" if v is None or (isinstance(v, float) and math.isnan(v)) else
                            (f"{v:.6g}" if isinstance(v, float) else v))
            w.writerow(vals)


def _panel(img: np.ndarray, x0: int, w: int, h: int, rows, key: str, title: str, log: bool) -> None:
    import cv2

    pad_l, pad_r, pad_t, pad_b = 60, 15, 30, 35
    cv2.putText(img, title, (x0 + pad_l, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
    pts = [(i, float(r[key])) for i, r in enumerate(rows) if r.get(key) is not None
           and math.isfinite(float(r[key])) and (not log or float(r[key]) > 0)]
    cv2.rectangle(img, (x0 + pad_l, pad_t), (x0 + w - pad_r, h - pad_b), (0, 0, 0), 1)
    if not pts:
        return
    ys = np.array([math.log10(v) if log else v for _, v in pts])
    lo, hi = float(ys.min()), float(ys.max())
    if hi - lo < 1e-12:
        lo, hi = lo - 0.5, hi + 0.5
    n = max(len(rows) - 1, 1)

    def px(i: float, y: float) -> tuple[int, int]:
        return (int(x0 + pad_l + (w - pad_l - pad_r) * i / n),
                int(h - pad_b - (h - pad_t - pad_b) * (y - lo) / (hi - lo)))

    for frac in (0.0, 0.5, 1.0):
        y = lo + frac * (hi - lo)
        label = f"{10 ** y:.3g}" if log else f"{y:.4g}"
        cv2.putText(img, label, (x0 + 2, px(0, y)[1] + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (60, 60, 60), 1,
                    cv2.LINE_AA)
    for (i0, _), (i1, _), y0, y1 in zip(pts, pts[1:], ys, ys[1:], strict=False):
        cv2.line(img, px(i0, y0), px(i1, y1), _COLOURS.get(rows[i1]["phase"], (0, 0, 0)), 2, cv2.LINE_AA)
    for (i, _), y in zip(pts, ys, strict=True):
        cv2.circle(img, px(i, y), 3, _COLOURS.get(rows[i]["phase"], (0, 0, 0)), -1, cv2.LINE_AA)
    cv2.putText(img, "epoch", (x0 + w // 2, h - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)


def write_curves_png(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """Training loss (log scale) and validation MPJPE (mm) per epoch, coloured by phase."""
    import cv2

    w, h = 480, 320
    img = np.full((h, 2 * w, 3), 255, dtype=np.uint8)
    _panel(img, 0, w, h, rows, "train_loss", "train loss (log)", True)
    _panel(img, w, w, h, rows, "val_mpjpe_mm", "validation MPJPE (mm)", False)
    x = 2 * w - 230
    for name, col in _COLOURS.items():
        cv2.putText(img, name, (x, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.45, col, 1, cv2.LINE_AA)
        x += 75
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.partial.png")
    cv2.imwrite(str(tmp), img)
    os.replace(tmp, path)
