"""Dual loss (λ placement, units, missing joints), adversarial losses and MPJPE."""

from __future__ import annotations

import math

import pytest
import torch

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.models import (
    PRESETS,
    discriminator_loss,
    dual_loss,
    dual_loss_for,
    generator_adversarial_loss,
    joint_mse,
    mpjpe_mm,
    volume_bce,
    volume_mse,
)


def _pair():
    pv = torch.full((2, 1, 4, 4, 4), 0.5)
    tv = torch.zeros(2, 1, 4, 4, 4)
    tv[:, :, :2] = 1.0  # half the voxels wrong by 0.5 either way: MSE 0.25
    pj = torch.zeros(2, 26, 3)
    tj = torch.zeros(2, 26, 3)
    tj[..., 0] = 0.01  # 1 cm along x at 1 unit = 1 m (scale 1000 -> mm)
    return pv, tv, pj, tj


def test_terms_and_lambda_placement():
    pv, tv, pj, tj = _pair()
    assert float(volume_mse(pv, tv)) == pytest.approx(0.25)
    # a third of the coordinates are off by 10 mm: mean squared error 100 / 3 mm²
    j = dual_loss(pv, tv, pj, tj, lambda_=1e-3, lambda_on="joints", joint_scale=1000.0)
    assert float(j.joints) == pytest.approx(100 / 3, rel=1e-5)
    assert float(j.total) == pytest.approx(0.25 + 1e-3 * 100 / 3, rel=1e-5)
    v = dual_loss(pv, tv, pj, tj, lambda_=1e-3, lambda_on="volume", joint_scale=1000.0)
    assert float(v.total) == pytest.approx(100 / 3 + 1e-3 * 0.25, rel=1e-5)
    # λ on the volume with metres balances the terms as λ on the joints with mm does
    vm = dual_loss(pv, tv, pj, tj, lambda_=1e-3, lambda_on="volume", joint_scale=1.0)
    assert float(vm.total) / 1e-3 == pytest.approx(float(j.total), rel=1e-5)
    with pytest.raises(ParameterError, match="lambda_on"):
        dual_loss(pv, tv, pj, tj, lambda_on="pose")


def test_dual_loss_for_uses_the_config():
    pv, tv, pj, tj = _pair()
    cfg = PRESETS["cpu"]
    a = dual_loss_for(cfg, pv, tv, pj, tj)
    b = dual_loss(pv, tv, pj, tj, lambda_=cfg.lambda_, lambda_on=cfg.lambda_on, joint_scale=cfg.joint_loss_scale)
    assert torch.equal(a.total, b.total)


def test_missing_joints_are_left_out_and_gradients_stay_finite():
    pred = torch.zeros(1, 26, 3, requires_grad=True)
    tgt = torch.full((1, 26, 3), 0.1)
    tgt[0, 5] = float("nan")
    loss = joint_mse(pred, tgt)
    assert float(loss.detach()) == pytest.approx(0.01)
    loss.backward()
    assert torch.isfinite(pred.grad).all() and torch.count_nonzero(pred.grad[0, 5]) == 0
    assert float(joint_mse(pred, torch.full((1, 26, 3), float("nan"))).detach()) == 0.0
    with pytest.raises(ShapeError):
        joint_mse(pred, tgt[:, :25])


def test_adversarial_losses():
    zero = torch.zeros(4)
    assert float(discriminator_loss(zero, zero)) == pytest.approx(2 * math.log(2))
    assert float(generator_adversarial_loss(zero)) == pytest.approx(math.log(2))
    # a discriminator that is right scores low; the generator's loss is -log D(G(z))
    assert float(discriminator_loss(torch.full((4,), 9.0), torch.full((4,), -9.0))) < 1e-3
    d_fake = torch.tensor([-2.0, 1.0])
    expect = -torch.log(torch.sigmoid(d_fake)).mean()
    torch.testing.assert_close(generator_adversarial_loss(d_fake), expect)


def test_mpjpe():
    pred = torch.zeros(2, 26, 3)
    tgt = torch.zeros(2, 26, 3)
    tgt[..., 1] = 0.03
    tgt[..., 2] = 0.04  # 5 cm
    assert float(mpjpe_mm(pred, tgt)) == pytest.approx(50.0)
    assert float(mpjpe_mm(pred, tgt, unit_m=1.1)) == pytest.approx(55.0)
    tgt[0, :, 0] = float("nan")
    tgt[1] = 0.0
    assert float(mpjpe_mm(pred, tgt)) == pytest.approx(0.0)  # only the finite frame counts
    assert math.isnan(float(mpjpe_mm(pred[:1], tgt[:1])))


