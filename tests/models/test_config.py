"""ModelConfig validation, presets and (de)serialisation."""

from __future__ import annotations

import json

import pytest

from semvol_cli.errors import ConfigError
from semvol_cli.models import PRESETS, TRAINING_FIELDS, ModelConfig, get_preset


def test_paper_preset_is_the_papers_network():
    p = PRESETS["paper"]
    assert p.enc_filters == (64, 64, 128, 128, 256)
    assert p.dec_filters == (256, 128, 128, 64, 64)
    assert p.enc_kernels == p.dec_kernels == (3, 3, 3, 3, 3)
    assert p.skips == (0, 1, 0, 1, 0)
    assert (p.latent, p.n_joints, p.joint_dim, p.code_dim) == (200, 26, 78, 278)
    assert (p.lstm_layers, p.lstm_hidden, p.window) == (2, 1024, 5)
    assert len(p.disc_filters) == 3
    assert p.lambda_ == 1e-3 and p.lambda_on == "joints"
    assert p.grid == 32 and p.bottleneck_grid == 4 and p.bottleneck_features == 256 * 64


def test_cpu_preset_is_narrower_with_the_same_topology():
    c, p = PRESETS["cpu"], PRESETS["paper"]
    assert all(a < b for a, b in zip(c.enc_filters, p.enc_filters, strict=True))
    assert (c.skips, c.strides, c.grid) == (p.skips, p.strides, p.grid)
    assert c.latent == 64 and c.lstm_hidden == 128


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_round_trip_through_json(name):
    cfg = PRESETS[name]
    back = ModelConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert back == cfg
    assert isinstance(back.enc_filters, tuple)


def test_from_dict_takes_defaults_and_lists():
    cfg = ModelConfig.from_dict({"grid": 64, "enc_filters": [8, 8, 16, 16, 32], "dec_filters": [32, 16, 16, 8, 8]})
    assert cfg.grid == 64 and cfg.enc_filters == (8, 8, 16, 16, 32) and cfg.latent == 200
    assert cfg.bottleneck_grid == 8


@pytest.mark.parametrize("bad, message", [
    ({"dec_filters": (256, 128, 128, 64)}, "dec_filters has 4 entries"),
    ({"dec_filters": (256, 128, 128, 32, 64)}, "skip at encoder layer 1"),
    ({"grid": 36}, "not divisible"),
    ({"strides": (1, 3, 1, 2, 2)}, "strides must be 1 or 2"),
    ({"skips": (0, 2, 0, 1, 0)}, "skips must be 0 or 1"),
    ({"enc_kernels": (3, 4, 3, 3, 3)}, "odd"),
    ({"latent": -1}, "latent"),
    ({"lambda_on": "both"}, "lambda_on"),
    ({"lambda_": -1.0}, "lambda_"),
    ({"joint_loss_scale": 0.0}, "joint_loss_scale"),
    ({"occupancy_weight": -1.0}, "occupancy_weight"),
    ({"volume_loss": "l1"}, "volume_loss"),
    ({"occupancy_weight": float("nan")}, "occupancy_weight"),
    ({"in_channels": 0}, "in_channels"),
    ({"grid": 4, "strides": (1, 1, 1, 1, 1)}, "too small"),
    ({"enc_filters": ()}, "at least one"),
])  # fmt: skip
def test_bad_configs_raise_config_error(bad, message):
    with pytest.raises(ConfigError, match=message):
        PRESETS["paper"].replace(**bad)


def test_from_dict_rejects_unknown_keys_and_bad_types():
    with pytest.raises(ConfigError, match="unknown keys lattent"):
        ModelConfig.from_dict({"lattent": 3})
    with pytest.raises(ConfigError, match="integer"):
        ModelConfig.from_dict({"grid": 32.5})
    with pytest.raises(ConfigError, match="list of integers"):
        ModelConfig.from_dict({"enc_filters": 5})


def test_unknown_preset_lists_the_valid_ones():
    with pytest.raises(ConfigError, match="cpu, paper|paper, cpu"):
        get_preset("gpu")


def test_config_is_frozen_and_keyword_only():
    with pytest.raises(TypeError):
        ModelConfig(1)  # type: ignore[misc]
    with pytest.raises(AttributeError):
        PRESETS["cpu"].grid = 16  # type: ignore[misc]


def test_training_fields_come_from_the_other_config_and_sizes_stay():
    net = PRESETS["cpu"].replace(in_channels=11, out_channels=11)
    other = PRESETS["paper"].replace(occupancy_weight=11.0, adv_weight=0.0, learning_rate=3e-4, lambda_=2e-3)
    cfg = net.with_training_fields_of(other)
    assert (cfg.enc_filters, cfg.in_channels, cfg.latent) == (net.enc_filters, 11, net.latent)
    assert all(getattr(cfg, k) == getattr(other, k) for k in TRAINING_FIELDS)
    assert (cfg.occupancy_weight, cfg.adv_weight, cfg.learning_rate) == (11.0, 0.0, 3e-4)
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg


def test_the_example_parts_loss_file_is_a_valid_override():
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "examples" / "parts_loss.json"
    cfg = ModelConfig.from_dict(PRESETS["cpu"].to_dict() | json.loads(path.read_text()))
    assert (cfg.volume_loss, cfg.occupancy_weight) == ("bce", 11.0)
    assert cfg.enc_filters == PRESETS["cpu"].enc_filters  # the loss only: the network is the preset's


def test_joint_head_values_and_the_map_it_needs():
    from semvol_cli.models import PRESETS, ModelConfig

    assert ModelConfig().joint_head == "linear"
    assert ModelConfig.from_dict(PRESETS["cpu"].to_dict()).joint_head == "linear"  # old files load
    cfg = ModelConfig.from_dict(PRESETS["cpu"].to_dict() | {"joint_head": "soft_argmax"})
    assert cfg.joint_head == "soft_argmax" and cfg.heatmap_layer == 3
    with pytest.raises(ConfigError, match="joint_head must be one of linear, soft_argmax"):
        ModelConfig(joint_head="mlp")
    # a 16³ grid downsampled at every layer has no 8³ map after the first
    assert ModelConfig(grid=32, strides=(2, 2, 2, 2, 2)).heatmap_layer == 1
    with pytest.raises(ConfigError, match="needs an encoder map of at least 8"):
        ModelConfig(grid=8, strides=(2, 1, 1, 1, 1), joint_head="soft_argmax")
