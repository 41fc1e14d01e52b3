"""Which semantic channels: the encoder phase on the same pair stores, with and without them.

Builds (or reuses) the pair stores of a ``semvol synth dataset`` with the ``--semantic`` form, then
trains the encoder phase twice from the same seed, on the same samples, rotations and schedule:
once on every channel of the pairs (occupancy + semantic), once on the occupancy channel alone
(``TrainOptions.channels``). Prints the validation MPJPE (mm) after every epoch of both: the
joint half of the measurement behind ``semvol train``'s default (docs/results.md, "Which
semantic channels"; the volume half is Table 3 of ``paper_tables.py``).

Run: ``python benchmarks/semantic_ablation.py DATASET OUT [--pairs DIR] [--semantic parts]
[--epochs 8] [--steps 500] [--cams 2] [--starts 4] [--seed 0] [--threads 1]``
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path


def run(dataset: Path, out: Path, *, pairs: Path | None, semantic: str, epochs: int, steps: int,
        cams: tuple[int, ...], starts: int, seed: int, detector: str = "cpm", batch: int | None = None,
        model_json: dict | None = None) -> dict[str, list[float]]:
    """Train both encoders; returns ``{"all": [...], "occupancy": [...]}``, the validation MPJPE
    per epoch (mm)."""
    from semvol_cli.models import ModelConfig, get_preset
    from semvol_cli.training.pairs import PairsConfig, build_pairs
    from semvol_cli.training.train import TrainOptions, train

    config = get_preset("cpu")
    if model_json:
        config = ModelConfig.from_dict(config.to_dict() | model_json)
    pcfg = PairsConfig(cams=cams, starts=starts, resolution=config.grid, semantic=semantic,
                       detector=detector)
    stores = list(build_pairs(dataset, pairs or out / "pairs", config=pcfg).stores)
    curves = {}
    for name, channels in (("all", None), ("occupancy", ("occupancy",))):
        opts = TrainOptions(phases=("encoder",), epochs=(epochs, 0, 0), cams=cams, seed=seed, steps_per_epoch=steps,
                            batch_size=batch, channels=channels)
        run_dir = out / name
        train(stores, run_dir, config=config, options=opts, resume=run_dir.exists(),
              data_info={"data": str(dataset), "semantic_ablation": name})
        with open(run_dir / "history.csv", newline="") as f:
            curves[name] = [float(r["val_mpjpe_mm"]) for r in csv.DictReader(f) if r["phase"] == "encoder"]
    return curves


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dataset", type=Path)
    ap.add_argument("out", type=Path)
    ap.add_argument("--pairs", type=Path, default=None, help="pair-store cache (default OUT/pairs)")
    ap.add_argument("--semantic", default="parts", choices=("parts", "dual"))
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--steps", type=int, default=500, help="steps per epoch")
    ap.add_argument("--cams", default="2")
    ap.add_argument("--starts", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    import torch

    from semvol_cli.cli._common import setup_logging

    torch.set_num_threads(args.threads)
    setup_logging()
    curves = run(args.dataset, args.out, pairs=args.pairs, semantic=args.semantic, epochs=args.epochs,
                 steps=args.steps, cams=tuple(int(c) for c in args.cams.split(",")), starts=args.starts,
                 seed=args.seed)
    print("| epoch | " + " | ".join(str(i + 1) for i in range(len(curves["all"]))) + " |")
    print("|---" * (len(curves["all"]) + 1) + "|")
    for name, label in (("occupancy", "occupancy alone"), ("all", f"occupancy + {args.semantic}")):
        print(f"| {label} | " + " | ".join(f"{v:.1f}" for v in curves[name]) + " |")
    a, o = curves["all"][-1], curves["occupancy"][-1]
    print(f"last epoch: {a:.1f} vs {o:.1f} mm ({100 * (o - a) / o:+.0f} % with the semantic channels)")


if __name__ == "__main__":
    main()
