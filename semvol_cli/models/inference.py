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
from torch.nn.utils.fusion import fuse_conv_bn_weights

from semvol_cli.errors import ParameterError, ShapeError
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


class _Folded(nn.Module):
    """A convolution (``transposed``: a transposed one) or, without ``geometry``, a linear layer with
    fixed weights: made without initialising weights of its own (no gradients, nothing to train)."""

    def __init__(self, weight: torch.Tensor, bias: torch.Tensor, *, transposed: bool = False,
                 **geometry: tuple[int, ...]) -> None:
        super().__init__()
        self.register_buffer("weight", weight.detach().clone())
        self.register_buffer("bias", bias.detach().clone())
        self.transposed, self.geometry = transposed, geometry

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.geometry:
            return nn.functional.linear(x, self.weight, self.bias)
        if self.transposed:
            return nn.functional.conv_transpose3d(x, self.weight, self.bias, **self.geometry)
        return nn.functional.conv3d(x, self.weight, self.bias, **self.geometry)


def _geometry(conv: nn.Conv3d | nn.ConvTranspose3d) -> dict[str, tuple[int, ...]]:
    out = dict(stride=conv.stride, padding=conv.padding, dilation=conv.dilation, groups=conv.groups)
    if isinstance(conv, nn.ConvTranspose3d):
        out["output_padding"] = conv.output_padding
    return out


def as_convolution(up: nn.ConvTranspose3d, weight: torch.Tensor | None = None,
                   bias: torch.Tensor | None = None) -> nn.Module:
    """The convolution (a module calling ``conv3d``) equal to a transposed convolution of stride 1 (no
    dilation, one group).

    Parameters
    ----------
    up : ConvTranspose3d
    weight, bias : tensors, optional
        Weights ``(C_in, C_out, k, k, k)`` and ``(C_out,)`` to use instead of ``up``'s.

    Raises
    ------
    ShapeError
        For a stride, dilation, output padding or group count other than 1 / 0.
    """
    k, p = up.kernel_size, up.padding
    if (up.stride, up.dilation, up.output_padding, up.groups) != ((1, 1, 1), (1, 1, 1), (0, 0, 0), 1):
        raise ShapeError(f"as_convolution: expected stride 1, dilation 1, output_padding 0 and groups 1, got stride "
                         f"{up.stride}, dilation {up.dilation}, output_padding {up.output_padding}, groups {up.groups}")
    if weight is None:
        weight, bias = up.weight, up.bias
    if bias is None:
        bias = weight.new_zeros(up.out_channels)
    pad = tuple(ki - 1 - pi for ki, pi in zip(k, p, strict=True))
    return _Folded(weight.detach().transpose(0, 1).flip(2, 3, 4), bias, stride=(1, 1, 1), padding=pad)


def _folded(conv: nn.Conv3d | nn.ConvTranspose3d, norm: nn.BatchNorm3d) -> nn.Module:
    """``norm(conv(x))`` (running statistics) as one convolution; a transposed one of stride 1 as a convolution."""
    transpose = isinstance(conv, nn.ConvTranspose3d)
    weight, bias = fuse_conv_bn_weights(conv.weight, conv.bias, norm.running_mean, norm.running_var, norm.eps,
                                        norm.weight, norm.bias, transpose=transpose)
    if transpose and conv.stride == (1, 1, 1):
        return as_convolution(conv, weight, bias)
    return _Folded(weight, bias, transposed=transpose, **_geometry(conv))


def _folded_linear(linear: nn.Linear, norm: nn.BatchNorm3d, voxels: int) -> nn.Module:
    """``norm(linear(code).reshape(B, C, g, g, g))`` as one linear layer (``voxels = g³`` outputs per channel)."""
    with torch.no_grad():
        per_channel = norm.weight / torch.sqrt(norm.running_var + norm.eps)
        scale = per_channel.repeat_interleave(voxels)
        bias = (norm.bias - norm.running_mean * per_channel).repeat_interleave(voxels)
        if linear.bias is not None:
            bias = bias + linear.bias * scale
        return _Folded(linear.weight * scale[:, None], bias)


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
        g = generator
        cfg: ModelConfig = g.config
        self.config = cfg
        self.encoder = nn.ModuleList(_folded(seq[0], seq[1]) for seq in g.encoder.layers)
        self.heatmap = None
        if g.encoder.heatmap is not None:
            conv, norm, _, scores = g.encoder.heatmap
            self.heatmap = nn.ModuleList([_folded(conv, norm), copy.deepcopy(scores)])
        self.bottleneck = copy.deepcopy(g.encoder.bottleneck)
        d = g.decoder
        self.expand = _folded_linear(d.expand, d.expand_norm, cfg.bottleneck_grid ** 3)
        self.decoder = nn.ModuleList(_folded(up, norm) for up, norm in zip(d.convs, d.norms, strict=True))
        self.head = as_convolution(d.head) if d.head.stride == (1, 1, 1) else copy.deepcopy(d.head)
        self.skip_from = d.skip_from
        self.joint_maps = copy.deepcopy(g.joint_maps)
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
    ParameterError
        When ``generator`` is in training mode (its batch statistics cannot be folded).
    """
    if generator.training:
        raise ParameterError("inference_generator: the generator is in training mode; call .eval() first (its batch "
                         "normalisations must use their running statistics to be folded)")
    return InferenceGenerator(generator)
