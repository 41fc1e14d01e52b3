"""Preview images: joint labels colour-coded over a frame, with the keypoints and the skeleton; a mesh over a frame."""

from __future__ import annotations

import cv2
import numpy as np

from semvol_cli.errors import check_shape
from semvol_cli.imaging.joint_sets import BONES26
from semvol_cli.joints import JOINT_NAMES, N_JOINTS

__all__ = ["JOINT_COLOURS", "draw_labels", "draw_mesh", "montage"]


def _palette() -> np.ndarray:
    """``(27, 3) uint8`` BGR: background black, then one colour per joint.

    The performer's left is warm (leg red to orange, arm yellow to olive), the right cool (leg
    green to teal, arm blue to violet), the trunk and head magenta to pink; neighbouring joints
    alternate in brightness so that the boundaries between them show.
    """
    # OpenCV hue (0-179) of each chain, from its root to its end
    chains = {
        ("Hips", "LowerBack", "Spine1", "Neck", "Head", "HeadEnd"): (150, 158, 166, 140, 172, 146),
        ("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LeftToeEnd"): (0, 8, 14, 4, 10),
        ("LeftShoulder", "LeftArm", "LeftForeArm", "LeftHand", "LeftHandEnd"): (20, 26, 32, 23, 29),
        ("RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "RightToeEnd"): (60, 72, 84, 66, 78),
        ("RightShoulder", "RightArm", "RightForeArm", "RightHand", "RightHandEnd"):
            (100, 110, 120, 105, 115),
    }
    out = np.zeros((N_JOINTS + 1, 3), dtype=np.uint8)
    for names, hues in chains.items():
        for k, (name, hue) in enumerate(zip(names, hues, strict=True)):
            value = 255 if k % 2 == 0 else 170
            hsv = np.uint8([[[hue, 255, value]]])
            out[JOINT_NAMES.index(name) + 1] = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0]
    return out


#: BGR colour of label ``l`` (0 = background) as ``JOINT_COLOURS[l]``
JOINT_COLOURS = _palette()


def draw_labels(frame: np.ndarray, labels: np.ndarray, keypoints: np.ndarray | None = None, *,
                alpha: float = 0.55, min_conf: float = 0.0, max_side: int | None = None,
                ) -> np.ndarray:
    """Blend colour-coded labels over a frame and draw the keypoints and bones.

    Parameters
    ----------
    frame : (H, W, 3) uint8 ndarray
        BGR frame.
    labels : (H, W) uint8 ndarray
        0 = background, ``j + 1`` = joint ``j``.
    keypoints : (26, 3) ndarray, optional
        ``x, y`` in pixels and confidence; joints with confidence <= ``min_conf`` are not drawn.
    alpha : float
        Opacity of the label colours.
    min_conf : float
    max_side : int, optional
        Downscale the result so that its longer side is at most this many pixels.

    Returns
    -------
    (h, w, 3) uint8 ndarray
        BGR image.
    """
    check_shape("frame", frame, (None, None, 3))
    check_shape("labels", labels, frame.shape[:2])
    out = frame.copy()
    mask = labels > 0
    colours = JOINT_COLOURS[labels[mask]].astype(np.float32)
    out[mask] = np.clip((1 - alpha) * out[mask].astype(np.float32) + alpha * colours, 0, 255
                        ).astype(np.uint8)
    h, w = labels.shape
    scale = 1.0
    if max_side is not None and max(h, w) > max_side:
        scale = max_side / max(h, w)
        out = cv2.resize(out, (max(1, round(w * scale)), max(1, round(h * scale))),
                         interpolation=cv2.INTER_AREA)
    if keypoints is not None:
        kp = np.asarray(keypoints, dtype=np.float64)
        check_shape("keypoints", kp, (N_JOINTS, 3))
        ok = np.isfinite(kp[:, :2]).all(axis=1) & (kp[:, 2] > min_conf)
        pts = np.round((kp[:, :2] + 0.5) * scale - 0.5).astype(np.int64)
        thick = max(1, round(max(out.shape[:2]) / 300))
        for a, b in BONES26:
            if ok[a] and ok[b]:
                cv2.line(out, tuple(map(int, pts[a])), tuple(map(int, pts[b])), (255, 255, 255),
                         thick, cv2.LINE_AA)
        for j in np.flatnonzero(ok):
            colour = tuple(int(c) for c in JOINT_COLOURS[j + 1])
            cv2.circle(out, tuple(map(int, pts[j])), thick + 2, colour, -1, cv2.LINE_AA)
            cv2.circle(out, tuple(map(int, pts[j])), thick + 2, (0, 0, 0), 1, cv2.LINE_AA)
    return out


def montage(images: list[np.ndarray], *, height: int | None = None) -> np.ndarray:
    """Images side by side, each resized to a common height (the smallest by default)."""
    if not images:
        raise ValueError("montage of no images")
    h = min(im.shape[0] for im in images) if height is None else int(height)
    row = [cv2.resize(im, (max(1, round(im.shape[1] * h / im.shape[0])), h),
                      interpolation=cv2.INTER_AREA) for im in images]
    return np.concatenate(row, axis=1)


def draw_mesh(frame: np.ndarray, vertices: np.ndarray, faces: np.ndarray, camera, *,
              colour: tuple[int, int, int] = (80, 160, 255), alpha: float = 0.6) -> np.ndarray:
    """A triangle mesh drawn over a frame as its camera sees it: each face filled far to near (the
    painter's order of their centres' depths), shaded by how squarely it faces the camera.

    Parameters
    ----------
    frame : (H, W, 3) uint8 ndarray
        BGR image of ``camera``.
    vertices : (V, 3) ndarray
        World metres.
    faces : (F, 3) int ndarray
    camera : Camera
        Projects with its lens distortion (:meth:`~semvol_cli.geometry.camera.Camera.project`).
    colour : (3,) int
        BGR of a face seen square on (darker as it turns away).
    alpha : float
        Opacity of the mesh over the frame, in [0, 1].

    Returns
    -------
    (H, W, 3) uint8 ndarray
        A new image; faces behind the camera are left out.
    """
    check_shape("frame", frame, (None, None, 3))
    vertices = np.asarray(vertices, dtype=np.float64)
    check_shape("vertices", vertices, (None, 3))
    faces = np.asarray(faces, dtype=np.int64)
    check_shape("faces", faces, (None, 3))
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"alpha {alpha}: give an opacity in [0, 1]")
    pix, depth = camera.project(vertices)
    tri = vertices[faces]  # (F, 3, 3)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-12)
    view = tri.mean(axis=1) - camera.center
    view /= np.maximum(np.linalg.norm(view, axis=-1, keepdims=True), 1e-12)
    shade = 0.25 + 0.75 * np.abs((normal * view).sum(-1))
    ok = (depth[faces] > 0).all(axis=1) & np.isfinite(pix[faces]).all(axis=(1, 2))
    layer, mask = frame.copy(), np.zeros(frame.shape[:2], dtype=np.uint8)
    base = np.asarray(colour, dtype=np.float64)
    for f in np.flatnonzero(ok)[np.argsort(-depth[faces[ok]].mean(axis=1))]:
        poly = np.round(pix[faces[f]]).astype(np.int32)
        c = tuple(int(round(x)) for x in base * shade[f])
        cv2.fillConvexPoly(layer, poly, c, lineType=cv2.LINE_AA)
        cv2.fillConvexPoly(mask, poly, 255)
    out = frame.copy()
    on = mask > 0
    out[on] = np.round((1.0 - alpha) * frame[on] + alpha * layer[on]).astype(np.uint8)
    return out
