"""Training options: the learning-rate schedule and refused values."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import zarr

from semvol_cli.errors import ConfigError, ModelFileError, StoreError
from semvol_cli.testing import one_line_error, run_cli
from semvol_cli.training.train import TrainOptions, train


@pytest.mark.parametrize("floor", [0.05, 0.0, 0.5, 1.0])
def test_cosine_falls_monotonically_from_one_to_the_floor(floor):
    opts = TrainOptions(lr_schedule="cosine", lr_floor=floor)
    assert opts.lr_factor(0.0) == pytest.approx(1.0)
    assert opts.lr_factor(1.0) == pytest.approx(floor)
    assert opts.lr_factor(0.5) == pytest.approx((1.0 + floor) / 2)
    assert opts.lr_factor(0.25) == pytest.approx(floor + (1 - floor) * (1 + math.cos(math.pi / 4)) / 2)
    values = np.array([opts.lr_factor(p) for p in np.linspace(0.0, 1.0, 101)])
    assert (np.diff(values) <= 1e-12).all() and values.min() >= floor - 1e-12 and values.max() <= 1 + 1e-12
    assert opts.lr_factor(-0.5) == pytest.approx(1.0) and opts.lr_factor(1.5) == pytest.approx(floor)


def test_the_default_is_cosine_and_constant_is_one_throughout():
    assert TrainOptions().lr_schedule == "cosine" and TrainOptions().lr_factor(1.0) < 1.0
    opts = TrainOptions(lr_schedule="constant")
    assert all(opts.lr_factor(p) == 1.0 for p in np.linspace(0.0, 1.0, 11))


def test_unknown_schedules_and_floors_are_refused():
    with pytest.raises(ConfigError, match="cosine or constant"):
        TrainOptions(lr_schedule="step")
    for floor in (-0.1, 1.5):
        with pytest.raises(ConfigError, match="lr_floor"):
            TrainOptions(lr_floor=floor)


def test_the_cli_refuses_an_unknown_schedule_in_one_line(tmp_path):
    res = run_cli("train", tmp_path, "-o", tmp_path / "run", "--lr-schedule", "linear")
    assert "--lr-schedule 'linear'" in one_line_error(res)
    assert not (tmp_path / "run").exists()


def test_training_sets_the_rate_of_the_schedule(pairs, tiny_model_config, tmp_path):
    lr = tiny_model_config.learning_rate
    for schedule, factor in (("cosine", 0.05 + 0.95 * (1 + math.cos(0.75 * math.pi)) / 2), ("constant", 1.0)):
        opts = TrainOptions(phases=("encoder",), epochs=(2, 0, 0), cams=(2,), batch_size=2, steps_per_epoch=2,
                            lr_schedule=schedule)
        train(pairs, tmp_path / schedule, config=tiny_model_config, options=opts)
        ckpt = torch.load(tmp_path / schedule / "checkpoint.pt", map_location="cpu", weights_only=True)
        # the last step is step 3 of 4: progress 3/4
        assert ckpt["optimizers"]["generator"]["param_groups"][0]["lr"] == pytest.approx(lr * factor)


def test_init_from_keeps_the_network_and_takes_this_runs_losses(pairs, tiny_model_config, tmp_path, caplog):
    from semvol_cli.models import PRESETS

    base = TrainOptions(phases=("encoder",), epochs=(1, 0, 0), cams=(2,), batch_size=2, steps_per_epoch=2)
    train(pairs, tmp_path / "a", config=tiny_model_config, options=base)
    # another network size (the cpu preset, 32³) with other loss weights: the sizes come from run a
    other = PRESETS["cpu"].replace(occupancy_weight=5.0, adv_weight=0.0, learning_rate=3e-4)
    opts = TrainOptions(phases=("gan",), epochs=(0, 1, 0), cams=(2,), batch_size=2, steps_per_epoch=2,
                        init_from=str(tmp_path / "a"), pairs_memory_gib=0.0)
    with caplog.at_level("INFO", logger="semvol_cli.training.pair_dataset"):
        res = train(pairs, tmp_path / "b", config=other, options=opts)
    assert "lazy" in caplog.text  # a zero budget reads the volumes per batch
    saved = torch.load(tmp_path / "b" / "model.pt", map_location="cpu", weights_only=True)["config"]
    assert (saved["grid"], saved["enc_filters"]) == (tiny_model_config.grid, list(tiny_model_config.enc_filters))
    assert (saved["occupancy_weight"], saved["adv_weight"], saved["learning_rate"]) == (5.0, 0.0, 3e-4)
    row = res.history[-1]
    assert row["phase"] == "gan" and 0.0 <= row["val_volume_iou"] <= 1.0 and row["val_volume_mse"] > 0
    with pytest.raises(ConfigError, match="pairs-memory"):
        TrainOptions(pairs_memory_gib=-1.0)


def test_init_from_can_switch_the_joint_head(pairs, tiny_model_config, tmp_path, caplog):
    from semvol_cli.pipeline.infer import load_trained

    base = TrainOptions(phases=("encoder",), epochs=(1, 0, 0), cams=(2,), batch_size=2, steps_per_epoch=2)
    train(pairs, tmp_path / "a", config=tiny_model_config, options=base)
    opts = TrainOptions(phases=("encoder",), epochs=(1, 0, 0), cams=(2,), batch_size=2, steps_per_epoch=1,
                        init_from=str(tmp_path / "a"), joint_head="soft_argmax")
    with caplog.at_level("INFO", logger="semvol_cli.training.train"):
        res = train(pairs, tmp_path / "b", config=tiny_model_config, options=opts)
    assert "the joint head is soft_argmax (the init model's: linear)" in caplog.text
    assert np.isfinite(res.history[-1]["val_mpjpe_mm"])
    a = torch.load(tmp_path / "a" / "model.pt", map_location="cpu", weights_only=True)
    b = torch.load(tmp_path / "b" / "model.pt", map_location="cpu", weights_only=True)
    assert b["config"]["joint_head"] == "soft_argmax" and a["config"]["joint_head"] == "linear"
    # the decoder was not trained in the encoder phase: it is run a's, unchanged
    dec = [k for k in a["model"] if k.startswith("generator.decoder.") and "num_batches" not in k]
    assert dec and all(torch.equal(a["model"][k], b["model"][k]) for k in dec)
    loaded = load_trained(tmp_path / "b", device="cpu")
    assert loaded.model.config.joint_head == "soft_argmax" and loaded.model.generator.encoder.heatmap is not None
    with pytest.raises(ConfigError, match="--joint-head 'mlp'"):
        TrainOptions(joint_head="mlp")


def test_the_cli_refuses_an_unknown_joint_head_in_one_line(tmp_path):
    res = run_cli("train", tmp_path, "-o", tmp_path / "run", "--joint-head", "mlp")
    assert "joint_head must be one of linear, soft_argmax" in one_line_error(res)
    assert not (tmp_path / "run").exists()


def test_init_from_a_missing_or_foreign_model_is_refused_before_any_run_is_written(pairs, tiny_model_config,
                                                                                   tmp_path):
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "model.pt").write_bytes(b"not a checkpoint")
    for init, message in ((tmp_path / "nothing", "no such model"), (junk, "is not a semvol model file")):
        opts = TrainOptions(phases=("encoder",), epochs=(1, 0, 0), cams=(2,), batch_size=2, steps_per_epoch=1,
                            init_from=str(init))
        with pytest.raises(ModelFileError, match=f"{init}.*{message}") as info:
            train(pairs, tmp_path / "run", config=tiny_model_config, options=opts)
        assert "--init-from" in str(info.value)
        assert not (tmp_path / "run" / "model.pt").exists()


def test_resume_from_a_damaged_checkpoint_is_refused_and_keeps_it(pairs, tiny_model_config, tmp_path):
    opts = TrainOptions(phases=("encoder",), epochs=(1, 0, 0), cams=(2,), batch_size=2, steps_per_epoch=1)
    train(pairs, tmp_path / "run", config=tiny_model_config, options=opts)
    ckpt = tmp_path / "run" / "checkpoint.pt"
    ckpt.write_bytes(ckpt.read_bytes()[:1000])
    damaged = ckpt.read_bytes()
    with pytest.raises(ModelFileError, match="checkpoint.pt is not a semvol training checkpoint.*--overwrite"):
        train(pairs, tmp_path / "run", config=tiny_model_config, options=opts, resume=True)
    assert ckpt.read_bytes() == damaged


def test_nonsense_options_are_refused_before_a_run_folder_is_made(tmp_path):
    for kwargs, message in (({"seed": -1}, "--seed -1"), ({"steps_per_epoch": 0}, "--steps-per-epoch 0"),
                            ({"steps_per_epoch": -1}, "--steps-per-epoch -1"),
                            ({"epochs": (0, 0, 0)}, "nothing to train"),
                            ({"phases": ("lstm",), "epochs": (3, 3, 0)}, "nothing to train")):
        with pytest.raises(ConfigError, match=message):
            TrainOptions(**kwargs)
    for args, message in ((("--seed", "-1"), "--seed -1"), (("--epochs", "0"), "nothing to train"),
                          (("--steps-per-epoch", "0"), "--steps-per-epoch 0")):
        out = one_line_error(run_cli("train", tmp_path, "-o", tmp_path / "run", *args))
        assert message in out
    assert not (tmp_path / "run").exists()


def test_model_json_of_the_wrong_types_is_one_line_naming_the_key(tmp_path):
    cases = (("[1, 2]", "give a JSON object"), ('{"enc_filters": "abc"}', "enc_filters must be a list of integers"),
             ('{"skips": "yes"}', "skips must be a list of integers"), ('{"enc_filters": [8, 1.5]}', "enc_filters"),
             ('{"joint_head": 3}', "joint_head must be a string"))
    for text, message in cases:
        path = tmp_path / "m.json"
        path.write_text(text)
        out = one_line_error(run_cli("train", tmp_path, "-o", tmp_path / "run", "--model-json", path))
        assert message in out, out


def test_an_output_or_pairs_folder_that_is_a_file_or_a_capture_is_refused(tmp_path):
    a_file = tmp_path / "joints.csv"
    a_file.write_text("mine")
    (tmp_path / "cap").mkdir()
    (tmp_path / "cap" / "calibration.toml").write_text("")
    for args, message in ((("-o", a_file), "is a file"), (("-o", a_file / "run"), "is a file"),
                          (("-o", tmp_path / "run", "--pairs", a_file), "is a file"),
                          (("-o", tmp_path / "cap"), "is a capture or dataset folder"),
                          (("-o", tmp_path / "run", "--pairs", tmp_path / "cap"), "--pairs")):
        out = one_line_error(run_cli("train", tmp_path, *args))
        assert message in out, out
    assert a_file.read_text() == "mine" and sorted(p.name for p in (tmp_path / "cap").iterdir()) == ["calibration.toml"]


def test_options_that_need_the_data_are_refused_before_the_run_is_written(pairs, tiny_model_config, tmp_path):
    base = {"phases": ("encoder",), "epochs": (1, 0, 0), "cams": (2,), "batch_size": 2, "steps_per_epoch": 1}
    with pytest.raises(ConfigError, match="--shift 8"):
        train(pairs, tmp_path / "a", config=tiny_model_config, options=TrainOptions(**base, shift_voxels=8))
    with pytest.raises(ConfigError, match="n_joints 5"):
        train(pairs, tmp_path / "a", config=tiny_model_config.replace(n_joints=5), options=TrainOptions(**base))
    assert not (tmp_path / "a").exists()
    # a run that failed before its first epoch does not block the same command
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "config.json").write_text("{}")
    res = train(pairs, tmp_path / "b", config=tiny_model_config, options=TrainOptions(**base))
    assert res.steps == 1 and (tmp_path / "b" / "model.pt").is_file()


def test_a_store_of_another_stage_in_the_pairs_folder_is_not_replaced(captures, pairs_config, tmp_path):
    from semvol_cli.training.pairs import build_pairs

    folder = tmp_path / "pairs"
    made = build_pairs(captures, folder, config=pairs_config).stores
    victim = made[0]
    block = zarr.open_group(str(victim), mode="r+")
    attrs = dict(block.attrs["semvol"])
    block.attrs["semvol"] = attrs | {"stage": "pvh"}
    with pytest.raises(StoreError, match="is not a finished pair store.*will not replace it"):
        build_pairs(captures, folder, config=pairs_config)
    assert dict(zarr.open_group(str(victim), mode="r").attrs["semvol"])["stage"] == "pvh"


def test_a_diverged_loss_stops_the_run_and_keeps_the_last_checkpoint(pairs, tiny_model_config, tmp_path,
                                                                      monkeypatch):
    import semvol_cli.training.train as train_module

    opts = TrainOptions(phases=("encoder",), epochs=(2, 0, 0), cams=(2,), batch_size=2, steps_per_epoch=1)
    real, calls = train_module._step, []

    def nan_in_epoch_2(*args, **kwargs):
        calls.append(1)
        out = real(*args, **kwargs)
        return out | {"loss": float("nan")} if len(calls) > 1 else out

    monkeypatch.setattr(train_module, "_step", nan_in_epoch_2)
    with pytest.raises(ConfigError, match="diverged in encoder epoch 2.*keeps its last checkpoint"):
        train(pairs, tmp_path / "run", config=tiny_model_config, options=opts)
    ckpt = torch.load(tmp_path / "run" / "checkpoint.pt", map_location="cpu", weights_only=True)
    assert ckpt["epoch"] == 1 and all(np.isfinite(r["train_loss"]) for r in ckpt["history"])


def test_a_resumed_finished_run_trains_nothing_and_says_so(pairs, tiny_model_config, tmp_path, caplog):
    opts = TrainOptions(phases=("encoder",), epochs=(1, 0, 0), cams=(2,), batch_size=2, steps_per_epoch=1)
    first = train(pairs, tmp_path / "run", config=tiny_model_config, options=opts)
    assert first.new_steps == first.steps == 1
    with caplog.at_level("WARNING", logger="semvol_cli.training.train"):
        again = train(pairs, tmp_path / "run", config=tiny_model_config.replace(latent=7), options=opts, resume=True)
    assert again.new_steps == 0 and again.steps == 1
    assert "keeps its own model config" in caplog.text and "latent 7" in caplog.text
    out = one_line_error(run_cli("train", tmp_path, "-o", tmp_path / "run", "--resume", "--overwrite"))
    assert "--resume" in out and "--overwrite" in out


def test_camera_counts_and_the_run_folder_are_checked(tmp_path, monkeypatch):
    for cams in ("2,,4", "2,2", "two"):
        out = one_line_error(run_cli("train", tmp_path, "-o", tmp_path / "run", "--cams", cams))
        assert "--cams" in out
    monkeypatch.chdir(tmp_path)
    out = one_line_error(run_cli("train", tmp_path, "-o", ""))
    assert "current folder" in out
