"""OpenCV ``FileStorage`` calibration as EasyMocap writes it: ``intri.yml`` + ``extri.yml``.

``intri.yml``::

    names: [ "1", "2", ... ]
    K_<cam>: !!opencv-matrix 3x3          intrinsic matrix, pixels
    dist_<cam>: !!opencv-matrix 1x5       k1, k2, p1, p2, k3 (4 values accepted)
    H_<cam>: 1080                         optional image height, pixels
    W_<cam>: 1920                         optional image width, pixels

``extri.yml``::

    names: [ ... ]
    R_<cam>: !!opencv-matrix 3x1          Rodrigues vector, world -> camera
    Rot_<cam>: !!opencv-matrix 3x3        the same rotation as a matrix (preferred when present)
    T_<cam>: !!opencv-matrix 3x1          translation, metres

Image size: EasyMocap does not always store it.  Without ``H_``/``W_`` the reader uses
``default_size`` when given, else infers ``(round(2 cx), round(2 cy))`` (a principal point near the
image centre) and logs a warning, because the size bounds what the camera sees.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np

from semvol_cli.errors import CalibrationError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.rig import Rig
from semvol_cli.io.calibration.toml_format import strip_camera_prefix

__all__ = ["read_opencv_yml", "write_opencv_yml", "resolve_yml_pair"]

logger = logging.getLogger(__name__)

_INTRI, _EXTRI = "intri", "extri"
_KEY = re.compile(r"[A-Za-z0-9_-]+")


def resolve_yml_pair(path: Path) -> tuple[Path, Path]:
    """``(intri, extri)`` paths for a folder, an ``intri.yml`` or an ``extri.yml``.

    Raises
    ------
    CalibrationError
        If either file is missing.
    """
    path = Path(path)
    folder = path if path.is_dir() else path.parent
    suffix = ".yml" if path.is_dir() else path.suffix
    pair = []
    for stem in (_INTRI, _EXTRI):
        candidates = [folder / f"{stem}{s}" for s in (suffix, ".yml", ".yaml")]
        found = next((c for c in candidates if c.is_file()), None)
        if found is None:
            raise CalibrationError(
                f"{folder}: an OpenCV/EasyMocap calibration needs both intri.yml and extri.yml; "
                f"{stem}.yml is missing"
            )
        pair.append(found)
    return pair[0], pair[1]


def _cv_reason(exc: BaseException) -> str:
    """The useful part of an OpenCV parser error: ``line N: reason``."""
    while exc.__cause__ is not None and "cv2" not in type(exc).__module__:
        exc = exc.__cause__
    msg = " ".join(str(exc).split())
    found = re.search(r"\((\d+)\): ([^']+)'?$", msg)
    if found:
        return f"line {found[1]}: {found[2]}"
    return msg or type(exc).__name__


class _Storage:
    """A read-only ``cv2.FileStorage`` that raises :class:`CalibrationError`."""

    def __init__(self, path: Path) -> None:
        import cv2

        self.path = path
        try:
            self.fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
        except Exception as exc:  # cv2.error, or a SystemError raised from it
            raise CalibrationError(
                f"{path}: not a readable OpenCV YAML file ({_cv_reason(exc)})"
            ) from exc
        if not self.fs.isOpened():
            raise CalibrationError(f"{path}: cannot open the OpenCV YAML file")

    def has(self, key: str) -> bool:
        return not self.fs.getNode(key).empty()

    def names(self) -> list[str]:
        node = self.fs.getNode("names")
        if node.empty() or not node.isSeq():
            raise CalibrationError(f"{self.path}: missing the 'names' list of cameras")
        out = []
        for i in range(node.size()):
            item = node.at(i)
            out.append(item.string() if item.isString() else f"{item.real():g}")
        return out

    def matrix(self, key: str, sizes: tuple[int, ...], cam: str) -> np.ndarray:
        node = self.fs.getNode(key)
        if node.empty():
            raise CalibrationError(f"{self.path}: camera {cam!r} has no {key!r}")
        try:
            mat = node.mat()
        except Exception as exc:
            raise CalibrationError(f"{self.path}: {key!r} is not an !!opencv-matrix") from exc
        if mat is None:
            raise CalibrationError(f"{self.path}: {key!r} is not an !!opencv-matrix")
        arr = np.asarray(mat, dtype=np.float64)
        if arr.size not in sizes:
            raise CalibrationError(
                f"{self.path}: {key!r} has {arr.size} values, expected "
                f"{' or '.join(map(str, sizes))}"
            )
        if not np.all(np.isfinite(arr)):
            raise CalibrationError(f"{self.path}: {key!r} contains NaN or infinite values")
        return arr

    def integer(self, key: str) -> int | None:
        node = self.fs.getNode(key)
        if node.empty():
            return None
        value = node.real()
        if value <= 0 or value != round(value):
            raise CalibrationError(
                f"{self.path}: {key!r} must be a positive whole number of pixels"
            )
        return int(value)


def read_opencv_yml(path: Path, *, default_size: tuple[int, int] | None = None) -> Rig:
    """Read an EasyMocap/OpenCV ``intri.yml`` + ``extri.yml`` pair.

    Parameters
    ----------
    path : Path
        The folder holding both files, or either file.
    default_size : (int, int), optional
        Width and height in pixels for cameras without ``W_``/``H_`` entries.  Without it the size
        is inferred as ``(round(2 cx), round(2 cy))`` with a logged warning.

    Returns
    -------
    Rig
        Cameras in the order of the ``names`` list of ``intri.yml``.

    Raises
    ------
    CalibrationError
        If a file is missing or unreadable, a camera lacks an entry, or values are invalid.
    """
    intri_path, extri_path = resolve_yml_pair(Path(path))
    intri, extri = _Storage(intri_path), _Storage(extri_path)
    names = intri.names()
    extra = sorted(set(names) - set(extri.names()))
    if extra:
        raise CalibrationError(f"{extri_path}: no extrinsics for camera(s) {', '.join(extra)}")
    cameras = []
    for name in names:
        k = intri.matrix(f"K_{name}", (9,), name).reshape(3, 3)
        dist = intri.matrix(f"dist_{name}", (4, 5, 8, 12, 14), name).reshape(-1)
        if dist.size > 5:
            if np.any(dist[5:] != 0):
                raise CalibrationError(
                    f"{intri_path}: camera {name!r} uses the {dist.size}-coefficient rational/"
                    "thin-prism model; semvol supports k1, k2, p1, p2, k3 only"
                )
            dist = dist[:5]
        if extri.has(f"Rot_{name}"):
            rotation = extri.matrix(f"Rot_{name}", (9,), name).reshape(3, 3)
        else:
            rotation = extri.matrix(f"R_{name}", (3,), name).reshape(3)
        translation = extri.matrix(f"T_{name}", (3,), name).reshape(3)
        w, h = intri.integer(f"W_{name}"), intri.integer(f"H_{name}")
        if w is not None and h is not None:
            size = (w, h)
        elif default_size is not None:
            size = (int(default_size[0]), int(default_size[1]))
        else:
            size = (max(1, round(2 * k[0, 2])), max(1, round(2 * k[1, 2])))
            logger.warning(
                "%s: camera %r has no W_/H_ image size; assuming %dx%d from its principal point "
                "(pass default_size to set it)", intri_path, name, *size,
            )
        try:
            cameras.append(Camera(name=name, size=size, matrix=k, distortions=dist,
                                  rotation=rotation, translation=translation))
        except CalibrationError as exc:
            raise CalibrationError(
                f"{intri_path.parent}: camera {name!r}: {strip_camera_prefix(exc, name)}"
            ) from exc
    return Rig(cameras=tuple(cameras), source=str(intri_path))


def write_opencv_yml(rig: Rig, path: Path) -> None:
    """Write ``rig`` as ``intri.yml`` and ``extri.yml``.

    Parameters
    ----------
    rig : Rig
        Pinhole cameras whose names are OpenCV keys (letters, digits, ``_`` and ``-``).
    path : Path
        The destination folder (created if needed), or the ``intri.yml`` path in it.

    Raises
    ------
    CalibrationError
        For a fisheye camera (the format has no flag for it) or a name OpenCV cannot store.
    """
    import cv2

    path = Path(path)
    folder = path.parent if path.suffix in (".yml", ".yaml") else path
    folder.mkdir(parents=True, exist_ok=True)
    for cam in rig.cameras:
        if cam.fisheye:
            raise CalibrationError(f"camera {cam.name!r}: intri.yml cannot hold a fisheye camera")
        if not _KEY.fullmatch(cam.name):
            raise CalibrationError(
                f"camera {cam.name!r}: OpenCV YAML keys allow only letters, digits, '_' and '-'; "
                "rename the camera"
            )
    files = {stem: cv2.FileStorage(str(folder / f"{stem}.yml"), cv2.FILE_STORAGE_WRITE)
             for stem in (_INTRI, _EXTRI)}
    try:
        for fs in files.values():
            fs.startWriteStruct("names", cv2.FileNode_SEQ)
            for cam in rig.cameras:
                fs.write("", cam.name)
            fs.endWriteStruct()
        for cam in rig.cameras:
            fi, fe = files[_INTRI], files[_EXTRI]
            fi.write(f"K_{cam.name}", cam.matrix)
            fi.write(f"dist_{cam.name}", cam.distortions.reshape(1, 5))
            fi.write(f"H_{cam.name}", cam.height)
            fi.write(f"W_{cam.name}", cam.width)
            fe.write(f"R_{cam.name}", cam.rvec.reshape(3, 1))
            fe.write(f"Rot_{cam.name}", cam.rotation)
            fe.write(f"T_{cam.name}", cam.translation.reshape(3, 1))
    finally:
        for fs in files.values():
            fs.release()
