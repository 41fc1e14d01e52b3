"""Qualisys Track Manager calibration export (``*.qca.txt``, XML).

Layout::

    <calibration ...>
      <cameras>
        <camera active="1" serial="cam01" viewrotation="0" ...>
          <fov_video left="0" top="0" right="1087" bottom="1919"/>
          <transform x=".." y=".." z=".." r11=".." ... r33=".."/>
          <intrinsic focalLengthU=".." focalLengthV=".." centerPointU=".." centerPointV=".."
                     sensorMaxU="69568" sensorMaxV="122816" skew="0"
                     radialDistortion1..3=".." tangentalDistortion1..2=".."/>

Conversion to semvol's :class:`~semvol_cli.geometry.camera.Camera` (worked out on the Pose2Sim
demo and checked against Pose2Sim's own conversion and an independent image-based solve; see
``docs/calibration.md``):

* ``U``/``V`` intrinsics are in sub-pixel units: ``s = sensorMaxU / (right - left)`` of the
  largest field of view (69568 / 1087 = 122816 / 1919 = 64).  ``fx = focalLengthU / s``,
  ``cx = centerPointU / s - fov_video.left`` (and likewise V, ``top``).
* ``size = (right - left + 1, bottom - top + 1)`` of ``fov_video``.
* ``x, y, z`` is the camera centre in the lab frame in millimetres; the rows of ``r11..r33`` are
  the camera axes in the lab frame, in a camera frame whose y axis points up the image and whose
  z axis points backwards (away from the scene).  semvol's camera frame has y down and z forwards,
  so ``R = diag(1, -1, -1) @ [r_ij]`` and ``t = -R @ centre / 1000``.
* Distortion: by default the coefficients are taken as stored (they are OpenCV's
  ``k1, k2, p1, p2, k3`` on normalised coordinates).  ``distortion="pose2sim"`` divides them by
  ``s`` as Pose2Sim's converter does; that makes them ~64 times too small (docs/calibration.md).
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from semvol_cli.errors import CalibrationError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.rig import Rig
from semvol_cli.io.calibration.toml_format import strip_camera_prefix

__all__ = ["DISTORTION_MODES", "read_qca", "write_qca", "QUALISYS_TO_OPENCV"]

logger = logging.getLogger(__name__)

#: the Qualisys camera frame (y up the image, z backwards) to OpenCV's (y down, z forwards)
QUALISYS_TO_OPENCV = np.diag([1.0, -1.0, -1.0])
#: ``"raw"``: coefficients as stored; ``"pose2sim"``: divided by the sub-pixel factor
DISTORTION_MODES = ("raw", "pose2sim")
_DEFAULT_SUBPIXELS = 64


def read_qca(path: Path, *, distortion: str = "raw") -> Rig:
    """Read a Qualisys ``.qca.txt`` calibration.

    Parameters
    ----------
    path : Path
        The XML file.
    distortion : {"raw", "pose2sim"}
        ``"raw"`` uses the stored distortion coefficients as OpenCV coefficients (correct, see
        the module docstring); ``"pose2sim"`` divides them by the sub-pixel factor (64) as
        Pose2Sim's ``calibration.py`` does, to reproduce its ``Calib_qualisys.toml``.

    Returns
    -------
    Rig
        Active cameras in file order, named by their ``serial`` attribute.

    Raises
    ------
    CalibrationError
        If the XML is broken, an element or attribute is missing or not a number, or a camera
        uses a feature this reader does not convert (view rotation, skew).
    """
    if distortion not in DISTORTION_MODES:
        raise CalibrationError(
            f"{path}: unknown Qualisys distortion mode {distortion!r}; choose one of "
            f"{', '.join(DISTORTION_MODES)}"
        )
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise CalibrationError(f"{path}: not valid Qualisys XML ({exc})") from exc
    except OSError as exc:
        raise CalibrationError(f"{path}: cannot read the calibration file ({exc})") from exc
    if root.tag != "calibration":
        raise CalibrationError(f"{path}: root element is <{root.tag}>, expected <calibration>")
    elements = root.findall("./cameras/camera")
    if not elements:
        raise CalibrationError(f"{path}: no <cameras><camera> element")
    cameras = []
    for index, element in enumerate(elements):
        name = element.get("serial") or f"camera_{index}"
        if element.get("active", "1").strip() == "0":
            logger.warning("%s: skipping inactive camera %r", path, name)
            continue
        cameras.append(_camera(element, name, f"{path}: camera {name!r}", distortion))
    if not cameras:
        raise CalibrationError(f"{path}: every camera is marked inactive (active=\"0\")")
    return Rig(cameras=tuple(cameras), source=str(path))


def _number(element: ET.Element, attr: str, where: str) -> float:
    raw = element.get(attr)
    if raw is None:
        raise CalibrationError(f"{where}: <{element.tag}> lacks the {attr!r} attribute")
    try:
        value = float(raw)
    except ValueError as exc:
        raise CalibrationError(f"{where}: <{element.tag} {attr}={raw!r}> is not a number") from exc
    if not np.isfinite(value):
        raise CalibrationError(f"{where}: <{element.tag} {attr}={raw!r}> is not finite")
    return value


def _child(element: ET.Element, tag: str, where: str) -> ET.Element:
    child = element.find(tag)
    if child is None:
        raise CalibrationError(f"{where}: missing the <{tag}> element")
    return child


def _subpixel_factor(element: ET.Element, intr: ET.Element, where: str) -> float:
    fov = next((element.find(t) for t in ("fov_video_max", "fov_marker_max", "fov_video")
                if element.find(t) is not None), None)
    if fov is None or intr.get("sensorMaxU") is None or intr.get("sensorMaxV") is None:
        logger.debug("%s: no sensorMax/fov: assuming %d sub-pixels", where, _DEFAULT_SUBPIXELS)
        return float(_DEFAULT_SUBPIXELS)
    span_u = _number(fov, "right", where) - _number(fov, "left", where)
    span_v = _number(fov, "bottom", where) - _number(fov, "top", where)
    if span_u <= 0 or span_v <= 0:
        raise CalibrationError(f"{where}: <{fov.tag}> is empty (right <= left or bottom <= top)")
    fu = _number(intr, "sensorMaxU", where) / span_u
    fv = _number(intr, "sensorMaxV", where) / span_v
    factor = round(fu)
    if factor < 1 or abs(fu - fv) > 0.01 * fu or abs(fu - factor) > 0.01 * fu:
        raise CalibrationError(
            f"{where}: cannot work out the sub-pixel factor (sensorMax / field of view gives "
            f"{fu:.3f} in U and {fv:.3f} in V; expected a whole number such as 64)"
        )
    return float(factor)


def _camera(element: ET.Element, name: str, where: str, distortion: str) -> Camera:
    if element.get("viewrotation") is not None and _number(element, "viewrotation", where) != 0:
        raise CalibrationError(
            f"{where}: viewrotation={element.get('viewrotation')} is not supported; export the "
            "calibration with view rotation 0"
        )
    intr = _child(element, "intrinsic", where)
    fov = _child(element, "fov_video", where)
    tr = _child(element, "transform", where)
    s = _subpixel_factor(element, intr, where)
    if intr.get("skew") is not None and _number(intr, "skew", where) != 0.0:
        raise CalibrationError(f"{where}: non-zero skew is not supported by this reader")
    left, top = _number(fov, "left", where), _number(fov, "top", where)
    size = (int(_number(fov, "right", where) - left) + 1,
            int(_number(fov, "bottom", where) - top) + 1)
    fx, fy = _number(intr, "focalLengthU", where) / s, _number(intr, "focalLengthV", where) / s
    cx = _number(intr, "centerPointU", where) / s - left
    cy = _number(intr, "centerPointV", where) / s - top
    matrix = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    dist = np.array(
        [
            _number(intr, "radialDistortion1", where),
            _number(intr, "radialDistortion2", where),
            _number(intr, "tangentalDistortion1", where),
            _number(intr, "tangentalDistortion2", where),
            _number(intr, "radialDistortion3", where) if intr.get("radialDistortion3") else 0.0,
        ]
    )
    if distortion == "pose2sim":
        dist = dist / s
    rq = np.array([[_number(tr, f"r{i}{j}", where) for j in (1, 2, 3)] for i in (1, 2, 3)])
    centre_m = np.array([_number(tr, axis, where) for axis in "xyz"]) / 1000.0
    rotation = QUALISYS_TO_OPENCV @ rq
    try:
        return Camera(name=name, size=size, matrix=matrix, distortions=dist, rotation=rotation,
                      translation=-rotation @ centre_m)
    except CalibrationError as exc:
        raise CalibrationError(f"{where}: {strip_camera_prefix(exc, name)}") from exc


def write_qca(rig: Rig, path: Path, *, subpixels: int = _DEFAULT_SUBPIXELS) -> None:
    """Write ``rig`` as a Qualisys ``.qca.txt`` file that :func:`read_qca` reads back.

    Parameters
    ----------
    rig : Rig
        Pinhole cameras without skew.
    path : Path
    subpixels : int
        Sub-pixel units per pixel (Qualisys uses 64).

    Raises
    ------
    CalibrationError
        For a fisheye camera or a camera with skew, which the format cannot hold.
    """
    root = ET.Element("calibration", {"source": "semvol", "type": "regular"})
    ET.SubElement(root, "results", {"min-max-diff": "0.", "std-dev": "0."})
    cams = ET.SubElement(root, "cameras")
    for cam in rig.cameras:
        if cam.fisheye or cam.matrix[0, 1] != 0.0:
            raise CalibrationError(
                f"camera {cam.name!r}: a Qualisys file cannot hold a fisheye camera or skew"
            )
        el = ET.SubElement(cams, "camera", {"active": "1", "serial": cam.name, "viewrotation": "0"})
        fov = {"left": "0", "top": "0", "right": str(cam.width - 1), "bottom": str(cam.height - 1)}
        for tag in ("fov_marker", "fov_marker_max", "fov_video", "fov_video_max"):
            ET.SubElement(el, tag, fov)
        rq = QUALISYS_TO_OPENCV @ cam.rotation
        attrs = {axis: repr(float(v) * 1000.0) for axis, v in zip("xyz", cam.center, strict=True)}
        attrs.update({f"r{i + 1}{j + 1}": repr(float(rq[i, j]))
                      for i in range(3) for j in range(3)})
        ET.SubElement(el, "transform", attrs)
        k, d = cam.matrix, cam.distortions
        ET.SubElement(el, "intrinsic", {
            "focalLengthU": repr(float(k[0, 0]) * subpixels),
            "focalLengthV": repr(float(k[1, 1]) * subpixels),
            "centerPointU": repr(float(k[0, 2]) * subpixels),
            "centerPointV": repr(float(k[1, 2]) * subpixels),
            "sensorMaxU": str((cam.width - 1) * subpixels),
            "sensorMaxV": str((cam.height - 1) * subpixels),
            "sensorMinU": "0", "sensorMinV": "0", "skew": "0",
            "radialDistortion1": repr(float(d[0])), "radialDistortion2": repr(float(d[1])),
            "radialDistortion3": repr(float(d[4])),
            "tangentalDistortion1": repr(float(d[2])), "tangentalDistortion2": repr(float(d[3])),
        })
    ET.indent(root)
    ET.ElementTree(root).write(Path(path), encoding="ascii", xml_declaration=True)
