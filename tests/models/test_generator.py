"""Generator: shapes through every block, the joint head read from the bottleneck, skips, seeds."""

from __future__ import annotations

import pytest
import torch

from semvol_cli.errors import ShapeError
from semvol_cli.models import PRESETS, Generator, build_model, layer_table


def expected_rows(cfg):
    """Analytic output shapes of every block (one sample) for the layout in generator.py."""
    g = cfg.grid
    res = []
    for s in cfg.strides:
        g //= s
        res.append(g)
    n = cfg.n_layers
    enc = [(f, r, r, r) for f, r in zip(cfg.enc_filters, res, strict=True)]
    dec = [(f, res[n - 1 - j], res[n - 1 - j], res[n - 1 - j]) for j, f in enumerate(cfg.dec_filters)]
    gd = cfg.grid
    disc = []
    for f in cfg.disc_filters:
        gd = (gd + 1) // 2
        disc.append((f, gd, gd, gd))
    return ([(cfg.in_channels, cfg.grid, cfg.grid, cfg.grid)] + enc + [(cfg.code_dim,), enc[-1]] + dec
            + [(cfg.out_channels, cfg.grid, cfg.grid, cfg.grid)] + disc + [(1,), (cfg.window, cfg.joint_dim)])


@pytest.mark.parametrize("name", ["cpu", "paper"])
def test_shapes_through_every_block(name):
    cfg = PRESETS[name]
    rows = layer_table(cfg)
    assert [r.shape for r in rows] == expected_rows(cfg)
    # the decoder really mirrors the encoder: layer j has encoder layer L-1-j's shape
    enc = [r.shape for r in rows[1:6]]
    dec = [r.shape for r in rows[8:13]]
    assert dec == enc[::-1] or cfg.enc_filters != cfg.dec_filters[::-1]
    assert sum(r.params for r in rows) == build_model(cfg).parameter_counts()["total"]


@pytest.mark.parametrize("name", ["cpu", "paper"])
def test_forward_in_training_mode(name):
    cfg = PRESETS[name]
    g = Generator(cfg).train()
    b = 2 if name == "cpu" else 1
    out = g(torch.rand(b, 1, 32, 32, 32))
    assert out.logits.shape == (b, 1, 32, 32, 32)
    assert out.joints.shape == (b, 26, 3)
    assert out.latent.shape == (b, cfg.latent)
    v = out.volume.detach()
    assert float(v.min()) >= 0.0 and float(v.max()) <= 1.0
    torch.testing.assert_close(v, torch.sigmoid(out.logits.detach()))


def test_other_sizes_from_the_same_code_path(tiny_config):
    cfg = tiny_config(in_channels=3, out_channels=2, grid=32, latent=0)
    out = Generator(cfg).eval()(torch.rand(2, 3, 32, 32, 32))
    assert out.logits.shape == (2, 2, 32, 32, 32) and out.latent.shape == (2, 0)
    cfg64 = tiny_config(grid=64, strides=(2, 2, 1, 2, 2))
    assert Generator(cfg64).eval()(torch.rand(1, 1, 64, 64, 64)).logits.shape == (1, 1, 64, 64, 64)


def test_joints_are_the_first_78_units_of_the_bottleneck(tiny_config):
    cfg = tiny_config()
    g = Generator(cfg).eval()
    seen = {}
    g.encoder.bottleneck.register_forward_hook(lambda m, i, o: seen.setdefault("code", o.detach().clone()))
    x = torch.rand(3, 1, 16, 16, 16)
    with torch.no_grad():
        out = g(x)
    code = seen["code"]
    assert code.shape == (3, 78 + cfg.latent)
    torch.testing.assert_close(out.joints, code[:, :78].reshape(3, 26, 3), rtol=0, atol=0)
    torch.testing.assert_close(out.latent, code[:, 78:], rtol=0, atol=0)


def test_perturbing_bottleneck_units_moves_exactly_the_matching_joint(tiny_config):
    g = Generator(tiny_config()).eval()
    x = torch.rand(2, 1, 16, 16, 16)
    with torch.no_grad():
        base = g(x)
        k = 3 * 7 + 2  # LeftLeg z
        g.encoder.bottleneck.bias[k] += 0.25
        moved = g(x)
        expect = base.joints.clone()
        expect[:, 7, 2] += 0.25
        torch.testing.assert_close(moved.joints, expect)
        assert not torch.equal(moved.logits, base.logits)  # the decoder reads the joints too
        # a latent unit leaves the joints alone but changes the volume
        g.encoder.bottleneck.bias[78] += 1.0
        lat = g(x)
        torch.testing.assert_close(lat.joints, moved.joints, rtol=0, atol=0)
        assert not torch.equal(lat.logits, moved.logits)
        # zeroing the 78 joint rows of the bottleneck zeroes the joints
        g.encoder.bottleneck.weight[:78] = 0
        g.encoder.bottleneck.bias[:78] = 0
        assert torch.count_nonzero(g(x).joints) == 0


def test_joints_do_not_depend_on_the_decoder(tiny_config):
    g = Generator(tiny_config()).eval()
    x = torch.rand(2, 1, 16, 16, 16)
    out = g(x)
    out.joints.sum().backward()
    assert all(p.grad is None for p in g.decoder.parameters())
    assert g.encoder.bottleneck.weight.grad is not None
    torch.testing.assert_close(g.joints(x), out.joints)


def test_skip_connections_average_then_rectify(tiny_config):
    cfg = tiny_config()
    g = Generator(cfg).eval()
    assert g.decoder.skip_from == (-1, 3, -1, 1, -1)
    enc = g.encoder(torch.rand(1, 1, 16, 16, 16))
    with torch.no_grad():
        full = g.decoder(enc.code, enc.skips)
        # doubling a skipped encoder map changes the output; a map that is not skipped does not matter
        s = list(enc.skips)
        s[1] = 2 * s[1]
        assert not torch.allclose(g.decoder(enc.code, tuple(s)), full)
        s = list(enc.skips)
        s[2] = torch.zeros_like(s[2])
        torch.testing.assert_close(g.decoder(enc.code, tuple(s)), full)
    noskip = Generator(tiny_config(skips=(0, 0, 0, 0, 0))).eval()
    assert noskip.decoder.skip_from == (-1,) * 5
    assert noskip.decoder(enc.code).shape == full.shape
    with pytest.raises(ShapeError, match="skip connections"):
        g.decoder(enc.code)


def test_bad_input_shapes(tiny_config):
    g = Generator(tiny_config())
    with pytest.raises(ShapeError, match=r"expected shape \(B, 1, 16, 16, 16\)"):
        g(torch.zeros(1, 1, 32, 32, 32))
    with pytest.raises(ShapeError):
        g(torch.zeros(1, 2, 16, 16, 16))
    with pytest.raises(ShapeError, match="decoder code"):
        g.decoder(torch.zeros(1, 5))


def test_seed_gives_identical_weights_and_outputs(tiny_config):
    cfg = tiny_config()
    state = torch.random.get_rng_state()
    a, b = build_model(cfg, seed=3), build_model(cfg, seed=3)
    assert torch.equal(torch.random.get_rng_state(), state)  # global RNG untouched
    c = build_model(cfg, seed=4)
    x = torch.rand(2, 1, 16, 16, 16)
    a.eval(), b.eval(), c.eval()
    with torch.no_grad():
        assert torch.equal(a(x).logits, b(x).logits) and torch.equal(a(x).joints, b(x).joints)
        assert not torch.equal(a(x).joints, c(x).joints)
    assert all(torch.equal(p, q) for p, q in zip(a.state_dict().values(), b.state_dict().values(), strict=True))
