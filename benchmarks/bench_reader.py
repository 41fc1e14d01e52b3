"""Benchmark of the reader thread (:func:`semvol_cli.io.prefetch.prefetched`): the mattes stage's loop
(decode every camera's frame, matte it at the reduced size) with the decoding in the caller's thread
(``depth 0``) and in a reader thread (``depth 2``), in interleaved rounds, wall and CPU seconds per frame.

The clean plate of each camera is its first frame (the loop's cost is what is timed, not the plate).

Run: ``python benchmarks/bench_reader.py CAPTURE [--views cam01,cam02] [--frames 0:30] [--side 640]``
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path


def _round(cap, views, frames, plates, depth: int) -> tuple[float, float]:
    from semvol_cli.imaging.mattes import quantize_matte
    from semvol_cli.io.prefetch import prefetched

    w0, c0 = time.perf_counter(), time.process_time()
    iters = [cap.iter_frames(v, frames) for v in views]
    for items in prefetched(zip(*iters, strict=False), depth=depth, close=iters):
        for v, (_, frame) in zip(views, items, strict=True):
            quantize_matte(plates[v].reduced(frame))
    return (time.perf_counter() - w0) / len(frames), (time.process_time() - c0) / len(frames)


def main() -> None:
    from semvol_cli.imaging.mattes import MatteConfig, ReducedMatte, matte_scale
    from semvol_cli.io.capture import load_capture
    from semvol_cli.pipeline.selection import parse_frames

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("capture", type=Path)
    ap.add_argument("--views", default=None)
    ap.add_argument("--frames", default="0:30")
    ap.add_argument("--side", type=int, default=640)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    with load_capture(args.capture, frames=lambda n: parse_frames(args.frames, n)) as cap:
        views = args.views.split(",") if args.views else list(cap.names[:2])
        plates = {}
        for v in views:
            _, first = next(iter(cap.iter_frames(v, cap.frames)))
            plates[v] = ReducedMatte.prepare(first, MatteConfig(), matte_scale(cap.source(v).size, args.side))
        rows = {0: [], 2: []}
        for _ in range(args.rounds):
            for depth in rows:
                rows[depth].append(_round(cap, views, cap.frames, plates, depth))
    print(f"| reader | wall ms/frame (best of {args.rounds}) | CPU ms/frame (best) |\n|---|---:|---:|")
    for depth, got in rows.items():
        label = "none (decoding in the loop)" if depth == 0 else f"thread, {depth} frames ahead"
        print(f"| {label} | {1000 * min(w for w, _ in got):.1f} | {1000 * min(c for _, c in got):.1f} |")


if __name__ == "__main__":
    main()
