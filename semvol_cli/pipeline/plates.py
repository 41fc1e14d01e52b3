"""Clean plates estimated with the performer left out, guided by a labels store's detections.

A capture without ``background/<cam>.png`` has its clean plate estimated as the temporal median of
frames spread over the take (:meth:`~semvol_cli.io.capture.Capture.clean_plate`); a performer who
stays in one place stays in it. Given the performer's 2D detections (a ``labels`` store: the
user's own keypoints imported by ``semvol label --keypoints``), :func:`guided_plate` draws where
the detected skeleton may be in each sampled frame (:func:`~semvol_cli.imaging.background.subject_mask`)
and leaves those pixels out of the median (:func:`~semvol_cli.imaging.background.estimate_clean_plate`);
pixels it covered in every sampled frame are filled from the background around them.
``semvol mattes --plate-labels LABELS`` and ``semvol infer --labels LABELS`` use it.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from semvol_cli.errors import StoreError
from semvol_cli.imaging.background import (
    DEFAULT_PLATE_FRAMES,
    SubjectMaskConfig,
    plate_sample_frames,
    subject_mask,
)
from semvol_cli.io.capture import Capture
from semvol_cli.io.schema import check_same_rig
from semvol_cli.io.stores import open_typed, recorded_path

__all__ = ["GuidedPlate", "PlateGuide", "guided_plate", "read_plate_guide"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True, eq=False)
class PlateGuide:
    """The performer's detections that a clean-plate estimate leaves out.

    Attributes
    ----------
    path : Path
        The labels store they come from (for messages and the mattes store's record).
    frames : (T,) int ndarray
        The labelled frames of the take.
    keypoints : dict of str to (T, 26, 3) ndarray
        Per camera: pixels and confidence of the 26 joints (NaN where missing), in the camera's
        full-frame pixels (:func:`read_plate_guide` checked the labelled frames' size).
    """

    path: Path
    frames: np.ndarray
    keypoints: dict[str, np.ndarray]


@dataclass(frozen=True, kw_only=True, eq=False)
class GuidedPlate:
    """A clean plate estimated with the performer left out.

    Attributes
    ----------
    plate : (H, W, 3) uint8 ndarray
        BGR.
    frames : int
        Frames sampled.
    masked_frames : int
        Of them, frames with a detection whose pixels were left out (the others were left out whole).
    held_share : float
        Share of the image covered by the performer in every sampled frame: it is filled from the pixels around it.
    """

    plate: np.ndarray
    frames: int
    masked_frames: int
    held_share: float


def read_plate_guide(labels: Path, capture: Capture, cameras: Sequence[str]) -> PlateGuide | None:
    """The detections in a labels store of those of ``cameras`` that have no clean plate (those the
    store lacks are left out); None when every one of ``cameras`` has its clean plate (the store is
    not read).

    Raises
    ------
    StoreNotFoundError, StoreError
        If the store is not a finished labels store, has none of those cameras, records no frame
        sizes, or was labelled on frames of another size than the capture's
        (:func:`~semvol_cli.io.schema.check_same_rig`).
    """
    need = [c for c in cameras if not capture.has_clean_plate(c)]
    if not need:
        return None
    g, meta = open_typed(labels, "labels")
    if len(meta.image_sizes) != len(meta.cameras):
        raise StoreError(f"{labels} records no frame size of its cameras (an older semvol's); label this capture "
                         "again (`semvol label`)")
    used = check_same_rig({c: capture.source(c).size for c in need}, meta, path=labels, any_of=True,
                          against="the capture's frames", fix="label this capture again (`semvol label`)")
    kp = np.asarray(g["keypoints"][:], dtype=np.float64)
    stored = list(meta.cameras)
    return PlateGuide(path=Path(labels), frames=np.asarray(g["frame_index"][:], dtype=np.int64),
                      keypoints={c: kp[:, stored.index(c)] for c in used})


def guided_plate(capture: Capture, name: str, guide: PlateGuide, *, max_frames: int = DEFAULT_PLATE_FRAMES,
                 config: SubjectMaskConfig = SubjectMaskConfig()) -> GuidedPlate:
    """The clean plate of camera ``name``: the temporal median of at most ``max_frames`` frames
    spread over the labelled part of the take, each frame's detected performer left out.

    Raises
    ------
    StoreError
        If the guide labels no frame of the take.
    """
    size = capture.source(name).size
    held = guide.frames[(guide.frames >= 0) & (guide.frames < capture.frame_count)]
    if held.size == 0:
        raise StoreError(f"{guide.path} labels none of the take's {capture.frame_count} frames; label this capture "
                         "(`semvol label`) or leave the option out")
    sample = plate_sample_frames(range(int(held.min()), int(held.max()) + 1), max_frames)
    row = {int(f): i for i, f in enumerate(guide.frames)}
    masks = [None if row.get(index) is None else subject_mask(guide.keypoints[name][row[index]], size, config=config)
             for index in sample]
    plate = capture.masked_plate(name, sample, masks)
    drawn = [m for m in masks if m is not None]
    held_share = float(np.logical_and.reduce(drawn).mean()) if drawn else 1.0  # a frame without one: all covered
    log.info("clean plate of %s: the temporal median of %d frames with the performer's detections of %s left out "
             "(%d frames had one); %.1f %% of the image was covered in every frame and is filled from around it",
             name, len(sample), recorded_path(guide.path), len(drawn), 100 * held_share)
    return GuidedPlate(plate=plate, frames=len(sample), masked_frames=len(drawn), held_share=held_share)