def test_the_occupancy_weight_scales_channel_0_only():
    pv = torch.zeros(2, 3, 4, 4, 4)
    tv = torch.zeros(2, 3, 4, 4, 4)
    tv[:, 0] = 0.5  # occupancy off by 0.5 everywhere: MSE_0 = 0.25
    tv[:, 2] = 0.1  # a semantic channel off by 0.1: MSE_2 = 0.01
    assert float(volume_mse(pv, tv)) == pytest.approx((0.25 + 0.01) / 3)
    assert float(volume_mse(pv, tv, occupancy_weight=3.0)) == pytest.approx((3 * 0.25 + 0.01) / 3)
    assert float(volume_mse(pv, tv, occupancy_weight=0.0)) == pytest.approx(0.01 / 3)
    # one channel: the weight does not apply
    assert float(volume_mse(pv[:, :1], tv[:, :1], occupancy_weight=7.0)) == pytest.approx(0.25)
    pj, tj = torch.zeros(2, 26, 3), torch.zeros(2, 26, 3)
    d = dual_loss(pv, tv, pj, tj, occupancy_weight=3.0)
    assert float(d.volume) == pytest.approx((3 * 0.25 + 0.01) / 3)
    with pytest.raises(ShapeError):
        volume_mse(pv[0], tv[0])


def test_the_bce_volume_loss_reads_logits_and_weights_occupancy():
    logits = torch.zeros(1, 2, 2, 2, 2)  # probability 0.5 everywhere
    target = torch.zeros(1, 2, 2, 2, 2)
    target[:, 0] = 1.0
    ln2 = math.log(2.0)
    assert float(volume_bce(logits, target)) == pytest.approx(ln2)
    logits[:, 0] = 20.0  # occupancy right and confident: its term vanishes, the other stays ln 2
    assert float(volume_bce(logits, target, occupancy_weight=5.0)) == pytest.approx(ln2 / 2, rel=1e-6)
    logits[:, 0] = -20.0  # confidently wrong: BCE keeps a gradient where the sigmoid is flat, MSE does not
    lg = logits.clone().requires_grad_(True)
    volume_bce(lg, target).backward()
    lm = logits.clone().requires_grad_(True)
    volume_mse(torch.sigmoid(lm), target).backward()
    assert float(lg.grad[:, 0].abs().mean()) > 1e4 * float(lm.grad[:, 0].abs().mean())
    pj = tj = torch.zeros(1, 26, 3)
    d = dual_loss(torch.sigmoid(logits), target, pj, tj, volume_loss="bce", pred_logits=logits)
    assert float(d.volume) == pytest.approx(float(volume_bce(logits, target)))
    with pytest.raises(ParameterError, match="pred_logits"):
        dual_loss(torch.sigmoid(logits), target, pj, tj, volume_loss="bce")
    with pytest.raises(ParameterError, match="volume_loss"):
        dual_loss(torch.sigmoid(logits), target, pj, tj, volume_loss="l1")


def test_the_default_occupancy_weight_is_the_channel_count():
    from semvol_cli.models import ModelConfig

    pv, tv = torch.zeros(2, 3, 4, 4, 4), torch.zeros(2, 3, 4, 4, 4)
    tv[:, 0] = 0.5
    tv[:, 2] = 0.1
    pj = tj = torch.zeros(2, 26, 3)
    cfg = ModelConfig(grid=16, in_channels=3, out_channels=3)
    assert cfg.occupancy_weight is None and cfg.occupancy_weight_value == 3.0
    d = dual_loss_for(cfg, pv, tv, pj, tj)
    assert float(d.volume) == pytest.approx((3 * 0.25 + 0.01) / 3)  # occupancy as in a 1-channel model
    plain = dual_loss_for(cfg.replace(occupancy_weight=1.0), pv, tv, pj, tj)
    assert float(plain.volume) == pytest.approx((0.25 + 0.01) / 3)
    assert ModelConfig.from_dict(cfg.to_dict()).occupancy_weight is None
    assert ModelConfig.from_dict({"occupancy_weight": 4}).occupancy_weight == 4.0
