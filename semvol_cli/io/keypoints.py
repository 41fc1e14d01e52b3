"""2D keypoint files written by pose estimators (file formats only; the joint sets are mapped in
:mod:`semvol_cli.imaging.joint_sets`).

One file per frame and camera:

* **OpenPose JSON** (also what Pose2Sim writes for every detector)::

      {"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": [x0, y0, c0, x1, ...],
                                   "face_keypoints_2d": [], ...}, ...]}

  An undetected keypoint is written ``0, 0, 0``.  semvol's own files add a top-level
  ``"keypoint_format"`` (e.g. ``"semvol26"``) that names the joint set.
* **MMPose / RTMPose instances**: a JSON list of instances (what ``MMPoseInferencer(...,
  pred_out_dir=...)`` writes per image), or ``{"instances": [...]}``, or
  ``{"predictions": [[...]]}``.  An instance is ``{"keypoints": [[x, y], ...] (or [[x, y, c], ...]
  or a flat list), "keypoint_scores": [c, ...], "bbox": ..., "bbox_score": ...}``.

One file per camera (all its frames):

* **MMPose video predictions** (``topdown_demo_with_mmdet.py --save-predictions``):
  ``{"meta_info": ..., "instance_info": [{"frame_id": 1, "instances": [...]}, ...]}``.  MMPose
  counts ``frame_id`` from 1; a file whose smallest ``frame_id`` is 0 is read as counted from 0.
* **COCO keypoint results**: a list of ``{"image_id", "category_id", "keypoints": [x, y, s, ...],
  "score"}``; ``image_id`` is the frame index (from 0).
* **COCO keypoint annotations**: ``{"images": [{"id", "file_name"}], "annotations": [{"image_id",
  "keypoints": [x, y, v, ...]}]}``; the frame is the last number in ``file_name``, and a
  keypoint counts when its visibility flag ``v`` is positive (confidence 1).

Pixels have their origin at the top-left of the frame (the centre of the top-left pixel is
``(0, 0)``).  Every reader returns ``(P, K, 3)`` arrays of ``x, y, confidence`` per person; a
missing keypoint (confidence <= 0, or not finite) is ``NaN, NaN, 0``.  Confidences are clipped
to [0, 1].
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.errors import KeypointError
from semvol_cli.io.atomic import write_text

__all__ = [
    "FRAME_FILE_READERS",
    "TAKE_FILE_READERS",
    "detect_json_style",
    "list_openpose_frames",
    "load_json",
    "read_frame_file",
    "read_instances_json",
    "read_openpose_json",
    "read_take_file",
    "write_openpose_json",
]

_DIGITS = re.compile(r"\d+")


def load_json(path: Path) -> Any:
    """Parse a JSON file, or raise a one-line :class:`KeypointError` naming it."""
    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise KeypointError(f"{path}: cannot read the keypoint file ({exc})") from exc
    except json.JSONDecodeError as exc:
        raise KeypointError(f"{path}: not valid JSON ({exc}); re-export the keypoints") from exc


def _finish(out: np.ndarray) -> np.ndarray:
    """Missing keypoints to ``NaN, NaN, 0`` and confidences into [0, 1]."""
    out = np.asarray(out, dtype=np.float64)
    missing = ~(out[..., 2] > 0) | ~np.all(np.isfinite(out), axis=-1)
    out[..., 2] = np.clip(out[..., 2], 0.0, 1.0)
    out[missing] = (np.nan, np.nan, 0.0)
    return out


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
    return _openpose_people(load_json(path), path, key=key, keypoints=keypoints)


def _openpose_people(doc: Any, path: Path, *, key: str = "pose_keypoints_2d",
                     keypoints: int | None = None) -> np.ndarray:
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
    return _finish(out)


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


# ============================================================================ MMPose / COCO
def _instance(inst: Any, where: str, keypoints: int | None) -> np.ndarray:
    """``(K, 3)`` of one MMPose instance or COCO annotation."""
    if not isinstance(inst, dict) or "keypoints" not in inst:
        raise KeypointError(f"{where}: an instance without 'keypoints'; is this an MMPose/COCO "
                            "keypoint file?")
    try:
        kp = np.asarray(inst["keypoints"], dtype=np.float64)
        scores = inst.get("keypoint_scores")
        scores = None if scores is None else np.asarray(scores, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise KeypointError(f"{where}: 'keypoints' must be numbers in [[x, y], ...] or a flat "
                            "list") from exc
    if kp.ndim == 1:
        width = 3 if scores is None or kp.size == 3 * scores.size else 2
        if kp.size % width:
            raise KeypointError(f"{where}: {kp.size} keypoint values are not a multiple of {width} "
                                "(x, y[, score])")
        kp = kp.reshape(-1, width)
    if kp.ndim != 2 or kp.shape[1] not in (2, 3):
        raise KeypointError(f"{where}: 'keypoints' has shape {kp.shape}, expected (K, 2) or "
                            "(K, 3)")
    k = kp.shape[0]
    if keypoints is not None and k != keypoints:
        raise KeypointError(f"{where}: {k} keypoints, expected {keypoints}")
    out = np.ones((k, 3))
    out[:, :2] = kp[:, :2]
    if kp.shape[1] == 3:
        out[:, 2] = kp[:, 2]
    if scores is not None:
        if scores.size != k:
            raise KeypointError(f"{where}: {scores.size} keypoint_scores for {k} keypoints")
        out[:, 2] = scores
    return out


def _stack(people: list[np.ndarray], where: str, keypoints: int | None) -> np.ndarray:
    sizes = {p.shape[0] for p in people}
    if len(sizes) > 1:
        raise KeypointError(f"{where}: instances have {sorted(sizes)} keypoints; the file mixes "
                            "skeletons")
    k = sizes.pop() if sizes else (keypoints or 0)
    if not people:
        return np.zeros((0, k, 3))
    return _finish(np.stack(people))


def _instances_of(doc: Any, path: Path) -> list:
    if isinstance(doc, dict):
        if isinstance(doc.get("instances"), list):
            return doc["instances"]
        preds = doc.get("predictions")
        if isinstance(preds, list):
            return preds[0] if preds and isinstance(preds[0], list) else preds
    if isinstance(doc, list):
        return doc
    raise KeypointError(f"{path}: neither an OpenPose 'people' list nor a list of MMPose "
                        "instances; see docs/labels.md for the accepted layouts")


def read_instances_json(path: Path, *, keypoints: int | None = None) -> np.ndarray:
    """Keypoints of every instance in one MMPose/RTMPose per-image JSON file.

    Parameters
    ----------
    path : Path
    keypoints : int, optional
        Expected keypoints per instance (17 for COCO-17).

    Returns
    -------
    (P, K, 3) ndarray
        ``x, y`` in pixels and the score; ``NaN, NaN, 0`` where the score is 0.  An instance
        given as ``(K, 2)`` without ``keypoint_scores`` gets confidence 1.

    Raises
    ------
    KeypointError
        If the file is not JSON or not a list of instances with ``keypoints``.
    """
    path = Path(path)
    return _mmpose_people(load_json(path), path, keypoints=keypoints)


def _mmpose_people(doc: Any, path: Path, *, keypoints: int | None = None) -> np.ndarray:
    insts = _instances_of(doc, path)
    people = [_instance(inst, f"{path}: instance {i}", keypoints) for i, inst in enumerate(insts)]
    return _stack(people, str(path), keypoints)


def detect_json_style(doc: Any) -> str:
    """Which layout a parsed keypoint JSON has.

    Returns
    -------
    str
        ``"openpose"`` or ``"mmpose"`` (one frame per file); ``"mmpose-video"``, ``"coco-results"``
        or ``"coco-annotations"`` (a whole take per file); ``"unknown"`` otherwise.
    """
    if isinstance(doc, dict):
        if isinstance(doc.get("people"), list):
            return "openpose"
        if isinstance(doc.get("instance_info"), list):
            return "mmpose-video"
        if isinstance(doc.get("annotations"), list) and isinstance(doc.get("images"), list):
            return "coco-annotations"
        if isinstance(doc.get("instances"), list) or isinstance(doc.get("predictions"), list):
            return "mmpose"
        return "unknown"
    if isinstance(doc, list):
        if doc and all(isinstance(d, dict) and "image_id" in d for d in doc):
            return "coco-results"
        if all(isinstance(d, dict) and "keypoints" in d for d in doc):
            return "mmpose"
    return "unknown"


#: per-frame readers: ``read(doc, path, keypoints=K) -> (P, K, 3)``
FRAME_FILE_READERS: dict[str, Callable[..., np.ndarray]] = {
    "openpose": _openpose_people,
    "mmpose": _mmpose_people,
}


def read_frame_file(path: Path, *, keypoints: int | None = None) -> tuple[np.ndarray, str | None]:
    """Read one per-frame keypoint file of any accepted layout.

    Returns
    -------
    people : (P, K, 3) ndarray
    declared_format : str or None
        The joint set a file names in a top-level ``"keypoint_format"`` (semvol's own files).

    Raises
    ------
    KeypointError
        Unreadable file, unknown layout, or a whole-take file where a frame file was expected.
    """
    path = Path(path)
    doc = load_json(path)
    style = detect_json_style(doc)
    if style not in FRAME_FILE_READERS:
        what = ("holds a whole take; give it as the camera's only file" if style != "unknown"
                else "is neither OpenPose ('people') nor MMPose instances")
        raise KeypointError(f"{path}: {what} (docs/labels.md lists the accepted layouts)")
    declared = doc.get("keypoint_format") if isinstance(doc, dict) else None
    return FRAME_FILE_READERS[style](doc, path, keypoints=keypoints), declared


def _take_mmpose_video(doc: dict, path: Path, keypoints: int | None) -> dict[int, np.ndarray]:
    entries = doc["instance_info"]
    ids = []
    for i, e in enumerate(entries):
        if not isinstance(e, dict) or not isinstance(e.get("frame_id"), int) or not isinstance(
                e.get("instances"), list):
            raise KeypointError(f"{path}: instance_info[{i}] needs an integer 'frame_id' and an "
                                "'instances' list")
        ids.append(e["frame_id"])
    base = 0 if ids and min(ids) == 0 else 1
    out: dict[int, np.ndarray] = {}
    for e in entries:
        frame = e["frame_id"] - base
        where = f"{path}: frame_id {e['frame_id']}"
        if frame in out:
            raise KeypointError(f"{where} appears twice")
        out[frame] = _stack([_instance(inst, where, keypoints) for inst in e["instances"]],
                            where, keypoints)
    return out


def _take_coco(anns: list, frame_of: Callable[[Any], int | None], path: Path,
               keypoints: int | None, flags: bool) -> dict[int, np.ndarray]:
    people: dict[int, list[np.ndarray]] = {}
    for i, ann in enumerate(anns):
        where = f"{path}: entry {i}"
        if not isinstance(ann, dict) or "image_id" not in ann:
            raise KeypointError(f"{where} has no 'image_id'")
        if ann.get("category_id", 1) != 1:
            continue  # COCO's person category is 1
        frame = frame_of(ann["image_id"])
        if frame is None:
            raise KeypointError(f"{where}: image_id {ann['image_id']!r} is not a frame index "
                                "(an integer from 0) or a listed image")
        kp = _instance(ann, where, keypoints)
        if flags:  # visibility flags 0 (not labelled), 1, 2
            kp[:, 2] = (kp[:, 2] > 0).astype(np.float64)
        people.setdefault(frame, []).append(kp)
    return {f: _stack(p, f"{path}: frame {f}", keypoints) for f, p in sorted(people.items())}


def _take_coco_results(doc: list, path: Path, keypoints: int | None) -> dict[int, np.ndarray]:
    def frame_of(image_id: Any) -> int | None:
        ok = isinstance(image_id, int) and not isinstance(image_id, bool) and image_id >= 0
        return image_id if ok else None

    return _take_coco(doc, frame_of, path, keypoints, flags=False)


def _take_coco_annotations(doc: dict, path: Path, keypoints: int | None) -> dict[int, np.ndarray]:
    frames: dict[Any, int] = {}
    for i, image in enumerate(doc["images"]):
        name = image.get("file_name") if isinstance(image, dict) else None
        groups = _DIGITS.findall(Path(name).stem) if isinstance(name, str) else []
        if not groups or "id" not in image:
            raise KeypointError(f"{path}: images[{i}] needs an 'id' and a 'file_name' with a frame "
                                "number")
        frames[image["id"]] = int(groups[-1])
    return _take_coco(doc["annotations"], frames.get, path, keypoints, flags=True)


#: whole-take readers: ``read(doc, path, keypoints) -> {frame: (P, K, 3)}``
TAKE_FILE_READERS: dict[str, Callable[[Any, Path, int | None], dict[int, np.ndarray]]] = {
    "mmpose-video": _take_mmpose_video,
    "coco-results": _take_coco_results,
    "coco-annotations": _take_coco_annotations,
}


def read_take_file(path: Path, *, keypoints: int | None = None) -> dict[int, np.ndarray]:
    """Read a keypoint file that holds every frame of one camera.

    Returns
    -------
    dict
        ``{frame index: (P, K, 3) ndarray}`` for the frames the file lists.

    Raises
    ------
    KeypointError
        Unreadable file or a layout that is not a whole-take layout.
    """
    path = Path(path)
    doc = load_json(path)
    style = detect_json_style(doc)
    if style not in TAKE_FILE_READERS:
        raise KeypointError(
            f"{path}: not a whole-take keypoint file (MMPose 'instance_info', COCO results or "
            "annotations); put one file per frame in a folder per camera instead")
    return TAKE_FILE_READERS[style](doc, path, keypoints)


# ================================================================================== writing
def write_openpose_json(path: Path, people: np.ndarray, *, keypoint_format: str | None = None,
                        ) -> None:
    """Write people's keypoints as an OpenPose JSON file (atomically).

    Parameters
    ----------
    path : Path
    people : (P, K, 3) ndarray
        ``x, y, confidence``; NaN or confidence 0 is written ``0, 0, 0``.
    keypoint_format : str, optional
        Joint set written as a top-level ``"keypoint_format"`` (``"semvol26"`` for the 26
        contract joints), which readers prefer to guessing from the keypoint count.
    """
    people = np.asarray(people, dtype=np.float64)
    if people.ndim != 3 or people.shape[2] != 3:
        raise KeypointError(f"{path}: people must be (P, K, 3), got {people.shape}")
    rows = []
    for person in people:
        flat = []
        for x, y, c in person:
            ok = math.isfinite(x) and math.isfinite(y) and c > 0
            flat += [float(x), float(y), float(c)] if ok else [0.0, 0.0, 0.0]
        rows.append({"person_id": [-1], "pose_keypoints_2d": flat})
    doc: dict[str, Any] = {"version": 1.3, "people": rows}
    if keypoint_format is not None:
        doc["keypoint_format"] = keypoint_format
    write_text(Path(path), json.dumps(doc))
