"""The measurement behind ``semvol infer``'s fusion defaults: MPJPE over ``λ`` and the smoothing.

Reads what ``benchmarks/paper_tables.py OUT`` left: the 2-camera result stores of the shipped
model (``OUT/evals/gan__main__c2/results``) and the labels of the same 2 views
(``OUT/test/<set>/<capture>/labels_c2.zarr``), re-fuses the network's joints (``joints_lstm``, or
``joints`` of a store made before the fusion) with every ``(λ, σ)`` of the grid and prints the
mean MPJPE over the captures (mm) against their true joints::

    python benchmarks/fusion_sweep.py /work/tables

The held-out captures served to choose the defaults (docs/model.md, "Fusing with the 2D
detections", says so and what checked them elsewhere).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def load(out: Path, cams: int = 2) -> list[dict]:
    import zarr

    from semvol_cli.io.capture import CAPTURE_TOML, load_capture, read_capture_meta
    from semvol_cli.io.joints_csv import read_joints_csv
    from semvol_cli.stages.infer import lstm_joints_name

    results = sorted((out / "evals" / f"gan__main__c{cams}" / "results").glob("*.zarr"))
    if not results:
        raise SystemExit(f"{out}: no evals/gan__main__c{cams}/results; run benchmarks/paper_tables.py first")
    items = []
    for store in results:
        g = zarr.open_group(str(store), mode="r")
        block = dict(g.attrs["semvol"])
        capture = Path(block["capture"])
        labels = next(out.glob(f"test/*/{store.stem}/labels_c{cams}.zarr"))
        frames = np.asarray(g["frame_index"][:])
        f_gt, gt = read_joints_csv(capture / "joints3d.csv")
        index = {int(f): i for i, f in enumerate(f_gt)}
        with load_capture(capture, frames=slice(0, 1)) as cap:
            rig = cap.rig
        items.append({"name": store.stem, "prior": np.asarray(g[lstm_joints_name(g)][:]),
                      "frames": frames, "truth": gt[[index[int(f)] for f in frames]], "labels": labels, "rig": rig,
                      "views": list(block["cameras"]),
                      "fps": read_capture_meta(capture / CAPTURE_TOML).fps})
    return items


def mpjpe_mm(joints: np.ndarray, truth: np.ndarray) -> float:
    """Mean joint error over the frames and joints both have, mm."""
    return float(1000 * np.nanmean(np.linalg.norm(joints - truth, axis=-1)))


def capture_errors(items: list[dict], config) -> dict[str, float]:
    """MPJPE (mm) of each capture of :func:`load` with its joints fused as ``config`` says."""
    from semvol_cli.stages.fuse import fuse_with_labels

    return {it["name"]: mpjpe_mm(fuse_with_labels(it["prior"], it["frames"], labels=it["labels"], rig=it["rig"],
                                                  views=it["views"], config=config, fps=it["fps"]).joints, it["truth"])
            for it in items}


def main() -> None:
    from semvol_cli.geometry.fusion import FusionConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path, help="the output folder of benchmarks/paper_tables.py")
    ap.add_argument("--weights", default="0.01,0.03,0.1,0.3,1", help="λ values, comma-separated")
    ap.add_argument("--smooth", default="0,0.033,0.067,0.1", help="smoothing σ in seconds, comma-separated")
    ap.add_argument("--agree", default="0,0.05,0.1,0.15,0.2", help="ray agreement gates in metres (at the default "
                    "λ and σ), comma-separated")
    args = ap.parse_args()
    items = load(args.out)
    weights = [float(v) for v in args.weights.split(",")]
    smooth = [float(v) for v in args.smooth.split(",")]

    def score(cfg: FusionConfig) -> float:
        return float(np.mean(list(capture_errors(items, cfg).values())))

    net = np.mean([mpjpe_mm(it["prior"], it["truth"]) for it in items])
    print(f"{len(items)} held-out captures, 2 cameras; the network alone (LSTM): {net:.1f} mm")
    agree = FusionConfig().agree_m
    print(f"\nλ against σ, rays agreeing within {agree:g} m (the default):")
    print("| λ \\ σ (s) | " + " | ".join(f"{s:g}" for s in smooth) + " |")
    print("|---|" + "---:|" * len(smooth))
    for w in weights:
        cells = [f"{score(FusionConfig(prior_weight=w, smooth_s=s)):.1f}" for s in smooth]
        print(f"| {w:g} | " + " | ".join(cells) + " |", flush=True)
    gates = [float(v) for v in args.agree.split(",")]
    print("\nthe agreement gate (m; 0: none) at the default λ and σ:")
    print("| gate | " + " | ".join(f"{g:g}" for g in gates) + " |")
    print("|---|" + "---:|" * len(gates))
    print("| MPJPE (mm) | " + " | ".join(f"{score(FusionConfig(agree_m=g)):.1f}" for g in gates) + " |")


if __name__ == "__main__":
    import logging

    logging.disable(logging.INFO)
    main()
