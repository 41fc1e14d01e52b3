"""Real footage as a user runs it: `semvol infer --labels` on the Pose2Sim take, per camera pair.

For each pair of neighbouring cameras of the Pose2Sim demo (4 real portrait cameras, no 3D
truth), runs ``semvol infer CAPTURE --cams 2 --start-view V --labels OPENPOSE --model M`` (a
streamed model makes its semantic channels from those OpenPose keypoints; every model fuses with
them) and reports, on the 14 joints BODY_25B measures directly, the distance of the network's
joints alone (``joints_raw``, ``joints_lstm``) and of the fused output (``joints``) from the
triangulation of all 4 cameras' detections, and ``semvol evaluate-2d``'s reprojection error in
the 2 cameras the pair did not use, against the pair's own triangulation.

Run (after ``semvol label CAPTURE --keypoints POSE -o op.zarr`` and ``semvol triangulate CAPTURE
--labels op.zarr -o tri4.csv``, as in ``examples/own_capture_pose2sim.sh``)::

    python benchmarks/pose2sim_infer_eval.py CAPTURE op.zarr tri4.csv -o OUT --model M [--frames 0:100]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from semvol_cli.imaging.joint_sets import derived_joints
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.stores import open_store
from semvol_cli.joints import JOINT_NAMES


def _semvol(*args) -> None:
    r = subprocess.run([sys.executable, "-m", "semvol_cli", *map(str, args)], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"semvol {' '.join(map(str, args))}\n{r.stderr[-2000:]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("capture", type=Path)
    ap.add_argument("labels", type=Path)
    ap.add_argument("reference", type=Path, help="the 4-view triangulation CSV")
    ap.add_argument("-o", "--output", type=Path, required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--frames", default="0:100")
    ap.add_argument("--refiner", default=None, help="refiner file for infer --refiner (none: --no-refine)")
    ap.add_argument("--starts", default="cam01,cam02,cam03,cam04")
    args = ap.parse_args()
    args.output.mkdir(parents=True, exist_ok=True)
    measured = [i for i, n in enumerate(JOINT_NAMES) if n not in derived_joints("body25b")]
    rf, rj = read_joints_csv(args.reference)
    ref = {int(f): j[measured] for f, j in zip(rf, rj, strict=True)}
    rows = []
    for start in args.starts.split(","):
        res = args.output / f"result_{start}.zarr"
        if not res.exists():
            extra = () if args.refiner is None else ("--no-refine",) if args.refiner == "none" else (
                "--refiner", args.refiner)
            _semvol("infer", args.capture, "--cams", 2, "--start-view", start, "--labels", args.labels, "--frames",
                    args.frames, "--model", args.model, *extra, "-o", res)
        ev = args.output / f"evaluate_2d_{start}"
        if not ev.exists():
            _semvol("evaluate-2d", res, "--labels", args.labels, "-o", ev, "--no-plots")
        g = open_store(res, stage="result")
        fi = np.asarray(g["frame_index"][:])
        row = {"start": start}
        for key in ("joints_raw", "joints_lstm", "joints_refined", "joints"):
            j = np.asarray(g[key if key in g else "joints_lstm"][:])[:, measured]
            d = [np.linalg.norm(j[i] - ref[int(f)], axis=-1) for i, f in enumerate(fi) if int(f) in ref]
            row[key] = float(np.nanmean(np.stack(d))) * 1000
        row["evaluate_2d"] = json.loads((ev / "metrics.json").read_text())
        rows.append(row)
        print(f"{start}+next: network raw {row['joints_raw']:.1f} mm, LSTM {row['joints_lstm']:.1f} mm, refined "
              f"{row['joints_refined']:.1f} mm, fused "
              f"{row['joints']:.1f} mm from the 4-view triangulation", flush=True)
    (args.output / "results.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
