"""Benchmark of the streamed training samples against what a training step consumes.

Prints, on one CPU thread each (the 2-core layout of ``semvol train --stream``: one process
makes samples, the other trains),

* the sample maker's frames/s (:class:`semvol_cli.training.stream.SampleMaker`, windows of ``T``
  frames, the default mix of 2-8 input views), with the share of each part of a sample;
* a training step's frames/s for the ``cpu`` preset with the dense joint head (and ``paper`` with
  ``--presets cpu,paper``; on CUDA when present): generator + discriminator update and the LSTM
  step on the same windows;
* their ratio: above 1 the maker is not the bottleneck.

Run: ``python benchmarks/bench_stream.py [--windows 8] [--steps 5] [--mocap ../shared/mocap]``
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time
from pathlib import Path

import torch

from semvol_cli.models import build_model, get_preset, make_optimizers, temporal_step, train_step
from semvol_cli.training.motion_library import MotionLibrary
from semvol_cli.training.stream import SampleMaker, StreamConfig
from semvol_cli.training.stream_train import default_stream_model

ROOT = Path(__file__).resolve().parents[1]


def _maker_rate(maker: SampleMaker, n: int, window: int) -> tuple[float, list[tuple[str, float]]]:
    maker.sample(0)
    prof = cProfile.Profile()
    t = time.perf_counter()
    prof.enable()
    for i in range(1, n + 1):
        maker.sample(i)
    prof.disable()
    dt = time.perf_counter() - t
    stats = pstats.Stats(prof)
    parts = {"silhouette": "silhouette", "matte noise": "corrupt_matte", "keypoints": "corrupt_keypoints",
             "labels": "keypoint_labels", "locate": "locate", "PVH": "build", "target": "voxelize_mesh",
             "retarget": "retarget"}
    shares = []
    for label, fn in parts.items():
        cum = sum(v[3] for k, v in stats.stats.items() if k[2] == fn)
        shares.append((label, cum / dt))
    return n * window / dt, shares


def _train_rate(preset: str, stream: StreamConfig, windows: int, steps: int, device: torch.device) -> float:
    cfg = default_stream_model(get_preset(preset), stream)
    model = build_model(cfg, seed=0).to(device).train()
    opts = make_optimizers(model)
    t, g = stream.window, stream.grid
    x = torch.rand(windows * t, cfg.in_channels, g, g, g, device=device)
    y = (torch.rand(windows * t, 1, g, g, g, device=device) > 0.8).float()
    j = torch.rand(windows, t, 26, 3, device=device) * 1.2 - 0.6
    off = torch.zeros(windows, t, 3, device=device)

    def step() -> None:
        out: list[torch.Tensor] = []
        train_step(model, opts, x, y, j.reshape(-1, 26, 3), outputs=out)
        temporal_step(model, opts.temporal, out[0].reshape(windows, t, 26, 3), j, offsets=off)

    step()
    if device.type == "cuda":
        torch.cuda.synchronize()
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    if device.type == "cuda":
        torch.cuda.synchronize()
    return steps * windows * t / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--windows", type=int, default=8, help="windows the maker makes (timed)")
    ap.add_argument("--steps", type=int, default=5, help="training steps timed")
    ap.add_argument("--batch-windows", type=int, default=2, help="windows per training batch")
    ap.add_argument("--presets", default="cpu")
    ap.add_argument("--mocap", type=Path, action="append", help="BVH folders (default: the packaged clip)")
    args = ap.parse_args()
    torch.set_num_threads(1)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    stream = StreamConfig()
    library = MotionLibrary(args.mocap or [ROOT / "semvol_cli" / "data" / "motion"])
    maker = SampleMaker(stream, library, seed=0)
    rate, shares = _maker_rate(maker, args.windows, stream.window)
    print(f"sample maker (1 process, 1 thread): {rate:.1f} frames/s ({rate / stream.window:.2f} windows/s)")
    print("  share of the time: " + ", ".join(f"{k} {100 * v:.0f} %" for k, v in shares))
    for preset in args.presets.split(","):
        train = _train_rate(preset, stream, args.batch_windows, args.steps, device)
        print(f"training step, {preset} preset, dense head, {device.type} (1 thread on CPU): {train:.1f} frames/s; "
              f"maker / training = {rate / train:.2f} (above 1: the maker keeps up with one core)")


if __name__ == "__main__":
    main()
