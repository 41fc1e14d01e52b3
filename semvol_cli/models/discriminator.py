"""The volume discriminator (paper Sec. 3.4): is this PVH from many cameras or from the generator?

``len(disc_filters)`` (3 in the paper) strided 3D convolutions, each followed by batch norm and a
leaky ReLU (slope 0.2), then a linear layer that gives one logit per volume. The input is an
occupancy-probability volume (the high camera count PVH, or ``sigmoid`` of the generator's
logits), unconditioned on the low camera count input, as in the paper.
"""

from __future__ import annotations

import torch
from torch import nn

from semvol_cli.models.config import ModelConfig
from semvol_cli.models.generator import check_volume

__all__ = ["Discriminator"]


class Discriminator(nn.Module):
    """``(B, C_out, G, G, G)`` probabilities -> ``(B,)`` logits (high = real).

    Parameters
    ----------
    config : ModelConfig
        Uses ``out_channels``, ``grid``, ``disc_filters``, ``disc_kernel`` and ``leaky_slope``.
    """

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        layers = []
        c = config.out_channels
        k = config.disc_kernel
        g = config.grid
        for f in config.disc_filters:
            layers += [nn.Conv3d(c, f, k, stride=2, padding=k // 2, bias=False), nn.BatchNorm3d(f),
                       nn.LeakyReLU(config.leaky_slope, inplace=True)]
            c = f
            g = (g + 1) // 2
        self.features = nn.Sequential(*layers)
        self.head = nn.Linear(c * g**3, 1)

    def forward(self, volume: torch.Tensor) -> torch.Tensor:
        """One logit per volume, shape ``(B,)``."""
        check_volume("discriminator input", volume, self.config.out_channels, self.config.grid)
        return self.head(self.features(volume).flatten(1)).squeeze(1)
