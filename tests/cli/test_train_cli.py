"""`semvol train`'s choice of semantic channels: the default for a new run, the run's own on --resume."""

from __future__ import annotations

import json

import pytest

from semvol_cli.errors import ConfigError
from semvol_cli.testing import run_cli
from semvol_cli.training.train_request import DEFAULT_TRAIN_SEMANTIC, run_semantic


def _run(tmp_path, pvh):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"model": {}, "pvh": pvh}))
    return run


def test_a_new_run_gets_the_measured_default(tmp_path):
    assert DEFAULT_TRAIN_SEMANTIC == "parts"
    assert run_semantic(tmp_path / "new", False, None, None) == ("parts", None, None)
    # --resume of a folder with no run yet starts a new one
    assert run_semantic(tmp_path / "new", True, None, None) == ("parts", None, None)


def test_a_resumed_run_keeps_its_own_channels_and_labeller(tmp_path):
    run = _run(tmp_path, {"semantic": {"form": "dual", "combine": "product"}, "labels": {"detector": "truth"}})
    assert run_semantic(run, True, None, None) == ("dual", "product", "truth")
    # without --resume the folder's config is not read (the run is replaced or refused later)
    assert run_semantic(run, False, None, None)[0] == DEFAULT_TRAIN_SEMANTIC


def test_an_occupancy_run_resumes_as_occupancy(tmp_path):
    # older runs record no semantic block: occupancy only
    assert run_semantic(_run(tmp_path, {}), True, None, None) == ("none", None, None)


def test_an_unreadable_run_config_is_one_clear_error(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text("{not json")
    with pytest.raises(ConfigError, match="config.json.*--semantic"):
        run_semantic(run, True, None, None)


def test_a_recorded_unknown_form_is_one_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="config.json.*--semantic"):
        run_semantic(_run(tmp_path, {"semantic": {"form": "both"}}), True, None, None)


def test_stream_training_refuses_data_and_a_resume_without_a_run(tmp_path):
    r = run_cli("train", tmp_path, "--stream", "-o", tmp_path / "run")
    assert r.exit_code == 1 and "--stream makes its own samples" in r.output
    r = run_cli("train", "--stream", "-o", tmp_path / "run", "--resume")
    assert r.exit_code == 1 and "no checkpoint.pt" in r.output, r.output
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "checkpoint.pt").write_bytes(b"x")
    r = run_cli("train", "--stream", "-o", tmp_path / "old")
    assert r.exit_code == 1 and "--resume" in r.output and "--overwrite" in r.output
