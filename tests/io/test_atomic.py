"""Outputs written beside their target and moved into place only when complete."""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest

from semvol_cli.errors import OutputLockedError
from semvol_cli.io.atomic import atomic_dir, partial_dir, replace_dir
from semvol_cli.io.stores import create_store


def test_a_stale_partial_folder_is_replaced_by_an_empty_one(tmp_path, caplog):
    dest = tmp_path / "out"
    stale = tmp_path / ".out.partial"
    stale.mkdir()
    (stale / "half.json").write_text("{")
    with caplog.at_level("WARNING", logger="semvol_cli.io.atomic"):
        tmp = partial_dir(dest)
    assert tmp == stale and tmp.is_dir() and not any(tmp.iterdir())
    assert "left by an interrupted run" in caplog.text
    assert not dest.exists()


def test_replace_dir_swaps_in_the_finished_output_and_drops_the_old_one(tmp_path):
    dest = tmp_path / "out"
    dest.mkdir()
    (dest / "old.txt").write_text("old")
    tmp = partial_dir(dest)
    (tmp / "new.txt").write_text("new")
    replace_dir(tmp, dest)
    assert sorted(p.name for p in dest.iterdir()) == ["new.txt"]
    assert not tmp.exists() and not (tmp_path / ".out.old").exists()


_HOLDER = """
import sys, time
from pathlib import Path
from semvol_cli.io.stores import create_store
out, ready = Path(sys.argv[1]), Path(sys.argv[2])
with create_store(out, stage="pvh", overwrite=False, attrs={}) as g:
    ready.write_text("writing")
    while ready.exists():
        time.sleep(0.02)
"""


@contextmanager
def writing(out):
    """A subprocess writing the store ``out`` (holding its lock) for as long as the block runs."""
    ready = out.with_name("ready")
    first = subprocess.Popen([sys.executable, "-c", _HOLDER, str(out), str(ready)])
    try:
        deadline = time.monotonic() + 60
        while not ready.exists():
            assert first.poll() is None and time.monotonic() < deadline, "the first writer did not start"
            time.sleep(0.02)
        yield first
    finally:
        ready.unlink(missing_ok=True)
        assert first.wait(timeout=60) == 0


def test_a_second_writer_of_the_same_output_stops_at_once(tmp_path):
    out = tmp_path / "pvh.zarr"
    with writing(out) as first:
        with pytest.raises(OutputLockedError, match=rf"pvh.zarr is being written by pid {first.pid}; wait for it"):
            with create_store(out, stage="pvh", overwrite=False, attrs={}):
                pass
        assert (tmp_path / ".pvh.zarr.partial").is_dir()  # the first writer's work was left alone
    assert (out / "zarr.json").is_file() and not (tmp_path / ".pvh.zarr.lock").exists()


def test_a_lock_whose_writer_has_not_yet_recorded_its_pid_is_not_taken_over(tmp_path):
    out = tmp_path / "pvh.zarr"
    with writing(out):
        (tmp_path / ".pvh.zarr.lock").write_text("")  # as just after its creation, before the pid is written
        with pytest.raises(OutputLockedError, match=r"pvh.zarr is being written by another process \(its pid not "
                                                    r"yet recorded\)"):
            with create_store(out, stage="pvh", overwrite=False, attrs={}):
                pass
        assert (tmp_path / ".pvh.zarr.partial").is_dir()


def test_a_lock_of_a_process_that_no_longer_runs_is_taken_over(tmp_path, caplog):
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    (tmp_path / ".out.lock").write_text(f"{gone.pid}\n")
    with caplog.at_level("WARNING", logger="semvol_cli.io.atomic"), atomic_dir(tmp_path / "out") as tmp:
        assert (tmp_path / ".out.lock").read_text().strip() != str(gone.pid)
        (tmp / "a.txt").write_text("a")
    assert f"taking over the lock of pid {gone.pid}, which no longer runs" in caplog.text
    assert (tmp_path / "out" / "a.txt").is_file() and not (tmp_path / ".out.lock").exists()


_RACER = """
import json, sys, time
from pathlib import Path
import zarr  # imported, as by a stage that has read its inputs
from semvol_cli.errors import OutputLockedError
from semvol_cli.io.stores import create_store
out, go = Path(sys.argv[1]), Path(sys.argv[2])
while not go.exists():
    time.sleep(0.001)
t0 = time.monotonic()
try:
    with create_store(out, stage="pvh", overwrite=True, attrs={}) as g:
        g.create_array("present", shape=(4,), dtype="bool")[:] = True
        time.sleep(2.0)  # still writing when the others try
    print(json.dumps({"ok": True, "s": time.monotonic() - t0}))
except OutputLockedError as exc:
    print(json.dumps({"ok": False, "s": time.monotonic() - t0, "error": str(exc)}))
"""


