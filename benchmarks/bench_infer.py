"""Benchmark of ``semvol infer``: frames/s from a PVH store to a result store (refined volume + joints).

For each preset it times, on CUDA when present and otherwise on the CPU with ``--threads`` threads,

* ``store``: :func:`semvol_cli.pipeline.infer.infer_store` end to end on a 2-view PVH store of
  ``--frames`` frames (read the store, generator in chunks, LSTM over each run of frames, world
  joints, write the result store);
* ``forward``: the generator alone on the same volumes already in memory, in chunks of the same
  size (the reference: ``store / forward`` is the share of the time that is the network);
* ``capture`` (``--capture``): from the capture folder (mattes, PVH on the model's grid, then as
  ``store``), what ``semvol infer CAPTURE --cams 2`` does.

The PVH store is the bundled synthetic example's (8 cameras, 320 x 180) for two neighbouring views,
repeated to ``--frames`` frames. The weights are the packaged default model's when it exists and
the preset is ``cpu`` (``--model`` for another), otherwise random: speed does not depend on them.
A semantic model's PVH store holds its channels too (the example's views labelled by its labeller
before the timing).

Run: ``python benchmarks/bench_infer.py [--presets cpu,paper] [--frames 300] [--threads 2] [--capture]``
"""

from __future__ import annotations

import argparse
import logging
import tempfile
import time
from pathlib import Path

import numpy as np
import torch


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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--presets", default="cpu,paper")
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--rounds", type=int, default=2, help="best of this many rounds")
    ap.add_argument("--model", type=Path, default=None, help="a trained model.pt (default: packaged or random)")
    ap.add_argument("--capture", action="store_true", help="also time from the capture folder")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    torch.set_num_threads(args.threads)
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")

    from semvol_cli.io.capture import load_capture
    from semvol_cli.io.stores import open_store
    from semvol_cli.pipeline.infer import CHUNK, build_capture_pvh, infer_store

    where = torch.cuda.get_device_name(device) if device.type == "cuda" else f"{args.threads} threads"
    print(f"device {device} ({where}), torch {torch.__version__}, {args.frames} frames of a 2-view 32^3 PVH, "
          f"chunks of {CHUNK}")
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        for preset in args.presets.split(","):
            loaded, what = _loaded(preset, args.model if preset == "cpu" else None, device)
            pvh, cap_dir = _pvh_store(work / preset, args.frames, loaded)
            vols = torch.from_numpy(np.asarray(open_store(pvh, stage="pvh")["pvh"][:], dtype=np.float32))
            net = loaded.model
            best = {"store": np.inf, "forward": np.inf, "capture": np.inf}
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
                if args.capture:
                    t = time.perf_counter()
                    with load_capture(cap_dir) as cap:
                        views = list(cap.rig.neighbours(2, cap.rig.names[0]).names)
                        p = build_capture_pvh(cap, views, work / f"cap_{preset}_{r}", loaded=loaded)
                        n_cap = len(cap.frames)
                    infer_store(p, work / f"cap_result_{preset}_{r}.zarr", loaded=loaded)
                    best["capture"] = min(best["capture"], (time.perf_counter() - t) / n_cap * args.frames)
            fps = {k: args.frames / v for k, v in best.items() if np.isfinite(v)}
            line = (f"{preset:6s} ({what}): PVH store -> result store {fps['store']:7.1f} frames/s; generator "
                    f"alone {fps['forward']:7.1f} frames/s (store/forward time ratio "
                    f"{best['store'] / best['forward']:.2f})")
            if "capture" in fps:
                line += f"; capture -> result {fps['capture']:.1f} frames/s"
            print(line)


if __name__ == "__main__":
    main()
