"""Outputs written beside their target and moved into place only when complete."""

from __future__ import annotations

import subprocess
import sys
import time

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


def test_a_second_writer_of_the_same_output_stops_at_once(tmp_path):
    out, ready = tmp_path / "pvh.zarr", tmp_path / "ready"
    first = subprocess.Popen([sys.executable, "-c", _HOLDER, str(out), str(ready)])
    try:
        deadline = time.monotonic() + 60
        while not ready.exists():
            assert first.poll() is None and time.monotonic() < deadline, "the first writer did not start"
            time.sleep(0.02)
        with pytest.raises(OutputLockedError, match=rf"pvh.zarr is being written by pid {first.pid}; wait for it"):
            with create_store(out, stage="pvh", overwrite=False, attrs={}):
                pass
        assert (tmp_path / ".pvh.zarr.partial").is_dir()  # the first writer's work was left alone
    finally:
        ready.unlink(missing_ok=True)
        assert first.wait(timeout=60) == 0
    assert (out / "zarr.json").is_file() and not (tmp_path / ".pvh.zarr.lock").exists()


def test_a_lock_of_a_process_that_no_longer_runs_is_taken_over(tmp_path, caplog):
    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    (tmp_path / ".out.lock").write_text(f"{gone.pid}\n")
    with caplog.at_level("WARNING", logger="semvol_cli.io.atomic"), atomic_dir(tmp_path / "out") as tmp:
        assert (tmp_path / ".out.lock").read_text().strip() != str(gone.pid)
        (tmp / "a.txt").write_text("a")
    assert f"taking over the lock of pid {gone.pid}, which no longer runs" in caplog.text
    assert (tmp_path / "out" / "a.txt").is_file() and not (tmp_path / ".out.lock").exists()
