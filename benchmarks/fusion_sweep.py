"""The measurement behind ``semvol infer``'s fusion defaults: MPJPE over ``λ`` and the smoothing.

Reads what ``benchmarks/paper_tables.py OUT`` left: the 2-camera result stores of the shipped
model (``OUT/evals/gan__main__c2/results``) and the labels of the same 2 views
(``OUT/test/<set>/<capture>/labels_c2.zarr``), re-fuses the network's joints (``joints_lstm``, or
``joints`` of a store made before the fusion) with every ``(λ, σ)`` of the grid, the agreement
gates and the gap fill settings, and prints the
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
    from semvol_cli.pipeline.infer import lstm_joints_name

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
    from semvol_cli.pipeline.fuse import fuse_with_labels

    return {it["name"]: mpjpe_mm(fuse_with_labels(it["prior"], it["frames"], labels=it["labels"], rig=it["rig"],
                                                  views=it["views"], config=config, fps=it["fps"]).joints, it["truth"])
            for it in items}


BREAKDOWN_GROUPS = (
    ("torso and head", ("Hips", "LowerBack", "Spine1", "Neck", "Head", "HeadEnd", "LeftShoulder", "RightShoulder")),
    ("hips to feet", ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LeftToeEnd", "RightUpLeg", "RightLeg",
                      "RightFoot", "RightToeBase", "RightToeEnd")),
    ("shoulders (Arm)", ("LeftArm", "RightArm")),
    ("elbows (ForeArm)", ("LeftForeArm", "RightForeArm")),
    ("wrists and hand ends", ("LeftHand", "LeftHandEnd", "RightHand", "RightHandEnd")),
)


def breakdown(items: list[dict], config) -> list[dict]:
    """Where the fused error comes from, per joint group (rows of :data:`BREAKDOWN_GROUPS`).

    Per group: the median 2D error (px) of the views' detections against the true joints'
    projections, the share of joint-frames with 0 / 1 / 2+ agreeing rays and the fused MPJPE
    (mm) of each, and the network's MPJPE.
    """
    from semvol_cli.geometry.fusion import usable_rays
    from semvol_cli.joints import JOINT_NAMES
    from semvol_cli.pipeline.fuse import detection_rays, fuse_with_labels

    px_err, rays, fused_err, net_err = [], [], [], []
    for it in items:
        det = detection_rays(it["labels"], rig=it["rig"], views=it["views"], frames=it["frames"])
        kp = det.keypoints
        cams = list(it["rig"].subset(det.views))
        truth_px = np.stack([cam.project(it["truth"])[0] for cam in cams], axis=1)
        px_err.append(np.linalg.norm(kp[..., :2] - truth_px, axis=-1))  # (T, V, J), NaN where missed
        rays.append(usable_rays(it["prior"], det.centres, det.directions, kp[..., 2],
                                min_confidence=config.min_confidence, agree_m=config.agree_m).sum(axis=1))
        fused = fuse_with_labels(it["prior"], it["frames"], labels=it["labels"], rig=it["rig"], views=it["views"],
                                 config=config, fps=it["fps"]).joints
        fused_err.append(np.linalg.norm(fused - it["truth"], axis=-1))
        net_err.append(np.linalg.norm(it["prior"] - it["truth"], axis=-1))
    px, n, fe, ne = (np.concatenate(a) for a in (px_err, rays, fused_err, net_err))
    rows = []
    for label, names in BREAKDOWN_GROUPS:
        cols = [JOINT_NAMES.index(name) for name in names]
        counts = np.minimum(n[:, cols], 2)
        row = {"group": label, "detection_median_px": float(np.nanmedian(px[:, :, cols])),
               "network_mm": 1000 * float(ne[:, cols].mean()), "fused_mm": 1000 * float(fe[:, cols].mean())}
        for k in (0, 1, 2):
            m = counts == k
            row[f"share_{k}"] = float(m.mean())
            row[f"fused_{k}_mm"] = 1000 * float(fe[:, cols][m].mean()) if m.any() else None
        rows.append(row)
    return rows


def main() -> None:
    from semvol_cli.geometry.fusion import FusionConfig

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path, help="the output folder of benchmarks/paper_tables.py")
    ap.add_argument("--weights", default="auto,0.01,0.03,0.1,0.3,1", help="λ values (auto: estimated per take), "
                    "comma-separated")
    ap.add_argument("--smooth", default="0,0.033,0.067,0.1", help="smoothing σ in seconds, comma-separated")
    ap.add_argument("--agree", default="0,0.05,0.1,0.15,0.2", help="ray agreement gates in metres (at the default "
                    "λ and σ), comma-separated")
    ap.add_argument("--gap-fill", default="0,0.2,1,3", help="gap fill spans in seconds (at the default λ and σ), "
                    "comma-separated")
    ap.add_argument("--lone-ray", default="0,0.2,0.3,0.5", help="lone ray distances in metres, comma-separated")
    ap.add_argument("--breakdown", action="store_true", help="also print where the fused error comes from, "
                    "per joint group (detection error, agreeing rays)")
    args = ap.parse_args()
    items = load(args.out)
    weights = [v if v == "auto" else float(v) for v in args.weights.split(",")]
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
        label = w if isinstance(w, str) else f"{w:g}"
        print(f"| {label} | " + " | ".join(cells) + " |", flush=True)
    gates = [float(v) for v in args.agree.split(",")]
    print("\nthe agreement gate (m; 0: none) at the default λ and σ:")
    print("| gate | " + " | ".join(f"{g:g}" for g in gates) + " |")
    print("|---|" + "---:|" * len(gates))
    print("| MPJPE (mm) | " + " | ".join(f"{score(FusionConfig(agree_m=g)):.1f}" for g in gates) + " |")
    spans = [float(v) for v in args.gap_fill.split(",")]
    lone = [float(v) for v in args.lone_ray.split(",")]
    print("\nthe gap fill (s; 0: off) against the lone ray distance (m; 0: off) at the default λ, σ and gate:")
    print("| gap fill \\ lone ray | " + " | ".join(f"{m:g}" for m in lone) + " |")
    print("|---|" + "---:|" * len(lone))
    for g in spans:
        cells = [f"{score(FusionConfig(gap_fill_s=g, lone_ray_m=m)):.1f}" for m in lone]
        print(f"| {g:g} | " + " | ".join(cells) + " |", flush=True)
    if args.breakdown:
        print("\nwhere the fused error comes from (default fusion; detections of the 2 views against the true "
              "joints' projections):")
        print("| joints | detection median (px) | network (mm) | fused (mm) | 2+ agreeing rays: share, fused (mm) "
              "| 1 ray | none: share, fused (mm) |")
        print("|---|---:|---:|---:|---:|---:|---:|")

        def cell(share: float, mm: float | None) -> str:
            return f"{100 * share:.0f} %" + ("" if mm is None else f", {mm:.1f}")

        for r in breakdown(items, FusionConfig()):
            print(f"| {r['group']} | {r['detection_median_px']:.1f} | {r['network_mm']:.1f} | {r['fused_mm']:.1f} | "
                  f"{cell(r['share_2'], r['fused_2_mm'])} | {cell(r['share_1'], r['fused_1_mm'])} | "
                  f"{cell(r['share_0'], r['fused_0_mm'])} |")


if __name__ == "__main__":
    import logging

    logging.disable(logging.INFO)
    main()
