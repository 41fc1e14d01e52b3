"""The generator: a 3D convolutional encoder-decoder whose bottleneck is the pose (paper Sec. 3.3).

Layout for ``L`` layers (``L = 5`` in the paper), ``s`` = ``config.strides``::

    x (B, C_in, G, G, G)
      e_0 .. e_{L-1}   Conv3d(k, stride s_i) -> BatchNorm3d -> ReLU          n_E[i] filters
      flatten -> Linear -> code (B, 78 + e) = [joints (78) | latent (e)]   <- the bottleneck
      Linear -> reshape (B, n_E[L-1], g, g, g) -> BatchNorm3d -> ReLU      g = G / prod(s)
      d_0 .. d_{L-1}   ConvTranspose3d(k, stride u_j) -> BatchNorm3d -> ReLU  n_D[j] filters
      head             ConvTranspose3d(k, stride s_0) -> volume logits (B, C_out, G, G, G)

Decoder layer ``d_j`` mirrors encoder layer ``e_{L-1-j}``: its output has that layer's
resolution, so it up-samples by ``u_0 = 1`` and ``u_j = s_{L-j}`` (the stride of the encoder
layer it undoes); the head undoes ``e_0``. Where ``skips[i] == 1`` the (rectified) map of
``e_i`` and the batch-normalised, not yet rectified map of ``d_{L-1-i}`` are averaged element-wise
and then rectified: ``ReLU((d + e) / 2)``. (Averaging two already rectified maps would make the
paper's "then rectified" a no-op.)

The joints are the first ``3 * n_joints`` units of the code, read as ``(B, n_joints, 3)`` in
CONTRACT §4 order, each ``(x, y, z)`` in normalised grid coordinates
(:mod:`semvol_cli.models.augment`); the decoder reads the whole code. The volume comes out as
logits: ``torch.sigmoid`` of them (:attr:`GeneratorOutput.volume`) is the occupancy probability
compared with the high camera count PVH.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from semvol_cli.errors import ShapeError
from semvol_cli.models.config import ModelConfig

__all__ = ["Decoder", "DenseJointHead", "Encoder", "EncoderOutput", "Generator", "GeneratorOutput", "check_volume",
           "soft_argmax3d", "switch_joint_head"]


def check_volume(name: str, x: torch.Tensor, channels: int, grid: int) -> None:
    """Raise :class:`ShapeError` unless ``x`` is ``(B, channels, grid, grid, grid)``."""
    if x.dim() != 5 or x.shape[1] != channels or tuple(x.shape[2:]) != (grid,) * 3:
        raise ShapeError(f"{name}: expected shape (B, {channels}, {grid}, {grid}, {grid}), "
                         f"got {tuple(x.shape)}")


def _up(in_ch: int, out_ch: int, kernel: int, stride: int, *, bias: bool) -> nn.ConvTranspose3d:
    """Transposed convolution that multiplies the resolution by exactly ``stride`` (1 or 2)."""
    pad = kernel // 2
    return nn.ConvTranspose3d(in_ch, out_ch, kernel, stride=stride, padding=pad,
                              output_padding=stride - 1, bias=bias)


class EncoderOutput(NamedTuple):
    """What :class:`Encoder` returns.

    Attributes
    ----------
    code : (B, 78 + e) tensor
        The bottleneck: joints then latent.
    joints : (B, n_joints, 3) tensor
        ``code[:, :78]`` reshaped; normalised grid coordinates.
    latent : (B, e) tensor
        ``code[:, 78:]``.
    skips : tuple of tensors
        Rectified output of every encoder layer, ``skips[i]`` of shape
        ``(B, n_E[i], G_i, G_i, G_i)`` (all layers, whether skipped or not).
    """

    code: torch.Tensor
    joints: torch.Tensor
    latent: torch.Tensor
    skips: tuple[torch.Tensor, ...]


class GeneratorOutput(NamedTuple):
    """What :class:`Generator` returns.

    Attributes
    ----------
    logits : (B, C_out, G, G, G) tensor
        Volume logits; :attr:`volume` is their sigmoid.
    joints : (B, n_joints, 3) tensor
        Joints read from the bottleneck, normalised grid coordinates ``(x, y, z)``.
    latent : (B, e) tensor
        The free part of the bottleneck.
    """

    logits: torch.Tensor
    joints: torch.Tensor
    latent: torch.Tensor
    #: the bottleneck's joints where they are not :attr:`joints` (the ``dense`` head), else None
    code_joints: torch.Tensor | None = None

    @property
    def volume(self) -> torch.Tensor:
        """(B, C_out, G, G, G) occupancy probabilities, ``sigmoid(logits)``."""
        return torch.sigmoid(self.logits)


def soft_argmax3d(scores: torch.Tensor) -> torch.Tensor:
    """The softmax-weighted mean voxel centre of each score map, in normalised grid coordinates.

    Parameters
    ----------
    scores : (B, J, D, H, W) tensor
        Unnormalised scores over ``(z, y, x)`` cells spanning the cube [-1, 1]³ edge to edge.

    Returns
    -------
    (B, J, 3) tensor
        ``(x, y, z)``; cell ``i`` of ``n`` along an axis has its centre at ``(2 i + 1) / n - 1``
        (the convention of :mod:`semvol_cli.models.augment`).
    """
    if scores.dim() != 5:
        raise ShapeError(f"soft_argmax3d: expected scores (B, J, D, H, W), got {tuple(scores.shape)}")
    b, j, d, h, w = scores.shape
    p = torch.softmax(scores.reshape(b, j, -1).float(), dim=-1).reshape(b, j, d, h, w)

    def centres(n: int) -> torch.Tensor:
        return (2 * torch.arange(n, device=scores.device, dtype=p.dtype) + 1) / n - 1

    x = (p.sum(dim=(2, 3)) * centres(w)).sum(-1)
    y = (p.sum(dim=(2, 4)) * centres(h)).sum(-1)
    z = (p.sum(dim=(3, 4)) * centres(d)).sum(-1)
    return torch.stack([x, y, z], dim=-1).to(scores.dtype)


class Encoder(nn.Module):
    """Strided 3D convolutions and the bottleneck carrying the pose.

    With ``config.joint_head == "soft_argmax"`` the joints come from per-joint score maps on an
    intermediate encoder map (:func:`soft_argmax3d`) and the linear layer gives the latent only.

    Parameters
    ----------
    config : ModelConfig
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        layers = []
        c = config.in_channels
        for f, k, s in zip(config.enc_filters, config.enc_kernels, config.strides, strict=True):
            layers.append(nn.Sequential(nn.Conv3d(c, f, k, stride=s, padding=k // 2, bias=False),
                                        nn.BatchNorm3d(f), nn.ReLU(inplace=True)))
            c = f
        self.layers = nn.ModuleList(layers)
        if config.joint_head == "soft_argmax":
            c = config.enc_filters[config.heatmap_layer]
            #: one score map per joint on the map of encoder layer ``config.heatmap_layer``
            self.heatmap = nn.Sequential(nn.Conv3d(c, c, 3, padding=1, bias=False), nn.BatchNorm3d(c),
                                         nn.ReLU(inplace=True), nn.Conv3d(c, config.n_joints, 1))
            #: the bottleneck's linear part: the latent only
            self.bottleneck = nn.Linear(config.bottleneck_features, config.latent)
        else:
            self.heatmap = None
            #: the bottleneck: its first 3 * n_joints outputs are the joints
            self.bottleneck = nn.Linear(config.bottleneck_features, config.code_dim)

    def forward(self, x: torch.Tensor) -> EncoderOutput:
        """Encode ``x`` (B, C_in, G, G, G) into the code and the per-layer maps."""
        cfg = self.config
        check_volume("generator input", x, cfg.in_channels, cfg.grid)
        maps = []
        h = x
        for layer in self.layers:
            h = layer(h)
            maps.append(h)
        if self.heatmap is None:
            code = self.bottleneck(h.flatten(1))
        else:
            joints = soft_argmax3d(self.heatmap(maps[cfg.heatmap_layer]))
            code = torch.cat([joints.flatten(1), self.bottleneck(h.flatten(1))], dim=1)
        joints = code[:, : cfg.joint_dim].reshape(-1, cfg.n_joints, 3)
        return EncoderOutput(code=code, joints=joints, latent=code[:, cfg.joint_dim:], skips=tuple(maps))


class Decoder(nn.Module):
    """Linear expansion of the code and mirrored up-convolutions back to the input's size.

    Parameters
    ----------
    config : ModelConfig
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        n = config.n_layers
        c0 = config.enc_filters[-1]
        self.expand = nn.Linear(config.code_dim, config.bottleneck_features, bias=False)
        self.expand_norm = nn.BatchNorm3d(c0)
        convs, norms = [], []
        c = c0
        for j, (f, k) in enumerate(zip(config.dec_filters, config.dec_kernels, strict=True)):
            up = 1 if j == 0 else config.strides[n - j]
            convs.append(_up(c, f, k, up, bias=False))
            norms.append(nn.BatchNorm3d(f))
            c = f
        self.convs = nn.ModuleList(convs)
        self.norms = nn.ModuleList(norms)
        self.head = _up(c, config.out_channels, config.dec_kernels[-1], config.strides[0], bias=True)
        #: for decoder layer j, the encoder layer whose map joins it (or -1)
        self.skip_from = tuple(n - 1 - j if config.skips[n - 1 - j] else -1 for j in range(n))

    def forward(self, code: torch.Tensor, skips: tuple[torch.Tensor, ...] | None = None) -> torch.Tensor:
        """Decode ``code`` (B, 78 + e) into volume logits (B, C_out, G, G, G).

        ``skips`` are the encoder maps (:attr:`EncoderOutput.skips`); they are required when the
        configuration has skip connections.
        """
        return self.features(code, skips)[0]

    def features(self, code: torch.Tensor, skips: tuple[torch.Tensor, ...] | None = None,
                 ) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """Volume logits and the rectified map of every decoder layer (what the dense joint head reads)."""
        cfg = self.config
        if code.dim() != 2 or code.shape[1] != cfg.code_dim:
            raise ShapeError(f"decoder code: expected shape (B, {cfg.code_dim}), got {tuple(code.shape)}")
        g = cfg.bottleneck_grid
        h = self.expand(code).reshape(-1, cfg.enc_filters[-1], g, g, g)
        h = torch.relu(self.expand_norm(h))
        maps = []
        for conv, norm, src in zip(self.convs, self.norms, self.skip_from, strict=True):
            h = norm(conv(h))
            if src >= 0:
                if skips is None:
                    raise ShapeError("decoder: this configuration has skip connections; pass the encoder maps")
                h = 0.5 * (h + skips[src])
            h = torch.relu(h)
            maps.append(h)
        return self.head(h), maps


class DenseJointHead(nn.Module):
    """Per-joint score maps at the grid's full resolution from the decoder's last two maps.

    ``scores = up(conv1(last)) + up(conv3(previous))``: a 1³ convolution of the last decoder map
    and a 3³ convolution of the one before it (up-sampled trilinearly to the last map's edge),
    then up-sampled to the grid; the joints are their :func:`soft_argmax3d`, which places a joint
    between voxel centres.

    Parameters
    ----------
    config : ModelConfig
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.fine = nn.Conv3d(config.dec_filters[-1], config.n_joints, 1)
        self.coarse = nn.Conv3d(config.dec_filters[-2], config.n_joints, 3, padding=1)

    def forward(self, maps: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """``(joints (B, J, 3), scores (B, J, G, G, G))`` from the decoder maps."""
        last, prev = maps[-1], maps[-2]
        scores = self.fine(last)
        coarse = self.coarse(prev)
        if coarse.shape[-1] != scores.shape[-1]:
            coarse = nn.functional.interpolate(coarse, size=scores.shape[-3:], mode="trilinear", align_corners=False)
        scores = scores + coarse
        g = self.config.grid
        if scores.shape[-1] != g:
            scores = nn.functional.interpolate(scores, size=(g, g, g), mode="trilinear", align_corners=False)
        return soft_argmax3d(scores), scores


class Generator(nn.Module):
    """Encoder + decoder: low camera count PVH -> (high camera count PVH logits, joints, latent).

    Parameters
    ----------
    config : ModelConfig

    Examples
    --------
    >>> from semvol_cli.models import PRESETS, Generator
    >>> g = Generator(PRESETS["cpu"]).eval()
    >>> out = g(torch.zeros(2, 1, 32, 32, 32))
    >>> tuple(out.logits.shape), tuple(out.joints.shape), tuple(out.latent.shape)
    ((2, 1, 32, 32, 32), (2, 26, 3), (2, 64))
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        self.encoder = Encoder(config)
        self.decoder = Decoder(config)
        #: the ``dense`` joint head (None for the others)
        self.joint_maps = DenseJointHead(config) if config.joint_head == "dense" else None

    def forward(self, x: torch.Tensor) -> GeneratorOutput:
        """Run ``x`` (B, C_in, G, G, G) through encoder and decoder."""
        enc = self.encoder(x)
        if self.joint_maps is None:
            return GeneratorOutput(logits=self.decoder(enc.code, enc.skips), joints=enc.joints, latent=enc.latent)
        logits, maps = self.decoder.features(enc.code, enc.skips)
        dense, _ = self.joint_maps(maps)
        return GeneratorOutput(logits=logits, joints=dense, latent=enc.latent, code_joints=enc.joints)

    def joints(self, x: torch.Tensor) -> torch.Tensor:
        """Joints (B, n_joints, 3) of ``x``: the encoder alone, except for the ``dense`` head,
        which reads the decoder's maps."""
        if self.joint_maps is not None:
            return self.forward(x).joints
        return self.encoder(x).joints


def switch_joint_head(state: dict[str, torch.Tensor], *, source: ModelConfig,
                      fresh: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """A trained model's weights for a copy of it with the other joint head (fine-tuning).

    Parameters
    ----------
    state : dict
        The trained model's ``state_dict`` (network of ``source``; a :class:`Generator`'s or a
        whole model's).
    source : ModelConfig
        Its configuration.
    fresh : dict
        The ``state_dict`` of a newly built model that differs from ``source`` only in
        ``joint_head``: its own weights are kept for the joint head that ``state`` lacks.

    Returns
    -------
    dict
        Every weight of ``state`` that the new model has, the bottleneck's latent rows kept
        (a linear head's joint rows are dropped; a new linear head's joint rows start fresh).
    """
    out = dict(fresh)
    j = source.joint_dim
    for key, value in state.items():
        if key not in out:
            continue
        if "encoder.bottleneck." in key and value.shape != out[key].shape:
            if value.shape[0] == out[key].shape[0] + j:  # linear -> soft_argmax: the latent rows
                value = value[j:]
            elif value.shape[0] + j == out[key].shape[0]:  # soft_argmax -> linear: fresh joint rows
                value = torch.cat([out[key][:j], value])
        if value.shape != out[key].shape:
            raise ShapeError(f"switch_joint_head: {key} is {tuple(value.shape)} in the trained model and "
                             f"{tuple(out[key].shape)} in the new one; only the joint head may differ")
        out[key] = value
    return out
