"""The labellers of the semantic PVH channels in training pairs and inference.

:func:`make_labeller` turns a name into a :class:`~semvol_cli.detectors.Detector` for
:func:`~semvol_cli.pipeline.label.write_label_store`:

``cpm`` (default)
    The built-in pose machine with the packaged weights (:mod:`semvol_cli.detectors.cpm`), what a
    real capture gets.
``truth``
    :class:`GroundTruthDetector`: the ground-truth 2D joints of a synthetic capture
    (``ground_truth/joints2d/<cam>.csv``), every joint in front of the camera at confidence 1, so
    that the label stage renders their belief maps (Gaussians + half-bone ridges) and Eq. 1 labels
    exactly as for a detector's keypoints. Occluded joints are kept (the cpm is trained on them
    too): the labels of a perfect cpm, an upper bound for the semantic channels.
any other registered name
    :func:`~semvol_cli.detectors.create_detector` with its defaults (``keypoints`` reads the
    detections folder of the capture, :func:`~semvol_cli.io.detections.default_detections_dir`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.detectors import DETECTORS, Detection, Detector, create_detector
from semvol_cli.errors import CaptureError, ConfigError
from semvol_cli.io.detections import default_detections_dir, format_frames
from semvol_cli.io.joints2d_csv import read_joints2d_csv
from semvol_cli.joints import N_JOINTS

__all__ = ["DEFAULT_LABELLER", "GroundTruthDetector", "TRUTH", "check_labeller", "label_detector", "labeller_names",
           "make_labeller"]

log = logging.getLogger(__name__)

#: the ground-truth labeller's name
TRUTH = "truth"
#: the labeller of a real capture (and of ``semvol infer``'s fusion when the model has none)
DEFAULT_LABELLER = "cpm"


def labeller_names() -> list[str]:
    """The names :func:`make_labeller` accepts (the registered detectors and ``truth``)."""
    return sorted({*DETECTORS, TRUTH})


def check_labeller(name: str, flag: str = "--labels-detector") -> str:
    """``name`` if :func:`make_labeller` knows it, else a :class:`ConfigError` listing the names."""
    if name not in labeller_names():
        raise ConfigError(f"{flag} {name!r}: unknown labeller; choose one of {', '.join(labeller_names())}")
    return name


class GroundTruthDetector:
    """The ``truth`` labeller: a synthetic capture's ground-truth 2D joints as detections.

    Parameters
    ----------
    capture_root : Path
        The capture folder (with ``ground_truth/joints2d/<cam>.csv``).
    """

    name = TRUTH
    needs_frames = False

    def __init__(self, *, capture_root: Path) -> None:
        self.root = Path(capture_root)
        self.joints: dict[str, dict[int, np.ndarray]] = {}

    def prepare(self, *, cameras: Sequence[str], sizes: Mapping[str, tuple[int, int]],
                frames: Sequence[int]) -> None:
        """Read every camera's 2D ground truth; it must cover ``frames``."""
        for cam in cameras:
            if cam in self.joints:
                continue
            path = self.root / "ground_truth" / "joints2d" / f"{cam}.csv"
            if not path.is_file():
                raise CaptureError(f"{path}: missing; the truth labeller needs a synthetic capture with its 2D "
                                   "ground truth (`semvol synth`), use --labels-detector cpm otherwise")
            fr, uv, _vis = read_joints2d_csv(path)
            self.joints[cam] = {int(f): u for f, u in zip(fr, uv, strict=True)}
            absent = [int(f) for f in frames if int(f) not in self.joints[cam]]
            if absent:
                raise CaptureError(f"{path} has no row for frame(s) {format_frames(absent)}; regenerate the capture")

    def detect(self, frame: np.ndarray | None, *, camera: str, index: int,
               matte: np.ndarray | None = None) -> Detection:
        """The 26 true joints of ``camera`` at frame ``index``: ``x, y`` and confidence 1 (0 behind it)."""
        if camera not in self.joints:
            self.prepare(cameras=[camera], sizes={}, frames=[index])
        try:
            uv = self.joints[camera][int(index)]
        except KeyError:
            raise CaptureError(f"{self.root}: no 2D ground truth of {camera} at frame {index}") from None
        kp = np.full((N_JOINTS, 3), np.nan, dtype=np.float32)
        ok = np.isfinite(uv).all(axis=1)
        kp[ok, :2] = uv[ok]
        kp[:, 2] = ok.astype(np.float32)
        return Detection(keypoints=kp, people=int(ok.any()), dropped=0)

    def describe(self) -> dict[str, Any]:
        return {"name": self.name, "source": "ground_truth/joints2d (every joint in front of the camera, "
                "occluded ones included, confidence 1)"}


def make_labeller(name: str, *, capture_root: Path) -> Detector:
    """The labeller ``name`` (module notes) for the capture in ``capture_root``."""
    check_labeller(name)
    if name == TRUTH:
        return GroundTruthDetector(capture_root=capture_root)
    options: dict[str, Any] = {}
    if name == "keypoints":
        options = {"keypoints_dir": default_detections_dir(Path(capture_root))}
    return create_detector(name, **options)


def label_detector(detector: str, *, capture: Path, keypoints: Path | None = None, keypoint_format: str = "auto",
                   model: Path | None = None) -> Detector:
    """The detector back end of ``semvol label``.

    Parameters
    ----------
    detector : str
        A name of :data:`~semvol_cli.detectors.DETECTORS`, or ``"auto"``: ``keypoints`` when ``keypoints``
        is given or the capture has a detections folder beside it, else the built-in ``cpm``.
    capture : Path
        The capture folder (its default detections folder).
    keypoints : Path, optional
        The detections folder of the ``keypoints`` back end (default: the capture's).
    keypoint_format : str
        Their format (``keypoints`` only).
    model : Path, optional
        The weights of the ``cpm`` back end (default: the packaged ones).
    """
    if detector == "auto":
        found = keypoints is not None or default_detections_dir(capture).is_dir()
        detector = "keypoints" if found else "cpm"
        log.info("--detector auto: %s", f"importing the detections in {keypoints or default_detections_dir(capture)}"
                 if found else "no detections found beside the capture; running the built-in cpm")
    options: dict[str, Any] = {}
    if detector == "keypoints":
        options = {"keypoints_dir": keypoints or default_detections_dir(capture), "keypoint_format": keypoint_format}
    elif detector == "cpm":
        options = {"model": model}
    return create_detector(detector, **options)
