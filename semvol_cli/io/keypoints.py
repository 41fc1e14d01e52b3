"""2D keypoint files written by pose estimators.

OpenPose JSON (one file per frame and camera)::

    {"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": [x0, y0, c0, x1, ...],
                                 "face_keypoints_2d": [], ...}, ...]}

Pixels have their origin at the top-left of the frame; an undetected keypoint is written
``0, 0, 0``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from semvol_cli.errors import KeypointError

__all__ = ["list_openpose_frames", "read_openpose_json"]

_DIGITS = re.compile(r"\d+")


def read_openpose_json(path: Path, *, key: str = "pose_keypoints_2d",
                       keypoints: int | None = None) -> np.ndarray:
    """Keypoints of every person in one OpenPose JSON file.

    Parameters
    ----------
    path : Path
        The ``.json`` file.
    key : str
        Which list of each person to read (``"pose_keypoints_2d"``, ``"hand_left_keypoints_2d"``,
        ...).
    keypoints : int, optional
        Expected keypoints per person (25 for BODY_25/BODY_25B).  By default the length of the
        first non-empty list; needed to give a shape to a file without any detection.

    Returns
    -------
    (P, K, 3) ndarray
        ``x, y`` in pixels and the confidence for ``P`` people.  A keypoint with confidence 0
        (OpenPose writes ``0, 0, 0``) is missing: NaN ``x, y`` and confidence 0.  A person whose
        list is empty has all keypoints missing.

    Raises
    ------
    KeypointError
        If the file is not JSON, has no ``people`` list, or a list has a length that is not
        ``3 K``.
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise KeypointError(f"{path}: cannot read the keypoint file ({exc})") from exc
    except json.JSONDecodeError as exc:
        raise KeypointError(f"{path}: not valid JSON ({exc}); re-export the keypoints") from exc
    people = doc.get("people") if isinstance(doc, dict) else None
    if not isinstance(people, list):
        raise KeypointError(f"{path}: no 'people' list; is this an OpenPose keypoint file?")
    flats = []
    for index, person in enumerate(people):
        values = person.get(key, []) if isinstance(person, dict) else None
        if not isinstance(values, list):
            raise KeypointError(f"{path}: person {index} has no {key!r} list")
        try:
            flat = np.asarray(values, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise KeypointError(f"{path}: person {index}: {key!r} holds non-numbers") from exc
        if flat.size % 3 or (keypoints is not None and flat.size not in (0, 3 * keypoints)):
            want = f"3 x {keypoints}" if keypoints is not None else "a multiple of 3"
            raise KeypointError(f"{path}: person {index}: {key!r} has {flat.size} values, "
                                f"expected {want} (x, y, confidence)")
        flats.append(flat)
    sizes = [(i, f.size // 3) for i, f in enumerate(flats) if f.size]
    k = keypoints if keypoints is not None else (sizes[0][1] if sizes else 0)
    for index, size in sizes:
        if size != k:
            raise KeypointError(f"{path}: person {index} has {size} keypoints, person "
                                f"{sizes[0][0]} has {k}; the file mixes skeletons")
    out = np.zeros((len(flats), k, 3))
    for index, flat in enumerate(flats):
        if flat.size:
            out[index] = flat.reshape(k, 3)
    missing = ~(out[..., 2] > 0)
    out[missing] = (np.nan, np.nan, 0.0)
    return out


def list_openpose_frames(folder: Path) -> list[Path]:
    """The ``*.json`` files of a folder in frame order.

    The frame number is the last group of digits of the file stem (``cam01.0007.json``,
    ``Static_cam_01.00007.json``, ``video_000000000007_keypoints.json``).

    Raises
    ------
    KeypointError
        If the folder does not exist, holds no JSON file, or two files have the same number.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise KeypointError(f"{folder}: no such keypoint folder")
    frames: dict[int, Path] = {}
    for p in folder.glob("*.json"):
        groups = _DIGITS.findall(p.stem)
        if not groups:
            raise KeypointError(f"{p}: no frame number in the file name")
        number = int(groups[-1])
        if number in frames:
            raise KeypointError(f"{folder}: {frames[number].name} and {p.name} are both frame "
                                f"{number}")
        frames[number] = p
    if not frames:
        raise KeypointError(f"{folder}: no .json keypoint file")
    return [frames[i] for i in sorted(frames)]
