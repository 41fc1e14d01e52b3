"""Draw the contact sheet of a synthetic capture: every camera of one frame, and one with its 2D joints.

Renders frame ``--frame`` of a 640 x 360 ``semvol synth`` take in memory (nothing is written but
the PNG) and tiles the 8 cameras, downscaled, with a ninth tile: a copy of ``--overlay-camera``
with the ground-truth 2D joints (green: visible, red: hidden) and the bones between them.

Usage::

    python examples/make_contact_sheet.py                      # docs/img/synth_contact_sheet.png
    python examples/make_contact_sheet.py out.png --seed 3 --frame 40
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from semvol_cli.joints import JOINT_NAMES
from semvol_cli.synth.config import SynthConfig
from semvol_cli.synth.scene import build_scene

DEFAULT = Path(__file__).resolve().parents[1] / "docs" / "img" / "synth_contact_sheet.png"
BONES = [("Hips", "LowerBack"), ("LowerBack", "Spine1"), ("Spine1", "Neck"), ("Neck", "Head"), ("Head", "HeadEnd")]
for side in ("Left", "Right"):
    BONES += [("Hips", f"{side}UpLeg"), (f"{side}UpLeg", f"{side}Leg"), (f"{side}Leg", f"{side}Foot"),
              (f"{side}Foot", f"{side}ToeBase"), (f"{side}ToeBase", f"{side}ToeEnd"), ("Spine1", f"{side}Shoulder"),
              (f"{side}Shoulder", f"{side}Arm"), (f"{side}Arm", f"{side}ForeArm"), (f"{side}ForeArm", f"{side}Hand"),
              (f"{side}Hand", f"{side}HandEnd")]


def overlay(image: np.ndarray, uv: np.ndarray, visible: np.ndarray, scale: int = 2) -> np.ndarray:
    """The image enlarged ``scale`` times with the joints and bones drawn on it."""
    out = cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR)
    p = np.rint((uv + 0.5) * scale - 0.5).astype(int)
    for a, b in BONES:
        i, j = JOINT_NAMES.index(a), JOINT_NAMES.index(b)
        cv2.line(out, tuple(p[i]), tuple(p[j]), (255, 255, 255), 2, cv2.LINE_AA)
    for k in range(len(p)):
        cv2.circle(out, tuple(p[k]), 5, (60, 220, 60) if visible[k] else (40, 40, 230), -1, cv2.LINE_AA)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", nargs="?", type=Path, default=DEFAULT)
    parser.add_argument("--seed", type=int, default=2)
    parser.add_argument("--frame", type=int, default=30)
    parser.add_argument("--overlay-camera", type=int, default=1, help="1-based camera of the ninth tile")
    parser.add_argument("--tile", type=int, default=208, help="tile width in pixels")
    args = parser.parse_args()
    scene = build_scene(SynthConfig(seed=args.seed, size=(640, 360), start=args.frame, max_frames=1))
    f = scene.frame(0, occupancy=False)
    tw = args.tile
    th = tw * 9 // 16
    tiles = []
    for c, img in enumerate(f.images):
        t = cv2.resize(img, (tw, th), interpolation=cv2.INTER_AREA)
        cv2.putText(t, scene.rig.names[c], (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(t)
    c = args.overlay_camera - 1
    uv, vis = f.joints2d[c], f.visible[c]
    box = uv[np.isfinite(uv).all(axis=1)]
    cx, cy = box.mean(axis=0)
    half_h = max(np.ptp(box[:, 1]) * 0.52, 50)
    half_w = half_h * 16 / 9
    x0, y0 = int(np.clip(cx - half_w, 0, 640 - 2 * half_w)), int(np.clip(cy - half_h, 0, 360 - 2 * half_h))
    crop = f.images[c][y0:y0 + int(2 * half_h), x0:x0 + int(2 * half_w)]
    zoom = overlay(crop, uv - [x0, y0], vis, scale=3)
    zoom = cv2.resize(zoom, (tw, th), interpolation=cv2.INTER_AREA)
    cv2.putText(zoom, f"{scene.rig.names[c]}: 2D joints", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1,
                cv2.LINE_AA)
    tiles.append(zoom)
    rows = [np.concatenate(tiles[r * 3:r * 3 + 3], axis=1) for r in range(3)]
    sheet = np.concatenate(rows, axis=0)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), sheet, [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"{args.out}: {sheet.shape[1]}x{sheet.shape[0]}, {args.out.stat().st_size / 1e3:.0f} kB")


if __name__ == "__main__":
    main()
