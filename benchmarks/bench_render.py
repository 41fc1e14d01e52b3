"""Benchmark of the z-buffer rasterizer and the synthetic frame pipeline on the CC0 body mesh.

The body of ``shared/body/base.obj`` (vertices 0-13379, 13378 quads split into 26 756 triangles,
decimetres Y up, turned here into metres Z up standing on the floor) is seen by an 8-camera ring
with lens distortion, and turned about its vertical axis from frame to frame.  For 320x180,
640x360 and 1920x1080 it prints

* ``raster``: camera-frames/s of :func:`semvol_cli.synth.raster.rasterize` alone;
* ``frame``: camera-frames/s of a whole frame: rasterize, per-pixel textured albedo, shading,
  the floor shadow (its floor map built once per frame and shared by the cameras), compositing
  over a clean plate and sensor noise; ``+jpeg`` adds a JPEG round trip;
* the silhouette against a reference painted with ``cv2.fillPoly`` (front faces one by one,
  1/256-pixel vertex positions), at the same resolution and at 4x sampled at the pixel centres:
  IoU, pixels only in one of them, and the reference's own rate;
* the time of four ways to keep the nearest fragment per pixel on the same fragments (the
  rasterizer uses the first): an argsort of a (pixel, depth) int64 key, ``np.minimum.at`` into a
  depth buffer, ``np.lexsort`` and an argsort by depth followed by ``np.unique``.

All timings are one process on one core (OpenCV's thread pool is set to one thread: on a busy
2-core machine its threads slowed cv2.remap and cv2.resize several times); the machine's load
average is printed before and after, since other work on the same cores slows it.  ``--parallel 2`` also runs the raster
benchmark in two processes at once and prints their summed throughput.

Run: ``python benchmarks/bench_render.py [--seconds 2] [--parallel 2]``
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
BODY = ROOT / ".." / "shared" / "body" / "base.obj"
SIZES = ((320, 180), (640, 360), (1920, 1080))
BODY_VERTICES = 13380


def load_body(path: Path = BODY):
    """Body vertices (V, 3) in metres (Z up, feet on z = 0), triangles (F, 3), regions (V,)."""
    verts, quads = [], []
    with open(path) as fh:
        for line in fh:
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("f "):
                quads.append([int(t.split("/")[0]) - 1 for t in line.split()[1:]])
    v = np.array(verts)[:BODY_VERTICES]
    q = np.array([f for f in quads if len(f) == 4 and max(f) < BODY_VERTICES])
    faces = np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]])
    w = np.stack([v[:, 0], -v[:, 2], v[:, 1]], axis=1) * 0.1  # dm, Y up -> m, Z up
    w[:, 2] -= w[:, 2].min()
    x, y, z = w.T
    regions = np.zeros(len(w), dtype=np.int64)  # skin; a rough outfit by height
    regions[(z >= 0.07) & (z < 0.98) & (np.abs(x) < 0.25)] = 2  # trousers
    regions[(z >= 0.98) & (z < 1.42) & (np.abs(x) < 0.42)] = 1  # top
    regions[z < 0.07] = 3  # shoes
    regions[(z > 1.55) & (y > -0.02)] = 4  # hair
    return w, faces, regions


def turned(vertices: np.ndarray, k: int) -> np.ndarray:
    a = 0.37 * k
    r = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1.0]])
    return vertices @ r.T + [0.1 * np.sin(k), 0.1 * np.cos(k), 0.0]


def cameras(size):
    from semvol_cli.synth.rigs import ring_rig

    return ring_rig(8, size=size, distortion=(-0.12, 0.04, 0.0005, -0.0004, 0.0)).cameras


def rate(fn, seconds: float) -> float:
    """Calls per second of ``fn(i)`` over about ``seconds``."""
    fn(0)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        fn(n)
        n += 1
    return n / (time.perf_counter() - t0)


def bench_raster(size, seconds: float) -> float:
    from semvol_cli.synth.raster import rasterize

    verts, faces, _ = load_body()
    cams = cameras(size)
    poses = [turned(verts, k) for k in range(4)]
    return rate(lambda i: rasterize(cams[i % 8], poses[(i // 8) % 4], faces), seconds)


def bench_frame(size, seconds: float, with_jpeg: bool) -> float:
    import cv2

    from semvol_cli.synth import appearance as ap
    from semvol_cli.synth.analytic import textured_background
    from semvol_cli.synth.raster import rasterize

    verts, faces, regions = load_body()
    cams = cameras(size)
    plates = [cv2.resize(textured_background(c.scaled(320 / size[0]), 0, supersample=1), size)
              for c in cams]
    rng = np.random.default_rng(0)
    app, light = ap.random_appearance(rng), ap.random_lighting(rng)
    state = {}

    def one(i):
        cam_i, frame_i = i % 8, i // 8
        if cam_i == 0 or not state:  # per frame: pose, normals, floor shadow map
            v = turned(verts, frame_i % 4)
            state.update(v=v, n=ap.vertex_normals(v, faces),
                         shadow=ap.floor_shadow(v, faces, light))
        cam = cams[cam_i]
        fr = rasterize(cam, state["v"], faces)
        img = ap.shade(fr, state["n"], app.pixel_albedo(fr, regions, verts), light)
        out, _ = ap.compose(plates[cam_i], fr, img, state["shadow"].factor(cam),
                            plate_gain=light.exposure)
        out = ap.add_sensor_noise(out, 2.0, rng)
        if with_jpeg:
            out = ap.jpeg(out, 90)
        return out

    return rate(one, seconds)


def fillpoly_reference(cam, verts, faces, scale: int = 1):
    """Front faces painted one by one with cv2.fillPoly at 1/256 pixel; (mask, seconds).

    One call per triangle: a single call with every triangle fills with the even-odd rule, so
    overlapping front faces (an arm before the chest) would cancel out.  With ``scale`` > 1 it
    paints at ``scale`` times the resolution and samples the pixel centres, which shrinks
    OpenCV's habit of also filling the pixels an edge passes near to 1 / (2 scale) pixel.
    """
    import cv2

    t0 = time.perf_counter()
    uv, z = cam.project(verts)
    p = uv[faces]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    front = (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0] < 0) & (z[faces] > 0.05).all(axis=1)
    pts = np.rint(p[front] * 256 * scale).astype(np.int32)
    mask = np.zeros((cam.height * scale, cam.width * scale), np.uint8)
    for tri in pts:
        cv2.fillPoly(mask, [tri], 1, lineType=cv2.LINE_8, shift=8)
    return mask[::scale, ::scale].astype(bool), time.perf_counter() - t0


def compare_fillpoly(size):
    """Worst IoU at 1x and 4x, mean pixels only in ours / only in the 4x reference, refs/s."""
    from semvol_cli.synth.raster import rasterize

    verts, faces, _ = load_body()
    iou1, iou4, only_ours, only_ref, secs = [], [], 0, 0, []
    for cam in cameras(size):
        ours = rasterize(cam, verts, faces).mask
        ref, dt = fillpoly_reference(cam, verts, faces)
        fine, _ = fillpoly_reference(cam, verts, faces, scale=4)
        iou1.append((ours & ref).sum() / (ours | ref).sum())
        iou4.append((ours & fine).sum() / (ours | fine).sum())
        only_ours += int((ours & ~fine).sum())
        only_ref += int((fine & ~ours).sum())
        secs.append(dt)
    n = len(secs)
    return min(iou1), min(iou4), only_ours / n, only_ref / n, 1.0 / np.mean(secs)


def compare_resolvers(size, repeats: int = 20):
    from semvol_cli.synth.raster import _candidates, _nearest

    verts, faces, _ = load_body()
    cam = cameras(size)[0]
    c = _candidates(cam, verts, faces, 0.05, True)
    pix, depth = c.pixel, c.depth
    n_pix = cam.width * cam.height

    def by_key():
        return _nearest(pix, depth)

    def by_minimum_at():
        zbuf = np.full(n_pix, np.inf)
        np.minimum.at(zbuf, pix, depth)
        return np.flatnonzero(depth == zbuf[pix])

    def by_lexsort():
        order = np.lexsort((depth, pix))
        ps = pix[order]
        first = np.ones(order.size, bool)
        first[1:] = ps[1:] != ps[:-1]
        return order[first]

    def by_unique():
        order = np.argsort(depth)
        _, first = np.unique(pix[order], return_index=True)
        return order[first]

    ref = np.sort(by_key())
    out = {}
    for name, fn in (("key argsort", by_key), ("minimum.at", by_minimum_at),
                     ("lexsort", by_lexsort), ("argsort+unique", by_unique)):
        assert np.array_equal(np.sort(fn()), ref), name
        t0 = time.perf_counter()
        for _ in range(repeats):
            fn()
        out[name] = (time.perf_counter() - t0) / repeats * 1e3
    return pix.size, out


def _worker(args):
    size, seconds = args
    return bench_raster(size, seconds)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="timing window per measurement")
    ap.add_argument("--parallel", type=int, default=0, help="also run N raster processes at once")
    args = ap.parse_args(argv)
    if not BODY.is_file():
        print(f"body mesh not found at {BODY}: run from a clone next to shared/", file=sys.stderr)
        return 1
    sys.path.insert(0, str(ROOT))
    import cv2

    cv2.setNumThreads(1)
    verts, faces, _ = load_body()
    print(f"body: {len(verts)} vertices, {len(faces)} triangles; 8-camera ring, distortion on")
    print(f"load average before: {os.getloadavg()[0]:.2f} ({os.cpu_count()} cores)")
    print("camera-frames/s; silhouette vs cv2.fillPoly: worst IoU over the 8 cameras painted at")
    print("1x and at 4x resolution, mean pixels only in ours / only in the 4x reference")
    print(f"{'size':>10} {'raster/s':>9} {'frame/s':>8} {'+jpeg/s':>8} {'IoU 1x':>7} "
          f"{'IoU 4x':>7} {'only ours':>10} {'only ref':>9} {'fillPoly/s':>11}")
    for size in SIZES:
        r = bench_raster(size, args.seconds)
        f = bench_frame(size, args.seconds, False)
        j = bench_frame(size, args.seconds, True)
        iou1, iou4, ours, ref, fp_rate = compare_fillpoly(size)
        print(f"{size[0]:>5}x{size[1]:<4} {r:9.1f} {f:8.1f} {j:8.1f} {iou1:7.4f} {iou4:7.4f} "
              f"{ours:10.1f} {ref:9.1f} {fp_rate:11.1f}")
    print("nearest-fragment resolution (ms per camera-frame, same fragments):")
    for size in SIZES[1:]:
        n, times = compare_resolvers(size)
        print(f"  {size[0]}x{size[1]} ({n} fragments): "
              + ", ".join(f"{k} {v:.2f}" for k, v in times.items()))
    if args.parallel > 1:
        for size in SIZES:
            with mp.get_context("spawn").Pool(args.parallel) as pool:
                rates = pool.map(_worker, [(size, args.seconds)] * args.parallel)
            print(f"raster, {args.parallel} processes at {size[0]}x{size[1]}: "
                  f"{sum(rates):.1f} camera-frames/s in all")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
