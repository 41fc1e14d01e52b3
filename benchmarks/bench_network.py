"""Benchmark of the network stage of ``semvol infer`` on the CPU: the plain generator against the one folded
for inference (:mod:`semvol_cli.models.inference`, what ``infer`` runs), in the same process.

The input is the bundled example's PVH (views cam_01 + cam_02, 30 frames, made as ``semvol infer`` makes
it for the packaged default model), tiled to ``--frames`` frames and run in chunks of
:data:`semvol_cli.pipeline.infer.CHUNK` frames, as ``infer_store`` does. Each variant runs once to warm up,
then ``--rounds`` interleaved rounds; the table gives the best round's CPU time (the process's, all
threads: it hardly moves when other programs load the cores) and wall time per frame, the CPU ratio
to the plain generator, and how far the variant's joints (mm) and volume (per voxel) are from the plain
generator's. The variants:

* ``eager``: the plain generator under ``torch.no_grad`` (the path before the folded one; training's);
* ``fast``: :attr:`LoadedModel.inference` (batch normalisations folded, stride-1 transposed convolutions
  as convolutions, channels-last, in-place rectification);
* ``inference_mode``: the plain generator under ``torch.inference_mode``;
* ``jit_freeze``: the plain generator traced, ``torch.jit.freeze`` (folds conv + batch norm);
* ``jit_ofi``: that and ``torch.jit.optimize_for_inference`` (oneDNN layouts);
* ``fast_jit_freeze``: the folded generator traced and frozen;
* ``fast_1thread``: the folded generator on one torch thread (CPU time; the wall would double on free cores).

It also times loading the model with and without the folding (``load_trained(fast=...)``).
The process lowers its own priority to nice 15.

Run: ``python benchmarks/bench_network.py [--frames 64] [--rounds 3] [--threads 2] [--variants all]``
"""

from __future__ import annotations

import argparse
import logging
import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from semvol_cli.cli.demo import bundled_capture
from semvol_cli.io.capture import load_capture
from semvol_cli.io.stores import open_store
from semvol_cli.pipeline.infer import CHUNK, build_capture_pvh, load_trained

VARIANTS = ("eager", "fast", "inference_mode", "jit_freeze", "jit_ofi", "fast_jit_freeze", "fast_1thread")


class _VolumeJoints(torch.nn.Module):
    """``(volume, joints)`` of a generator or folded generator, as a module ``torch.jit.trace`` takes."""

    def __init__(self, net) -> None:
        super().__init__()
        self.net = net

    def forward(self, x):
        o = self.net(x)
        return o.volume, o.joints


def _example_pvh(loaded, frames: int) -> torch.Tensor:
    """The example's PVH as the model reads it, ``(frames, C_in, G, G, G)`` float32."""
    with tempfile.TemporaryDirectory() as tmp, load_capture(bundled_capture()) as cap:
        pvh = build_capture_pvh(cap, ["cam_01", "cam_02"], Path(tmp), loaded=loaded)
        x = np.asarray(open_store(pvh, stage="pvh", arrays=("pvh",))["pvh"][:], dtype=np.float32)
    x = x[:, :loaded.model.config.in_channels]
    return torch.from_numpy(np.concatenate([x] * -(-frames // len(x)))[:frames])


def _runners(loaded, x: torch.Tensor, names, threads: int) -> dict:
    """``name -> (function of a chunk -> (volume, joints), torch threads)``."""
    plain, fast = loaded.model.generator, loaded.inference

    def grad_free(net, mode=torch.no_grad):
        def run(chunk):
            with mode():
                o = net(chunk)
                return o.volume, o.joints
        return run

    def traced(net, optimize: bool):
        with torch.no_grad():
            mod = torch.jit.freeze(torch.jit.trace(_VolumeJoints(net).eval(), x[:CHUNK], check_trace=False))
            mod = torch.jit.optimize_for_inference(mod) if optimize else mod

        def run(chunk):
            with torch.no_grad():
                return mod(chunk)
        return run

    made = {"eager": lambda: (grad_free(plain), threads), "fast": lambda: (grad_free(fast), threads),
            "inference_mode": lambda: (grad_free(plain, torch.inference_mode), threads),
            "jit_freeze": lambda: (traced(plain, False), threads), "jit_ofi": lambda: (traced(plain, True), threads),
            "fast_jit_freeze": lambda: (traced(fast, False), threads), "fast_1thread": lambda: (grad_free(fast), 1)}
    return {name: made[name]() for name in names}


def _run_all(run, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    outs = [run(x[b0:b0 + CHUNK]) for b0 in range(0, len(x), CHUNK)]
    return torch.cat([o[0] for o in outs]), torch.cat([o[1] for o in outs])


def _time_loading(rounds: int) -> dict[bool, float]:
    best = {False: np.inf, True: np.inf}
    for _ in range(rounds):
        for fast in (False, True):
            c = time.process_time()
            load_trained(None, device="cpu", fast=fast)
            best[fast] = min(best[fast], time.process_time() - c)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=3, help="best of this many interleaved rounds")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--variants", default="eager,fast", help=f"comma-separated, or all ({', '.join(VARIANTS)})")
    args = ap.parse_args()
    os.nice(max(0, 15 - os.nice(0)))
    logging.basicConfig(level=logging.WARNING)
    names = VARIANTS if args.variants == "all" else tuple(args.variants.split(","))
    unknown = sorted(set(names) - set(VARIANTS))
    if unknown or "eager" not in names:
        raise SystemExit(f"--variants: eager and any of {', '.join(VARIANTS)} (unknown: {', '.join(unknown)})")
    torch.set_num_threads(args.threads)
    loaded = load_trained(None, device="cpu")
    x = _example_pvh(loaded, args.frames)
    runners = _runners(loaded, x, names, args.threads)
    outputs, best = {}, {k: (np.inf, np.inf) for k in runners}
    for name, (run, threads) in runners.items():  # warm-up, and the outputs compared
        torch.set_num_threads(threads)
        outputs[name] = _run_all(run, x)
    for _ in range(args.rounds):
        for name, (run, threads) in runners.items():
            torch.set_num_threads(threads)
            w, c = time.perf_counter(), time.process_time()
            _run_all(run, x)
            w, c = time.perf_counter() - w, time.process_time() - c
            best[name] = (min(best[name][0], c), min(best[name][1], w))
    torch.set_num_threads(args.threads)
    n, metres = len(x), float(loaded.grid["size_m"]) / 2
    ref_v, ref_j = outputs["eager"]
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread(s), {n} frames of the example's "
          f"{tuple(x.shape[1:])} PVH in chunks of {CHUNK}, best of {args.rounds} round(s), load average "
          f"{os.getloadavg()[0]:.1f}\n")
    print("| variant | CPU ms/frame | wall ms/frame | CPU eager / variant | joints max (mm) | volume max |")
    print("|---|---:|---:|---:|---:|---:|")
    for name, (c, w) in best.items():
        v, j = outputs[name]
        dj = float(torch.linalg.norm(j - ref_j, dim=-1).max()) * metres * 1000
        print(f"| {name} | {1000 * c / n:.1f} | {1000 * w / n:.1f} | {best['eager'][0] / c:.2f} | {dj:.4f} | "
              f"{float((v - ref_v).abs().max()):.1e} |")
    load = _time_loading(args.rounds)
    print(f"\nload_trained: {1000 * load[False]:.0f} CPU ms plain, {1000 * load[True]:.0f} CPU ms with the folding "
          f"(best of {args.rounds})")


if __name__ == "__main__":
    main()
