"""Benchmark of ``semvol infer``: frames/s from a PVH store to a result store, and a per-stage profile from a capture.

Without ``--capture`` it times, for each preset, on CUDA when present and otherwise on the CPU with
``--threads`` threads,

* ``store``: :func:`semvol_cli.pipeline.infer.infer_store` end to end on a 2-view PVH store of
  ``--frames`` frames (read the store, generator in chunks, LSTM over each run of frames, world
  joints, write the result store);
* ``forward``: the generator alone on the same volumes already in memory, in chunks of the same
  size (the reference: ``store / forward`` is the share of the time that is the network).

The PVH store is the bundled synthetic example's (8 cameras, 320 x 180) for two neighbouring views,
repeated to ``--frames`` frames. The weights are the packaged default model's when it exists and
the preset is ``cpu`` (``--model`` for another), otherwise random: speed does not depend on them.

With ``--capture DIR`` (repeatable; ``--capture example`` or a bare ``--capture`` is the bundled
example) it profiles ``semvol infer DIR --cams 2 [--labels L]`` followed by ``semvol export-mesh``
of its result, each capture in a fresh process (so that the peak memory is that take's): a table
of the stages of :data:`semvol_cli.profiling.STAGES` in wall ms/frame, CPU ms/frame and share of
the wall time, the frames/s by wall and by CPU time (the CPU figure hardly moves when other
programs load the cores; the wall figure does), the peak resident memory (``getrusage``) above the
process's after its imports, and the size of the result store. ``--labels`` and ``--take-frames``
pair with the ``--capture`` of the same position (``-`` for none / all frames).

Run: ``python benchmarks/bench_infer.py [--presets cpu,paper] [--frames 300] [--threads 2]`` or
``python benchmarks/bench_infer.py --capture [DIR] [--labels L] [--take-frames 0:100]``
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from semvol_cli import ENVIRONMENT_DEFAULTS


def _pvh_store(work: Path, frames: int, loaded) -> tuple[Path, Path]:
    """A 2-view 32^3 PVH store of the example capture as ``loaded`` reads it (occupancy, and the
    labels' semantic channels for a semantic model), tiled to ``frames`` frames."""
    from semvol_cli.io.capture import load_capture
    from semvol_cli.io.stores import create_store, open_store, semvol_attrs
    from semvol_cli.pipeline.infer import build_capture_pvh
    from semvol_cli.synth.example import write_example_capture

    work.mkdir(parents=True, exist_ok=True)
    cap_dir = work / "capture"
    if not cap_dir.exists():
        write_example_capture(cap_dir, n_frames=30)
    with load_capture(cap_dir) as cap:
        views = list(cap.rig.neighbours(2, cap.rig.names[0]).names)
        (work / "made").mkdir(exist_ok=True)
        made = build_capture_pvh(cap, views, work / "made", loaded=loaded)
    src = open_store(made, stage="pvh")
    block = semvol_attrs(src)
    reps = -(-frames // src["pvh"].shape[0])
    data = {k: np.concatenate([np.asarray(src[k][:])] * reps)[:frames] for k in ("pvh", "origin", "present")}
    data["frame_index"] = np.arange(frames)
    out = work / "pvh.zarr"
    keep = {k: v for k, v in block.items() if k not in ("format", "stage", "complete", "software")}
    with create_store(out, stage="pvh", attrs=keep, overwrite=False) as g:
        for name, arr in data.items():
            chunks = (1,) + arr.shape[1:] if name == "pvh" else arr.shape
            g.create_array(name, shape=arr.shape, chunks=chunks, dtype=arr.dtype)[:] = arr
    return out, cap_dir


def _loaded(preset: str, model: Path | None, device: torch.device):
    from semvol_cli.models import build_model
    from semvol_cli.pipeline.infer import DEFAULT_MODEL, LoadedModel, load_trained

    path = model or (DEFAULT_MODEL if preset == "cpu" and DEFAULT_MODEL.is_file() else None)
    if path is not None:
        return load_trained(path, device=device.type), f"weights {path.name}"
    net = build_model(preset, grid=32).to(device).eval()
    grid = {"size_m": 2.2, "resolution": 32, "voxel_size_m": 2.2 / 32, "channel_names": ["occupancy"]}
    return LoadedModel(model=net, path=Path(f"random-{preset}"), grid=grid, pvh={}, phases_done=(),
                       device=device), "random weights"


def _profile_one(capture: Path, labels: Path | None, frames: str | None, cams: int, threads: int,
                 matte_side: int | str = "auto") -> None:
    """Profile ``semvol infer CAPTURE`` + ``export-mesh`` in this process and print the table (module notes)."""
    import resource

    from semvol_cli.cli.infer import infer
    from semvol_cli.pipeline.mesh import export_meshes
    from semvol_cli.profiling import STAGES, profiling

    torch.set_num_threads(threads)
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "result.zarr"
        with profiling() as prof:
            w0, c0 = time.perf_counter(), time.process_time()
            infer(input=capture, output=out, cams=cams, frames=frames, labels=labels, device="cpu",
                  matte_side=matte_side)
            export_meshes(out, Path(tmp) / "meshes")
            wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        from semvol_cli.io.stores import open_store

        n = open_store(out, stage="result")["frame_index"].shape[0]
        size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file()) / 1e6
    rows = [(k, prof.wall.get(k, 0.0), prof.cpu.get(k, 0.0)) for k in STAGES]
    rows += [(k, prof.wall[k], prof.cpu[k]) for k in prof.wall if k not in STAGES]
    rows.append(("other (untimed)", wall - sum(prof.wall.values()), cpu - sum(prof.cpu.values())))
    side = f" --matte-side {matte_side}"
    print(f"\n### {capture.name}: `semvol infer --cams {cams}`{' --labels' if labels else ''}{side} + export-mesh, "
          f"{n} frames, {threads} torch thread(s)\n")
    print("| stage | wall ms/frame | CPU ms/frame | share of wall |\n|---|---:|---:|---:|")
    for k, w, c in rows:
        if w > 0 or c > 0:
            print(f"| {k} | {1000 * w / n:.1f} | {1000 * c / n:.1f} | {100 * w / wall:.1f} % |")
    print(f"| **total** | **{1000 * wall / n:.1f}** | **{1000 * cpu / n:.1f}** | 100 % |\n")
    print(f"{n / wall:.2f} frames/s by wall, {n / cpu:.2f} frames/s by CPU time (CPU/wall {cpu / wall:.2f}); peak "
          f"RSS {rss:.0f} MB ({rss - rss0:.0f} MB above the {rss0:.0f} MB after imports); result store "
          f"{size:.2f} MB ({100 * size / n:.1f} MB per 100 frames)", flush=True)


def _profile(args) -> None:
    """Each ``--capture`` profiled in a fresh process (its own peak memory)."""
    import os
    import subprocess
    import sys

    labels, takes = args.labels or [], args.take_frames or []
    for i, cap in enumerate(args.capture):
        cmd = [sys.executable, __file__, "--one", cap, "--threads", str(args.threads), "--cams", str(args.cams),
               "--matte-side", str(args.matte_side)]
        if i < len(labels) and labels[i] != "-":
            cmd += ["--labels", labels[i]]
        if i < len(takes) and takes[i] != "-":
            cmd += ["--take-frames", takes[i]]
        # as `semvol` has them (this script imports torch before the package sets them)
        env = {**ENVIRONMENT_DEFAULTS, **os.environ}
        done = subprocess.run(cmd, env=env, stderr=subprocess.PIPE, text=True)
        if done.returncode:
            raise SystemExit(f"{cap}: the profile failed\n{done.stderr[-3000:]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="cpu,paper")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2, help="best of this many rounds")
    ap.add_argument("--model", type=Path, default=None, help="a trained model.pt (default: packaged or random)")
    ap.add_argument("--capture", action="append", nargs="?", const="example",
                    help="profile `semvol infer` on this capture folder (repeatable; bare: the bundled example)")
    ap.add_argument("--labels", action="append", help="the --labels store of the --capture at the same position")
    ap.add_argument("--take-frames", action="append", help="START:STOP (infer --frames) of the --capture at the "
                    "same position (- for all)")
    ap.add_argument("--cams", type=int, default=2)
    ap.add_argument("--matte-side", default="auto", help="infer --matte-side (auto, the default: from the "
                    "calibration; 0: full-resolution mattes)")
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    if args.one is not None:
        from semvol_cli.cli.demo import bundled_capture

        cap = bundled_capture() if args.one == "example" else Path(args.one)
        labels = Path(args.labels[0]) if args.labels else None
        _profile_one(cap, labels, args.take_frames[0] if args.take_frames else None, args.cams, args.threads,
                     args.matte_side)
        return
    if args.capture:
        _profile(args)
        return
    torch.set_num_threads(args.threads)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")

    from semvol_cli.io.stores import open_store
    from semvol_cli.pipeline.infer import CHUNK, infer_store

    where = torch.cuda.get_device_name(device) if device.type == "cuda" else f"{args.threads} threads"
    print(f"device {device} ({where}), torch {torch.__version__}, {args.frames} frames of a 2-view 32^3 PVH, "
          f"chunks of {CHUNK}")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for preset in args.presets.split(","):
            loaded, what = _loaded(preset, args.model if preset == "cpu" else None, device)
            pvh, _ = _pvh_store(work / preset, args.frames, loaded)
            vols = torch.from_numpy(np.asarray(open_store(pvh, stage="pvh")["pvh"][:], dtype=np.float32))
            net = loaded.model
            best = {"store": np.inf, "forward": np.inf}
            for r in range(args.rounds):
                t = time.perf_counter()
                with torch.no_grad():
                    for b0 in range(0, len(vols), CHUNK):
                        o = net.generator(vols[b0:b0 + CHUNK, :net.config.in_channels].to(device))
                        o.volume.cpu()
                best["forward"] = min(best["forward"], time.perf_counter() - t)
                t = time.perf_counter()
                infer_store(pvh, work / f"result_{preset}_{r}.zarr", loaded=loaded)
                best["store"] = min(best["store"], time.perf_counter() - t)
            fps = {k: args.frames / v for k, v in best.items()}
            print(f"{preset:6s} ({what}): PVH store -> result store {fps['store']:7.1f} frames/s; generator "
                  f"alone {fps['forward']:7.1f} frames/s (store/forward time ratio "
                  f"{best['store'] / best['forward']:.2f})")


if __name__ == "__main__":
    main()
