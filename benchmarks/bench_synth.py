"""Benchmark of synthetic capture generation (``semvol synth capture``), in camera-frames per second.

Three figures, on the bundled walking clip and the 8-camera TotalCapture-like studio (distortion on):

* ``raster``: :func:`semvol_cli.synth.raster.rasterize` of the posed body alone;
* ``render``: :meth:`SynthScene.frame` without the occupancy volume (skinning, normals, floor
  shadow, per camera rasterize, textured albedo, shading, compositing over the plate, blur, noise,
  2D joints and visibility);
* ``capture``: :func:`semvol_cli.pipeline.synth.write_synth_capture` end to end (motion loading,
  retargeting, room plates, everything above, the 64^3 occupancy with 2^3 supersampling, JPEG
  encoding and writing every file), with 1 and 2 worker processes, and its set-up time (scene and
  plates before the first frame).

OpenCV runs one thread per process.  Wall-clock rates depend on what else runs on the cores, so
the load average is printed before and after, and every figure also comes as CPU time: ``cpu/s``
is camera-frames per CPU-second of this process and its workers, the rate of one idle core.

Run: ``python benchmarks/bench_synth.py [--frames 60] [--size 640x360] [--workers 1 2]``
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--frames", type=int, default=60, help="frames per capture")
    ap.add_argument("--size", default="640x360", help="WIDTHxHEIGHT")
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts to time")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import cv2

    cv2.setNumThreads(1)
    from semvol_cli.pipeline.synth import write_synth_capture
    from semvol_cli.synth.config import SynthConfig
    from semvol_cli.synth.raster import rasterize
    from semvol_cli.synth.scene import build_scene

    w, h = (int(v) for v in args.size.lower().split("x"))
    cfg = SynthConfig(seed=0, size=(w, h), max_frames=args.frames, jpeg_quality=90)
    print(f"load average before: {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores); {w}x{h}, 8 cameras, "
          f"{args.frames} frames of the bundled walk, JPEG 90, occupancy 64^3 x 2^3 samples")
    t0 = time.perf_counter()
    scene = build_scene(cfg)
    setup = time.perf_counter() - t0
    n_cam = len(scene.rig)
    frames = range(min(args.frames, 20))
    verts = [scene.posed.vertices(i) for i in frames]
    def timed(fn) -> tuple[float, float]:
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        return len(frames) * n_cam / (time.perf_counter() - t0), len(frames) * n_cam / (time.process_time() - c0)

    raster = timed(lambda: [rasterize(cam, v, scene.posed.faces) for v in verts for cam in scene.rig])
    scene.frame(0, occupancy=False)  # warm the per-camera tables
    render = timed(lambda: [scene.frame(i, occupancy=False) for i in frames])
    with_occ = timed(lambda: [scene.frame(i, occupancy=True) for i in frames])
    print(f"scene set-up (motion, body, retarget, rig, 8 room plates): {setup:.2f} s")
    print(f"raster   {raster[0]:7.1f} camera-frames/s, {raster[1]:6.1f} cpu/s  (rasterize alone)")
    print(f"render   {render[0]:7.1f} camera-frames/s, {render[1]:6.1f} cpu/s  (SynthScene.frame, no occupancy)")
    print(f"         {with_occ[0]:7.1f} camera-frames/s, {with_occ[1]:6.1f} cpu/s  (with the occupancy volume)")
    for workers in args.workers:
        with tempfile.TemporaryDirectory() as tmp:
            t0, c0 = time.perf_counter(), time.process_time()
            k0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            first: list[float] = []
            res = write_synth_capture(cfg, Path(tmp) / "cap", workers=workers,
                                      advance=lambda n, first=first: first or first.append(time.perf_counter()))
            total = time.perf_counter() - t0
            k1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpu = time.process_time() - c0 + (k1.ru_utime + k1.ru_stime) - (k0.ru_utime + k0.ru_stime)
            steady = (res.frames - 1) * n_cam / (total - (first[0] - t0)) if res.frames > 1 else float("nan")
            size = sum(p.stat().st_size for p in (Path(tmp) / "cap").rglob("*") if p.is_file())
        print(f"capture  {res.frames * n_cam / total:7.1f} camera-frames/s, {res.frames * n_cam / cpu:6.1f} cpu/s  "
              f"(write_synth_capture, {workers} worker{'s' if workers > 1 else ''}: {total:.1f} s for "
              f"{res.frames * n_cam} camera-frames, {steady:.1f}/s after the first frame; {size / 1e6:.1f} MB)")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
