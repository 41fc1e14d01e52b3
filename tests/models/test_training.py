"""Update steps: a tiny model overfits a tiny set; alternating updates keep the other network fixed."""

from __future__ import annotations

import time

import pytest
import torch

from semvol_cli.errors import ConfigError, ParameterError
from semvol_cli.models import (
    VolumetricModel,
    build_model,
    encoder_pretrain_step,
    make_optimizers,
    mpjpe_mm,
    temporal_step,
    train_step,
    volume_mse,
)


def tiny_set(b: int = 4, n: int = 16, seed: int = 0):
    """Input PVH (target + phantom noise), target PVH (balls at the joints), joints."""
    g = torch.Generator().manual_seed(seed)
    c = (2 * torch.arange(n) + 1) / n - 1
    zz, yy, xx = torch.meshgrid(c, c, c, indexing="ij")
    p = torch.stack([xx, yy, zz], -1)
    joints = 0.5 * (2 * torch.rand(b, 26, 3, generator=g) - 1)
    d = ((p[None, None] - joints[:, :, None, None, None]) ** 2).sum(-1).min(1).values.sqrt()
    target = torch.sigmoid((0.25 - d) / 0.05)[:, None]
    inputs = torch.clamp(target + 0.3 * torch.rand(b, 1, n, n, n, generator=g), 0, 1)
    return inputs, target, joints


def _params(module):
    return [p.detach().clone() for p in module.parameters()]


def _same(a, b):
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


def test_tiny_model_overfits_a_tiny_set(tiny_config):
    inputs, target, joints = tiny_set()
    model = build_model(tiny_config(), seed=0).train()
    opts = make_optimizers(model)
    # CPU seconds of one thread: not inflated by other load on the machine (nor by OpenMP spin-waits)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        t0 = time.process_time()
        hist = [train_step(model, opts, inputs, target, joints, adversarial=False) for _ in range(120)]
        cpu_s = time.process_time() - t0
    finally:
        torch.set_num_threads(threads)
    assert cpu_s < 30
    first, last = hist[0], hist[-10:]
    assert first["loss"] / max(h["loss"] for h in last) > 10
    assert first["volume"] / max(h["volume"] for h in last) > 10
    model.eval()
    with torch.no_grad():
        out = model(inputs)
    assert float(volume_mse(out.volume, target)) < 0.02
    assert float(mpjpe_mm(out.joints, joints, unit_m=1.1)) < 100  # from ~600 mm at start


def test_the_bce_volume_loss_trains_the_volume_from_the_logits(tiny_config):
    from semvol_cli.models import volume_bce

    inputs, target, joints = tiny_set()
    model = build_model(tiny_config(volume_loss="bce"), seed=0).train()
    opts = make_optimizers(model)
    with torch.no_grad():
        first = float(volume_mse(model(inputs).volume, target))
    hist = [train_step(model, opts, inputs, target, joints, adversarial=False) for _ in range(60)]
    with torch.no_grad():
        out = model(inputs)
    # the reported volume term is the cross-entropy of the logits, and it fell
    assert hist[-1]["volume"] < hist[0]["volume"]
    assert float(volume_mse(out.volume, target)) < first / 4
    assert float(volume_bce(out.logits, target)) < hist[0]["volume"]


def test_alternating_updates_keep_the_other_network_fixed(tiny_config):
    inputs, target, joints = tiny_set()
    model = build_model(tiny_config(), seed=1).train()
    opts = make_optimizers(model)
    seen = {}
    d_step = opts.discriminator.step

    def spy(*a, **k):
        # during the discriminator's update the generator has taken no gradient
        seen["g_grads"] = [p.grad for p in model.generator.parameters()]
        seen["d_grads"] = [p.grad.clone() for p in model.discriminator.parameters()]
        out = d_step(*a, **k)
        seen["d_after"] = _params(model.discriminator)
        return out

    opts.discriminator.step = spy
    g_before = _params(model.generator)
    r = train_step(model, opts, inputs, target, joints)
    assert all(g is None for g in seen["g_grads"])
    # the generator's update changed neither the discriminator's weights nor its gradients
    assert _same(_params(model.discriminator), seen["d_after"])
    assert all(torch.equal(p.grad, g) for p, g in zip(model.discriminator.parameters(), seen["d_grads"],
                                                      strict=True))
    assert not _same(_params(model.generator), g_before)
    assert all(p.requires_grad for p in model.discriminator.parameters())
    assert r["disc"] > 0 and r["adv"] > 0
    assert r["loss"] == pytest.approx(r["volume"] + model.config.lambda_ * r["joints"]
                                      + model.config.adv_weight * r["adv"], rel=1e-4)


def test_gan_training_runs_and_learns(tiny_config):
    inputs, target, joints = tiny_set(seed=2)
    model = build_model(tiny_config(), seed=2).train()
    opts = make_optimizers(model)
    hist = [train_step(model, opts, inputs, target, joints) for _ in range(60)]
    assert all(torch.isfinite(torch.tensor(list(h.values()))).all() for h in hist)
    assert hist[0]["volume"] / hist[-1]["volume"] > 3


def test_encoder_pretraining_touches_only_the_encoder(tiny_config):
    inputs, _, joints = tiny_set(seed=3)
    model = build_model(tiny_config(), seed=3).train()
    opts = make_optimizers(model)
    dec, disc = _params(model.generator.decoder), _params(model.discriminator)
    losses = [encoder_pretrain_step(model, opts.generator, inputs, joints) for _ in range(40)]
    assert losses[0] / losses[-1] > 10
    assert _same(_params(model.generator.decoder), dec) and _same(_params(model.discriminator), disc)


def test_temporal_step_learns_to_smooth(tiny_config):
    torch.manual_seed(0)
    model = build_model(tiny_config(lstm_hidden=32), seed=4).train()
    opts = make_optimizers(model, learning_rate=1e-2)
    t = torch.linspace(0, 1, 5)
    base = 0.3 * torch.rand(16, 1, 26, 3)
    truth = base + 0.2 * t[None, :, None, None] * torch.randn(16, 1, 26, 1)
    raw = truth + 0.05 * torch.randn(16, 5, 26, 3)
    g_before = _params(model.generator)
    losses = [temporal_step(model, opts.temporal, raw, truth) for _ in range(60)]
    assert losses[-1] < 0.7 * losses[0]
    assert _same(_params(model.generator), g_before)


def test_temporal_step_with_offsets_works_in_the_last_frames_grid(tiny_config):
    torch.manual_seed(1)
    world_raw, world_truth = torch.rand(4, 5, 26, 3), torch.rand(4, 5, 26, 3)
    centres = torch.cumsum(0.05 * torch.randn(4, 5, 3), 1)
    a, b = (build_model(tiny_config(), seed=5).train() for _ in range(2))
    la = temporal_step(a, make_optimizers(a).temporal, world_raw - centres[:, :, None],
                       world_truth - centres[:, :, None], offsets=centres)
    last = centres[:, -1:, None]
    lb = temporal_step(b, make_optimizers(b).temporal, world_raw - last, world_truth - last)
    assert la == pytest.approx(lb, rel=1e-5)


def test_build_model_inputs():
    m = build_model("cpu", in_channels=3)
    assert isinstance(m, VolumetricModel) and m.config.in_channels == 3
    counts = m.parameter_counts()
    assert counts["total"] == sum(p.numel() for p in m.parameters())
    with pytest.raises(ConfigError, match="unknown model preset"):
        build_model("huge")
    with pytest.raises(ParameterError):
        build_model(42)  # type: ignore[arg-type]
    with pytest.raises(ConfigError):
        build_model("cpu", grid=30)
