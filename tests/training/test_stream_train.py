"""Streamed training: a tiny model overfits a tiny streamed set; a stopped run resumes to the same weights."""

from __future__ import annotations

from pathlib import Path

import torch

from semvol_cli.io.torch_files import read_torch_file
from semvol_cli.models import ModelConfig
from semvol_cli.pipeline.infer import load_trained, model_reads_keypoints
from semvol_cli.training.stream import StreamConfig
from semvol_cli.training.stream_train import StreamTrainOptions, default_stream_model, train_streamed

MOTION = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "motion"
TINY = ModelConfig(grid=16, enc_filters=(4, 4, 8, 8, 8), dec_filters=(8, 8, 8, 4, 4), latent=8, lstm_hidden=16,
                   disc_filters=(4, 8, 8), learning_rate=3e-3, batch_size=4)
STREAM = StreamConfig(grid=16, window=3, cams=(2,))


def _options(**kw) -> StreamTrainOptions:
    base = dict(mocap=(MOTION,), max_minutes=5, windows=2, workers=0, validate_every=1000, val_windows=2)
    return StreamTrainOptions(**base | kw)


def test_a_tiny_model_overfits_a_tiny_streamed_set(tmp_path):
    cfg = default_stream_model(TINY, STREAM)
    res = train_streamed(tmp_path / "run", config=cfg, stream=STREAM,
                         options=_options(cycle=2, windows=1, max_steps=160, validate_every=20))
    joints = [r["train_joints"] for r in res.history]
    assert res.steps == 160 and len(joints) == 8
    assert joints[-1] < 0.2 * joints[0]
    model = read_torch_file(tmp_path / "run" / "model.pt", kinds=("semvol-volumetric-model",), what="model", fix="")
    assert model["phase"] == "stream" and model["frames_seen"] == 160 * 3


def test_a_stopped_run_resumes_to_the_same_weights_and_curve(tmp_path):
    cfg = default_stream_model(TINY, STREAM)
    straight = train_streamed(tmp_path / "a", config=cfg, stream=STREAM, options=_options(max_steps=4,
                                                                                          validate_every=2))
    train_streamed(tmp_path / "b", config=cfg, stream=STREAM, options=_options(max_steps=2, validate_every=2))
    resumed = train_streamed(tmp_path / "b", config=cfg, stream=STREAM, options=_options(max_steps=2, validate_every=2),
                             resume=True)
    assert resumed.frames_seen == straight.frames_seen == 4 * 2 * 3
    a = torch.load(tmp_path / "a" / "model.pt", weights_only=True)["model"]
    b = torch.load(tmp_path / "b" / "model.pt", weights_only=True)["model"]
    for k in a:
        torch.testing.assert_close(a[k], b[k], rtol=0, atol=1e-6, msg=k)
    for ra, rb in zip(straight.history, resumed.history, strict=True):
        assert abs(ra["train_loss"] - rb["train_loss"]) < 1e-4 * max(1.0, abs(ra["train_loss"]))


def test_the_model_file_says_its_channels_come_from_keypoints(tmp_path):
    cfg = default_stream_model(TINY, STREAM)
    train_streamed(tmp_path / "run", config=cfg, stream=STREAM, options=_options(max_steps=1))
    loaded = load_trained(tmp_path / "run")
    assert model_reads_keypoints(loaded)
    assert loaded.model.config.joint_head == "dense" and loaded.model.config.out_channels == 1
    assert list(loaded.grid["channel_names"])[0] == "occupancy" and len(loaded.grid["channel_names"]) == 11


def test_init_from_a_streamed_model_continues_its_schedule_and_stream(tmp_path):
    cfg = default_stream_model(TINY, STREAM)
    train_streamed(tmp_path / "a", config=cfg, stream=STREAM, options=_options(max_steps=2))
    first = torch.load(tmp_path / "a" / "model.pt", weights_only=True)
    assert first["next_sample"] == 2 * 2 and first["frames_seen"] == 2 * 2 * 3
    res = train_streamed(tmp_path / "b", config=cfg, stream=STREAM,
                         options=_options(max_steps=1, init_from=tmp_path / "a" / "model.pt"))
    assert res.frames_seen == 3 * 2 * 3
    assert torch.load(tmp_path / "b" / "model.pt", weights_only=True)["next_sample"] == 3 * 2


def test_a_run_resumed_with_another_stream_records_it_for_the_next_resume(tmp_path):
    import json
    from dataclasses import replace

    from semvol_cli.cli.train_stream import stream_config

    cfg = default_stream_model(TINY, STREAM)
    train_streamed(tmp_path / "r", config=cfg, stream=STREAM, options=_options(max_steps=1))
    assert stream_config(tmp_path / "r", None) == STREAM
    harsher = replace(STREAM, leg_swap=0.5, matte=replace(STREAM.matte, camouflage=0.9))
    res = train_streamed(tmp_path / "r", config=cfg, stream=harsher, options=_options(max_steps=1), resume=True)
    assert res.steps == 1 and res.frames_seen == 2 * 2 * 3
    assert stream_config(tmp_path / "r", None) == harsher
    assert json.loads((tmp_path / "r" / "config.json").read_text())["model"] == cfg.to_dict()
    model = torch.load(tmp_path / "r" / "model.pt", weights_only=True)
    assert model["stream"]["matte"]["camouflage"] == 0.9 and model["stream"]["leg_swap"] == 0.5
