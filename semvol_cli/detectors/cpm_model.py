"""A small Convolutional Pose Machine (Wei et al., CVPR 2016) for the 26 joints (pure torch).

Input: a square person crop, ``(N, 3, S, S)`` float (BGR, ``uint8 / 255 - 0.5``; ``S =
input_size``, 64 by default).  A light backbone (four 3x3 conv blocks, two of stride 2, then
two dilated ones) gives features at stride 4, ``(N, C, S/4, S/4)``.  Stage 1 predicts belief
maps of the 26 joints plus a background map from the features alone; each later stage takes the
features and the previous stage's maps and refines them (dilated 3x3 convolutions, dilation 1, 2,
4, 8, so that one stage sees the whole crop).  Every stage is supervised (intermediate
supervision: :func:`cpm_loss` is the sum of the stages' mean squared errors).

Targets are the belief maps of docs/labels.md (a Gaussian at each joint plus its half-bone
ridges, :func:`~semvol_cli.imaging.joint_maps.belief_maps`, sigma in crop pixels) on the
``(S/4, S/4)`` output grid, and ``1 - max_j m_j`` for the background; a map cell ``i`` is at crop
pixel ``(i + 0.5) * 4 - 0.5``.

The module holds no I/O: weights files, cropping and the ``cpm`` backend are in
:mod:`semvol_cli.detectors.cpm`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np
import torch
from scipy import ndimage
from torch import nn

from semvol_cli.errors import ConfigError, ParameterError, ShapeError, check_shape
from semvol_cli.joints import MIRROR, N_JOINTS, SIDE_CHAINS

__all__ = [
    "CPM", "CPMConfig", "DARK_SMOOTH_CELLS", "DECODERS", "FLIP_PERMUTATION", "SIDES", "SOFTARGMAX_RADIUS", "STRIDE",
    "cpm_loss", "decode_peaks", "flip_merged_maps", "image_sides", "normalise_images",
]

#: output stride of the network (crop pixels per map cell)
STRIDE = 4
#: the largest crop side accepted (a 96-px crop is the packaged default)
MAX_INPUT_SIZE = 1024
#: meanings of the Left/Right channels (:class:`CPMConfig` ``sides``)
SIDES = ("body", "image")


#: ``FLIP_PERMUTATION[j]`` is the joint that ``j`` becomes in a horizontally mirrored image
FLIP_PERMUTATION: tuple[int, ...] = MIRROR


@dataclass(frozen=True, kw_only=True)
class CPMConfig:
    """Architecture and target settings of a :class:`CPM` (stored with its weights).

    Parameters
    ----------
    input_size : int
        Side ``S`` of the square crop in pixels (a multiple of 4); maps are ``S / 4``.
    backbone : (int, int, int)
        Channels of the backbone at stride 2, 4 and of its (dilated) output.
    stage_channels : int
        Channels inside each stage.
    stages : int
        Number of stages (1 = no refinement).
    sigma_px : float
        Gaussian sigma of the targets, in crop pixels.
    limbs : bool
        Targets include the half-bone ridges (docs/labels.md), so that argmax labels tile the limbs.
    margin : float
        The crop's square side is the person box's longer side times ``1 + 2 margin``.
    sides : {"image", "body"}
        What the network's Left and Right channels mean.  ``"body"``: the performer's left and
        right (the classic targets; a network that cannot tell front from back then hedges and
        puts both limbs in both maps).  ``"image"``: per limb chain, ``Left*`` is the chain lying
        more to the image's right (its joints' mean x; where a performer facing the camera has
        their left), ``Right*`` the other: the targets are then a function of the image, and the
        performer's own left is recovered from several views (:mod:`semvol_cli.geometry.sides`).
    """

    input_size: int = 64
    backbone: tuple[int, int, int] = (16, 32, 32)
    stage_channels: int = 32
    stages: int = 3
    sigma_px: float = 2.5
    limbs: bool = True
    margin: float = 0.15
    sides: str = "body"

    def __post_init__(self) -> None:
        if self.sides not in SIDES:
            raise ConfigError(f"cpm sides {self.sides!r} must be one of {', '.join(SIDES)}")
        if not 16 <= self.input_size <= MAX_INPUT_SIZE or self.input_size % STRIDE:
            raise ConfigError(f"--input-size {self.input_size}: give a crop side in pixels, a multiple of {STRIDE} "
                              f"from 16 to {MAX_INPUT_SIZE}")
        if len(self.backbone) != 3 or min(self.backbone) < 1 or self.stage_channels < 1:
            raise ConfigError(f"cpm backbone {self.backbone} needs 3 positive channel counts")
        if not 1 <= self.stages <= 8:
            raise ConfigError(f"--stages {self.stages}: give 1 to 8 CPM stages")
        if not (math.isfinite(self.sigma_px) and 0 < self.sigma_px <= self.input_size / 4):
            raise ConfigError(f"--sigma {self.sigma_px}: give a target spread in crop pixels, above 0 and at most a "
                              f"quarter of the {self.input_size}-px crop")
        if not 0 <= self.margin <= 1:
            raise ConfigError(f"cpm margin {self.margin} must lie in [0, 1]")
        object.__setattr__(self, "backbone", tuple(int(c) for c in self.backbone))

    @property
    def map_size(self) -> int:
        """Side of the output maps, ``input_size / 4``."""
        return self.input_size // STRIDE

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["backbone"] = list(self.backbone)
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> CPMConfig:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"cpm config: unknown key(s) {', '.join(unknown)}")
        d = dict(data)
        if "backbone" in d:
            d["backbone"] = tuple(d["backbone"])
        return cls(**d)


def _block(cin: int, cout: int, *, stride: int = 1, dilation: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride=stride, padding=dilation, dilation=dilation, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


class CPM(nn.Module):
    """Multi-stage convolutional pose machine (module docstring).

    Parameters
    ----------
    config : CPMConfig
    """

    def __init__(self, config: CPMConfig | None = None) -> None:
        super().__init__()
        self.config = cfg = config or CPMConfig()
        c1, c2, c3 = cfg.backbone
        k = N_JOINTS + 1
        self.backbone = nn.Sequential(
            _block(3, c1, stride=2), _block(c1, c1),
            _block(c1, c2, stride=2), _block(c2, c2),
            _block(c2, c3, dilation=2), _block(c3, c3, dilation=4),
        )
        sc = cfg.stage_channels
        self.stage1 = nn.Sequential(_block(c3, sc), nn.Conv2d(sc, k, 1))
        self.refine = nn.ModuleList(
            nn.Sequential(_block(c3 + k, sc), _block(sc, sc, dilation=2), _block(sc, sc, dilation=4),
                          _block(sc, sc, dilation=8), nn.Conv2d(sc, k, 1))
            for _ in range(cfg.stages - 1)
        )

    def resized(self, input_size: int) -> CPM:
        """The same weights for crops of ``input_size`` pixels (the network is fully convolutional).

        The target sigma scales with the crop (``sigma_px * input_size / old``), so that a
        fine-tune at the new size (``semvol train-labeller --init W --input-size N``) keeps the
        maps' width relative to the body. Without a fine-tune the maps are those of a body drawn
        larger than in training (docs/labels.md measures what that costs).

        Returns
        -------
        CPM
            A new module (``self`` is unchanged); in the mode of ``self``.
        """
        cfg = self.config
        if input_size == cfg.input_size:
            return self
        new = type(self)(replace(cfg, input_size=int(input_size), sigma_px=cfg.sigma_px * input_size / cfg.input_size))
        new.load_state_dict(self.state_dict())
        return new.train(self.training)

    def forward(self, images: torch.Tensor) -> list[torch.Tensor]:
        """Belief maps of every stage.

        Parameters
        ----------
        images : (N, 3, S, S) float tensor
            Normalised crops (:func:`normalise_images`).

        Returns
        -------
        list of (N, 27, S/4, S/4) float tensors
            One per stage, the last the final prediction; channels 0-25 are the joints, 26 the
            background.
        """
        s = self.config.input_size
        if images.ndim != 4 or tuple(images.shape[1:]) != (3, s, s):
            raise ShapeError(f"cpm input must be (N, 3, {s}, {s}), got {tuple(images.shape)}")
        feats = self.backbone(images)
        out = [self.stage1(feats)]
        for stage in self.refine:
            out.append(stage(torch.cat([feats, out[-1]], dim=1)))
        return out


def image_sides(x: np.ndarray) -> np.ndarray:
    """The permutation that turns performer's sides into the ``"image"`` convention (:class:`CPMConfig`).

    Parameters
    ----------
    x : (26,) ndarray
        The joints' image x (NaN where unknown), performer's left and right.

    Returns
    -------
    (26,) int ndarray
        ``perm`` such that ``keypoints[perm]`` holds, per limb chain
        (:data:`~semvol_cli.joints.SIDE_CHAINS`), in its ``Left`` rows the chain whose joints'
        mean x is the larger (the image's right); a chain with no joint known on both sides
        keeps its order.
    """
    xs = np.asarray(x, dtype=np.float64)
    check_shape("x", xs, (N_JOINTS,))
    perm = np.arange(N_JOINTS)
    for lefts, rights in SIDE_CHAINS.values():
        lo, ro = list(lefts), list(rights)
        both = np.isfinite(xs[lo]) & np.isfinite(xs[ro])
        if both.any() and xs[lo][both].mean() < xs[ro][both].mean():
            perm[lo], perm[ro] = ro, lo
    return perm


def normalise_images(crops: np.ndarray) -> torch.Tensor:
    """``(N, S, S, 3) uint8`` BGR crops -> ``(N, 3, S, S)`` float32 tensor in [-0.5, 0.5]."""
    a = np.asarray(crops)
    check_shape("crops", a, (None, None, None, 3))
    t = torch.from_numpy(np.ascontiguousarray(a)).permute(0, 3, 1, 2).float()
    return t.div_(255.0).sub_(0.5)


def flip_merged_maps(direct: np.ndarray, mirrored: np.ndarray) -> np.ndarray:
    """Average the maps of crops with those of the same crops mirrored left to right (flip test).

    The mirrored crop's maps are mirrored back (map columns reversed: cell ``i`` of an ``m``-cell
    row of the mirrored crop lies where cell ``m - 1 - i`` of the crop does) and their Left and
    Right channels swapped (:data:`FLIP_PERMUTATION`).  The swap holds for both
    :class:`CPMConfig` ``sides``: in a mirror the performer's left limb looks like a right one
    (``"body"``), and the chain lying more to the image's right lies more to its left
    (``"image"``).  A network that mirrors exactly with its input (``f(flip x) = flip(f(x))`` with
    the sides swapped) returns ``direct`` unchanged.

    Parameters
    ----------
    direct, mirrored : (N, 26, m, m) ndarray
        Joint maps of the crops and of the crops mirrored (``crop[:, :, ::-1]``).

    Returns
    -------
    (N, 26, m, m) ndarray
        Of ``direct``'s dtype.
    """
    check_shape("direct", direct, (None, N_JOINTS, None, None))
    check_shape("mirrored", mirrored, direct.shape)
    back = np.asarray(mirrored)[:, list(FLIP_PERMUTATION), :, ::-1]
    return (0.5 * (np.asarray(direct) + back)).astype(np.asarray(direct).dtype)


def cpm_loss(outputs: Sequence[torch.Tensor], target: torch.Tensor) -> torch.Tensor:
    """Intermediate supervision: the sum over stages of the mean squared error to ``target``.

    Parameters
    ----------
    outputs : sequence of (N, 27, h, w) tensors
    target : (N, 27, h, w) tensor

    Returns
    -------
    scalar tensor
    """
    return sum(torch.mean((o - target) ** 2) for o in outputs)


#: sub-cell decoders of :func:`decode_peaks`
DECODERS = ("parabola", "taylor", "dark", "softargmax")
#: Gaussian sigma (map cells) with which the ``"dark"`` decoder smooths a map before its Taylor step
#: (about the targets' own sigma, 3.75 px / 4 of the packaged weights)
DARK_SMOOTH_CELLS = 1.0
#: half width (cells) of the window of the ``"softargmax"`` decoder
SOFTARGMAX_RADIUS = 2
_LOG_FLOOR = 1e-6


def decode_peaks(maps: np.ndarray, *, decoder: str = "parabola") -> np.ndarray:
    """Peaks of the joint maps, refined to sub-cell, in crop pixels.

    Each map's argmax cell is refined by

    * ``"parabola"``: a parabola through the cell and its two neighbours, per axis (the step is at
      most half a cell);
    * ``"taylor"``: the map's logarithm expanded to second order at the argmax (gradient and
      Hessian, cross term included, by central differences) and one Newton step ``-H^-1 g`` (at
      most one cell per axis) to its stationary point.  A Gaussian's logarithm is a quadratic, so
      on a Gaussian blob the step is exact where the parabola on the values is biased towards the
      cell centre;
    * ``"dark"``: ``"taylor"`` on the map smoothed first by a Gaussian of :data:`DARK_SMOOTH_CELLS`
      cells, from the smoothed map's argmax (distribution-aware decoding: the smoothing damps
      the noise of a network's maps, and widens their non-Gaussian parts too);
    * ``"softargmax"``: the centroid of the map's values in the ``(2r + 1)^2`` window
      (:data:`SOFTARGMAX_RADIUS`) around the argmax, less the window's smallest value.

    Parameters
    ----------
    maps : (26, h, w) ndarray
        Joint belief maps on the output grid (cell ``i`` at crop pixel ``(i + 0.5) * 4 - 0.5``).
    decoder : {"parabola", "taylor", "dark", "softargmax"}

    Returns
    -------
    (26, 3) float64 ndarray
        ``x, y`` in crop pixels and the peak value (of the maps as given) clipped to [0, 1];
        ``NaN, NaN, 0`` where a map has no positive value.

    Raises
    ------
    ParameterError
        For an unknown ``decoder``.
    """
    b = np.asarray(maps, dtype=np.float64)
    check_shape("maps", b, (N_JOINTS, None, None))
    if decoder not in DECODERS:
        raise ParameterError(f"decoder={decoder!r}: choose one of {', '.join(DECODERS)}")
    v = b.reshape(N_JOINTS, -1).max(axis=1)
    if decoder in ("taylor", "dark"):
        pos = _taylor_cells(b, DARK_SMOOTH_CELLS if decoder == "dark" else 0.0)
    elif decoder == "softargmax":
        pos = _softargmax_cells(b, SOFTARGMAX_RADIUS)
    else:
        pos = _parabola_cells(b)
    out = np.empty((N_JOINTS, 3))
    out[:, :2] = (pos + 0.5) * STRIDE - 0.5
    out[:, 2] = np.clip(v, 0.0, 1.0)
    out[~(v > 0)] = (np.nan, np.nan, 0.0)
    return out


def _argmax_cells(b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Column and row of each ``(J, h, w)`` map's argmax."""
    idx = np.argmax(b.reshape(len(b), -1), axis=1)
    ys, xs = np.divmod(idx, b.shape[2])
    return xs, ys


