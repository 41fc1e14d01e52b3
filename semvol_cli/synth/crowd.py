"""A second person in a synthetic take: drawn, placed so that the two pass each other, and drawn into
the same z-buffer (``semvol synth capture --people 2``).

The second person is another body of the body model (its shape and clothes drawn from the subject
seed's ``body`` and ``appearance`` streams, sub-key 1) performing the same clip
:data:`TIME_OFFSET_S` later in the clip where the clip is long enough (from the same frame
otherwise), turned round (heading + 180 degrees) and moved :data:`SEPARATION_M` sideways of the
subject's path: the two walk towards each other, pass side by side half-way through the take and,
for the cameras that look along the line between them, cover each other.

Both people are rasterized as one mesh (:func:`people_fragments`), so every pixel shows the nearer
surface of either person; each person's silhouette is also rasterized alone (the whole silhouette,
the parts hidden behind the other included).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from semvol_cli.geometry.camera import Camera
from semvol_cli.synth.appearance import Appearance, random_appearance
from semvol_cli.synth.body import BodyModel, random_shape
from semvol_cli.synth.config import stream
from semvol_cli.synth.raster import Fragments, rasterize
from semvol_cli.synth.retarget import retarget

__all__ = ["MAX_PEOPLE", "SEPARATION_M", "TIME_OFFSET_S", "OtherPerson", "PersonTruth", "extended_bones",
           "people_fragments", "place_take", "second_person", "select_frames"]

#: people a synthetic take can hold
MAX_PEOPLE = 2
#: sideways distance between the two people's paths, metres (hips to hips when they pass)
SEPARATION_M = 0.7
#: how much later in the clip the second person's motion starts, seconds (when the clip has it)
TIME_OFFSET_S = 0.5


@dataclass(frozen=True, kw_only=True, eq=False)
class OtherPerson:
    """A person of the take besides the subject.

    Attributes
    ----------
    posed : PosedSequence
        The selected frames, placed in the room.
    appearance : Appearance
    record : dict
        What was drawn (recorded in ``capture.toml``'s ``[synth.people]``).
    """

    posed: Any
    appearance: Appearance
    record: dict[str, Any]


@dataclass(frozen=True, kw_only=True, eq=False)
class PersonTruth:
    """Ground truth of one other person in one frame.

    Attributes
    ----------
    joints3d : (26, 3) float64 ndarray
        World metres.
    joints2d : (C, 26, 2) float64 ndarray
        Pixels (lens distortion included).
    depth : (C, 26) float64 ndarray
        Metres along each optical axis.
    visible : (C, 26) bool ndarray
        Seen by the camera, neither person's surface in front of it
        (:func:`~semvol_cli.synth.ground_truth.joint_visibility` on both people's z-buffer).
    masks : tuple of (H, W) bool ndarray
        The person's whole silhouette per camera.
    """

    joints3d: np.ndarray
    joints2d: np.ndarray
    depth: np.ndarray
    visible: np.ndarray
    masks: tuple[np.ndarray, ...]


def select_frames(posed: Any, sel: slice) -> Any:
    """The frames ``sel`` of a PosedSequence."""
    return replace(posed, rotations=posed.rotations[sel], root_translations=posed.root_translations[sel],
                   heads=posed.heads[sel], tails=posed.tails[sel], joints26=posed.joints26[sel],
                   floor_offsets=posed.floor_offsets[sel], contact=posed.contact[sel])


def place_take(posed: Any, target_xy: np.ndarray, heading: float) -> tuple[Any, np.ndarray, np.ndarray]:
    """Turn the take by ``heading`` about the middle of its hips path and move that onto ``target_xy``.

    Returns the placed take, the middle of its hips path before (x, y metres) and the shift applied.
    """
    hips = posed.joints26[:, 0, :2]
    centre = 0.5 * (hips.min(axis=0) + hips.max(axis=0))
    c, s = np.cos(heading), np.sin(heading)
    rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    pivot = np.array([centre[0], centre[1], 0.0])
    shift = np.array([target_xy[0], target_xy[1], 0.0])

    def move(p: np.ndarray) -> np.ndarray:
        return (p - pivot) @ rz.T + shift

    heads = move(posed.heads)
    placed = replace(posed, rotations=rz @ posed.rotations, heads=heads, tails=move(posed.tails),
                     joints26=move(posed.joints26),
                     root_translations=heads[:, 0] - posed.body.rest_heads[0])
    return placed, centre, shift[:2] - centre


def _sideways(subject_hips: np.ndarray) -> np.ndarray:
    """(2,) unit vector across the subject's walking direction (x, y)."""
    d = subject_hips[-1, :2] - subject_hips[0, :2]
    if np.linalg.norm(d) < 1e-6:  # standing still: any side
        return np.array([0.0, 1.0])
    d = d / np.linalg.norm(d)
    return np.array([-d[1], d[0]])


def second_person(clip: Any, *, subject: Any, subject_seed: int, start: int, count: int, fps: float,
                  heading: float, target_xy: np.ndarray, background_bgr: Any) -> OtherPerson:
    """Draw, pose and place the second person (module notes).

    Parameters
    ----------
    clip : MotionClip
        The subject's clip, at ``fps``.
    subject : PosedSequence
        The subject, placed.
    subject_seed : int
    start, count : int
        The subject's frames of the clip.
    fps : float
    heading : float
        The subject's heading, radians.
    target_xy : (2,) ndarray
        Where the middle of the subject's hips path stands, metres.
    background_bgr : array_like
        Passed to :func:`~semvol_cli.synth.appearance.random_appearance`.
    """
    shape = random_shape(stream(subject_seed, "body", 1))
    body = BodyModel.default().shaped(**shape)
    room = int(clip.n_frames) - start - count
    offset = int(min(max(room, 0), round(TIME_OFFSET_S * fps)))
    posed = select_frames(retarget(body, clip), slice(start + offset, start + offset + count))
    side = _sideways(subject.joints26[:, 0])
    where = np.asarray(target_xy, dtype=np.float64) + SEPARATION_M * side
    posed, _, _ = place_take(posed, where, heading + np.pi)
    appearance = random_appearance(stream(subject_seed, "appearance", 1), background_bgr=background_bgr)
    record = {"count": 2, "second": {"body": shape, "appearance": appearance.to_dict(), "clip_offset_frames": offset,
                                     "heading_deg": float(np.degrees(heading + np.pi)),
                                     "target_m": where.tolist(), "separation_m": SEPARATION_M}}
    return OtherPerson(posed=posed, appearance=appearance, record=record)


def extended_bones(vertex_bones: Sequence[np.ndarray], person: int, n_bones: int) -> np.ndarray:
    """(V_all,) the bone of each vertex of all people's meshes for person ``person``'s visibility:
    its own bones, and ``n_bones`` (a column of no joint's adjacency) for the others' vertices."""
    return np.concatenate([vb if k == person else np.full(vb.shape, n_bones, dtype=vb.dtype)
                           for k, vb in enumerate(vertex_bones)])


def people_fragments(camera: Camera, vertices: Sequence[np.ndarray], faces: Sequence[np.ndarray]
                     ) -> tuple[Fragments, np.ndarray]:
    """All people as one mesh seen by ``camera``, and which person each pixel shows.

    Parameters
    ----------
    camera : Camera
    vertices : sequence of (V_k, 3) ndarray
        Each person's posed vertices, metres.
    faces : sequence of (F_k, 3) int ndarray
        Each person's triangles (its own vertex indices).

    Returns
    -------
    fragments : Fragments
        Of the concatenated mesh (the people's vertices one after the other).
    owner : (H, W) int64 ndarray
        The person nearest to the camera at each pixel; -1 where no one is.
    """
    starts = np.cumsum([0] + [len(v) for v in vertices])
    f_starts = np.cumsum([0] + [len(f) for f in faces])
    fr = rasterize(camera, np.concatenate(vertices),
                   np.concatenate([np.asarray(f, dtype=np.int64) + s for f, s in zip(faces, starts, strict=False)]))
    owner = np.where(fr.face >= 0, np.searchsorted(f_starts, fr.face, side="right") - 1, -1)
    return fr, owner
