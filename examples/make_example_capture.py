"""Regenerate the bundled example capture ``semvol_cli/data/example_capture``.

The bundled capture is synthetic (``semvol synth``): a randomly shaped and dressed body walking
(the bundled CMU 02_01 clip) in the 8-camera TotalCapture-like studio, 30 frames at 320 x 180, JPEG,
with its ground truth (joints3d.csv, 2D joints, occupancy).  ``--analytic`` writes the older analytic
capsule capture instead (``semvol_cli.synth.example``; the tests use it for exact silhouettes).

Usage::

    python examples/make_example_capture.py            # the bundled capture, replaced in place
    python examples/make_example_capture.py OUT --frames 60 --size 640 360 --jpeg 90
    python examples/make_example_capture.py OUT --analytic --cameras 4 --frames 12
"""

from __future__ import annotations

import argparse
import logging
import subprocess
import time
from pathlib import Path

BUNDLED = Path(__file__).resolve().parents[1] / "semvol_cli" / "data" / "example_capture"
#: the bundled example's settings (JPEG quality 65 keeps a frame under 8 kB, the package under 3 MB)
EXAMPLE = {"seed": 0, "frames": 30, "size": (320, 180), "jpeg": 65}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dest", nargs="?", type=Path, default=BUNDLED,
                        help="capture folder to write (default: the bundled example)")
    parser.add_argument("--analytic", action="store_true", help="the analytic capsule scene instead")
    parser.add_argument("--cameras", type=int, default=8, help="(analytic only)")
    parser.add_argument("--frames", type=int, default=EXAMPLE["frames"])
    parser.add_argument("--size", type=int, nargs=2, default=EXAMPLE["size"], metavar=("W", "H"))
    parser.add_argument("--jpeg", type=int, default=EXAMPLE["jpeg"], help="JPEG quality of the frames")
    parser.add_argument("--seed", type=int, default=EXAMPLE["seed"])
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    start = time.perf_counter()
    if args.analytic:
        from semvol_cli.synth.example import write_example_capture

        dest = write_example_capture(args.dest, n_cameras=args.cameras, n_frames=args.frames,
                                     size=tuple(args.size), seed=args.seed, overwrite=True)
    else:
        from semvol_cli.pipeline.synth import write_synth_capture
        from semvol_cli.synth.config import SynthConfig

        cfg = SynthConfig(seed=args.seed, rig="ring8", size=tuple(args.size), max_frames=args.frames,
                          jpeg_quality=args.jpeg, masks=False, subject="synthetic subject (seed 0)",
                          sequence="walking (CMU 02_01, first second)")
        dest = write_synth_capture(cfg, args.dest, overwrite=True).path
    total = sum(p.stat().st_size for p in dest.rglob("*") if p.is_file())
    du = subprocess.run(["du", "-sh", str(dest)], capture_output=True, text=True).stdout.split()[0]
    logging.info("%s: %.2f MB in files, %s on disk (du), in %.1f s", dest, total / 1e6, du,
                 time.perf_counter() - start)


if __name__ == "__main__":
    main()
