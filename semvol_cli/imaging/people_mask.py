"""Other people out of a subject's mattes: capsules round their bones, projected into each view.

A person's 3D extent is taken as capsules of radius ``radius_m`` round the 25 bones of its 26
joints (:data:`~semvol_cli.joints.BONES26`), drawn into a view as thick segments between the
projected joints (lens distortion included at the joints; the thickness from the depth of the
bone's middle).  :func:`others_footprint` is the pixels a matte of the subject alone must not hold:
those of another person's capsules that are not also the subject's.  Where the two overlap in a
view the pixel stays, whichever is in front: if the other person is nearer, the subject may still
be behind it, and a visual hull must never be carved by a pixel the subject could occupy (a hull
is carved wherever one view's silhouette is empty), so the overlap is left for the other views to
carve.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from semvol_cli.errors import check_shape
from semvol_cli.geometry.camera import Camera
from semvol_cli.joints import BONES26, N_JOINTS

__all__ = ["CAPSULE_RADIUS_M", "capsule_footprint", "others_footprint"]

#: radius of the capsules round a person's bones, metres: the trunk's half-width, so that a capsule
#: chain covers the torso; limbs are thinner and are over-covered
CAPSULE_RADIUS_M = 0.15


def capsule_footprint(camera: Camera, joints: np.ndarray, *, radius_m: float = CAPSULE_RADIUS_M) -> np.ndarray:
    """(H, W) bool: the pixels of ``camera`` covered by the capsules round a person's bones.

    Parameters
    ----------
    camera : Camera
    joints : (26, 3) ndarray
        World metres; a bone with a NaN end, or an end behind the camera, is left out.
    radius_m : float
        Capsule radius, metres.
    """
    joints = np.asarray(joints, dtype=np.float64)
    check_shape("joints", joints, (N_JOINTS, 3))
    w, h = camera.size
    out = np.zeros((h, w), dtype=np.uint8)
    ok = np.isfinite(joints).all(axis=1)
    if not ok.any():
        return out.astype(bool)
    uv = np.full((N_JOINTS, 2), np.nan)
    depth = np.full(N_JOINTS, np.nan)
    uv[ok], depth[ok] = camera.project(joints[ok])
    focal = float(np.mean(np.diag(camera.matrix)[:2]))
    limit = 4.0 * max(w, h)
    for a, b in BONES26:
        if not (ok[a] and ok[b] and depth[a] > 0.05 and depth[b] > 0.05):
            continue
        if not (np.abs(uv[[a, b]]) < limit).all():
            continue
        r_px = focal * radius_m / (0.5 * (depth[a] + depth[b]))
        pa, pb = (tuple(int(round(c)) for c in uv[k]) for k in (a, b))
        cv2.line(out, pa, pb, 1, thickness=max(1, int(round(2 * r_px))), lineType=cv2.LINE_8)
        for p, k in ((pa, a), (pb, b)):
            cv2.circle(out, p, max(1, int(round(focal * radius_m / depth[k]))), 1, thickness=-1)
    return out.astype(bool)


def others_footprint(camera: Camera, subject: np.ndarray | None, others: Sequence[np.ndarray], *,
                     radius_m: float = CAPSULE_RADIUS_M) -> np.ndarray:
    """(H, W) bool: the pixels to clear from the subject's matte in ``camera`` (module notes).

    Parameters
    ----------
    camera : Camera
    subject : (26, 3) ndarray or None
        The subject's joints, metres; None or all NaN: nothing is cleared (the subject's place is
        unknown, so any pixel may be its).
    others : sequence of (26, 3) ndarray
        The other people's joints, metres (NaN where unknown).
    radius_m : float
    """
    w, h = camera.size
    clear = np.zeros((h, w), dtype=bool)
    if subject is None or not np.isfinite(subject).all(axis=1).any():
        return clear
    for person in others:
        clear |= capsule_footprint(camera, person, radius_m=radius_m)
    return clear & ~capsule_footprint(camera, subject, radius_m=radius_m)
