"""``build-pvh`` from store to store over a long take: speed and bounded memory.

Writes a synthetic mattes store (an 8-camera 1920x1080 ring, a moving blob) of N frames, then runs
the build-pvh stage (2 views, 64^3) on it in a fresh process for N = 100 and N = 1000 and prints
frames/s and the peak resident memory of each: memory must not grow with the length of the take.

Run: ``python benchmarks/bench_pvh_store.py [--frames 1000] [--cams 2]``
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def write_mattes(path: Path, n: int, cams) -> None:
    import cv2

    from semvol_cli.io.stores import create_store

    w, h = cams[0].size
    with create_store(path, stage="mattes", overwrite=True,
                      attrs={"cameras": [c.name for c in cams],
                             "image_sizes": [list(c.size) for c in cams]}) as g:
        arr = g.create_array("matte", shape=(n, len(cams), h, w), chunks=(1, 1, h, w), dtype="uint8",
                             fill_value=0, dimension_names=("t", "camera", "y", "x"))
        g.create_array("frame_index", data=np.arange(n, dtype=np.int64), chunks=(n,),
                       dimension_names=("t",))
        rng = np.random.default_rng(0)
        base = np.stack([rng.normal(0, 0.15, 800), rng.normal(0, 0.12, 800), rng.uniform(0.05, 1.75, 800)], 1)
        buf = np.zeros((len(cams), h, w), np.uint8)
        for t in range(n):
            pts = base + [0.5 * np.sin(t / 50), 0.5 * np.cos(t / 70), 0]
            buf[:] = 0
            for c, cam in enumerate(cams):
                uv, _ = cam.project(pts)
                for u, v in uv[cam.in_image(uv)].astype(int):
                    cv2.circle(buf[c], (int(u), int(v)), 20, 255, -1)
            arr[t] = buf


def child(mattes: str, out: str, n_views: int) -> None:
    from bench_pvh import ring

    from semvol_cli.geometry.rig import Rig
    from semvol_cli.pipeline.pvh import PVHStoreConfig, build_pvh_store

    rig = Rig(cameras=tuple(ring(8)))
    views = list(rig.neighbours(n_views).names)
    t0 = time.perf_counter()
    res = build_pvh_store(rig, Path(mattes), Path(out), PVHStoreConfig(views=views), overwrite=True)
    dt = time.perf_counter() - t0
    print(json.dumps({"frames": res.frames, "present": res.present, "seconds": dt,
                      "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--cams", type=int, default=2)
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child[0], args.child[1], args.cams)
        return
    sys.path.insert(0, str(HERE))
    from bench_pvh import ring

    from semvol_cli.geometry.rig import Rig

    rig = Rig(cameras=tuple(ring(8)))
    cams = list(rig.neighbours(args.cams))  # mattes only for the views used
    with tempfile.TemporaryDirectory() as tmp:
        print(f"build-pvh store to store: {args.cams} of 8 views, 64^3, 1920x1080 mattes")
        for n in sorted({100, args.frames}):
            m = Path(tmp) / f"m{n}.zarr"
            t0 = time.perf_counter()
            write_mattes(m, n, cams)
            print(f"  wrote a {n}-frame mattes store in {time.perf_counter() - t0:.1f} s")
            out = subprocess.run([sys.executable, __file__, "--cams", str(args.cams), "--child", str(m),
                                  str(Path(tmp) / f"p{n}.zarr")], capture_output=True, text=True,
                                 check=True, cwd=HERE)
            r = json.loads(out.stdout.strip().splitlines()[-1])
            print(f"  {n:>5} frames: {r['frames'] / r['seconds']:6.1f} frames/s (zarr read + locate + "
                  f"PVH + zarr write), peak RSS {r['peak_rss_mib']:.0f} MiB, {r['present']} with subject")


if __name__ == "__main__":
    main()
