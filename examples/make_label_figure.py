"""Regenerate ``docs/img/pose2sim_labels.png``: Eq. 1 labels of the Pose2Sim demo, 4 views.

Labels the real Pose2Sim balancing trial (``../shared/pose2sim-demo``: the Demo_SinglePerson
videos with the S00 BODY_25B OpenPose detections) at one frame, crops every view around the
subject, puts the views side by side and reduces the colours (k-means) so that the PNG stays
small.

Usage::

    python examples/make_label_figure.py [--frame 50] [--height 360] [--out docs/img/pose2sim_labels.png]
"""

from __future__ import annotations

import argparse
import logging
import tempfile
from pathlib import Path

import cv2
import numpy as np

from semvol_cli.imaging.overlays import draw_labels, montage
from semvol_cli.io.capture import load_capture
from semvol_cli.io.stores import open_store
from semvol_cli.pipeline.label import write_label_store

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT.parent / "shared" / "pose2sim-demo"
CAPTURE = DEMO / "Demo_SinglePerson"
POSE = DEMO / "S00_Demo_Session/S00_P00_SingleParticipant/S00_P00_T01_BalancingTrial/pose"


def quantize(image: np.ndarray, colours: int) -> np.ndarray:
    """The image with ``colours`` k-means colours (deterministic)."""
    cv2.setRNGSeed(0)
    z = image.reshape(-1, 3).astype(np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 20, 1.0)
    _, idx, centres = cv2.kmeans(z, colours, None, criteria, 2, cv2.KMEANS_PP_CENTERS)
    return centres.astype(np.uint8)[idx.ravel()].reshape(image.shape)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frame", type=int, default=50)
    parser.add_argument("--height", type=int, default=360)
    parser.add_argument("--colours", type=int, default=64)
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "img" / "pose2sim_labels.png")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    with tempfile.TemporaryDirectory() as tmp, load_capture(
            CAPTURE, frames=range(args.frame, args.frame + 1)) as cap:
        store = Path(tmp) / "labels.zarr"
        write_label_store(cap, None, store, keypoints_dir=POSE)
        g = open_store(store, stage="labels")
        views = []
        for c, name in enumerate(cap.names):
            frame = cap.read(name, args.frame)
            h, w = frame.shape[:2]
            kp = g["keypoints"][0, c]
            overlay = draw_labels(frame, g["labels"][0, c, :h, :w], kp)
            ok = kp[:, 2] > 0
            lo, hi = kp[ok, :2].min(axis=0), kp[ok, :2].max(axis=0)
            pad = 0.12 * float((hi - lo).max())
            x0, y0 = np.maximum(lo - pad, 0).astype(int)
            x1, y1 = np.minimum(hi + pad, [w, h]).astype(int)
            views.append(overlay[y0:y1, x0:x1])
    image = quantize(montage(views, height=args.height), args.colours)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), image, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    logging.info("%s: %dx%d, %.0f KB", args.out, image.shape[1], image.shape[0],
                 args.out.stat().st_size / 1e3)


if __name__ == "__main__":
    main()
