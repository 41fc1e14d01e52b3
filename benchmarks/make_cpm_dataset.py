"""Render the synthetic set the shipped ``cpm`` weights were trained on (docs/labels.md).

A TotalCapture-like dataset (``semvol synth dataset`` with a custom size: many short sequences
rather than a few long ones, a small occupancy cube since only the images and the 2D joints are
used), plus a few single captures of random extra subjects (other bodies, clothes, rooms and
rigs) for appearance variety.  The held-out sequences of the unseen subjects S4 and S5 are the
test set.

    python benchmarks/make_cpm_dataset.py OUT --mocap ../shared/mocap [--extra 8] [--workers 2]
"""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from semvol_cli.pipeline.synth import write_synth_capture
from semvol_cli.synth.config import SynthConfig
from semvol_cli.training import synth_dataset as sd

PRESET = sd.DatasetPreset(name="cpm", frames=20, rig="ring8", size=(320, 180), grid_resolution=16,
                          supersample=1, train_sequences=16, test_sequences=3, masks=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--mocap", type=Path, required=True)
    ap.add_argument("--extra", type=int, default=8, help="single captures of random extra subjects")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO)
    sd.PRESETS[PRESET.name] = PRESET
    plan = sd.plan_dataset(args.out / "dataset", args.mocap, preset=PRESET.name, seed=args.seed)
    sd.write_dataset(plan, workers=args.workers)
    train = [c for c in plan.captures if c.split == "train"]
    for k in range(args.extra):
        c = train[(7 * k) % len(train)]
        dest = args.out / "extra" / f"X{k + 1}"
        if dest.is_dir():
            continue
        cfg = SynthConfig(motion=str(plan.mocap / c.clip), fps=30.0, start=c.start, max_frames=PRESET.frames,
                          rig="ring8", size=PRESET.size, seed=1000 + args.seed + k, grid_resolution=16,
                          supersample=1, masks=False, subject=f"X{k + 1}")
        write_synth_capture(cfg, dest, workers=args.workers)


if __name__ == "__main__":
    main()
