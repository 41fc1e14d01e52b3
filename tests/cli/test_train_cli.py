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


class _Shout:
    """A pickled object whose loading would run code (``weights_only=True`` refuses it)."""

    def __reduce__(self):
        import os

        return (os.system, ("touch RAN",))


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    from semvol_cli.synth.example import write_example_capture

    return write_example_capture(tmp_path_factory.mktemp("cap") / "capture", n_cameras=3, n_frames=2,
                                 size=(128, 72), seed=3)


def test_init_from_is_checked_before_any_pair_is_built_and_leaves_nothing(capture, tmp_path, monkeypatch):
    import torch

    from semvol_cli.models import get_preset
    from semvol_cli.pipeline.infer import DEFAULT_MODEL
    from semvol_cli.testing import one_line_error

    monkeypatch.chdir(tmp_path)
    bad = {"missing": tmp_path / "none.pt", "not torch": tmp_path / "text.pt", "a pickle": tmp_path / "evil.pt",
           "another grid": tmp_path / "grid48.pt"}
    bad["not torch"].write_text("not a model")
    torch.save({"kind": "semvol-volumetric-model", "model": _Shout()}, bad["a pickle"])
    data = torch.load(DEFAULT_MODEL, weights_only=True)
    data["config"] = get_preset("cpu").replace(grid=48).to_dict()
    torch.save(data, bad["another grid"])
    foreign = "is not a semvol model file"
    want = {"missing": "no such model", "not torch": foreign, "a pickle": foreign,
            "another grid": "its network reads 48³ grids but this run's are 32³"}
    for case, path in bad.items():
        run = tmp_path / f"run_{case.replace(' ', '_')}"
        msg = one_line_error(run_cli("train", capture, "--init-from", path, "-o", run, "--epochs", "1"))
        assert str(path) in msg and "--init-from" in msg and want[case] in msg, (case, msg)
        assert not run.exists() and not (tmp_path / "RAN").exists(), case  # no pairs, no run folder, no code run
    for case in ("missing", "a pickle"):
        msg = one_line_error(run_cli("train", "--stream", "--init-from", bad[case], "-o", tmp_path / "srun"))
        assert str(bad[case]) in msg and not (tmp_path / "srun").exists(), (case, msg)


def test_stream_json_is_read_checked_and_laid_over_a_resumed_run(tmp_path):
    import json

    from semvol_cli.cli.train_stream import stream_config
    from semvol_cli.training.stream import StreamConfig

    bad = tmp_path / "bad.json"
    bad.write_text("{cams: 2")
    r = run_cli("train", "--stream", "-o", tmp_path / "run", "--stream-json", bad)
    assert r.exit_code == 1 and "bad.json" in r.output and "not a readable JSON" in r.output, r.output
    bad.write_text(json.dumps({"camz": [2]}))
    r = run_cli("train", "--stream", "-o", tmp_path / "run", "--stream-json", bad)
    assert r.exit_code == 1 and "camz" in r.output, r.output
    assert not (tmp_path / "run").exists()
    run = tmp_path / "run"
    run.mkdir()
    recorded = StreamConfig(cams=(2, 2, 4), leg_swap=0.3)
    (run / "config.json").write_text(json.dumps({"stream": recorded.describe()}))
    assert stream_config(run, None) == recorded  # a resumed run keeps its stream
    over = tmp_path / "over.json"
    over.write_text(json.dumps({"leg_swap": 0.05}))
    assert stream_config(run, over) == StreamConfig(cams=(2, 2, 4), leg_swap=0.05)
    assert stream_config(None, over) == StreamConfig(leg_swap=0.05)