def _parabola_cells(b: np.ndarray) -> np.ndarray:
    """``(J, 2)`` argmax cells refined by a parabola per axis."""
    _, h, w = b.shape
    xs, ys = _argmax_cells(b)
    j = np.arange(len(b))
    v = b[j, ys, xs]
    pos = np.stack([xs, ys], axis=1).astype(np.float64)
    for axis, (c, n) in enumerate(((xs, w), (ys, h))):
        inner = (c > 0) & (c < n - 1)
        lo, hi = np.zeros(len(b)), np.zeros(len(b))
        if axis == 0:
            lo[inner] = b[j[inner], ys[inner], xs[inner] - 1]
            hi[inner] = b[j[inner], ys[inner], xs[inner] + 1]
        else:
            lo[inner] = b[j[inner], ys[inner] - 1, xs[inner]]
            hi[inner] = b[j[inner], ys[inner] + 1, xs[inner]]
        den = lo - 2 * v + hi
        ok = inner & (den < 0)
        pos[ok, axis] += np.clip(0.5 * (lo[ok] - hi[ok]) / den[ok], -0.5, 0.5)
    return pos


def _taylor_cells(b: np.ndarray, smooth: float) -> np.ndarray:
    """``(J, 2)`` stationary points of the log of the maps (smoothed by ``smooth`` cells) near their argmax."""
    sm = ndimage.gaussian_filter(b, sigma=(0.0, smooth, smooth), mode="constant") if smooth > 0 else b
    lg = np.log(np.maximum(sm, _LOG_FLOOR * np.maximum(sm.max(axis=(1, 2), keepdims=True), _LOG_FLOOR)))
    _, h, w = b.shape
    xs, ys = _argmax_cells(sm)
    pos = np.stack([xs, ys], axis=1).astype(np.float64)
    inner = (xs > 0) & (xs < w - 1) & (ys > 0) & (ys < h - 1)
    j = np.flatnonzero(inner)
    x, y = xs[j], ys[j]

    def at(dx: int, dy: int) -> np.ndarray:
        return lg[j, y + dy, x + dx]

    gx, gy = 0.5 * (at(1, 0) - at(-1, 0)), 0.5 * (at(0, 1) - at(0, -1))
    hxx = at(1, 0) - 2.0 * at(0, 0) + at(-1, 0)
    hyy = at(0, 1) - 2.0 * at(0, 0) + at(0, -1)
    hxy = 0.25 * (at(1, 1) - at(-1, 1) - at(1, -1) + at(-1, -1))
    det = hxx * hyy - hxy * hxy
    ok = (det > 0) & (hxx < 0)  # a maximum: the Hessian negative definite
    safe = np.where(ok, det, 1.0)
    step = np.stack([-(hyy * gx - hxy * gy) / safe, -(hxx * gy - hxy * gx) / safe], axis=1)
    pos[j[ok]] += np.clip(step[ok], -1.0, 1.0)
    return pos


def _softargmax_cells(b: np.ndarray, radius: int) -> np.ndarray:
    """``(J, 2)`` centroids of the ``(2 radius + 1)^2`` windows around the argmax (less their minimum)."""
    _, h, w = b.shape
    xs, ys = _argmax_cells(b)
    pos = np.empty((len(b), 2))
    for k, (x, y) in enumerate(zip(xs, ys, strict=True)):
        y0, y1, x0, x1 = max(0, y - radius), min(h, y + radius + 1), max(0, x - radius), min(w, x + radius + 1)
        win = b[k, y0:y1, x0:x1]
        wt = win - win.min()
        total = wt.sum()
        if not total > 0:
            pos[k] = x, y
            continue
        gy, gx = np.mgrid[y0:y1, x0:x1]
        pos[k] = (wt * gx).sum() / total, (wt * gy).sum() / total
    return pos
