"""A faster copy of a trained :class:`~semvol_cli.models.Generator` for inference on the CPU.

:func:`inference_generator` makes, from a generator in eval mode, a module that computes the same
volume and joints with fewer and cheaper operations (measured in ``benchmarks/bench_network.py``,
docs/performance.md):

* every batch normalisation folded into the convolution (or linear layer) before it: with frozen
  running statistics ``BN(conv(x))`` is a convolution with scaled weights and a bias;
* the transposed convolutions of stride 1 written as ordinary convolutions (the kernel flipped and
  its input and output channels swapped, padding ``k - 1 - p``), which oneDNN runs faster;
* the weights and feature maps in ``torch.channels_last_3d`` memory order, for which oneDNN's 3D
  convolutions need no reordering;
* the rectifications in place (no gradients are kept).

The results are the generator's up to float rounding (the order of the sums differs):
``tests/models/test_inference.py`` bounds them on random weights, ``tests/pipeline/test_infer.py``
on the packaged model and the bundled example. The copy is for inference only: it has no gradients
to train, shares no weights with the generator (training it would change nothing) and must be made
again after the generator's weights change.
"""

from __future__ import annotations

import copy
from typing import NamedTuple

import torch
from torch import nn
from torch.nn.utils.fusion import fuse_conv_bn_eval

from semvol_cli.errors import ConfigError, ShapeError
from semvol_cli.models.config import ModelConfig
from semvol_cli.models.generator import Generator, check_volume, soft_argmax3d

__all__ = ["InferenceGenerator", "InferenceOutput", "as_convolution", "inference_generator"]

_LAYOUT = torch.channels_last_3d


class InferenceOutput(NamedTuple):
    """What :class:`InferenceGenerator` returns (the fields :func:`~semvol_cli.models.quarter_turn_average` reads).

    Attributes
    ----------
    volume : (B, C_out, G, G, G) tensor
        Occupancy probabilities (the generator's :attr:`~semvol_cli.models.GeneratorOutput.volume`).
    joints : (B, n_joints, 3) tensor
        Normalised grid coordinates (its :attr:`~semvol_cli.models.GeneratorOutput.joints`).
    """

    volume: torch.Tensor
    joints: torch.Tensor


def as_convolution(up: nn.ConvTranspose3d) -> nn.Conv3d:
    """The :class:`~torch.nn.Conv3d` equal to a transposed convolution of stride 1 (no dilation, one group).

    Raises
    ------
    ShapeError
        For a stride, dilation, output padding or group count other than 1 / 0.
    """
    k, p = up.kernel_size, up.padding
    if (up.stride, up.dilation, up.output_padding, up.groups) != ((1, 1, 1), (1, 1, 1), (0, 0, 0), 1):
        raise ShapeError(f"as_convolution: expected stride 1, dilation 1, output_padding 0 and groups 1, got stride "
                         f"{up.stride}, dilation {up.dilation}, output_padding {up.output_padding}, groups {up.groups}")
    pad = tuple(ki - 1 - pi for ki, pi in zip(k, p, strict=True))
    conv = nn.Conv3d(up.in_channels, up.out_channels, k, padding=pad, bias=up.bias is not None)
    conv = conv.to(up.weight.device, up.weight.dtype)
    with torch.no_grad():
        conv.weight.copy_(up.weight.transpose(0, 1).flip(2, 3, 4))
        if up.bias is not None:
            conv.bias.copy_(up.bias)
    return conv


def _fold_linear(linear: nn.Linear, norm: nn.BatchNorm3d, voxels: int) -> nn.Linear:
    """``BN(linear(code).reshape(B, C, g, g, g))`` as one linear layer (``voxels = g³`` outputs per channel)."""
    scale = norm.weight / torch.sqrt(norm.running_var + norm.eps)
    shift = norm.bias - norm.running_mean * scale
    out = nn.Linear(linear.in_features, linear.out_features, bias=True).to(linear.weight.device, linear.weight.dtype)
    with torch.no_grad():
        out.weight.copy_(linear.weight * scale.repeat_interleave(voxels)[:, None])
        bias = shift.repeat_interleave(voxels)
        out.bias.copy_(bias if linear.bias is None else bias + linear.bias * scale.repeat_interleave(voxels))
    return out


