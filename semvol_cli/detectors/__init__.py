"""2D joint detectors for ``semvol label``: a registry of backends, chosen with ``--detector``.

A backend is an object with

* ``name`` (str) and ``needs_frames`` (bool: whether :meth:`detect` looks at the pixels; the
  ``keypoints`` import does not, so the label stage skips decoding the videos);
* ``prepare(*, cameras, sizes, frames)``: called once before the first frame with the camera
  names, their ``{camera: (width, height)}`` and the frame indices to be labelled; it checks that
  it can serve all of them (e.g. that detections exist for every frame) and raises a
  :class:`~semvol_cli.errors.SemvolError` naming what is missing;
* ``detect(frame, *, camera, index, matte=None) -> Detection``: ``frame`` is ``(H, W, 3) uint8``
  BGR (None when ``needs_frames`` is false), ``matte`` the ``(H, W)`` occupancy in [0, 1] when a
  mattes store was given;
* ``describe() -> dict``: JSON-serialisable settings, stored with the labels.

A backend returns 26 keypoints (CONTRACT §4 order), belief maps, or both; the label stage renders
belief maps from keypoints (:func:`~semvol_cli.imaging.joint_maps.labels_from_keypoints`) and
takes keypoints at the peaks of belief maps (:func:`~semvol_cli.imaging.joint_maps.belief_peaks`)
when one of the two is missing.

Backends are registered by name with an import path (``"module:attribute"``) so that heavy
dependencies (torch, mediapipe) are imported only when that backend is chosen.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from semvol_cli.errors import ConfigError, check_shape
from semvol_cli.joints import N_JOINTS

__all__ = ["DETECTORS", "Detection", "Detector", "create_detector", "register_detector"]


@dataclass(frozen=True, kw_only=True)
class Detection:
    """What a backend found in one image.

    Attributes
    ----------
    keypoints : (26, 3) ndarray or None
        ``x, y`` in full-frame pixels and confidence in [0, 1]; ``NaN, NaN, 0`` where missing.
    beliefs : (26, h, w) ndarray or None
        Belief maps covering the whole frame at any resolution (pixel centres at full-frame
        ``(i + 0.5) W / w - 0.5``), in [0, 1].
    people : int
        People detected in the image (the subject included); -1 if the backend does not count.
    dropped : int
        Detected people other than the subject.
    """

    keypoints: np.ndarray | None = None
    beliefs: np.ndarray | None = None
    people: int = 1
    dropped: int = 0

    def __post_init__(self) -> None:
        if self.keypoints is None and self.beliefs is None:
            raise ValueError("a Detection needs keypoints or beliefs")
        if self.keypoints is not None:
            check_shape("keypoints", self.keypoints, (N_JOINTS, 3))
        if self.beliefs is not None:
            check_shape("beliefs", self.beliefs, (N_JOINTS, None, None))


@runtime_checkable
class Detector(Protocol):
    """The interface of a ``semvol label`` backend (see the module docstring)."""

    name: str
    needs_frames: bool

    def prepare(self, *, cameras: Sequence[str], sizes: Mapping[str, tuple[int, int]],
                frames: Sequence[int]) -> None: ...

    def detect(self, frame: np.ndarray | None, *, camera: str, index: int,
               matte: np.ndarray | None = None) -> Detection: ...

    def describe(self) -> dict[str, Any]: ...


#: ``{name: "module:factory" or factory}``; the factory takes the backend's keyword options
DETECTORS: dict[str, str | Callable[..., Detector]] = {
    "keypoints": "semvol_cli.detectors.keypoints:KeypointFileDetector",
    "cpm": "semvol_cli.detectors.cpm:CPMDetector",
    "mediapipe": "semvol_cli.detectors.mediapipe_pose:MediaPipeDetector",
}


def register_detector(name: str, factory: str | Callable[..., Detector]) -> None:
    """Add (or replace) a backend: ``factory`` is a callable or a ``"module:attribute"`` path."""
    DETECTORS[name] = factory


def create_detector(name: str, **options: Any) -> Detector:
    """Instantiate the backend ``name`` with its options.

    Raises
    ------
    ConfigError
        If no backend has that name (the message lists them) or its module cannot be imported
        (an optional dependency is missing).
    """
    try:
        factory = DETECTORS[name]
    except KeyError:
        raise ConfigError(f"--detector {name!r}: unknown detector; choose one of "
                          f"{', '.join(sorted(DETECTORS))}") from None
    if isinstance(factory, str):
        module, _, attr = factory.partition(":")
        try:
            factory = getattr(importlib.import_module(module), attr)
        except ImportError as exc:
            raise ConfigError(f"--detector {name}: cannot import {module} ({exc}); install the "
                              "optional dependency it needs") from None
    return factory(**options)