def test_four_writers_started_at_once_one_succeeds_the_others_fail_at_once(tmp_path):
    import json

    out, go = tmp_path / "pvh.zarr", tmp_path / "go"
    procs = [subprocess.Popen([sys.executable, "-c", _RACER, str(out), str(go)], stdout=subprocess.PIPE, text=True)
             for _ in range(4)]
    time.sleep(1.5)  # let them import semvol and wait for the start
    go.write_text("go")
    results = [json.loads(p.communicate(timeout=60)[0]) for p in procs]
    assert all(p.returncode == 0 for p in procs)
    won = [r for r in results if r["ok"]]
    lost = [r for r in results if not r["ok"]]
    assert len(won) == 1 and len(lost) == 3, results
    # a loser that tries in the instant before the winner has recorded its pid is told "another process"
    assert all(r["s"] < 1.0 and "pvh.zarr is being written by " in r["error"] for r in lost), lost
    assert (out / "zarr.json").is_file() and not list(tmp_path.glob(".pvh.zarr.*"))


_KILLED = """
import sys, time
import numpy as np
import zarr
from pathlib import Path
from semvol_cli.io.stores import create_store
out = Path(sys.argv[1])
print("ready", flush=True)
with create_store(out, stage="pvh", overwrite=True, attrs={"cameras": ["a"]}) as g:
    g.create_array("frame_index", shape=(8,), chunks=(8,), dtype="int64")[:] = np.arange(8)
    g.create_array("origin", shape=(8, 3), chunks=(1, 3), dtype="float64")[:] = 1.0
    p = g.create_array("present", shape=(8,), chunks=(1,), dtype="bool")
    for t in range(8):
        p[t] = True
        time.sleep(0.01)
"""


def kill_writer_at_random(out, rng) -> None:
    """Start a writer of the store ``out`` and kill it (SIGKILL) at a random point of its writing."""
    proc = subprocess.Popen([sys.executable, "-c", _KILLED, str(out)], stdout=subprocess.PIPE, text=True)
    with proc.stdout:
        assert proc.stdout.readline().strip() == "ready"
        time.sleep(float(rng.uniform(0.0, 0.3)))  # the writing takes about 0.1-0.3 s
        proc.kill()
        proc.wait()


def test_a_writer_killed_at_random_points_never_leaves_a_store_that_opens_as_complete(tmp_path):
    import numpy as np

    from semvol_cli.errors import StoreError, StoreNotFoundError
    from semvol_cli.io.stores import open_store

    out = tmp_path / "pvh.zarr"
    rng = np.random.default_rng(0)
    for _ in range(5):  # each writer takes over the lock and partial store the one before left
        shutil.rmtree(out, ignore_errors=True)
        kill_writer_at_random(out, rng)
        try:
            g = open_store(out, stage="pvh")
        except (StoreError, StoreNotFoundError):
            pass  # killed before it finished: nothing complete-looking is left
        else:  # killed after the rename: the store is whole
            assert g["present"][:].all() and (g["origin"][:] == 1.0).all()
    done = subprocess.run([sys.executable, "-c", _KILLED, str(out)], timeout=60, stdout=subprocess.DEVNULL)
    assert done.returncode == 0
    assert open_store(out, stage="pvh")["present"][:].all()
    assert not list(tmp_path.glob(".pvh.zarr.*"))


_WORKER = """
import sys, time
from pathlib import Path
from semvol_cli.io.atomic import output_lock, work_dir
out = Path(sys.argv[1])
with output_lock(out), work_dir(out) as tmp:
    (tmp / "mattes.zarr").mkdir()
    print(tmp, flush=True)
    time.sleep(60)
"""


def test_work_folders_of_killed_runs_are_removed_by_the_next_run_but_never_a_live_runs(tmp_path, caplog):
    from semvol_cli.io.atomic import remove_stale_work, work_dir

    out = tmp_path / "r.zarr"
    killed = subprocess.Popen([sys.executable, "-c", _WORKER, str(out)], stdout=subprocess.PIPE, text=True)
    left = Path(killed.stdout.readline().strip())
    killed.kill()  # kill -9: no clean-up runs
    killed.wait()
    killed.stdout.close()
    assert left.is_dir() and left.name.startswith(f".r.zarr.work-{killed.pid}-")
    live = subprocess.Popen([sys.executable, "-c", _WORKER, str(tmp_path / "other.zarr")], stdout=subprocess.PIPE,
                            text=True)
    try:
        kept = Path(live.stdout.readline().strip())
        mine = kept.rename(tmp_path / f".r.zarr.work-{live.pid}-abc")  # a live run's folder beside our output
        with caplog.at_level("WARNING", logger="semvol_cli.io.atomic"), atomic_dir(out) as tmp:
            (tmp / "a.txt").write_text("a")
        assert not left.exists() and mine.is_dir()
        assert f"left by pid {killed.pid}, which no longer runs" in caplog.text
        with work_dir(out) as tmp:
            assert tmp.is_dir() and remove_stale_work(out) == [] and tmp.is_dir()  # our own is live
        assert not tmp.exists() and mine.is_dir()
    finally:
        live.kill()
        live.wait()
        live.stdout.close()
    assert remove_stale_work(out) == [mine] and not mine.exists()


def test_the_output_lock_is_reentrant_within_a_process(tmp_path):
    from semvol_cli.io.atomic import output_lock

    out = tmp_path / "pvh.zarr"
    with output_lock(out) as lock:
        with create_store(out, stage="pvh", overwrite=False, attrs={}) as g:  # takes the same lock again
            g.create_array("present", shape=(1,), dtype="bool")[:] = True
        assert lock.is_file()  # still held by the outer block
    assert (out / "zarr.json").is_file() and not lock.exists()