def _decoder_layer(up: nn.ConvTranspose3d, norm: nn.BatchNorm3d) -> nn.Module:
    fused = fuse_conv_bn_eval(up, norm, transpose=True)
    return as_convolution(fused) if fused.stride == (1, 1, 1) else fused


class InferenceGenerator(nn.Module):
    """The generator's layers folded for inference (module notes); made by :func:`inference_generator`.

    Parameters
    ----------
    generator : Generator
        A generator in eval mode (its batch normalisations use their running statistics); it is
        copied, not changed.
    """

    def __init__(self, generator: Generator) -> None:
        super().__init__()
        g = copy.deepcopy(generator).eval()
        cfg: ModelConfig = g.config
        self.config = cfg
        self.encoder = nn.ModuleList(fuse_conv_bn_eval(seq[0], seq[1]) for seq in g.encoder.layers)
        self.heatmap = None
        if g.encoder.heatmap is not None:
            conv, norm, _, scores = g.encoder.heatmap
            self.heatmap = nn.ModuleList([fuse_conv_bn_eval(conv, norm), scores])
        self.bottleneck = g.encoder.bottleneck
        d = g.decoder
        self.expand = _fold_linear(d.expand, d.expand_norm, cfg.bottleneck_grid ** 3)
        self.decoder = nn.ModuleList(_decoder_layer(up, norm) for up, norm in zip(d.convs, d.norms, strict=True))
        self.head = as_convolution(d.head) if d.head.stride == (1, 1, 1) else d.head
        self.skip_from = d.skip_from
        self.joint_maps = g.joint_maps
        self.to(memory_format=_LAYOUT)
        self.requires_grad_(False)

    def forward(self, x: torch.Tensor) -> InferenceOutput:
        """The volume and joints of ``x`` (B, C_in, G, G, G), as the generator's."""
        cfg = self.config
        check_volume("generator input", x, cfg.in_channels, cfg.grid)
        h = x.contiguous(memory_format=_LAYOUT)
        maps = []
        for layer in self.encoder:
            h = torch.relu_(layer(h))
            maps.append(h)
        if self.heatmap is None:
            code = self.bottleneck(h.flatten(1))
        else:
            conv, scores = self.heatmap
            joints = soft_argmax3d(scores(torch.relu_(conv(maps[cfg.heatmap_layer]))))
            code = torch.cat([joints.flatten(1), self.bottleneck(h.flatten(1))], dim=1)
        g = cfg.bottleneck_grid
        h = torch.relu_(self.expand(code).reshape(-1, cfg.enc_filters[-1], g, g, g)).contiguous(memory_format=_LAYOUT)
        decoded = []
        for layer, src in zip(self.decoder, self.skip_from, strict=True):
            h = layer(h)
            if src >= 0:
                h = (h + maps[src]).mul_(0.5)
            h = torch.relu_(h)
            decoded.append(h)
        volume = torch.sigmoid_(self.head(h)).contiguous()
        if self.joint_maps is not None:
            joints = self.joint_maps(decoded)[0]
        else:
            joints = code[:, :cfg.joint_dim].reshape(-1, cfg.n_joints, 3)
        return InferenceOutput(volume=volume, joints=joints)


def inference_generator(generator: Generator) -> InferenceGenerator:
    """A folded, channels-last copy of ``generator`` for inference (module notes).

    Parameters
    ----------
    generator : Generator
        In eval mode; not changed.

    Returns
    -------
    InferenceGenerator
        Its volume and joints are the generator's but for float rounding.

    Raises
    ------
    ConfigError
        When ``generator`` is in training mode (its batch statistics cannot be folded).
    """
    if generator.training:
        raise ConfigError("inference_generator: the generator is in training mode; call .eval() first (its batch "
                         "normalisations must use their running statistics to be folded)")
    return InferenceGenerator(generator)
