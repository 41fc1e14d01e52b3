"""The generator folded for inference (:mod:`semvol_cli.models.inference`) against the generator itself,
on random weights and batch statistics far from the identity, for every joint head."""

from __future__ import annotations

import pytest
import torch
from torch import nn

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.models import Generator, quarter_turn_average
from semvol_cli.models.inference import InferenceGenerator, as_convolution, inference_generator

#: float rounding of the folded layers (the order of the sums differs), on outputs of order 1
TOLERANCE = 1e-5


def _trained_looking(cfg, seed: int = 0) -> Generator:
    """A generator in eval mode whose batch normalisations have statistics and affine parameters
    far from the identity, so that folding them changes every weight."""
    torch.manual_seed(seed)
    g = Generator(cfg)
    for m in g.modules():
        if isinstance(m, nn.BatchNorm3d):
            m.running_mean.uniform_(-0.5, 0.5)
            m.running_var.uniform_(0.3, 3.0)
            with torch.no_grad():
                m.weight.uniform_(0.5, 1.5)
                m.bias.uniform_(-0.3, 0.3)
    return g.eval()


@pytest.mark.parametrize("head", ["linear", "soft_argmax", "dense"])
def test_folded_generator_equals_the_generator(tiny_config, head):
    cfg = tiny_config(in_channels=3, out_channels=2, joint_head=head, skips=(1, 1, 0, 1, 0))
    g = _trained_looking(cfg)
    fast = inference_generator(g)
    x = torch.rand(3, 3, cfg.grid, cfg.grid, cfg.grid) * (torch.rand(3, 3, cfg.grid, cfg.grid, cfg.grid) > 0.7)
    with torch.no_grad():
        want, got = g(x), fast(x)
    assert got.volume.shape == want.volume.shape and got.joints.shape == want.joints.shape
    assert got.volume.is_contiguous()
    assert (got.volume - want.volume).abs().max() < TOLERANCE
    assert (got.joints - want.joints).abs().max() < TOLERANCE
    assert want.joints.std() > 1e-3  # the joints do depend on the weights (not a constant both agree on)


def test_folded_generator_takes_any_batch_and_the_quarter_turns(tiny_config):
    g = _trained_looking(tiny_config(), seed=1)
    fast = inference_generator(g)
    x = torch.rand(5, 1, 16, 16, 16)
    with torch.no_grad():
        for n in (1, 2, 5):
            assert (fast(x[:n]).joints - g(x[:n]).joints).abs().max() < TOLERANCE
        v_fast, j_fast = quarter_turn_average(fast, x, 4)
        v, j = quarter_turn_average(g, x, 4)
    assert (v_fast - v).abs().max() < TOLERANCE and (j_fast - j).abs().max() < TOLERANCE


def test_the_generator_is_copied_not_changed_and_still_trains(tiny_config):
    g = _trained_looking(tiny_config(), seed=2)
    before = {k: v.clone() for k, v in g.state_dict().items()}
    fast = inference_generator(g)
    after = g.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert all(p.requires_grad for p in g.parameters()) and not any(p.requires_grad for p in fast.parameters())
    assert not any(isinstance(m, nn.BatchNorm3d) for m in fast.modules())  # every normalisation folded
    assert any(isinstance(m, nn.BatchNorm3d) for m in g.modules())
    theirs = [*fast.parameters(), *fast.buffers()]
    assert all(p.data_ptr() != q.data_ptr() for p in g.parameters() for q in theirs)


def test_a_generator_in_training_mode_is_refused(tiny_config):
    with pytest.raises(ParameterError, match="training mode"):
        inference_generator(Generator(tiny_config()).train())
    assert isinstance(inference_generator(Generator(tiny_config()).eval()), InferenceGenerator)


def test_wrong_input_shape_is_refused(tiny_config):
    fast = inference_generator(Generator(tiny_config()).eval())
    with pytest.raises(ShapeError, match=r"expected shape \(B, 1, 16, 16, 16\)"):
        fast(torch.zeros(1, 2, 16, 16, 16))


@pytest.mark.parametrize("kernel,padding", [(3, 1), (5, 2), (3, 0)])
def test_a_stride_one_transposed_convolution_is_a_convolution(kernel, padding):
    torch.manual_seed(3)
    up = nn.ConvTranspose3d(4, 6, kernel, padding=padding, bias=True)
    x = torch.randn(2, 4, 7, 7, 7)
    with torch.no_grad():
        want, got = up(x), as_convolution(up)(x)
    assert got.shape == want.shape
    assert (got - want).abs().max() < 1e-5


def test_a_strided_transposed_convolution_is_refused():
    with pytest.raises(ShapeError, match="stride"):
        as_convolution(nn.ConvTranspose3d(4, 6, 3, stride=2, padding=1, output_padding=1))
