"""The canonical ``calibration.toml`` (Pose2Sim / anipose / FreeMoCap convention, CONTRACT §2).

One ``[section]`` per camera::

    [cam_01]
    name = "cam_01"
    size = [ 1920.0, 1080.0 ]
    matrix = [ [ fx, 0.0, cx ], [ 0.0, fy, cy ], [ 0.0, 0.0, 1.0 ] ]
    distortions = [ k1, k2, p1, p2 ]      # a 5th value is k3; k1..k4 when fisheye = true
    rotation = [ rx, ry, rz ]             # Rodrigues vector, world -> camera
    translation = [ tx, ty, tz ]          # metres: x_cam = R x_world + t
    fisheye = false

A ``[metadata]`` table (``adjusted``, ``error``) is ignored on read and written with
``adjusted = false`` and ``error = 0.0``.  Reading uses :mod:`tomllib`; writing is done by hand so
that no TOML writer is needed.
"""

from __future__ import annotations

import logging
import math
import re
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.errors import CalibrationError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.rig import Rig

__all__ = ["format_toml", "parse_toml", "read_toml", "strip_camera_prefix", "write_toml"]

logger = logging.getLogger(__name__)

_REQUIRED = ("size", "matrix", "distortions", "rotation", "translation")
_METADATA = "metadata"


def read_toml(path: Path) -> Rig:
    """Read a calibration TOML file.

    Parameters
    ----------
    path : Path
        The ``.toml`` file.

    Returns
    -------
    Rig
        The cameras in file order; ``source`` is ``str(path)``.

    Raises
    ------
    CalibrationError
        If the file is not valid TOML, a camera misses a key, or a value has the wrong shape, is
        NaN, or describes an impossible camera (singular K, a matrix that is not a rotation).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path}: cannot read the calibration file ({exc})") from exc
    return parse_toml(text, source=str(path))


def parse_toml(text: str, *, source: str = "<string>") -> Rig:
    """Parse the text of a calibration TOML file (see :func:`read_toml`)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CalibrationError(f"{source}: not valid TOML ({exc}); fix the syntax") from exc
    cameras = []
    for section, table in doc.items():
        if not isinstance(table, dict):
            logger.warning("%s: ignoring top-level key %r (not a [camera] table)", source, section)
            continue
        if section == _METADATA and "matrix" not in table:
            continue
        cameras.append(_camera_from_table(section, table, source))
    if not cameras:
        raise CalibrationError(
            f"{source}: no camera section (a table with name, size, matrix, ...)"
        )
    return Rig(cameras=tuple(cameras), source=source)


def _camera_from_table(section: str, table: dict[str, Any], source: str) -> Camera:
    where = f"{source}: [{section}]"
    missing = [k for k in _REQUIRED if k not in table]
    if missing:
        raise CalibrationError(
            f"{where}: missing key{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
            f"(a camera needs {', '.join(('name',) + _REQUIRED)})"
        )
    name = table.get("name", section)
    if not isinstance(name, str) or not name:
        raise CalibrationError(f"{where}: 'name' must be a non-empty string, got {name!r}")
    fisheye = table.get("fisheye", False)
    if not isinstance(fisheye, bool):
        raise CalibrationError(f"{where}: 'fisheye' must be true or false, got {fisheye!r}")
    size = _array(table["size"], (2,), "size", where)
    if np.any(size != np.round(size)) or np.any(size <= 0):
        raise CalibrationError(
            f"{where}: size must be two positive whole numbers, got {size.tolist()}"
        )
    matrix = _array(table["matrix"], (3, 3), "matrix", where)
    dist = _array(table["distortions"], None, "distortions", where)
    allowed = (4,) if fisheye else (4, 5)
    if dist.ndim != 1 or dist.size not in allowed:
        raise CalibrationError(
            f"{where}: 'distortions' must hold {' or '.join(map(str, allowed))} values "
            f"({'k1, k2, k3, k4' if fisheye else 'k1, k2, p1, p2[, k3]'}), got shape {dist.shape}"
        )
    rotation = _array(table["rotation"], None, "rotation", where)
    if rotation.shape not in ((3,), (3, 3)):
        raise CalibrationError(
            f"{where}: 'rotation' must be a Rodrigues vector [rx, ry, rz] (or a 3x3 matrix), "
            f"got shape {rotation.shape}"
        )
    translation = _array(table["translation"], (3,), "translation", where)
    try:
        return Camera(
            name=name,
            size=(int(size[0]), int(size[1])),
            matrix=matrix,
            distortions=dist,
            rotation=rotation,
            translation=translation,
            fisheye=fisheye,
        )
    except CalibrationError as exc:
        raise CalibrationError(f"{where}: {strip_camera_prefix(exc, name)}") from exc


def strip_camera_prefix(exc: Exception, name: str) -> str:
    """The message of a :class:`Camera` validation error without its ``camera 'name': `` head."""
    msg = str(exc)
    head = f"camera {name!r}: "
    return msg[len(head):] if msg.startswith(head) else msg


def _array(value: Any, shape: tuple[int, ...] | None, key: str, where: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise CalibrationError(f"{where}: {key!r} must be numbers, got {value!r}") from exc
    if shape is not None and arr.shape != shape:
        raise CalibrationError(f"{where}: {key!r} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(f"{where}: {key!r} contains NaN or infinite values")
    return arr


# --------------------------------------------------------------------------------- writing
def _float(x: float) -> str:
    x = float(x)
    if not math.isfinite(x):
        raise CalibrationError(f"cannot write the non-finite value {x} to a calibration TOML")
    return repr(x)


def _floats(values: np.ndarray) -> str:
    return "[ " + ", ".join(_float(v) for v in np.asarray(values).reshape(-1)) + " ]"


def _string(s: str) -> str:
    """A TOML basic string: quotes, backslashes and control characters escaped, UTF-8 kept."""
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _key(s: str) -> str:
    return s if re.fullmatch(r"[A-Za-z0-9_-]+", s) else _string(s)


def format_toml(rig: Rig) -> str:
    """The calibration TOML text of ``rig`` (see the module docstring for the layout)."""
    blocks = []
    for index, cam in enumerate(rig.cameras):
        section = cam.name if cam.name != _METADATA else f"camera_{index}"
        dist = cam.distortions[:4] if cam.fisheye or cam.distortions[4] == 0 else cam.distortions
        rows = ", ".join(_floats(row) for row in cam.matrix)
        blocks.append(
            "\n".join(
                [
                    f"[{_key(section)}]",
                    f"name = {_string(cam.name)}",
                    f"size = {_floats(np.asarray(cam.size, dtype=np.float64))}",
                    f"matrix = [ {rows} ]",
                    f"distortions = {_floats(dist)}",
                    f"rotation = {_floats(cam.rvec)}",
                    f"translation = {_floats(cam.translation)}",
                    f"fisheye = {'true' if cam.fisheye else 'false'}",
                ]
            )
        )
    blocks.append(f"[{_METADATA}]\nadjusted = false\nerror = 0.0")
    return "\n\n".join(blocks) + "\n"


def write_toml(rig: Rig, path: Path) -> None:
    """Write ``rig`` as a calibration TOML file.

    Rotations are written as Rodrigues vectors, so a rig read back has rotation matrices equal to
    the written ones to about 1e-15, not bit for bit.

    Parameters
    ----------
    rig : Rig
    path : Path
        Destination file; its folder must exist.
    """
    Path(path).write_text(format_toml(rig), encoding="utf-8")
