"""``semvol batch`` on a 2-worker Dask LocalCluster: two tiny takes give the results of running them
one by one, a second batch skips them (verified complete), a failing take is reported while the
other succeeds, and a worker killed mid-take costs only its task, which is run again."""

from __future__ import annotations

import csv
import os
import shutil
import signal
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.io.session import discover_takes
from semvol_cli.io.stores import open_store
from semvol_cli.pipeline import batch as batch_mod
from semvol_cli.pipeline.batch import CACHED, DONE, FAILED, BatchConfig, run_batch, run_take
from semvol_cli.pipeline.infer import DEFAULT_MODEL

distributed = pytest.importorskip("distributed")

CONFIG = BatchConfig(cams=2, device="cpu")


@pytest.fixture(scope="module")
def session(captures, tmp_path_factory) -> Path:
    """Two tiny takes (4 cameras, 160 x 90, 6 frames) and a broken one, in one session folder."""
    if not DEFAULT_MODEL.is_file():
        pytest.skip("no packaged default model")
    root = tmp_path_factory.mktemp("session")
    for name, cap in zip(("take_a", "take_b"), captures, strict=True):
        shutil.copytree(cap, root / "good" / name)
    bad = root / "bad" / "take_c" / "images" / "cam_01"
    bad.mkdir(parents=True)
    (bad / "0000.png").write_bytes(b"not a png")
    return root


@pytest.fixture(scope="module")
def client():
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as c, \
            distributed.Client(c) as cl:
        yield cl


@pytest.fixture(scope="module")
def serial(session, tmp_path_factory) -> Path:
    """The two good takes run one by one in this process."""
    out = tmp_path_factory.mktemp("serial")
    for take in discover_takes(session / "good"):
        assert run_take(take, out, CONFIG).status == DONE
    return out


def _same_results(a: Path, b: Path) -> None:
    ga, gb = open_store(a, stage="result"), open_store(b, stage="result")
    for key in ("joints", "joints_raw", "joints_lstm", "origin", "present", "frame_index", "volume"):
        np.testing.assert_array_equal(np.asarray(ga[key][:]), np.asarray(gb[key][:]), err_msg=key)


def test_two_takes_on_two_workers_equal_the_takes_run_one_by_one(session, client, serial, tmp_path):
    summary = run_batch(session / "good", tmp_path, config=CONFIG, client=client)
    assert [(r.take, r.status, r.frames) for r in summary.results] == [("take_a", DONE, 6), ("take_b", DONE, 6)]
    for name in ("take_a", "take_b"):
        _same_results(tmp_path / name / "result.zarr", serial / name / "result.zarr")
    rows = list(csv.DictReader((tmp_path / "summary.csv").read_text().splitlines()))
    assert [r["take"] for r in rows] == ["take_a", "take_b"] and all(float(r["frames_per_s"]) > 0 for r in rows)
    assert "| take_a | done | 6 | " in (tmp_path / "summary.md").read_text()

    # resumed: nothing to do, no cluster started, in seconds
    def no_cluster(**kwargs):
        raise AssertionError("a cluster was started although every take is finished")

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(batch_mod, "batch_client", no_cluster)
        start = time.perf_counter()
        again = run_batch(session / "good", tmp_path, config=CONFIG)
        assert time.perf_counter() - start < 10
    assert [r.status for r in again.results] == [CACHED, CACHED]
    assert [r.frames for r in again.results] == [6, 6]

    # a take whose result lost a chunk file is not finished: only it runs again
    chunk = next(p for p in (tmp_path / "take_b" / "result.zarr" / "joints").iterdir() if p.name != "zarr.json")
    chunk.unlink()
    third = run_batch(session / "good", tmp_path, config=CONFIG, client=client)
    assert [r.status for r in third.results] == [CACHED, DONE]
    _same_results(tmp_path / "take_b" / "result.zarr", serial / "take_b" / "result.zarr")


def test_a_failing_take_is_reported_and_the_others_finish(session, client, tmp_path):
    summary = run_batch(session, tmp_path, config=CONFIG, client=client)
    status = {r.take: r for r in summary.results}
    assert status["good/take_a"].status == DONE and status["good/take_b"].status == DONE
    bad = status["bad/take_c"]
    assert bad.status == FAILED and bad.error and "\n" not in bad.error
    rows = {r["take"]: r for r in csv.DictReader((tmp_path / "summary.csv").read_text().splitlines())}
    assert rows["bad/take_c"]["status"] == FAILED and rows["bad/take_c"]["error"] == bad.error
    assert summary.counts == {DONE: 2, CACHED: 0, FAILED: 1, "not run": 0}


def test_a_worker_killed_mid_take_costs_only_its_task(session, client, serial, tmp_path):
    pids = client.run(os.getpid)
    killed, failures = [], []

    def kill_a_busy_worker():
        # the worker is killed once its take has begun writing and not yet finished (its folder exists, its
        # record does not): a take of a tenth of a second is still caught, and none is killed once done
        try:
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline and not killed:
                for addr, keys in client.processing().items():
                    names = [str(key).rsplit("-", 1)[-1] for key in keys]
                    if any((tmp_path / n).is_dir() and not (tmp_path / n / batch_mod.RECORD).exists() for n in names):
                        os.kill(pids[addr], signal.SIGKILL)
                        killed.append(addr)
                        break
                time.sleep(0.005)
        except Exception as exc:  # noqa: BLE001 - reported by the test, never left to a later one
            failures.append(exc)

    thread = threading.Thread(target=kill_a_busy_worker, daemon=True)
    thread.start()
    summary = run_batch(session / "good", tmp_path, config=CONFIG, client=client)
    thread.join(timeout=5)
    assert not failures, failures
    assert killed, "no worker was busy to kill"
    assert [r.status for r in summary.results] == [DONE, DONE]
    for name in ("take_a", "take_b"):
        _same_results(tmp_path / name / "result.zarr", serial / name / "result.zarr")


def test_a_failed_takes_error_names_the_options_as_the_cli_does(tmp_path, monkeypatch):
    from semvol_cli.errors import ParameterError
    from semvol_cli.io.session import Take

    def refuse(request, progress):
        if request.output.parent.name == "param":
            raise ParameterError("level=1.5: the iso-level of a probability; give a number in (0, 1)", "level")
        raise ValueError("level=2 is a bug's message\nsecond line")

    monkeypatch.setattr(batch_mod, "run_infer", refuse)
    said = run_take(Take(name="param", path=tmp_path / "param"), tmp_path / "out", CONFIG)
    assert said.status == FAILED
    assert said.error == "--level 1.5: the iso-level of a probability; give a number in (0, 1)"
    bug = run_take(Take(name="bug", path=tmp_path / "bug"), tmp_path / "out", CONFIG)
    assert bug.status == FAILED and bug.error == "ValueError: level=2 is a bug's message"  # not the user's option
