"""Package a `semvol train` run as the default model shipped in semvol_cli/data/models/.

Writes ``volumetric_default.pt`` (the run's ``model.pt`` with its floating-point weights stored as
float16, which ``load_state_dict`` widens back to float32 on load: half the size — unless that moves
the joints by more than 1 mm on random volumes, checked here, in which case float32 is kept) and
``volumetric_default.json`` (provenance: the run's config, history and the command given).

Run: ``python benchmarks/package_default_model.py RUN_DIR --command "semvol train ..."``
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
from pathlib import Path

import torch

OUT = Path(__file__).resolve().parents[1] / "semvol_cli" / "data" / "models"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("--command", required=True, help="the exact command that trained the run")
    ap.add_argument("--out", type=Path, default=OUT)
    args = ap.parse_args()

    from semvol_cli.io.model_file import CHECKPOINT, read_checkpoint, read_model_file, write_model_file
    from semvol_cli.models import build_model

    data = read_model_file(args.run)
    half = {k: v.half() if v.is_floating_point() else v for k, v in data.weights.items()}
    # the float16 weights must give the same joints as the float32 ones (to well under a millimetre)
    config = data.config
    full, packed = build_model(config).eval(), build_model(config).eval()
    full.load_state_dict(data.weights)
    packed.load_state_dict(half)
    x = (torch.rand(8, config.in_channels, config.grid, config.grid, config.grid) > 0.7).float()
    with torch.no_grad():
        diff = (full.generator.joints(x) - packed.generator.joints(x)).abs().max().item()
    unit_mm = data.grid["size_m"] / 2 * 1000
    print(f"float16 weights move the joints by at most {diff * unit_mm:.3f} mm on random volumes")
    weights = half
    if diff * unit_mm > 1.0:
        print("more than 1 mm: the weights are kept as float32")
        weights = data.weights
    training = data.training
    ckpt = args.run / CHECKPOINT
    if training.phase == "stream" and ckpt.is_file():  # what --init-from needs to continue the stream
        training = read_checkpoint(ckpt, fix="package a finished run").training
    out = dataclasses.replace(data, weights=weights, training=training,
                              extra=dict(data.extra) | {"packaged_from": str(args.run)})
    args.out.mkdir(parents=True, exist_ok=True)
    dst = args.out / "volumetric_default.pt"
    write_model_file(dst, out)
    config_json = json.loads((args.run / "config.json").read_text())
    history = (args.run / "history.csv").read_text().splitlines()
    meta = {"file": dst.name, "sha256": hashlib.sha256(dst.read_bytes()).hexdigest(), "bytes": dst.stat().st_size,
            "command": args.command, "run_config": config_json, "history_csv": history,
            "phases_done": list(data.training.phases_done)}
    (args.out / "volumetric_default.json").write_text(json.dumps(meta, indent=1) + "\n")
    print(f"wrote {dst} ({dst.stat().st_size / 1e6:.2f} MB) and volumetric_default.json")


if __name__ == "__main__":
    main()
