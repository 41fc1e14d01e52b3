"""Held-out evaluation as a user runs it: `semvol infer` on capture folders, against their truth.

For each capture folder (made with settings training never used: held-out performers, body and
scene seeds, lighting) and each model, runs ``semvol infer CAPTURE --cams N --start-view V`` for
the view sets below, and scores the network alone (``joints_raw``, ``joints_lstm``, ``joints_refined``) and the
default fused output (``joints``) against ``joints3d.csv``; the baseline is ``semvol triangulate``
of the built-in detector's labels of the same views, labelled alone (``semvol label --views``: their
left and right resolved over those views, as ``infer`` resolves its own; before 2026-12-23 night the
labels of every camera were triangulated, whose sides resolved over all 8 flattered the 2-view
baseline, still printed as the last column). The network's and the fused figures are also given on
the joint-frames the triangulation has (it leaves some out). Prints one Markdown table per model and
writes ``results.json``.

View sets: 8-camera rigs get 2 neighbouring views from two start views, 4 views and all 8; 4-camera
rigs 2 neighbouring views from two start views and all 4.

Run: ``python benchmarks/heldout_eval.py CAPTURE... -o OUT [--model NAME=PATH ...] [--refiner PATH]``
(the packaged default model and refiner when none is given; ``--refiner none``: without one).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.stores import open_store, semvol_attrs
from semvol_cli.metrics.pose import joint_errors_mm


def _semvol(*args) -> None:
    cmd = [sys.executable, "-m", "semvol_cli", *map(str, args)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")


def _view_sets(n: int) -> list[tuple[int, str]]:
    if n >= 8:
        return [(2, "cam_01"), (2, "cam_05"), (4, "cam_01"), (8, "cam_01")]
    return [(2, "cam_01"), (2, "cam_03"), (n, "cam_01")]


def _errors(pred: np.ndarray, frames: np.ndarray, truth: dict[int, np.ndarray]) -> np.ndarray:
    rows = [(p, truth[int(f)]) for p, f in zip(pred, frames, strict=True) if int(f) in truth]
    p = np.stack([r[0] for r in rows])
    t = np.stack([r[1] for r in rows])
    return joint_errors_mm(p, t)


def _summ(e: np.ndarray) -> dict[str, float]:
    return {"mpjpe_mm": float(np.nanmean(e)), "missing": float(np.isnan(e).mean())}


def _on_triangulated(pred: np.ndarray, frames: np.ndarray, tri: dict[int, np.ndarray],
                     truth: dict[int, np.ndarray]) -> float:
    """MPJPE (mm) of ``pred`` on the joint-frames the triangulation has (it leaves some out): the
    like-for-like comparison with its figure."""
    has = np.array([np.isfinite(tri[int(f)]).all(axis=-1) if int(f) in tri else np.zeros(pred.shape[1], bool)
                    for f in frames])
    return float(np.nanmean(_errors(np.where(has[..., None], pred, np.nan), frames, truth)))


def _triangulation(cap: Path, work: Path, views: list[str], n_cams: int,
                   truth: dict[int, np.ndarray]) -> tuple[dict[str, float], dict[int, np.ndarray]]:
    """The baseline of a view set: ``semvol triangulate`` of the built-in detector's labels of
    those views alone (``semvol label --views``: their left and right resolved over them, as
    ``infer`` resolves its own), its figures and its joints by frame."""
    if len(views) == n_cams:
        labels = work / "labels.zarr"
    else:
        labels = work / f"labels_{'_'.join(views)}.zarr"
        if not labels.exists():
            _semvol("label", cap, "--mattes", work / "mattes.zarr", "--views", ",".join(views), "-o", labels)
    tri = work / f"tri_{'_'.join(views)}.csv"
    if not tri.exists():
        _semvol("triangulate", cap, "-l", labels, "-o", tri)
    tf, tj = read_joints_csv(tri)
    return _summ(_errors(tj, tf, truth)), {int(f): j for f, j in zip(tf, tj, strict=True)}


def _all_camera_sides(cap: Path, work: Path, cams: int, start: str, truth: dict[int, np.ndarray]) -> dict[str, float]:
    """The earlier baseline: the views triangulated from the labels of every camera (their sides
    resolved over all of them)."""
    old = work / f"tri_{cams}_{start}.csv"
    if not old.exists():
        _semvol("triangulate", cap, "-l", work / "labels.zarr", "--cams", cams, "--start-view", start, "-o", old)
    of, oj = read_joints_csv(old)
    return _summ(_errors(oj, of, truth))


def evaluate_capture(cap: Path, models: dict[str, str], out: Path, refiner: str | None = None) -> list[dict]:
    work = out / cap.name
    work.mkdir(parents=True, exist_ok=True)
    frames, joints = read_joints_csv(cap / "joints3d.csv")
    truth = {int(f): j for f, j in zip(frames, joints, strict=True)}
    n_cams = sum(1 for line in (cap / "calibration.toml").read_text().splitlines() if line.startswith("name ="))
    if not (work / "labels.zarr").exists():
        _semvol("mattes", cap, "-o", work / "mattes.zarr")
        _semvol("label", cap, "--mattes", work / "mattes.zarr", "-o", work / "labels.zarr")
    rows = []
    for cams, start in _view_sets(n_cams):
        results = {}
        for name, model in models.items():
            res = work / f"{name}_{cams}_{start}.zarr"
            if not res.exists():
                extra = () if refiner is None else ("--no-refine",) if refiner == "none" else ("--refiner", refiner)
                _semvol("infer", cap, "--cams", cams, "--start-view", start, "--model", model, *extra, "-o", res)
            results[name] = res
        views = list(semvol_attrs(open_store(next(iter(results.values())), stage="result"))["cameras"])
        base, tri_by_frame = _triangulation(cap, work, views, n_cams, truth)
        all_sides = base if len(views) == n_cams else _all_camera_sides(cap, work, cams, start, truth)
        for name, res in results.items():
            g = open_store(res, stage="result")
            fi = np.asarray(g["frame_index"][:])
            row = {"capture": cap.name, "model": name, "cams": cams, "start": start, "views": views,
                   "triangulate": base, "triangulate_all_camera_sides": all_sides}
            for key in ("joints_raw", "joints_lstm", "joints_refined", "joints"):
                if key not in g:  # a store from before the joint refiner: its LSTM's
                    row[key] = row["joints_lstm"]
                    continue
                row[key] = _summ(_errors(np.asarray(g[key][:]), fi, truth))
                row[key]["on_triangulated_mm"] = _on_triangulated(np.asarray(g[key][:]), fi, tri_by_frame, truth)
            rows.append(row)
            print(f"{cap.name} {name} {cams} cams from {start}: raw {row['joints_raw']['mpjpe_mm']:.1f}, lstm "
                  f"{row['joints_lstm']['mpjpe_mm']:.1f}, refined {row['joints_refined']['mpjpe_mm']:.1f}, fused "
                  f"{row['joints']['mpjpe_mm']:.1f}, triangulate "
                  f"{base['mpjpe_mm']:.1f} mm ({100 * base['missing']:.0f} % missing; on its joint-frames the network "
                  f"{row['joints_lstm']['on_triangulated_mm']:.1f}, fused {row['joints']['on_triangulated_mm']:.1f}); "
                  f"triangulated from labels with all {n_cams} cameras' sides {all_sides['mpjpe_mm']:.1f}", flush=True)
    return rows


def table(rows: list[dict], model: str) -> str:
    lines = [f"### {model}", "", "| capture | cams | start | network (raw) | network (LSTM) | network (refined) | "
             "fused (default) | triangulate | tri. missing | fused where tri. has | tri., all cameras' sides |",
             "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        if r["model"] != model:
            continue
        lines.append(f"| {r['capture']} | {r['cams']} | {r['start']} | {r['joints_raw']['mpjpe_mm']:.1f} | "
                     f"{r['joints_lstm']['mpjpe_mm']:.1f} | {r['joints_refined']['mpjpe_mm']:.1f} | "
                     f"{r['joints']['mpjpe_mm']:.1f} | "
                     f"{r['triangulate']['mpjpe_mm']:.1f} | {100 * r['triangulate']['missing']:.0f} % | "
                     f"{r['joints']['on_triangulated_mm']:.1f} | {r['triangulate_all_camera_sides']['mpjpe_mm']:.1f} |")
    for cams in sorted({r["cams"] for r in rows}):
        sel = [r for r in rows if r["model"] == model and r["cams"] == cams]
        if sel:
            m = {k: np.mean([r[k]["mpjpe_mm"] for r in sel]) for k in ("joints_raw", "joints_lstm", "joints_refined",
                                                                      "joints", "triangulate")}
            on = np.mean([r["joints"]["on_triangulated_mm"] for r in sel])
            sides = np.mean([r["triangulate_all_camera_sides"]["mpjpe_mm"] for r in sel])
            lines.append(f"| **mean, {cams} cams** | {cams} | | {m['joints_raw']:.1f} | {m['joints_lstm']:.1f} | "
                         f"{m['joints_refined']:.1f} | "
                         f"{m['joints']:.1f} | {m['triangulate']:.1f} | | {on:.1f} | {sides:.1f} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("captures", type=Path, nargs="+")
    ap.add_argument("-o", "--output", type=Path, required=True)
    ap.add_argument("--model", action="append", default=[], help="NAME=PATH (repeat)")
    ap.add_argument("--refiner", default=None, help="refiner file for infer --refiner (none: --no-refine)")
    args = ap.parse_args()
    root = Path(__file__).resolve().parents[1]
    models = dict(m.split("=", 1) for m in args.model) or {
        "default": str(root / "semvol_cli" / "data" / "models" / "volumetric_default.pt")}
    args.output.mkdir(parents=True, exist_ok=True)
    rows = []
    for cap in args.captures:
        rows += evaluate_capture(cap, models, args.output, args.refiner)
    (args.output / "results.json").write_text(json.dumps(rows, indent=1))
    for name in models:
        print()
        print(table(rows, name))


if __name__ == "__main__":
    main()
