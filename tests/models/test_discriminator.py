"""Discriminator shapes and layers."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from semvol_cli.errors import ShapeError
from semvol_cli.models import PRESETS, Discriminator


@pytest.mark.parametrize("name", ["cpu", "paper"])
def test_one_logit_per_volume(name):
    cfg = PRESETS[name]
    d = Discriminator(cfg).train()
    out = d(torch.rand(2, 1, 32, 32, 32))
    assert out.shape == (2,)
    convs = [m for m in d.features if isinstance(m, nn.Conv3d)]
    assert len(convs) == 3 and [c.out_channels for c in convs] == list(cfg.disc_filters)
    assert all(c.stride == (2, 2, 2) for c in convs)
    assert sum(isinstance(m, nn.BatchNorm3d) for m in d.features) == 3
    lrelu = [m for m in d.features if isinstance(m, nn.LeakyReLU)]
    assert len(lrelu) == 3 and all(m.negative_slope == 0.2 for m in lrelu)


def test_other_sizes_and_bad_input(tiny_config):
    d = Discriminator(tiny_config(out_channels=2, disc_filters=(4, 4, 4, 4))).eval()
    assert d(torch.rand(3, 2, 16, 16, 16)).shape == (3,)
    with pytest.raises(ShapeError, match="discriminator input"):
        d(torch.rand(3, 1, 16, 16, 16))
