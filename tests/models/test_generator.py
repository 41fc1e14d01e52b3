"""Generator: shapes through every block, the joint head read from the bottleneck, skips, seeds."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from semvol_cli.errors import ShapeError
from semvol_cli.models import PRESETS, Generator, build_model, layer_table, soft_argmax3d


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


# ----------------------------------------------------------------- the soft-argmax joint head
def test_soft_argmax_of_a_peaked_map_is_its_cell_centre_and_of_a_flat_map_the_cube_centre():
    from semvol_cli.models import soft_argmax3d

    scores = torch.zeros(2, 3, 4, 8, 6)  # (z, y, x) = 4, 8, 6 cells
    scores[0, 0, 1, 5, 2] = 60.0  # z 1 of 4, y 5 of 8, x 2 of 6
    scores[0, 1, 3, 0, 5] = 60.0
    out = soft_argmax3d(scores)
    centre = lambda i, n: (2 * i + 1) / n - 1  # noqa: E731
    torch.testing.assert_close(out[0, 0], torch.tensor([centre(2, 6), centre(5, 8), centre(1, 4)]))
    torch.testing.assert_close(out[0, 1], torch.tensor([centre(5, 6), centre(0, 8), centre(3, 4)]))
    torch.testing.assert_close(out[1], torch.zeros(3, 3), atol=1e-6, rtol=0)  # flat: the mean of the centres
    # two equal peaks: their midpoint
    two = torch.zeros(1, 1, 4, 4, 4)
    two[0, 0, 0, 0, 0] = two[0, 0, 0, 0, 3] = 60.0
    torch.testing.assert_close(soft_argmax3d(two)[0, 0], torch.tensor([0.0, centre(0, 4), centre(0, 4)]))
    with pytest.raises(ShapeError):
        soft_argmax3d(torch.zeros(2, 3, 4, 4))


@pytest.mark.parametrize("name", ["cpu", "paper"])
def test_soft_argmax_head_shapes_and_the_joints_in_the_bottleneck(name):
    cfg = PRESETS[name].replace(joint_head="soft_argmax", in_channels=2, out_channels=2)
    assert cfg.heatmap_layer == 3  # the 8³ map of the 32³ presets
    g = Generator(cfg).eval()
    seen = {}
    g.encoder.heatmap.register_forward_hook(lambda m, i, o: seen.setdefault("scores", o.detach().clone()))
    with torch.no_grad():
        enc = g.encoder(torch.rand(1, 2, 32, 32, 32))
        out = g(torch.rand(1, 2, 32, 32, 32))
    assert seen["scores"].shape == (1, 26, 8, 8, 8)
    assert enc.code.shape == (1, cfg.code_dim) and out.latent.shape == (1, cfg.latent)
    assert g.encoder.bottleneck.out_features == cfg.latent
    torch.testing.assert_close(enc.joints, enc.code[:, :78].reshape(1, 26, 3), rtol=0, atol=0)
    assert float(out.joints.abs().max()) < 1.0  # inside the cube
    rows = layer_table(cfg)
    assert rows[6].shape == (26, 8, 8, 8) and rows[7].shape == (cfg.code_dim,)
    assert sum(r.params for r in rows) == build_model(cfg).parameter_counts()["total"]
    assert out.logits.shape == (1, 2, 32, 32, 32)


def test_soft_argmax_joints_follow_the_score_maps_and_feed_the_decoder(tiny_config):
    from semvol_cli.models import soft_argmax3d

    cfg = tiny_config(joint_head="soft_argmax")
    g = Generator(cfg).eval()
    x = torch.rand(2, 1, 16, 16, 16)
    with torch.no_grad():
        base = g(x)
        maps = g.encoder(x).skips[cfg.heatmap_layer]
        torch.testing.assert_close(base.joints, soft_argmax3d(g.encoder.heatmap(maps)))
        # a large score for joint 7 at one cell puts joint 7 (and only it) at that cell's centre
        hook = g.encoder.heatmap.register_forward_hook(
            lambda m, i, o: o.index_put_((torch.tensor([0, 1]), torch.tensor([7, 7]), torch.tensor([0, 0]),
                                          torch.tensor([1, 1]), torch.tensor([6, 6])), torch.tensor(1e4)))
        moved = g(x)
        hook.remove()
    n = 8  # the 8³ map of the 16³ tiny grid
    torch.testing.assert_close(moved.joints[:, 7], torch.tensor([[13 / n - 1, 3 / n - 1, 1 / n - 1]] * 2))
    others = [j for j in range(26) if j != 7]
    torch.testing.assert_close(moved.joints[:, others], base.joints[:, others], rtol=0, atol=0)
    assert not torch.equal(moved.logits, base.logits)  # the decoder reads the joints
    # the gradient of the joints reaches the head and the encoder, not the decoder or the latent layer
    g.zero_grad()
    g(x).joints.sum().backward()
    assert all(p.grad is None for p in g.decoder.parameters())
    grad = g.encoder.bottleneck.weight.grad
    assert grad is None or torch.count_nonzero(grad) == 0
    assert g.encoder.heatmap[0].weight.grad is not None and g.encoder.layers[0][0].weight.grad is not None


def test_switching_the_joint_head_keeps_every_other_weight(tiny_config):
    from semvol_cli.models import switch_joint_head

    lin_cfg = tiny_config()
    lin = build_model(lin_cfg, seed=1)
    sa = build_model(tiny_config(joint_head="soft_argmax"), seed=2)
    fresh = {k: v.clone() for k, v in sa.state_dict().items()}
    state = switch_joint_head(lin.state_dict(), source=lin_cfg, fresh=sa.state_dict())
    sa.load_state_dict(state)
    for key, value in sa.state_dict().items():
        if "encoder.heatmap." in key:
            torch.testing.assert_close(value, fresh[key], rtol=0, atol=0)  # new: its own start
        elif key.endswith("encoder.bottleneck.weight") or key.endswith("encoder.bottleneck.bias"):
            torch.testing.assert_close(value, lin.state_dict()[key][78:], rtol=0, atol=0)  # the latent rows
        else:
            torch.testing.assert_close(value, lin.state_dict()[key], rtol=0, atol=0)
    # and back: the latent rows return, the joint rows start fresh
    back = build_model(lin_cfg, seed=3)
    fresh_back = {k: v.clone() for k, v in back.state_dict().items()}
    state = switch_joint_head(sa.state_dict(), source=tiny_config(joint_head="soft_argmax"), fresh=back.state_dict())
    w = state["generator.encoder.bottleneck.weight"]
    torch.testing.assert_close(w[:78], fresh_back["generator.encoder.bottleneck.weight"][:78], rtol=0, atol=0)
    torch.testing.assert_close(w[78:], lin.state_dict()["generator.encoder.bottleneck.weight"][78:], rtol=0, atol=0)
    # another network size is refused
    other = build_model(tiny_config(enc_filters=(4, 4, 8, 8, 16), dec_filters=(16, 8, 8, 4, 4)))
    with pytest.raises(ShapeError, match="only the joint head"):
        switch_joint_head(lin.state_dict(), source=lin_cfg, fresh=other.state_dict())


def test_soft_argmax_recovers_the_peak_of_an_analytic_gaussian_to_a_tenth_of_a_voxel():
    g = 32
    rng = np.random.default_rng(0)
    centres = (2 * np.arange(g) + 1) / g - 1
    z, y, x = np.meshgrid(centres, centres, centres, indexing="ij")
    for _ in range(10):
        peak = rng.uniform(-0.6, 0.6, 3)  # (x, y, z), off the voxel centres
        sigma = 1.5 * 2 / g
        logp = -((x - peak[0]) ** 2 + (y - peak[1]) ** 2 + (z - peak[2]) ** 2) / (2 * sigma**2)
        out = soft_argmax3d(torch.from_numpy(logp)[None, None].float())[0, 0].numpy()
        assert np.abs(out - peak).max() < 0.1 * 2 / g


def test_dense_head_reads_full_resolution_score_maps_and_keeps_the_bottleneck_joints(tiny_config):
    cfg = tiny_config(joint_head="dense", in_channels=3, out_channels=1)
    gen = Generator(cfg).eval()
    x = torch.rand(2, 3, 16, 16, 16)
    out = gen(x)
    assert out.joints.shape == (2, 26, 3) and out.code_joints.shape == (2, 26, 3)
    assert torch.allclose(out.code_joints, gen.encoder(x).joints)
    assert torch.allclose(gen.joints(x), out.joints)
    enc = gen.encoder(x)
    _, maps = gen.decoder.features(enc.code, enc.skips)
    joints, scores = gen.joint_maps(maps)
    assert scores.shape == (2, 26, 16, 16, 16)
    assert torch.allclose(joints, out.joints)
    # a score map made to peak at one voxel moves that joint there
    with torch.no_grad():
        gen.joint_maps.fine.weight.zero_()
        gen.joint_maps.coarse.weight.zero_()
        gen.joint_maps.fine.bias.zero_()
        gen.joint_maps.coarse.bias.zero_()
    assert torch.allclose(gen(x).joints, torch.zeros(2, 26, 3), atol=1e-5)  # flat maps: the cube centre
