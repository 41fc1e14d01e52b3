"""Benchmark of the built-in ``cpm`` joint detector: accuracy on unseen subjects and images/s.

* **accuracy** (:func:`semvol_cli.evaluation.evaluate_labeller.evaluate_labeller`): PCK@0.1 of the
  joints' box diagonal over the visible joints, and the per-pixel Eq. 1 label accuracy inside
  the true silhouette, on the held-out sequences of the unseen subjects (``test_unseen`` split)
  of a ``semvol synth dataset`` folder (every ``--frame-step``-th frame of every camera); once
  with the true silhouette as the matte (one pass on its box) and once without a matte (a
  whole-image pass, then one on the box of its keypoints);
* **speed**: ``CPMDetector.detect`` (crop, network, peaks, belief maps resampled to the frame)
  on the first images of the set, with ``CPMDetector(threads=T)`` for each ``--threads``;
  images/s by wall clock and by CPU time of this process (the rate on idle cores).  Wall-clock
  rates depend on what else runs on the machine: the load average is printed.

Every capture's cameras are scored together: with ``--sides auto`` (the default, as ``semvol
label``) a detector that orders left and right by image position has them made consistent across
the views and with the body first (:mod:`semvol_cli.geometry.sides`), what a labels store holds.
The PCK ignoring left/right identity (a joint may match its mirror joint) is printed beside it.

Run: ``python benchmarks/bench_cpm.py DATASET [--model cpm.pt] [--frame-step 4] [--threads 1 2] [--sides auto]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("dataset", type=Path, help="a `semvol synth dataset` folder (or test captures)")
    ap.add_argument("--model", type=Path, default=None, help="cpm weights (default: packaged)")
    ap.add_argument("--split", default="test_unseen")
    ap.add_argument("--frame-step", type=int, default=4)
    ap.add_argument("--threads", type=int, nargs="+", default=[2, 1])
    ap.add_argument("--speed-images", type=int, default=60)
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    ap.add_argument("--sides", default="auto", choices=["auto", "resolve", "keep"],
                    help="left/right made consistent across each capture's cameras before scoring (as `semvol label`)")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import torch

    from semvol_cli.detectors.cpm import CPMDetector
    from semvol_cli.evaluation.evaluate_labeller import evaluate_labeller
    from semvol_cli.io.capture import load_capture
    from semvol_cli.training.train_labeller import find_captures

    caps = find_captures([args.dataset], split=args.split)
    print(f"load average {os.getloadavg()[0]:.2f}; {len(caps)} {args.split} captures")
    report: dict = {"captures": [str(c) for c in caps], "frame_step": args.frame_step}
    torch.set_num_threads(args.threads[0])
    for use_matte in (True, False):
        ev = evaluate_labeller(caps, CPMDetector(model=args.model), frame_step=args.frame_step,
                               use_matte=use_matte, sides=args.sides)
        key = "with_matte" if use_matte else "no_matte"
        report[key] = ev.to_dict()
        la = "n/a" if ev.label_accuracy is None else f"{100 * ev.label_accuracy:.1f} %"
        print(f"{key:10s}: {ev.images} images, PCK@0.1 {100 * ev.pck:.1f} % of {ev.joints} visible joints, "
              f"label accuracy inside the matte {la}; sides resolved across views: {ev.sides_resolved}; "
              f"PCK ignoring left/right identity {100 * ev.pck_any_side:.1f} %")
        worst = sorted(ev.pck_per_joint.items(), key=lambda kv: kv[1])[:5]
        print("            worst joints: " + ", ".join(f"{n} {100 * v:.0f} %" for n, v in worst))
        px = ev.error_px_median_per_joint
        groups = {"torso": ("Hips", "Spine1", "Neck", "Head", "LeftShoulder", "RightShoulder"),
                  "legs": ("LeftLeg", "LeftFoot", "RightLeg", "RightFoot"), "shoulders": ("LeftArm", "RightArm"),
                  "elbows": ("LeftForeArm", "RightForeArm"), "wrists": ("LeftHand", "RightHand"),
                  "hand ends": ("LeftHandEnd", "RightHandEnd")}
        print(f"            error of the detected visible joints: median {ev.error_px_median:.2f} px, 90th "
              f"percentile {ev.error_px_p90:.2f} px; medians " +
              ", ".join(f"{g} {sum(px[n] for n in names) / len(names):.2f}" for g, names in groups.items()))
    images = []
    with load_capture(caps[0]) as cap:
        for name in cap.names:
            for f in cap.frames:
                if len(images) < args.speed_images:
                    images.append(cap.read(name, f))
    h, w = images[0].shape[:2]
    matte = None
    speed = {}
    for threads in args.threads:
        torch.set_num_threads(threads)
        det = CPMDetector(model=args.model, threads=threads)  # the detector's passes default to 1 thread
        det.prepare(cameras=["c"], sizes={"c": (w, h)}, frames=[0])
        for mode in ("with_matte", "no_matte"):
            m = None
            if mode == "with_matte":
                import numpy as np

                matte = np.zeros((h, w), np.float32)
                matte[h // 8: h - h // 8, w // 3: w - w // 3] = 1.0
                m = matte
            det.detect(images[0], camera="c", index=0, matte=m)
            t, c = time.perf_counter(), time.process_time()
            for im in images:
                det.detect(im, camera="c", index=0, matte=m)
            wall, cpu = time.perf_counter() - t, time.process_time() - c
            speed[f"{mode}_threads{threads}"] = {"images_per_s": len(images) / wall,
                                                 "images_per_cpu_s": len(images) / cpu}
            print(f"speed {mode:10s} threads {threads}: {len(images) / wall:6.1f} images/s wall, "
                  f"{len(images) / cpu:6.1f} per CPU-second ({w}x{h} frames, input "
                  f"{det.predictor.config.input_size} px)")
    report["speed"] = speed
    print(f"load average {os.getloadavg()[0]:.2f}")
    if args.json:
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
