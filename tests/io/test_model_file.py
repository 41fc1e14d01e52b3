"""The model file's one layout: written, read back, refused when damaged, never executing code."""

from __future__ import annotations

import os
import pickle

import pytest
import torch

from semvol_cli.errors import ModelFileError, SemvolError, UsageError
from semvol_cli.io.model_file import (
    CHECKPOINT_KIND,
    FORMAT,
    MODEL_KIND,
    ModelFile,
    TrainingRecord,
    model_file_in,
    read_checkpoint,
    read_model_file,
    write_checkpoint,
    write_model_file,
)
from semvol_cli.joints import JOINT_NAMES
from semvol_cli.models import build_model, get_preset


def _model_file(**extra) -> ModelFile:
    config = get_preset("cpu").replace(grid=16)
    net = build_model(config, seed=3)
    record = TrainingRecord(phases_done=("encoder",), phase="gan", epoch=2, steps=40, frames_seen=320,
                            next_sample=80, cams=(2, 4), history=({"epoch": 1, "val_mpjpe_mm": 90.5},),
                            val_mpjpe_mm=90.5)
    return ModelFile(weights=net.state_dict(), config=config,
                     grid={"size_m": 2.2, "resolution": 16, "channel_names": ["occupancy"]}, pvh={"combine": "mean"},
                     training=record, extra=extra)


def test_a_model_file_reads_back_as_written(tmp_path):
    want = _model_file()
    write_model_file(tmp_path / "model.pt", want)
    got = read_model_file(tmp_path)  # a run folder: its model.pt
    assert got.config == want.config and got.training == want.training and got.joints == JOINT_NAMES
    assert dict(got.grid) == dict(want.grid) and dict(got.pvh) == dict(want.pvh) and got.format == FORMAT
    assert got.weights.keys() == want.weights.keys()
    assert all(torch.equal(got.weights[k], want.weights[k]) for k in want.weights)
    assert model_file_in(tmp_path) == tmp_path / "model.pt" and model_file_in(tmp_path / "x.pt") == tmp_path / "x.pt"


def test_a_checkpoint_keeps_what_resuming_needs_and_a_model_file_does_not(tmp_path):
    full = _model_file(optimizers={"g": {"lr": 1e-3}}, rng={"seed": 1}, options={"batch": 8}, packaged_from="run")
    write_checkpoint(tmp_path / "checkpoint.pt", full)
    write_model_file(tmp_path / "model.pt", full)
    ckpt = read_checkpoint(tmp_path / "checkpoint.pt", fix="start again")
    assert ckpt.extra["optimizers"] == {"g": {"lr": 1e-3}} and ckpt.extra["rng"] == {"seed": 1}
    model = read_model_file(tmp_path / "model.pt")
    assert set(model.extra) == {"packaged_from"}
    raw = torch.load(tmp_path / "model.pt", weights_only=True)
    assert raw["kind"] == MODEL_KIND and raw["format"] == FORMAT and raw["joints"] == list(JOINT_NAMES)
    with pytest.raises(ModelFileError, match="not a semvol training checkpoint"):
        read_checkpoint(tmp_path / "model.pt", fix="start again")
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["kind"] == CHECKPOINT_KIND


def test_a_file_written_before_the_joint_names_reads_as_the_contracts_joints(tmp_path):
    data = _model_file().to_dict()
    del data["joints"]
    data["format"] = 1
    torch.save(data, tmp_path / "old.pt")
    got = read_model_file(tmp_path / "old.pt")
    assert got.format == 1 and got.joints == JOINT_NAMES


@pytest.mark.parametrize(("change", "message"), [
    (lambda d: d.pop("config"), "no config"),
    (lambda d: d.update(format=FORMAT + 1), "upgrade semvol"),
    (lambda d: d.update(joints=list(JOINT_NAMES[::-1])), "not the contract's 26"),
    (lambda d: d.update(model={"w": [1.0, 2.0]}), "not a mapping of tensors"),
    (lambda d: d["config"].update(wings=2), "config, grid or training record cannot be read .*unknown keys wings"),
    (lambda d: d.update(grid=3), "config, grid or training record cannot be read"),
    (lambda d: d.update(epoch="two"), "config, grid or training record cannot be read"),
])
def test_incomplete_newer_or_foreign_files_are_refused_with_the_fix(tmp_path, change, message):
    data = _model_file().to_dict()
    change(data)
    torch.save(data, tmp_path / "m.pt")
    with pytest.raises(ModelFileError, match=message) as info:
        read_model_file(tmp_path / "m.pt")
    assert str(tmp_path / "m.pt") in str(info.value) and "\n" not in str(info.value)
    assert isinstance(info.value, SemvolError) and not isinstance(info.value, UsageError)  # not the caller's options


class _Payload:
    """Unpickling this runs ``os.system``: what a crafted model file would do."""

    def __init__(self, marker: str) -> None:
        self.marker = marker

    def __reduce__(self):
        return os.system, (f"touch {self.marker}",)


def test_a_model_file_holding_code_is_refused_without_running_it(tmp_path):
    marker = tmp_path / "ran"
    path = tmp_path / "evil.pt"
    with path.open("wb") as f:
        pickle.dump({"kind": MODEL_KIND, "model": _Payload(str(marker))}, f)
    with pytest.raises(ModelFileError, match="unreadable"):
        read_model_file(path)
    assert not marker.exists()
