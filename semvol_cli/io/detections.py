"""Where a capture's 2D detections are: one folder or one file per camera.

A detections folder (``--keypoints DIR``; by default ``CAPTURE/pose/``, Pose2Sim's layout, else
``CAPTURE/keypoints/``) holds, per camera, either

* a folder of per-frame JSON files (OpenPose or MMPose instances): ``cam01_json/cam01.0000.json``,
  ``cam01/000012.json``, ``video_000000000012_keypoints.json`` — the frame is the last number of
  the file name; or
* one file with the whole take: JSON (MMPose ``instance_info``, COCO results or annotations):
  ``cam01.json``, ``results_cam01.json``; a DeepLabCut CSV (``cam01DLC_resnet50_...csv``) or a SLEAP
  analysis HDF5 (``cam01.analysis.h5``), :mod:`semvol_cli.io.pose_tables`.

Folder and file names are matched to the capture's cameras as the capture loader matches videos:
exactly, else loosely (case, punctuation, ``int_``/``_json``/``_img``/``_keypoints`` decorations,
a ``results_`` prefix, DeepLabCut's ``DLC_...`` suffix and anything after a first dot ignored).  A
detections folder without any match but with a ``pose/`` subfolder (a Pose2Sim trial folder) is
searched there.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType

import numpy as np

from semvol_cli.errors import KeypointError
from semvol_cli.io.calibration import camera_key
from semvol_cli.io.keypoints import list_openpose_frames, read_frame_file, read_take_file
from semvol_cli.io.pose_tables import POSE_TABLE_SUFFIXES, read_pose_table

__all__ = ["CameraDetections", "default_detections_dir", "format_frames", "open_detections"]

_RESULTS = re.compile(r"^results[_-]", re.IGNORECASE)
_TRACKER = re.compile(r"(DLC_.*|\..*)$")  # DeepLabCut's network suffix; SLEAP's .analysis, .predictions...


def _key(name: str) -> str:
    return camera_key(_RESULTS.sub("", _TRACKER.sub("", name)))


def format_frames(frames: Sequence[int], limit: int = 6) -> str:
    """``"3, 4, 9 (and 12 more)"``."""
    shown = ", ".join(str(f) for f in frames[:limit])
    return shown + (f" (and {len(frames) - limit} more)" if len(frames) > limit else "")


@dataclass(frozen=True, kw_only=True)
class CameraDetections:
    """The detections of one camera.

    Attributes
    ----------
    camera : str
        Capture camera name.
    source : Path
        Its folder of per-frame files, or its whole-take file.
    files : Mapping[int, Path]
        Per-frame files by frame index (empty for a whole-take file).
    table : Mapping[int, ndarray]
        People ``(P, K, 3)`` by frame index, read from a whole-take file (empty otherwise).
    joint_set : str, optional
        The joint set of ``table`` when its file says (DeepLabCut, SLEAP: from the body-part names).
    """

    camera: str
    source: Path
    files: Mapping[int, Path] = field(default_factory=dict)
    table: Mapping[int, np.ndarray] = field(default_factory=dict)
    joint_set: str | None = None

    @property
    def frames(self) -> frozenset[int]:
        """Frame indices that have detections."""
        return frozenset(self.files) | frozenset(self.table)

    def path_of(self, frame: int) -> Path:
        """The file holding ``frame`` (for messages)."""
        return self.files.get(frame, self.source)

    def read(self, frame: int) -> tuple[np.ndarray, str | None]:
        """People ``(P, K, 3)`` of ``frame`` and the joint set the file declares (or None).

        Raises
        ------
        KeypointError
            If the frame has no detections or its file is broken.
        """
        if frame in self.table:
            return self.table[frame], self.joint_set
        if frame not in self.files:
            raise KeypointError(f"{self.source}: no detections for frame {frame} of camera "
                                f"{self.camera!r}")
        return read_frame_file(self.files[frame])

    def check_covers(self, frames: Sequence[int]) -> None:
        """Raise a KeypointError naming the frames of ``frames`` without detections."""
        have = self.frames
        missing = [f for f in frames if f not in have]
        if missing:
            span = f"{min(have)}-{max(have)}" if have else "none"
            raise KeypointError(
                f"{self.source}: camera {self.camera!r} has no detections for frame(s) "
                f"{format_frames(missing)} (it has {len(have)} frames, {span}); detect them or "
                "restrict --frames")


def default_detections_dir(capture_root: Path) -> Path:
    """``CAPTURE/pose`` (Pose2Sim) if it exists, else ``CAPTURE/keypoints``."""
    root = Path(capture_root)
    return root / "pose" if (root / "pose").is_dir() else root / "keypoints"


def _entries(folder: Path) -> list[Path]:
    return sorted(p for p in folder.iterdir() if not p.name.startswith(".")
                  and (p.is_dir() or (p.is_file() and p.suffix.lower() in (".json", *POSE_TABLE_SUFFIXES))))


def _match(cameras: Sequence[str], entries: list[Path]) -> dict[str, Path]:
    names = {p: (p.name if p.is_dir() else p.stem) for p in entries}
    out: dict[str, Path] = {}
    for cam in cameras:
        exact = [p for p, n in names.items() if n == cam]
        cands = exact or [p for p, n in names.items() if _key(n) == _key(cam)]
        if len(cands) > 1:
            raise KeypointError(f"{entries[0].parent}: camera {cam!r} matches "
                                f"{', '.join(p.name for p in cands)}; keep one")
        if cands:
            out[cam] = cands[0]
    return out


def open_detections(folder: Path, cameras: Sequence[str]) -> dict[str, CameraDetections]:
    """Find and index the detections of every camera.

    Per-frame files are only listed here (read when needed); a whole-take file is read at once.

    Parameters
    ----------
    folder : Path
        The detections folder.
    cameras : sequence of str
        Capture camera names.

    Returns
    -------
    dict
        ``{camera: CameraDetections}`` in the order of ``cameras``.

    Raises
    ------
    KeypointError
        If the folder does not exist, a camera has no detections or several candidates, or a
        file is broken.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise KeypointError(f"{folder}: no such detections folder; pass --keypoints DIR with one "
                            "folder (or JSON file) of detections per camera")
    entries = _entries(folder)
    found = _match(cameras, entries)
    if not found and (folder / "pose").is_dir():
        folder = folder / "pose"
        entries = _entries(folder)
        found = _match(cameras, entries)
    missing = [c for c in cameras if c not in found]
    if missing:
        have = ", ".join(p.name for p in entries) or "nothing"
        raise KeypointError(
            f"{folder}: no detections for camera(s) {', '.join(missing)} (found {have}); expected "
            f"a folder like {missing[0]}_json/ or a file {missing[0]}.json per camera")
    out: dict[str, CameraDetections] = {}
    for cam in cameras:
        path = found[cam]
        if path.is_dir():
            numbered = {_frame_number(p): p for p in list_openpose_frames(path)}
            out[cam] = CameraDetections(camera=cam, source=path,
                                        files=MappingProxyType(numbered))
        elif path.suffix.lower() in POSE_TABLE_SUFFIXES:
            table, joint_set = read_pose_table(path)
            out[cam] = CameraDetections(camera=cam, source=path, table=MappingProxyType(table), joint_set=joint_set)
        else:
            out[cam] = CameraDetections(camera=cam, source=path,
                                        table=MappingProxyType(read_take_file(path)))
    return out


_DIGITS = re.compile(r"\d+")


def _frame_number(path: Path) -> int:
    return int(_DIGITS.findall(path.stem)[-1])
