"""2D precision of the built-in ``cpm`` detector per test-time variant, against the true 2D joints.

For every capture (a synthetic one, with ``ground_truth/joints2d/<cam>.csv``) and every frame of the
ground truth (every ``--frame-step``-th), the packaged cpm runs on every camera the way ``semvol label``
does: the frame's views in one batch (:meth:`CPMPredictor.predict_many`), each cropped by the box of
its matte from the capture's ``semvol mattes`` store (``MATTES_ROOT/<capture name>/mattes.zarr``, read
by the label stage's reader), the maps' merged sides pulled apart. Variants:

* network: the crop as is, or also mirrored (``flip``: :func:`~semvol_cli.detectors.cpm_model.flip_merged_maps`),
  at the packaged ``input_size`` or at the ``--sizes`` given (same weights, :meth:`CPM.resized`);
* decoder: each of :data:`~semvol_cli.detectors.cpm_model.DECODERS`, on the same maps
  (:func:`~semvol_cli.detectors.cpm.frame_keypoints`: what ``CPMPredictor(decoder=...)`` returns).

Error: the pixel distance of each joint in front of the camera (hidden ones included, as the labels
of ``semvol label`` are scored elsewhere; ``visible``: those the renderer saw) to its true position;
left and right are scored per limb chain in the assignment nearer the truth (the detector's sides
are ``"image"``; the label stage resolves them across the views, which moves the figures by under
0.1 px and is not measured here). Joints the detector misses are counted apart (``missing``).
``--stores-root`` also scores the keypoints of an existing labels store (``ROOT/<capture
name>/labels.zarr``) the same way: the baseline variant must give the same figures.

Time: the wall-clock and CPU seconds of ``predict_many`` per crop (the network pass, the crops, side
separation and the default decoder), and of each decoder alone; the load average is printed (the
machine is shared).

Run: ``python benchmarks/cpm_precision.py /work/eval/caps/* -o OUT.json --mattes-root /work/eval/out8``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import zarr

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from semvol_cli.detectors.cpm import CPMPredictor, frame_keypoints, load_cpm  # noqa: E402
from semvol_cli.detectors.cpm_model import DECODERS  # noqa: E402
from semvol_cli.io.capture import load_capture  # noqa: E402
from semvol_cli.io.joints2d_csv import read_joints2d_csv  # noqa: E402
from semvol_cli.joints import JOINT_GROUPS, JOINT_NAMES, N_JOINTS, SIDE_CHAINS  # noqa: E402
from semvol_cli.pipeline.label import _Mattes  # noqa: E402

#: joint groups of :data:`JOINT_GROUPS` with left and right together
GROUPS: dict[str, list[int]] = {}
for _name, _joints in JOINT_GROUPS:
    GROUPS.setdefault(_name.removeprefix("left_").removeprefix("right_"), []).extend(
        JOINT_NAMES.index(j) for j in _joints)


def nearer_sides(kp: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """``kp`` (26, 2+) with each limb chain's left and right in the assignment nearer ``uv`` (26, 2)."""
    out = np.array(kp, dtype=np.float64)
    for lefts, rights in SIDE_CHAINS.values():
        lo, ro = list(lefts), list(rights)
        keep = np.linalg.norm(out[lo + ro, :2] - uv[lo + ro], axis=1)
        swap = np.linalg.norm(out[ro + lo, :2] - uv[lo + ro], axis=1)
        both = np.isfinite(keep) & np.isfinite(swap)
        if both.any() and swap[both].sum() < keep[both].sum():
            out[lo + ro] = out[ro + lo]
    return out


def errors(kp: np.ndarray, uv: np.ndarray, visible: np.ndarray) -> np.ndarray:
    """(2, 26) pixel errors after :func:`nearer_sides` of the joints with a true position, and of the
    visible ones (NaN elsewhere, inf: missing)."""
    d = np.linalg.norm(nearer_sides(kp, uv)[:, :2] - uv, axis=1)
    d[~np.isfinite(d)] = np.inf
    d[~np.isfinite(uv).all(axis=1)] = np.nan
    return np.stack([d, np.where(visible, d, np.nan)])


def summary(err: np.ndarray) -> dict:
    """Median, mean, p90, p99 (px) of the found joints, per group too, and of the visible ones;
    missing joints counted."""
    e = np.asarray(err).reshape(-1, 2, N_JOINTS)
    vis, e = e[:, 1], e[:, 0]
    counted = np.isfinite(e) | np.isinf(e)

    def figs(a: np.ndarray) -> dict:
        a = a[np.isfinite(a)]
        return {"median": float(np.median(a)), "mean": float(a.mean()), "p90": float(np.percentile(a, 90)),
                "p99": float(np.percentile(a, 99)), "n": int(a.size)}

    out = figs(e.ravel())
    out["missing"] = int(np.isinf(e).sum())
    out["counted"] = int(counted.sum())
    out["groups"] = {g: figs(e[:, js].ravel()) for g, js in GROUPS.items()}
    out["visible"] = figs(vis.ravel())
    return out


def capture_truth(root: Path, names: list[str]) -> tuple[list[int], dict]:
    """Frames with ground truth in every camera and ``{camera: {frame: (uv, visible)}}``."""
    truth = {}
    for n in names:
        frames, uv, vis = read_joints2d_csv(root / "ground_truth" / "joints2d" / f"{n}.csv")
        truth[n] = {int(f): (uv[i], vis[i]) for i, f in enumerate(frames)}
    common = sorted(set.intersection(*(set(t) for t in truth.values())))
    return common, truth


