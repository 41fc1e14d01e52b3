"""What left and right cost the 2-view fused joints: the fusion re-run with the detections' sides
as they are, and with the sides of each view's leg and arm chains taken from the truth.

Reads what ``benchmarks/heldout_eval.py`` left in its output folder: per capture the 2-view result
stores of a model (``OUT/<capture>/<model>_2_<start>.zarr``) and the labels of the same views
labelled alone (``labels_<views>.zarr``). For each, the network's joints (``joints_lstm``) are fused
again (:func:`semvol_cli.pipeline.fuse.fuse_with_labels`, the default :class:`FusionConfig`) with

* the detections as they are (what ``semvol infer`` did: the check that the re-run matches);
* the network deciding the legs' sides as well as the arms' (``FusionConfig(side_chains=("arms", "legs"))``);
* each view-frame's leg chain swapped where that brings its joints nearer the true joints'
  projections (an oracle of the legs' sides), and the same for legs and arms (``sides="labels"``,
  so that the fusion's own choice of the arms does not undo it);

and prints the mean MPJPE (mm) of each, then, per joint of the leg chain, the share of frames whose
2-view triangulation (the views' left with left, right with right) has left and right exchanged in
3D against the truth, and the share where the network's joints have.

Run: ``python benchmarks/sides_headroom.py OUT CAPTURES_FOLDER [--model NAME]`` (CAPTURES_FOLDER
holds the capture folders by the names of OUT's sub-folders).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

import semvol_cli.pipeline.fuse as fuse
from semvol_cli.geometry.fusion import FusionConfig
from semvol_cli.geometry.triangulation import triangulate_dlt
from semvol_cli.io.capture import CAPTURE_TOML, load_capture, read_capture_meta
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.stores import open_store, semvol_attrs
from semvol_cli.joints import JOINT_NAMES, SIDE_CHAINS


def load(out: Path, captures: Path, model: str) -> list[dict]:
    """The 2-view result stores of ``model`` under ``out``, with their labels, rig and truth."""
    items = []
    for folder in sorted(p for p in out.iterdir() if p.is_dir()):
        for store in sorted(folder.glob(f"{model}_2_*.zarr")):
            g = open_store(store, stage="result")
            views = list(semvol_attrs(g)["cameras"])
            cap = captures / folder.name
            f_gt, gt = read_joints_csv(cap / "joints3d.csv")
            row = {int(f): i for i, f in enumerate(f_gt)}
            frames = np.asarray(g["frame_index"][:])
            with load_capture(cap, frames=slice(0, 1)) as c:
                rig = c.rig
            items.append({"name": f"{folder.name}/{store.stem}", "prior": np.asarray(g["joints_lstm"][:]),
                          "frames": frames, "truth": gt[[row[int(f)] for f in frames]], "rig": rig, "views": views,
                          "labels": folder / f"labels_{'_'.join(views)}.zarr",
                          "fps": read_capture_meta(cap / CAPTURE_TOML).fps})
    return items


def oracle_sides(rays: fuse.DetectionRays, cameras: list, truth: np.ndarray, chains: tuple[str, ...]
                 ) -> fuse.DetectionRays:
    """``rays`` with each view-frame's chains swapped where the swap brings them nearer the truth's
    projections (summed pixel distance over the chain's joints)."""
    kp = rays.keypoints.copy()
    true_px = np.stack([cam.project(truth)[0] for cam in cameras], axis=1)  # (T, V, 26, 2)
    for name in chains:
        left, right = (list(c) for c in SIDE_CHAINS[name])

        def cost(a, b):
            return np.nansum(np.linalg.norm(kp[..., a, :2] - true_px[..., b, :], axis=-1), axis=-1)

        swap = (cost(right, left) + cost(left, right)) < (cost(left, left) + cost(right, right))
        held = kp[..., left, :].copy()
        kp[..., left, :] = np.where(swap[..., None, None], kp[..., right, :], held)
        kp[..., right, :] = np.where(swap[..., None, None], held, kp[..., right, :])
    directions = np.stack([cam.keypoint_rays(kp[:, i, :, :2]) for i, cam in enumerate(cameras)], axis=1)
    return dataclasses.replace(rays, keypoints=kp, directions=directions)


def fused_mm(items: list[dict], chains: tuple[str, ...] | None, config: FusionConfig | None = None) -> float:
    """Mean over ``items`` of the fused MPJPE (mm), with the oracle sides of ``chains`` (None: as detected),
    by ``config`` (default: :class:`FusionConfig`'s, ``sides="labels"`` with an oracle)."""
    original = fuse.detection_rays
    errors = []
    try:
        for it in items:
            if chains is not None:
                cams = list(it["rig"].subset(it["views"]))
                fuse.detection_rays = lambda *a, _it=it, _cams=cams, **k: oracle_sides(  # noqa: E731
                    original(*a, **k), _cams, _it["truth"], chains)
            cfg = config or (FusionConfig() if chains is None else FusionConfig(sides="labels"))
            joints = fuse.fuse_with_labels(it["prior"], it["frames"], labels=it["labels"], rig=it["rig"],
                                           views=it["views"], config=cfg, fps=it["fps"]).joints
            errors.append(1000 * np.nanmean(np.linalg.norm(joints - it["truth"], axis=-1)))
    finally:
        fuse.detection_rays = original
    return float(np.mean(errors))


def _exchanged(x: np.ndarray, truth: np.ndarray, a: int, b: int) -> np.ndarray:
    """``(T,)``: whether joints ``a`` and ``b`` of ``x`` lie nearer the truth's ``b`` and ``a`` than its own."""
    keep = np.linalg.norm(x[:, a] - truth[:, a], axis=-1) + np.linalg.norm(x[:, b] - truth[:, b], axis=-1)
    swap = np.linalg.norm(x[:, a] - truth[:, b], axis=-1) + np.linalg.norm(x[:, b] - truth[:, a], axis=-1)
    return swap < keep


def handedness_errors(items: list[dict]) -> dict[str, tuple[float, float]]:
    """Per joint of the leg chain: the share of frames (where left and right are 10 cm apart or more)
    whose 2-view triangulation, and whose network joints, have left and right exchanged in 3D."""
    left, right = (list(c) for c in SIDE_CHAINS["legs"])
    counts = np.zeros((len(left), 3))
    for it in items:
        rays = fuse.detection_rays(it["labels"], rig=it["rig"], views=it["views"], frames=it["frames"])
        cams = list(it["rig"].subset(rays.views))
        pix = rays.keypoints[..., :2]
        w = np.isfinite(pix).all(-1).astype(float)
        flat = np.nan_to_num(pix).transpose(1, 0, 2, 3).reshape(len(cams), -1, 2)
        tri = triangulate_dlt(cams, flat, w.transpose(1, 0, 2).reshape(len(cams), -1)).reshape(pix.shape[0], -1, 3)
        t, net = it["truth"], it["prior"]
        for k, (a, b) in enumerate(zip(left, right, strict=True)):
            apart = np.linalg.norm(t[:, a] - t[:, b], axis=-1) >= 0.1
            counts[k] += (apart.sum(), (_exchanged(tri, t, a, b) & apart).sum(),
                          (_exchanged(net, t, a, b) & apart).sum())
    return {JOINT_NAMES[a][4:]: (c[1] / max(c[0], 1), c[2] / max(c[0], 1)) for a, c in zip(left, counts, strict=True)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path, help="the output folder of benchmarks/heldout_eval.py")
    ap.add_argument("captures", type=Path, help="the folder holding the capture folders")
    ap.add_argument("--model", default="default", help="the model name given to heldout_eval.py")
    args = ap.parse_args()
    items = load(args.out, args.captures, args.model)
    if not items:
        raise SystemExit(f"{args.out}: no {args.model}_2_*.zarr result stores; run benchmarks/heldout_eval.py first")
    print(f"{len(items)} two-view result stores of {args.model!r}; fused MPJPE, mm (mean over them):")
    print("| sides | fused |\n|---|---:|")
    for label, chains in (("as detected (infer's own)", None), ("legs from the truth", ("legs",)),
                          ("legs and arms from the truth", ("legs", "arms"))):
        print(f"| {label} | {fused_mm(items, chains):.1f} |")
    print(f"| legs and arms by the network (side_chains arms, legs) | "
          f"{fused_mm(items, None, FusionConfig(side_chains=('arms', 'legs'))):.1f} |")
    print("\nleft and right exchanged in 3D (frames where they are >= 10 cm apart):")
    print("| joint | 2-view triangulation | network |\n|---|---:|---:|")
    for name, (tri, net) in handedness_errors(items).items():
        print(f"| {name} | {100 * tri:.0f} % | {100 * net:.0f} % |")


if __name__ == "__main__":
    main()
