"""A table of the network's layers with their output shapes and parameter counts."""

from __future__ import annotations

from typing import NamedTuple

import torch

from semvol_cli.models.config import ModelConfig
from semvol_cli.models.training import build_model

__all__ = ["LayerRow", "layer_table"]


class LayerRow(NamedTuple):
    """One row of :func:`layer_table`: block name, output shape of one sample, parameters."""

    name: str
    shape: tuple[int, ...]
    params: int


def _params(m: torch.nn.Module) -> int:
    return sum(p.numel() for p in m.parameters())


@torch.no_grad()
def layer_table(config: ModelConfig) -> list[LayerRow]:
    """Run one zero volume through every block and list what each produces.

    Returns rows for the encoder layers, the bottleneck, the decoder's expansion and layers, the
    output head, the discriminator layers and head, and the LSTM (on a ``(1, T, 78)`` window).
    """
    model = build_model(config, seed=0).eval()
    g, d = model.generator, model.discriminator
    rows: list[LayerRow] = []
    x = torch.zeros(1, config.in_channels, config.grid, config.grid, config.grid)
    rows.append(LayerRow("input", tuple(x.shape[1:]), 0))
    enc = g.encoder(x)
    for i, (layer, m) in enumerate(zip(g.encoder.layers, enc.skips, strict=True)):
        tag = f"enc{i} conv{config.enc_kernels[i]} s{config.strides[i]}" + (" [skip]" if config.skips[i] else "")
        rows.append(LayerRow(tag, tuple(m.shape[1:]), _params(layer)))
    if g.encoder.heatmap is None:
        rows.append(LayerRow(f"bottleneck linear ({config.joint_dim} joints + {config.latent} latent)",
                             tuple(enc.code.shape[1:]), _params(g.encoder.bottleneck)))
    else:
        k = config.heatmap_layer
        scores = g.encoder.heatmap(enc.skips[k])
        rows.append(LayerRow(f"joint head on enc{k}: conv3 + BN + ReLU, conv1 (scores)", tuple(scores.shape[1:]),
                             _params(g.encoder.heatmap)))
        rows.append(LayerRow(f"bottleneck: soft-argmax ({config.joint_dim} joints) + linear ({config.latent} "
                             "latent)", tuple(enc.code.shape[1:]), _params(g.encoder.bottleneck)))
    dec = g.decoder
    gb = config.bottleneck_grid
    rows.append(LayerRow("expand linear + BN + ReLU", (config.enc_filters[-1], gb, gb, gb),
                         _params(dec.expand) + _params(dec.expand_norm)))
    h = torch.relu(dec.expand_norm(dec.expand(enc.code).reshape(1, config.enc_filters[-1], gb, gb, gb)))
    n = config.n_layers
    for j, (conv, norm, src) in enumerate(zip(dec.convs, dec.norms, dec.skip_from, strict=True)):
        h = norm(conv(h))
        if src >= 0:
            h = 0.5 * (h + enc.skips[src])
        h = torch.relu(h)
        up = 1 if j == 0 else config.strides[n - j]
        tag = f"dec{j} upconv{config.dec_kernels[j]} x{up}" + (f" [avg enc{src}]" if src >= 0 else "")
        rows.append(LayerRow(tag, tuple(h.shape[1:]), _params(conv) + _params(norm)))
    out = dec.head(h)
    rows.append(LayerRow(f"head upconv{config.dec_kernels[-1]} x{config.strides[0]} (logits)",
                         tuple(out.shape[1:]), _params(dec.head)))
    v = torch.sigmoid(out)
    for i in range(len(config.disc_filters)):
        block = d.features[3 * i : 3 * i + 3]
        v = block(v)
        rows.append(LayerRow(f"disc{i} conv{config.disc_kernel} s2 + BN + LReLU", tuple(v.shape[1:]),
                             _params(block)))
    rows.append(LayerRow("disc head linear", (1,), _params(d.head)))
    seq = torch.zeros(1, config.window, config.joint_dim)
    rows.append(LayerRow(f"LSTM {config.lstm_layers}x{config.lstm_hidden} + residual readout",
                         tuple(model.temporal(seq).shape[1:]), _params(model.temporal)))
    return rows
