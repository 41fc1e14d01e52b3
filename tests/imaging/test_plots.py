"""OpenCV charts and renders: sizes, where the ink goes, NaN handling."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import ShapeError
from semvol_cli.imaging.plots import bar_chart, draw_skeleton, line_chart, tile, titled, volume_mip

RED = (0, 0, 255)
BLUE = (255, 0, 0)


def _count(img: np.ndarray, colour) -> int:
    return int((img == np.array(colour, np.uint8)).all(axis=-1).sum())


def test_volume_mip_orientation():
    v = np.zeros((4, 5, 6), np.float32)
    v[3, 1, 5] = 1.0  # top (z = 3), x = 5
    front = volume_mip(v, axis="y", px=60, colormap=0)  # COLORMAP_AUTUMN: 0 red, 1 yellow
    assert front.shape == (40, 60, 3)  # (Z, X) scaled by 10
    bright = np.argwhere(front.sum(axis=-1) == front.sum(axis=-1).max())
    assert bright[:, 0].max() < 10 and bright[:, 1].min() >= 50  # top row, right column
    side = volume_mip(v, axis="x", px=50, colormap=0)
    assert side.shape == (40, 50, 3)
    with pytest.raises(ShapeError):
        volume_mip(np.zeros((3, 3)))
    with pytest.raises(ShapeError, match="axis"):
        volume_mip(v, axis="w")


def test_line_chart_draws_finite_values_only():
    x = np.arange(10)
    img = line_chart(x, [("a", np.linspace(1, 5, 10), RED), ("b", np.full(10, np.nan), BLUE)], title="t",
                     size=(400, 200))
    assert img.shape == (200, 400, 3)
    plot_area = img[40:-45, 65:-20]
    assert _count(plot_area, RED) > 100 and _count(plot_area, BLUE) == 0
    # a rising series: its ink is lower (larger row) on the left than on the right
    rows, cols = np.nonzero((plot_area == np.array(RED, np.uint8)).all(axis=-1))
    assert rows[cols < 50].mean() > rows[cols > plot_area.shape[1] - 50].mean()
    with pytest.raises(ShapeError):
        line_chart(x, [("a", np.zeros(9), RED)])


def test_bar_chart_lengths():
    img = bar_chart(["short", "long", "none"], [("s", np.array([1.0, 4.0, np.nan]), RED)], width=400)
    assert img.shape[1] == 400 and img.shape[0] > 3 * 7
    mask = (img == np.array(RED, np.uint8)).all(axis=-1)
    ys = np.nonzero(mask.any(axis=1))[0]
    rows = np.split(ys, np.nonzero(np.diff(ys) > 1)[0] + 1)  # the two drawn bars (the legend swatch first)
    widths = [mask[r].sum(axis=1).max() for r in rows[1:]]
    assert len(widths) == 2 and widths[1] == pytest.approx(4 * widths[0], rel=0.05)


def test_draw_skeleton_leaves_out_missing_joints():
    img = np.zeros((100, 100, 3), np.uint8)
    uv = np.full((26, 2), np.nan)
    uv[0] = (20, 20)  # Hips
    uv[1] = (20, 80)  # LowerBack: one bone between them
    out = draw_skeleton(img, uv, (0, 255, 0))
    assert out[50, 20, 1] > 150 and out[:, 40:, 1].max() == 0
    assert img.max() == 0  # not modified
    with pytest.raises(ShapeError):
        draw_skeleton(img, np.zeros((25, 2)), (0, 255, 0))


def test_layout():
    a = np.zeros((10, 20, 3), np.uint8)
    assert titled(a, "x").shape == (32, 20, 3)
    assert tile([[a, a], [a]], gap=2).shape == (2 * 12 + 2, 2 * 22 + 2, 3)
