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
from torch import nn

from semvol_cli.errors import ConfigError, ShapeError, check_shape
from semvol_cli.joints import MIRROR, N_JOINTS, SIDE_CHAINS

__all__ = [
    "CPM", "CPMConfig", "FLIP_PERMUTATION", "SIDES", "STRIDE", "cpm_loss", "decode_peaks", "image_sides",
    "normalise_images",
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


def decode_peaks(maps: np.ndarray) -> np.ndarray:
    """Peaks of the joint maps, refined to sub-cell by a parabola per axis, in crop pixels.

    Parameters
    ----------
    maps : (26, h, w) ndarray
        Joint belief maps on the output grid (cell ``i`` at crop pixel ``(i + 0.5) * 4 - 0.5``).

    Returns
    -------
    (26, 3) float64 ndarray
        ``x, y`` in crop pixels and the peak value clipped to [0, 1]; ``NaN, NaN, 0`` where a map
        has no positive value.
    """
    b = np.asarray(maps, dtype=np.float64)
    check_shape("maps", b, (N_JOINTS, None, None))
    _, h, w = b.shape
    flat = b.reshape(N_JOINTS, -1)
    idx = np.argmax(flat, axis=1)
    ys, xs = np.divmod(idx, w)
    j = np.arange(N_JOINTS)
    v = flat[j, idx]
    pos = np.stack([xs, ys], axis=1).astype(np.float64)
    for axis, (c, n) in enumerate(((xs, w), (ys, h))):
        inner = (c > 0) & (c < n - 1)
        lo, hi = np.zeros(N_JOINTS), np.zeros(N_JOINTS)
        if axis == 0:
            lo[inner] = b[j[inner], ys[inner], xs[inner] - 1]
            hi[inner] = b[j[inner], ys[inner], xs[inner] + 1]
        else:
            lo[inner] = b[j[inner], ys[inner] - 1, xs[inner]]
            hi[inner] = b[j[inner], ys[inner] + 1, xs[inner]]
        den = lo - 2 * v + hi
        ok = inner & (den < 0)
        pos[ok, axis] += np.clip(0.5 * (lo[ok] - hi[ok]) / den[ok], -0.5, 0.5)
    out = np.empty((N_JOINTS, 3))
    out[:, :2] = (pos + 0.5) * STRIDE - 0.5
    out[:, 2] = np.clip(v, 0.0, 1.0)
    out[~(v > 0)] = (np.nan, np.nan, 0.0)
    return out
