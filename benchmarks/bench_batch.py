"""Benchmark of ``semvol batch``: the wall time of a session on a 2-worker LocalCluster against the sum
of its takes run one by one, and the time of a second batch over the same session (nothing to do).

The session is ``--takes`` copies of the bundled example (8 cameras, 320 x 180, 30 frames), or
``--session DIR`` (e.g. ``../shared/pose2sim-demo/S00_Demo_Session``). The serial reference runs
:func:`~semvol_cli.pipeline.batch.run_take` for each take in this process, on one thread as a
worker does; then :func:`~semvol_cli.pipeline.batch.run_batch` runs them on a fresh
``LocalCluster(n_workers=--workers, threads_per_worker=1)`` (its start-up included in the wall
time), a second ``run_batch`` finds them finished, and a third runs them again into another folder
on a cluster started (its workers' imports done) before the clock starts. It prints the ratio wall / serial sum (the
issue's target: at most 0.65 with 2 workers on 2 cores): how much of a second core the batch got.
On a machine whose cores other jobs keep busy it cannot reach that: say so with the figure.

Run: ``python benchmarks/bench_batch.py [--takes 4] [--workers 2] [--frames 0:30] [--session DIR]``
"""

from __future__ import annotations

import argparse
import logging
import os
import shutil
import tempfile
import time
from importlib import import_module
from pathlib import Path

from semvol_cli.cli.demo import bundled_capture
from semvol_cli.io.session import discover_takes
from semvol_cli.pipeline.batch import DONE, BatchConfig, batch_client, run_batch, run_take


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--takes", type=int, default=4)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--frames", default=None, help="START:STOP of every take")
    ap.add_argument("--session", type=Path, default=None)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    config = BatchConfig(cams=2, frames=args.frames)
    with tempfile.TemporaryDirectory() as tmp:
        session = args.session
        if session is None:
            session = Path(tmp) / "session"
            for i in range(args.takes):
                shutil.copytree(bundled_capture(), session / f"take_{i}")
        takes = [t for t in discover_takes(session) if t.problem is None]
        serial = {}
        for take in takes:
            r = run_take(take, Path(tmp) / "serial", config)
            assert r.status == DONE, r.error
            serial[take.name] = (r.seconds, r.frames, r.cpu_seconds)
        total = sum(v[0] for v in serial.values())
        start = time.perf_counter()
        summary = run_batch(session, Path(tmp) / "batch", config=config, workers=args.workers)
        wall = time.perf_counter() - start
        start = time.perf_counter()
        again = run_batch(session, Path(tmp) / "batch", config=config, workers=args.workers)
        resume = time.perf_counter() - start
        with batch_client(workers=args.workers) as client:  # started (and warmed) before the clock starts
            client.run(import_module, "semvol_cli.pipeline.batch")
            start = time.perf_counter()
            warmed = run_batch(session, Path(tmp) / "warm", config=config, client=client)
            warm = time.perf_counter() - start
    frames = sum(v[1] for v in serial.values())
    cpu_serial = sum(v[2] for v in serial.values())
    cpu_batch = sum(r.cpu_seconds for r in summary.results)
    cpu_warm = sum(r.cpu_seconds for r in warmed.results)
    print(f"{len(takes)} takes, {frames} frames, {os.cpu_count()} cores, load average "
          f"{', '.join(f'{x:.1f}' for x in os.getloadavg())}")
    for name, (s, f, c) in serial.items():
        print(f"  {name}: serial {s:.1f} s ({f / s:.2f} frames/s), {c:.1f} CPU s")
    print(f"serial sum {total:.1f} s; batch on {args.workers} workers {wall:.1f} s wall "
          f"(statuses {', '.join(r.status for r in summary.results)}): ratio {wall / total:.2f}; "
          f"second batch {resume:.2f} s ({', '.join(r.status for r in again.results)}); on a cluster started "
          f"before the clock {warm:.1f} s: ratio {warm / total:.2f}")
    print(f"CPU seconds of the takes: serial {cpu_serial:.1f}, in the batch's workers {cpu_batch:.1f} (ratio "
          f"{cpu_batch / cpu_serial:.2f}); with {args.workers} free cores the batch's wall would be about "
          f"{cpu_batch / args.workers / cpu_serial:.2f} x the serial sum plus the cluster's start; on the warm "
          f"cluster {cpu_warm:.1f} CPU s (ratio {cpu_warm / cpu_serial:.2f}, wall estimate "
          f"{cpu_warm / args.workers / cpu_serial:.2f} x)")


if __name__ == "__main__":
    main()
