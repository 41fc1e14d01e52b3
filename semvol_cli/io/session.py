"""A session of takes: the capture folders below a folder, and the calibration each one uses.

Two layouts are recognised (docs/batch.md):

* a folder of capture folders (CONTRACT §1), at any depth: every folder with ``videos/`` or
  ``images/`` is a take, and what is below it is not searched further;
* Pose2Sim's ``SESSION/PARTICIPANT/TRIAL/{videos,pose}`` with the calibration in
  ``SESSION/*calibration*/`` (``S00_Demo_Session/S00_Calibration/Calib.qca.txt``): a take without a
  calibration of its own uses the nearest such folder above it. A trial with ``pose/`` detections
  but no frames is listed (semvol needs the images for its mattes) so that the summary says why it
  was not run.

The session itself may be one capture folder (one take).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from semvol_cli.errors import CalibrationError, CaptureError
from semvol_cli.io.calibration import find_calibration, read_calibration
from semvol_cli.io.detections import default_detections_dir

__all__ = ["Take", "discover_takes", "has_frames"]

#: folders that hold a take's frames (CONTRACT §1)
FRAME_FOLDERS = ("videos", "images")
#: how deep below the session takes are looked for (Pose2Sim: participant / trial)
MAX_DEPTH = 4
#: calibration files of a session's calibration folder, most preferred first: the Qualisys export
#: read the project's way before Pose2Sim's conversion of it (docs/calibration.md)
CALIBRATION_PATTERNS = ("*.qca.txt", "*.qca", "calibration.toml", "*.toml", "intri.yml")


@dataclass(frozen=True, kw_only=True)
class Take:
    """One take of a session.

    Parameters
    ----------
    name : str
        Its path below the session (``S00_P00_SingleParticipant/S00_P00_T01_BalancingTrial``), or the
        session folder's name when the session is one capture.
    path : Path
        The capture folder.
    calibration : Path or None
        The session's calibration file where the take has none of its own (None: its own).
    keypoints : Path or None
        Its 2D detections folder (``pose/`` or ``keypoints/``, OpenPose JSON and the like), if any.
    problem : str or None
        Why the take cannot be run (no frames), None when it can.
    """

    name: str
    path: Path
    calibration: Path | None = None
    keypoints: Path | None = None
    problem: str | None = None


def has_frames(folder: Path) -> bool:
    """Whether ``folder`` holds a take's frames (a ``videos/`` or ``images/`` folder that is not empty)."""
    return any((folder / f).is_dir() and any((folder / f).iterdir()) for f in FRAME_FOLDERS)


def _calibration_file(folder: Path) -> Path | None:
    """The calibration a session's calibration folder holds (:data:`CALIBRATION_PATTERNS`), None without."""
    for pattern in CALIBRATION_PATTERNS:
        for path in sorted(folder.glob(pattern)):
            try:
                read_calibration(path, check=False)
            except (CalibrationError, CaptureError, OSError, ValueError):
                continue
            return path
    return None


def _own_calibration(folder: Path) -> bool:
    try:
        find_calibration(folder)
    except (CalibrationError, CaptureError):
        return False
    return True


def _session_calibration(take: Path, session: Path) -> Path | None:
    """The calibration of the nearest ``*calibration*`` folder beside ``take`` or a folder above it."""
    folder = take
    while folder != session and session in folder.parents:
        for sibling in sorted(folder.parent.iterdir()):
            if sibling.is_dir() and "calibration" in sibling.name.lower():
                found = _calibration_file(sibling)
                if found is not None:
                    return found
        folder = folder.parent
    return None


def _candidates(folder: Path, depth: int) -> Iterator[Path]:
    """The folders below ``folder`` that are takes (frames, or Pose2Sim detections without frames)."""
    if depth > MAX_DEPTH:
        return
    for sub in sorted(p for p in folder.iterdir() if p.is_dir() and not p.name.startswith(".")):
        if "calibration" in sub.name.lower() or sub.name in FRAME_FOLDERS:
            continue
        if has_frames(sub) or default_detections_dir(sub).is_dir():
            yield sub
        else:
            yield from _candidates(sub, depth + 1)


def discover_takes(session: Path) -> list[Take]:
    """The takes of ``session`` (module notes), sorted by name.

    Raises
    ------
    CaptureError
        If ``session`` is not a folder or holds no take.
    """
    session = Path(session)
    if not session.is_dir():
        raise CaptureError(f"{session} is not a folder; give a session folder of capture folders (docs/batch.md)")
    found = [session] if has_frames(session) else list(_candidates(session, 1))
    takes = []
    for path in found:
        name = session.name if path == session else path.relative_to(session).as_posix()
        detections = default_detections_dir(path)
        keypoints = detections if detections.is_dir() else None
        if not has_frames(path):
            takes.append(Take(name=name, path=path, keypoints=keypoints,
                              problem="no videos/ or images/ (semvol needs the frames for its mattes)"))
            continue
        calibration = None if _own_calibration(path) else _session_calibration(path, session)
        takes.append(Take(name=name, path=path, calibration=calibration, keypoints=keypoints))
    if not takes:
        raise CaptureError(f"{session}: no take found (a folder with videos/ or images/, at most {MAX_DEPTH} "
                           "levels down); give a session folder of capture folders (docs/batch.md)")
    return takes