def run(args: argparse.Namespace) -> dict:
    model, meta = load_cpm(args.model)
    sizes = args.sizes or [model.config.input_size]
    nets = [(size, flip) for size in sizes for flip in (False, True)]
    predictors = {(size, flip): CPMPredictor(model.resized(size), flip_test=flip) for size, flip in nets}
    errs: dict[str, list] = {}
    times: dict[str, list[float]] = {}
    crops = 0
    store_errs: list = []
    for root in args.captures:
        cap = load_capture(root)
        names = list(cap.names)
        frames, truth = capture_truth(root, names)
        frames = frames[::args.frame_step]
        sizes_px = {n: cap.source(n).size for n in names}
        mattes = _Mattes(args.mattes_root / root.name / "mattes.zarr", names, sizes_px, frames, cap.provenance)
        store = None
        if args.stores_root is not None:
            g = zarr.open_group(str(args.stores_root / root.name / "labels.zarr"), mode="r")
            order = [list(g.attrs["semvol"]["cameras"]).index(n) for n in names]
            store = ({int(f): t for t, f in enumerate(g["frame_index"][:])}, np.asarray(g["keypoints"][:]), order)
        for f in frames:
            images = [cap.read(n, f) for n in names]
            frame_mattes = mattes.read_frame(f)
            ms = [frame_mattes[n] for n in names]
            crops += len(names)
            for (size, flip), pred in predictors.items():
                t0, c0 = time.perf_counter(), time.process_time()
                results = pred.predict_many(images, ms)
                times.setdefault(f"net {size} {'flip' if flip else 'direct'}", []).append(
                    (time.perf_counter() - t0, time.process_time() - c0))
                for dec in DECODERS:
                    key = f"{size}px {'flip' if flip else 'direct'} {dec}"
                    t0, c0 = time.perf_counter(), time.process_time()
                    kps = [frame_keypoints(r.maps, r.transform, im.shape[:2], decoder=dec)
                           for r, im in zip(results, images, strict=True)]
                    times.setdefault(f"decode {dec}", []).append((time.perf_counter() - t0, time.process_time() - c0))
                    for n, kp in zip(names, kps, strict=True):
                        errs.setdefault(key, []).append(errors(kp, *truth[n][f]))
            if store is not None and f in store[0]:
                for c, n in enumerate(names):
                    store_errs.append(errors(store[1][store[0][f], store[2][c]], *truth[n][f]))
        print(f"{root.name}: {len(frames)} frames x {len(names)} cameras", flush=True)
    report = {"captures": [str(c) for c in args.captures], "frame_step": args.frame_step, "crops": crops,
              "model": meta["recorded"], "load_average": os.getloadavg()[0],
              "variants": {k: summary(np.array(v)) for k, v in errs.items()},
              "time_per_crop_ms": {k: {"wall": 1e3 * sum(t[0] for t in v) / crops,
                                       "cpu": 1e3 * sum(t[1] for t in v) / crops} for k, v in times.items()}}
    if store_errs:
        report["variants"]["store labels.zarr"] = summary(np.array(store_errs))
    return report


def print_report(report: dict) -> None:
    groups = list(GROUPS)
    print(f"\n{report['crops']} crops; load average {report['load_average']:.2f}")
    print(f"{'variant':28s} {'median':>6s} {'mean':>6s} {'p90':>6s} {'p99':>6s} {'miss':>5s}  "
          + " ".join(f"{g[:10]:>10s}" for g in groups) + "  (group medians, px)")
    for k, v in report["variants"].items():
        print(f"{k:28s} {v['median']:6.2f} {v['mean']:6.2f} {v['p90']:6.2f} {v['p99']:6.2f} {v['missing']:5d}  "
              + " ".join(f"{v['groups'][g]['median']:10.2f}" for g in groups))
    print("\nvisible joints only: median / mean / p90 px")
    for k, v in report["variants"].items():
        f = v["visible"]
        print(f"  {k:26s} {f['median']:6.2f} {f['mean']:6.2f} {f['p90']:6.2f}")
    print("\ntime per crop (ms): wall / cpu")
    for k, v in report["time_per_crop_ms"].items():
        print(f"  {k:24s} {v['wall']:7.2f} / {v['cpu']:7.2f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("captures", type=Path, nargs="+", help="synthetic capture folders with ground_truth/joints2d")
    ap.add_argument("-o", "--output", type=Path, required=True, help="the figures as JSON")
    ap.add_argument("--mattes-root", type=Path, required=True,
                    help="folder holding <capture name>/mattes.zarr (`semvol mattes` of each capture)")
    ap.add_argument("--stores-root", type=Path, default=None,
                    help="also score <capture name>/labels.zarr under this folder")
    ap.add_argument("--model", type=Path, default=None, help="cpm weights (default: packaged)")
    ap.add_argument("--sizes", type=int, nargs="+", default=None,
                    help="crop sides to run the weights at (default: the model's own)")
    ap.add_argument("--frame-step", type=int, default=1)
    args = ap.parse_args(argv)
    report = run(args)
    print_report(report)
    args.output.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
