"""SIGINT and SIGTERM stop a stage within a second: one error line, no finished-looking output, the lock released.

Each test runs ``semvol`` as a real process on the bundled example capture and signals it once it has
started writing (its temporary store or work folder exists).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from semvol_cli.errors import StoreError, StoreNotFoundError
from semvol_cli.io.stores import open_store

EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
ROOT = Path(__file__).resolve().parents[2]


def _stop_while_writing(args: list, started: Path, signum: int, *, after_s: float) -> tuple[int, str, float]:
    """Run ``semvol ARGS``, send ``signum`` ``after_s`` seconds after ``started`` appears; ``(exit code, stderr,
    seconds from the signal to the exit)``."""
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "200"}
    proc = subprocess.Popen([sys.executable, "-m", "semvol_cli", *map(str, args)], stderr=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, text=True, env=env)
    deadline = time.monotonic() + 120
    while not list(started.parent.glob(started.name)):
        assert proc.poll() is None and time.monotonic() < deadline, "the stage did not start writing"
        time.sleep(0.01)
    time.sleep(after_s)
    assert proc.poll() is None, "the stage finished before it was signalled"
    sent = time.monotonic()
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    return proc.returncode, err, time.monotonic() - sent


def _assert_stopped(code: int, err: str, took: float, signum: int, out: Path) -> None:
    name = signal.Signals(signum).name
    assert code == 128 + signum and took < 2.0, (code, took, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert lines[-1].startswith(f"error: interrupted by {name}: the stage stopped and left no finished-looking "
                                "output") and "Traceback" not in err
    assert sum(ln.startswith("error:") for ln in lines) == 1
    assert not out.exists() and not out.with_name(f".{out.name}.lock").exists()
    with pytest.raises((StoreError, StoreNotFoundError)):
        open_store(out, stage=("pvh", "result"))
    for left in out.parent.glob(f".{out.name}.*"):  # what the next run removes: never a store
        assert not (left / "zarr.json").exists()


@pytest.fixture(scope="module")
def mattes(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("mattes") / "mattes.zarr"
    done = subprocess.run([sys.executable, "-m", "semvol_cli", "mattes", str(EXAMPLE), "--frames", "0:12", "-o",
                           str(out)], capture_output=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=300)
    assert done.returncode == 0, done.stderr
    return out


def test_sigterm_stops_build_pvh_between_frames(mattes, tmp_path):
    out = tmp_path / "pvh.zarr"  # 12 frames at 128³: several seconds of work after the store is begun
    code, err, took = _stop_while_writing(["build-pvh", EXAMPLE, "--mattes", mattes, "--resolution", "128", "-o", out],
                                          tmp_path / ".pvh.zarr.partial", signal.SIGTERM, after_s=1.0)
    _assert_stopped(code, err, took, signal.SIGTERM, out)


def test_sigint_stops_infer_from_a_capture_and_the_next_run_cleans_up(tmp_path):
    out = tmp_path / "result.zarr"
    # all 30 frames, signalled 0.5 s into its work folder (its mattes and labels): on an idle machine 12 frames
    # were done within 2 s, and a signal after the result is written tests nothing
    code, err, took = _stop_while_writing(["infer", EXAMPLE, "-o", out],
                                          tmp_path / ".result.zarr.work-*", signal.SIGINT, after_s=0.5)
    _assert_stopped(code, err, took, signal.SIGINT, out)
    from semvol_cli.io.atomic import remove_stale_work

    remove_stale_work(out)  # what the next run on the output does first
    assert not list(tmp_path.glob(".result.zarr.*"))



def test_a_signal_after_the_command_finished_ends_the_process_in_one_line():
    """Once the command has returned (its output complete) a signal interrupts only the interpreter's exit
    (here made slow): one line that says the output is complete, exit code 128 + signum, no traceback.
    Before, the stages' handler raised KeyboardInterrupt there and the process died of the signal."""
    script = ("import os, signal, sys, threading, time\n"
              "import semvol_cli.cli as cli\n"
              "cli.run_command_line = lambda argv: 0\n"
              "def slow_exit(code):\n"
              "    time.sleep(10)\n"
              "    raise SystemExit(code)\n"
              "sys.exit = slow_exit\n"
              "threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT)).start()\n"
              "cli.main()\n")
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert done.returncode == 128 + signal.SIGINT, (done.returncode, done.stderr)
    assert done.stderr.strip().splitlines() == [
        "error: interrupted by SIGINT after the command finished: its output is complete"], done.stderr
