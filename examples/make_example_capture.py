"""Regenerate the bundled example capture ``semvol_cli/data/example_capture``.

Usage::

    python examples/make_example_capture.py            # the bundled capture, replaced in place
    python examples/make_example_capture.py OUT --cameras 4 --frames 30 --size 640 360
"""

from __future__ import annotations

import argparse
import logging
import time
from pathlib import Path

from semvol_cli.synth.example import write_example_capture

BUNDLED = Path(__file__).resolve().parents[1] / "semvol_cli" / "data" / "example_capture"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dest", nargs="?", type=Path, default=BUNDLED,
                        help="capture folder to write (default: the bundled example)")
    parser.add_argument("--cameras", type=int, default=8)
    parser.add_argument("--frames", type=int, default=12)
    parser.add_argument("--size", type=int, nargs=2, default=(320, 180), metavar=("W", "H"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    start = time.perf_counter()
    dest = write_example_capture(args.dest, n_cameras=args.cameras, n_frames=args.frames,
                                 size=tuple(args.size), seed=args.seed, overwrite=True)
    total = sum(p.stat().st_size for p in dest.rglob("*") if p.is_file())
    logging.info("%s: %.2f MB in %.1f s", dest, total / 1e6, time.perf_counter() - start)


if __name__ == "__main__":
    main()
