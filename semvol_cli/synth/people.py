"""Two people crossing paths, and what a 2D detector would report of them in each view (pure numpy).

Ground truth for the association and tracking of several people
(:mod:`~semvol_cli.geometry.people`, :mod:`~semvol_cli.geometry.people_tracking`):

* :func:`crossing_walk`: the 3D joints of two people (the body model's rest joints, the second
  turned round and scaled) walking towards each other along x, side by side in y, so that they
  pass each other and, for cameras on the x axis, cover each other;
* :func:`detect_people`: their detections in every camera of a rig as a detector gives them
  (OpenPose's ``person_id`` is -1): pixel noise, the people in a random order in each view and
  frame, the joints of a person hidden behind the one nearer to the camera missing (a person with
  fewer than 4 joints left is not detected), and optional dropped people, extra detections and
  detections with left and right exchanged.
  The true person of each detection is kept beside it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.geometry.rig import Rig
from semvol_cli.joints import MIRROR, N_JOINTS
from semvol_cli.synth.body import BodyModel

__all__ = ["PeopleTake", "crossing_walk", "detect_people"]

#: joints a detection needs to be reported
_MIN_JOINTS = 4


@dataclass(frozen=True, kw_only=True, eq=False)
class PeopleTake:
    """Detections of several people in every view of every frame.

    Attributes
    ----------
    truth : (T, N, 26, 3) ndarray
        The people's joints, metres.
    detections : list of list of (P, 26, 3) ndarray
        ``T`` frames of ``C`` views: ``x, y`` pixels and confidence of each detection (NaN, NaN, 0
        where a joint is hidden).
    identity : list of list of (P,) int ndarray
        The true person (index along ``N``) of each detection; -1 for an extra (false) detection.
    """

    truth: np.ndarray
    detections: list[list[np.ndarray]]
    identity: list[list[np.ndarray]]


def crossing_walk(frames: int = 60, *, length_m: float = 2.4, separation_m: float = 0.5,
                  scale: float = 0.9) -> np.ndarray:
    """(T, 2, 26, 3) two people walking towards each other along x and passing side by side.

    Person 0 (the body model's rest joints) walks from ``-length_m / 2`` to ``+length_m / 2`` at
    ``y = +separation_m / 2``; person 1 (turned round about the vertical and scaled by ``scale``
    about the floor under its hips) walks back at ``y = -separation_m / 2``.  They pass each other
    half-way, their hips ``separation_m`` apart; both bob 2 cm up and down.
    """
    if frames < 2 or not length_m > 0 or not separation_m >= 0 or not scale > 0:
        raise ParameterError("crossing_walk: frames >= 2, length_m > 0, separation_m >= 0 and scale > 0")
    rest = BodyModel.default().rest_joints26
    foot = np.array([rest[0, 0], rest[0, 1], 0.0])  # on the floor under the hips (joint 0)
    body = rest - foot
    turned = scale * body * np.array([-1.0, -1.0, 1.0])
    s = np.linspace(-length_m / 2, length_m / 2, frames)
    bob = 0.02 * np.sin(np.linspace(0, 6 * np.pi, frames))
    a = body[None] + np.stack([s, np.full(frames, separation_m / 2), bob], -1)[:, None]
    b = turned[None] + np.stack([-s, np.full(frames, -separation_m / 2), bob], -1)[:, None]
    return np.stack([a, b], axis=1)


def _hidden(near: np.ndarray, far: np.ndarray, radius_px: float) -> np.ndarray:
    """(26,) bool: joints of ``far`` within ``radius_px`` of a joint of ``near`` (pixels, (26, 2))."""
    d = np.linalg.norm(far[:, None] - near[None], axis=-1)
    return np.nanmin(d, axis=1) < radius_px


def _view(cam, people3d: np.ndarray, rng: np.random.Generator, noise_px: float, occlude: bool) -> list[np.ndarray]:
    """Each person's (26, 3) detection in one camera (None when not detected)."""
    uv, depth = cam.project(people3d.reshape(-1, 3))
    uv = uv.reshape(-1, N_JOINTS, 2) + rng.normal(0, noise_px, (people3d.shape[0], N_JOINTS, 2))
    depth = depth.reshape(-1, N_JOINTS)
    kp = np.concatenate([uv, np.full(uv.shape[:2] + (1,), 0.9)], axis=-1)
    inside = cam.in_image(uv, depth)
    kp[~inside] = [np.nan, np.nan, 0.0]
    if occlude:
        order = np.argsort(np.median(depth, axis=1))
        for rank, far in enumerate(order):
            for near in order[:rank]:
                height = np.nanmax(uv[near, :, 1]) - np.nanmin(uv[near, :, 1])
                kp[far, _hidden(uv[near], uv[far], 0.06 * height)] = [np.nan, np.nan, 0.0]
    return [p if (p[:, 2] > 0).sum() >= _MIN_JOINTS else None for p in kp]


def detect_people(rig: Rig, truth: np.ndarray, *, noise_px: float = 1.0, seed: int = 0, shuffle: bool = True,
                  occlude: bool = True, drop: Sequence[tuple[int, int, int]] = (),
                  extra: Sequence[tuple[int, int]] = (), swap: Sequence[tuple[int, int, int]] = ()) -> PeopleTake:
    """The detections of the people of ``truth`` in every camera of ``rig``.

    Parameters
    ----------
    rig : Rig
        ``C`` cameras.
    truth : (T, N, 26, 3) ndarray
        The people's joints, metres.
    noise_px : float
        Standard deviation of the pixel noise.
    seed : int
    shuffle : bool
        Report each view's people in a random order (as a detector does); else in the order of ``truth``.
    occlude : bool
        Hide the joints of a person that fall near a joint of a person nearer to the camera.
    drop : sequence of (frame, view, person)
        Detections to leave out.
    extra : sequence of (frame, view)
        Where to add a false detection (26 random points in the image, confidence 0.5).
    swap : sequence of (frame, view, person)
        Detections whose left and right are exchanged (as OpenPose does on back views).
    """
    truth = np.asarray(truth, dtype=np.float64)
    if truth.ndim != 4 or truth.shape[2:] != (N_JOINTS, 3):
        raise ShapeError(f"detect_people: truth must be (T, N, {N_JOINTS}, 3), got {truth.shape}")
    rng = np.random.default_rng(seed)
    dropped, added, swapped = set(drop), set(extra), set(swap)
    detections, identity = [], []
    for t in range(truth.shape[0]):
        frame_kp, frame_id = [], []
        for v, cam in enumerate(rig):
            seen = _view(cam, truth[t], rng, noise_px, occlude)
            seen = [p[list(MIRROR)] if p is not None and (t, v, n) in swapped else p for n, p in enumerate(seen)]
            kps = [p for n, p in enumerate(seen) if p is not None and (t, v, n) not in dropped]
            ids = [n for n, p in enumerate(seen) if p is not None and (t, v, n) not in dropped]
            if (t, v) in added:
                w, h = cam.size
                kps.append(np.concatenate([rng.uniform([0, 0], [w, h], (N_JOINTS, 2)), np.full((N_JOINTS, 1), 0.5)],
                                          -1))
                ids.append(-1)
            order = rng.permutation(len(kps)) if shuffle else np.arange(len(kps))
            frame_kp.append(np.stack([kps[i] for i in order]) if kps else np.zeros((0, N_JOINTS, 3)))
            frame_id.append(np.asarray(ids, dtype=np.int64)[order])
        detections.append(frame_kp)
        identity.append(frame_id)
    return PeopleTake(truth=truth, detections=detections, identity=identity)
