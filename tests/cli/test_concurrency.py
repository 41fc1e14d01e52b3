"""Several ``semvol build-pvh`` processes started at once on one output: exactly one writes it, the others stop
in under a second after they try its lock, with "OUTPUT is being written by pid N".

Each process is the real command line (``semvol_cli.cli.main``); a probe records the moment it tries the lock
(``CLOCK_MONOTONIC``, the same in every process), so the time to fail is measured from there, not from the
imports, which take seconds on a busy machine.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from semvol_cli.io.stores import open_store

EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
ROOT = Path(__file__).resolve().parents[2]

_PROBED = """
import sys, time
from semvol_cli.io import atomic
take, probe = atomic._take, sys.argv[1]
def probed(lock):
    with open(probe, "w") as fh:
        fh.write(repr(time.monotonic()))
    return take(lock)
atomic._take = probed
sys.argv = ["semvol", *sys.argv[2:]]
from semvol_cli.cli import main
main()
"""


@pytest.fixture(scope="module")
def mattes(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("mattes") / "mattes.zarr"
    done = subprocess.run([sys.executable, "-m", "semvol_cli", "mattes", str(EXAMPLE), "--frames", "0:12", "-o",
                           str(out)], capture_output=True, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=300)
    assert done.returncode == 0, done.stderr
    return out


@pytest.mark.parametrize("n", [2, 4])
def test_runs_started_at_once_on_one_output_one_writes_the_others_fail_at_once(n, mattes, tmp_path):
    out = tmp_path / "pvh.zarr"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "COLUMNS": "300"}
    args = ["build-pvh", str(EXAMPLE), "--mattes", str(mattes), "--resolution", "128", "-o", str(out)]
    probes = [tmp_path / f"tried-{i}" for i in range(n)]
    procs = [subprocess.Popen([sys.executable, "-c", _PROBED, str(p), *args], stdout=subprocess.DEVNULL,
                              stderr=subprocess.PIPE, text=True, env=env) for p in probes]
    ended: dict[int, float] = {}
    deadline = time.monotonic() + 600
    while len(ended) < n and time.monotonic() < deadline:
        for i, p in enumerate(procs):
            if i not in ended and p.poll() is not None:
                ended[i] = time.monotonic()
        time.sleep(0.005)
    errs = [p.communicate(timeout=60)[1] for p in procs]
    codes = [p.returncode for p in procs]
    assert sorted(codes) == [0] + [1] * (n - 1), (codes, errs)
    winner = procs[codes.index(0)]
    for i, (code, err) in enumerate(zip(codes, errs, strict=True)):
        if code == 0:
            continue
        assert probes[i].is_file(), err
        took = ended[i] - float(probes[i].read_text())
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and "Traceback" not in err, err
        assert (f"pvh.zarr is being written by pid {winner.pid}" in lines[0]
                or "pvh.zarr is being written by another process (its pid not yet recorded)" in lines[0]), lines
        assert took < 1.0, (took, lines)
    assert open_store(out, stage="pvh", arrays=("pvh",))["present"][:].all()
    assert not list(tmp_path.glob(".pvh.zarr.*"))
