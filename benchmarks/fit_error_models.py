"""Measure a 2D detector's errors, in the terms of the streamed samples' detector-error model.

For view-frames with a reference (a synthetic capture's true 2D joints, or the reprojection of a
triangulation of all cameras for a real take), prints what
:class:`semvol_cli.training.detector_noise.DetectorNoise` draws: the jitter as a fraction of the
person's size (robust: 1.4826 x median absolute error per axis; body and extremities apart), the
share of whole-view left/right swaps and of single limb-pair swaps, of outliers (> 10 % of the
person's size after the swap is undone) and of misses (confidence below 0.3 or no position),
beside the model's defaults.

Run:
  python benchmarks/fit_error_models.py --synthetic CAPTURE:LABELS [...]       # e.g. the cpm on held-out renders
  python benchmarks/fit_error_models.py --real CAPTURE:LABELS:JOINTS_CSV [...]  # e.g. OpenPose on Pose2Sim
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from semvol_cli.imaging.joint_maps import person_scale_px
from semvol_cli.io.capture import load_capture
from semvol_cli.io.joints2d_csv import read_joints2d_csv
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.stores import open_store, semvol_attrs
from semvol_cli.training.detector_noise import _ARM, _EXTREMITY, _LEG, SWAP, DetectorNoise

MIN_CONF = 0.3


def _pairs_synthetic(capture: Path, labels: Path):
    g = open_store(labels, stage="labels")
    cams = list(semvol_attrs(g)["cameras"])
    kp = np.asarray(g["keypoints"][:])
    frames = np.asarray(g["frame_index"][:])
    for c, cam in enumerate(cams):
        fr, uv, _ = read_joints2d_csv(capture / "ground_truth" / "joints2d" / f"{cam}.csv")
        truth = {int(f): u for f, u in zip(fr, uv, strict=True)}
        for t, f in enumerate(frames):
            if int(f) in truth:
                yield kp[t, c], truth[int(f)]


def _pairs_real(capture: Path, labels: Path, joints_csv: Path):
    g = open_store(labels, stage="labels")
    cams = list(semvol_attrs(g)["cameras"])
    kp = np.asarray(g["keypoints"][:])
    frames = np.asarray(g["frame_index"][:])
    jf, jw = read_joints_csv(joints_csv)
    world = {int(f): j for f, j in zip(jf, jw, strict=True)}
    with load_capture(capture) as cap:
        rig = cap.rig
    for c, cam in enumerate(cams):
        camera = rig[cam]
        for t, f in enumerate(frames):
            if int(f) in world:
                pix, depth = camera.project(world[int(f)])
                yield kp[t, c], np.where((depth > 0)[:, None], pix, np.nan)


def fit(pairs) -> dict[str, float]:
    body, ext, swaps_view, swaps_limb, outliers, misses, seen, joints = [], [], 0, 0, 0, 0, 0, 0
    for det, ref in pairs:
        ok_ref = np.isfinite(ref).all(axis=1)
        if ok_ref.sum() < 8:
            continue
        s = person_scale_px(np.concatenate([ref, ok_ref[:, None].astype(float)], axis=1))
        if s < 10:
            continue
        seen += 1
        found = (det[:, 2] >= MIN_CONF) & np.isfinite(det[:, :2]).all(axis=1)
        misses += int((~found & ok_ref).sum())
        joints += int(ok_ref.sum())
        both = found & ok_ref

        def err(p, both=both, ref=ref):
            return np.linalg.norm(p[both] - ref[both], axis=1).mean() if both.any() else np.inf

        d = det[:, :2].copy()
        if err(d[SWAP]) < 0.7 * err(d):
            swaps_view += 1
            d = d[SWAP]
        else:
            for limb in (_ARM, _LEG):
                a, b = limb["Left"], limb["Right"]
                alt = d.copy()
                alt[a + b] = d[b + a]
                if err(alt) < 0.85 * err(d):
                    swaps_limb += 1
                    d = alt
                    break
        e = (d - ref) / s
        dist = np.linalg.norm(e, axis=1)
        out = both & (dist > 0.1)
        outliers += int(out.sum())
        keep = both & ~out
        body.append(e[keep & ~_EXTREMITY])
        ext.append(e[keep & _EXTREMITY])
    b = np.concatenate(body) if body else np.zeros((0, 2))
    x = np.concatenate(ext) if ext else np.zeros((0, 2))

    def robust(v):
        return float(1.4826 * np.median(np.abs(v - np.median(v, axis=0)))) if len(v) else float("nan")

    jb, jx = robust(b), robust(x)
    return {"view_frames": seen, "jitter_body": jb, "jitter_extremity": jx, "extremity_factor": jx / jb,
            "swap_view": swaps_view / max(seen, 1), "swap_limb": swaps_limb / max(seen, 1),
            "outlier": outliers / max(joints, 1), "miss": misses / max(joints, 1)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--synthetic", action="append", default=[], help="CAPTURE:LABELS (2D truth in the capture)")
    ap.add_argument("--real", action="append", default=[], help="CAPTURE:LABELS:JOINTS_CSV (reference triangulation)")
    args = ap.parse_args()
    d = DetectorNoise()
    print(f"model defaults: jitter {d.jitter[0]:.3f}-{d.jitter[1]:.3f} of the person's size, extremities x"
          f"{d.extremity_factor}, swap_view {d.swap_view}, swap_limb {d.swap_limb}, outlier {d.outlier}, "
          f"miss {d.miss[0]}-{d.miss[1]}")
    for spec in args.synthetic:
        cap, lab = spec.split(":")
        print(f"{cap} ({lab}):", _fmt(fit(_pairs_synthetic(Path(cap), Path(lab)))))
    for spec in args.real:
        cap, lab, csv = spec.split(":")
        print(f"{cap} ({lab} vs {csv}):", _fmt(fit(_pairs_real(Path(cap), Path(lab), Path(csv)))))


def _fmt(r: dict[str, float]) -> str:
    return (f"{r['view_frames']} view-frames: jitter {r['jitter_body']:.4f} (body), {r['jitter_extremity']:.4f} "
            f"(extremities, x{r['extremity_factor']:.2f}); swap_view {r['swap_view']:.3f}, swap_limb "
            f"{r['swap_limb']:.3f}, outlier {r['outlier']:.3f}, miss {r['miss']:.3f}")


if __name__ == "__main__":
    main()
