"""A result's body drawn over the capture's frames: the figure of docs/body_shape.md.

For one frame of a result store (``semvol infer``), the body of its joints as ``export-mesh`` makes
it (``--shape skinned``: the body model posed by the joints; ``body``: the capsule body) drawn over
that frame of each camera asked for (:func:`~semvol_cli.imaging.overlays.draw_mesh`), side by side.

Run: ``python tools/mesh_overlay.py CAPTURE RESULT.zarr -o overlay.png [--frame F] [--cameras a,b,c]
[--shape skinned|body] [--height 480]``
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from semvol_cli.imaging.overlays import draw_mesh, montage
from semvol_cli.io.capture import load_capture
from semvol_cli.io.stores import open_store
from semvol_cli.synth.body import BodyModel
from semvol_cli.volume.body_shape import body_occupancy, bone_radii
from semvol_cli.volume.mesh import extract_surface
from semvol_cli.volume.skinned_body import SkinnedBody, performer_body


def _body(joints: np.ndarray, t: int, shape: str) -> tuple[np.ndarray, np.ndarray]:
    rest = BodyModel.default()
    body, scale = performer_body(rest, joints)
    if shape == "skinned":
        posed = SkinnedBody(joints, body)
        return posed.vertices(t), posed.faces
    made = body_occupancy(joints[t], bone_radii(rest.rest_joints26, rest.vertices) * scale)
    surface = extract_surface(*made)
    return surface.vertices, surface.faces


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("capture", type=Path)
    ap.add_argument("result", type=Path)
    ap.add_argument("-o", "--output", type=Path, required=True)
    ap.add_argument("--frame", type=int, help="take frame (default: the result's middle entry)")
    ap.add_argument("--cameras", help="comma-separated (default: every camera of the capture)")
    ap.add_argument("--shape", choices=("skinned", "body"), default="skinned")
    ap.add_argument("--height", type=int, default=480, help="pixel height of each panel")
    args = ap.parse_args()
    g = open_store(args.result, stage="result")
    frames = np.asarray(g["frame_index"][:])
    t = len(frames) // 2 if args.frame is None else int(np.flatnonzero(frames == args.frame)[0])
    vertices, faces = _body(np.asarray(g["joints"][:], dtype=np.float64), t, args.shape)
    panels = []
    with load_capture(args.capture) as cap:
        names = args.cameras.split(",") if args.cameras else list(cap.names)
        for name in names:
            image = cap.read(name, int(frames[t]))
            drawn = draw_mesh(image, vertices, faces, cap.rig[name])
            cv2.putText(drawn, name, (12, 40), cv2.FONT_HERSHEY_SIMPLEX, 1.2, (255, 255, 255), 2, cv2.LINE_AA)
            panels.append(drawn)
    cv2.imwrite(str(args.output), montage(panels, height=args.height), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {args.output}: frame {int(frames[t])}, {', '.join(names)}, {args.shape} body of {len(faces)} faces")


if __name__ == "__main__":
    main()
