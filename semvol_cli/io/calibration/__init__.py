"""Calibration file formats: a registry of readers and writers, format detection and lookup.

Formats (``CALIBRATION_FORMATS``):

* ``"toml"`` — the canonical ``calibration.toml`` of CONTRACT §2 (Pose2Sim, anipose, FreeMoCap).
* ``"qualisys"`` — Qualisys ``*.qca.txt`` / ``*.qca`` XML exports.
* ``"opencv"`` — OpenCV ``FileStorage`` ``intri.yml`` + ``extri.yml`` as EasyMocap writes them.

Camera names: :func:`match_camera_names` pairs the names a capture uses (video files, image or
keypoint folders) with the names of a calibration: an exact match first, else a unique match of
:func:`camera_key`, which ignores case and punctuation (``rig.normalize_name``) after stripping
file extensions and the decorations other tools add (``cam01.mp4``, ``cam01_json`` and
``int_cam01_img`` all match ``cam_01``).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from semvol_cli.errors import CalibrationError, CaptureError
from semvol_cli.geometry.rig import Rig, normalize_name
from semvol_cli.io.calibration.opencv_yml import read_opencv_yml, write_opencv_yml
from semvol_cli.io.calibration.qualisys import read_qca, write_qca
from semvol_cli.io.calibration.toml_format import read_toml, write_toml

__all__ = [
    "CALIBRATION_FORMATS",
    "Format",
    "camera_key",
    "detect_format",
    "find_calibration",
    "match_camera_names",
    "name_match_level",
    "read_calibration",
    "write_calibration",
]

CANONICAL_NAME = "calibration.toml"


@dataclass(frozen=True, kw_only=True)
class Format:
    """One calibration file format.

    Parameters
    ----------
    name : str
        Registry key (``--calibration-format`` value).
    description : str
        One line for help texts and error messages.
    read : callable
        ``read(path, **options) -> Rig``.
    write : callable or None
        ``write(rig, path) -> None``.
    claims : callable
        ``claims(path) -> bool``: whether the file name says it is this format.
    options : tuple of str
        Keyword options ``read`` accepts.
    """

    name: str
    description: str
    read: Callable[..., Rig]
    write: Callable[[Rig, Path], None] | None
    claims: Callable[[Path], bool]
    options: tuple[str, ...] = field(default=())


def _is_toml(path: Path) -> bool:
    return path.is_file() and path.suffix.lower() == ".toml"


def _is_qca(path: Path) -> bool:
    name = path.name.lower()
    return path.is_file() and (name.endswith(".qca.txt") or name.endswith(".qca"))


def _is_yml(path: Path) -> bool:
    if path.is_dir():
        return any((path / f"intri{s}").is_file() for s in (".yml", ".yaml"))
    return path.is_file() and path.stem.lower() in ("intri", "extri") and path.suffix.lower() in (
        ".yml", ".yaml")


CALIBRATION_FORMATS: dict[str, Format] = {
    "toml": Format(name="toml", description="Pose2Sim/anipose calibration.toml",
                   read=read_toml, write=write_toml, claims=_is_toml),
    "qualisys": Format(name="qualisys", description="Qualisys .qca.txt XML", read=read_qca,
                       write=write_qca, claims=_is_qca, options=("distortion",)),
    "opencv": Format(name="opencv", description="OpenCV/EasyMocap intri.yml + extri.yml",
                     read=read_opencv_yml, write=write_opencv_yml, claims=_is_yml,
                     options=("default_size",)),
}


def _supported() -> str:
    return "; ".join(f"{f.name} ({f.description})" for f in CALIBRATION_FORMATS.values())


def detect_format(path: Path) -> str:
    """Name of the format of ``path``, from its name, else from its first bytes.

    Raises
    ------
    CalibrationError
        If the path does not exist or its format is not recognised.
    """
    path = Path(path)
    if not path.exists():
        raise CalibrationError(f"{path}: no such calibration file or folder")
    for fmt in CALIBRATION_FORMATS.values():
        if fmt.claims(path):
            return fmt.name
    if path.is_file():
        try:
            head = path.read_bytes()[:4096].decode("utf-8", errors="replace").lstrip()
        except OSError as exc:
            raise CalibrationError(f"{path}: cannot read the calibration file ({exc})") from exc
        if head.startswith("<?xml") or head.startswith("<calibration"):
            return "qualisys"
        if head.startswith("%YAML") and re.search(r"^(K|R|Rot|T)_", head, re.MULTILINE):
            return "opencv"
        if re.search(r"^\s*\[[^\]]+\]\s*$", head, re.MULTILINE) and "matrix" in head:
            return "toml"
    else:
        raise CalibrationError(
            f"{path}: a folder without intri.yml and extri.yml; pass the calibration file itself "
            f"(supported: {_supported()})"
        )
    raise CalibrationError(f"{path}: unknown calibration format; supported: {_supported()}")


def read_calibration(path: Path, *, format: str | None = None, check: bool = True,
                     **options: Any) -> Rig:
    """Read a calibration in any supported format.

    Parameters
    ----------
    path : Path
        A calibration file, or the folder holding ``intri.yml`` and ``extri.yml``.
    format : str, optional
        A key of :data:`CALIBRATION_FORMATS`; detected from the name or content by default.
    check : bool
        Run :meth:`Rig.check_plausible` (metres, no coincident cameras).
    **options
        Format options, e.g. ``distortion="pose2sim"`` for Qualisys or
        ``default_size=(w, h)`` for OpenCV YAML.

    Returns
    -------
    Rig

    Raises
    ------
    CalibrationError
        For an unknown format or option, or any problem of the file.
    """
    path = Path(path)
    name = format if format is not None else detect_format(path)
    fmt = CALIBRATION_FORMATS.get(name)
    if fmt is None:
        raise CalibrationError(f"unknown calibration format {name!r}; supported: {_supported()}")
    unknown = sorted(set(options) - set(fmt.options))
    if unknown:
        raise CalibrationError(
            f"{path}: the {fmt.name} reader has no option {', '.join(unknown)} "
            f"(options: {', '.join(fmt.options) or 'none'})"
        )
    rig = fmt.read(path, **options)
    if check:
        rig.check_plausible()
    return rig


def write_calibration(rig: Rig, path: Path, *, format: str = "toml") -> None:
    """Write ``rig``; the canonical TOML by default.

    Parameters
    ----------
    rig : Rig
    path : Path
        The file (or, for ``"opencv"``, the folder) to write.
    format : str
        A key of :data:`CALIBRATION_FORMATS` that has a writer.
    """
    fmt = CALIBRATION_FORMATS.get(format)
    if fmt is None or fmt.write is None:
        writable = ", ".join(f.name for f in CALIBRATION_FORMATS.values() if f.write)
        raise CalibrationError(f"cannot write calibration format {format!r}; choose {writable}")
    fmt.write(rig, Path(path))


# --------------------------------------------------------------------------------- names
_DECORATIONS = re.compile(r"^(int|ext)[_-]|[_-](img|images?|json|keypoints)$", re.IGNORECASE)
_MEDIA = (".mp4", ".avi", ".mov", ".mkv", ".png", ".jpg", ".jpeg", ".json")


def camera_key(name: str) -> str:
    """Loose key of a camera name: extension and tool decorations stripped, then normalised.

    ``"cam_01"``, ``"Cam01"``, ``"cam01.mp4"``, ``"cam01_json"`` and ``"int_cam01_img"`` all give
    ``"cam01"``.
    """
    stem = name
    if stem.lower().endswith(_MEDIA):
        stem = stem.rsplit(".", 1)[0]
    previous = None
    while previous != stem:
        previous, stem = stem, _DECORATIONS.sub("", stem)
    return normalize_name(stem) or normalize_name(name)


def match_camera_names(calibration_names: Sequence[str], names: Sequence[str]) -> dict[str, str]:
    """Pair each of ``names`` with one calibration camera.

    Parameters
    ----------
    calibration_names : sequence of str
        The camera names of a calibration.
    names : sequence of str
        The names used elsewhere (video stems, frame or keypoint folders).

    Returns
    -------
    dict
        ``{name: calibration_name}``.  A name matches exactly, else by :func:`camera_key`, and the
        match must be unique and one-to-one.

    Raises
    ------
    CaptureError
        If a name matches no camera or several, or two names match the same camera.
    """
    keys: dict[str, list[str]] = {}
    for cal in calibration_names:
        keys.setdefault(camera_key(cal), []).append(cal)
    out: dict[str, str] = {}
    for name in names:
        if name in calibration_names:
            out[name] = name
            continue
        found = keys.get(camera_key(name), [])
        if len(found) != 1:
            what = "no camera" if not found else f"several cameras ({', '.join(found)})"
            raise CaptureError(
                f"camera {name!r} matches {what} of the calibration "
                f"({', '.join(calibration_names)}); rename the files or the calibration cameras"
            )
        out[name] = found[0]
    taken: dict[str, str] = {}
    for name, cal in out.items():
        if cal in taken:
            raise CaptureError(f"cameras {taken[cal]!r} and {name!r} both match calibration "
                               f"camera {cal!r}; rename one of them")
        taken[cal] = name
    return out


def name_match_level(calibration_names: Sequence[str], names: Sequence[str]) -> int | None:
    """How closely ``names`` match a calibration's cameras; lower is closer.

    Returns
    -------
    int or None
        0 if every name is a calibration camera name; 1 if every name matches one camera by
        :func:`~semvol_cli.geometry.rig.normalize_name` (``Cam_01`` and ``cam01``); 2 if
        :func:`match_camera_names` pairs them (:func:`camera_key`); ``None`` if they do not match.
    """
    if all(n in calibration_names for n in names):
        return 0
    loose = [normalize_name(c) for c in calibration_names]
    if all(loose.count(normalize_name(n)) == 1 for n in names) and len(
            {normalize_name(n) for n in names}) == len(names):
        return 1
    try:
        match_camera_names(calibration_names, names)
    except CaptureError:
        return None
    return 2


# --------------------------------------------------------------------------------- lookup
def _candidates(folder: Path) -> list[Path]:
    found: list[Path] = []
    for where in (folder, folder / "calibration"):
        if not where.is_dir():
            continue
        for p in sorted(where.iterdir()):
            if _is_qca(p):
                found.append(p)
            elif p.is_file() and p.name.lower() in ("intri.yml", "intri.yaml"):
                found.append(p)
            elif _is_toml(p) and p.name.lower() != "capture.toml":  # the capture's metadata, never a calibration
                try:
                    read_toml(p)
                except CalibrationError:
                    continue
                found.append(p)
    return found


def find_calibration(folder: Path, camera_names: Sequence[str] | None = None) -> Path:
    """The calibration file of a capture folder.

    ``folder/calibration.toml`` if it exists; otherwise the one calibration among the TOML files
    that parse as calibrations, ``*.qca.txt``/``*.qca`` and ``intri.yml`` in ``folder`` and
    ``folder/calibration/``.  With ``camera_names`` only calibrations that have a camera for
    every name count, and of those the ones whose names match most closely
    (:func:`name_match_level`: exact, then ``normalize_name``, then :func:`camera_key`).

    Parameters
    ----------
    folder : Path
        The capture folder.
    camera_names : sequence of str, optional
        Names the capture uses for its cameras.

    Returns
    -------
    Path
        The calibration file (``intri.yml`` for an OpenCV pair).

    Raises
    ------
    CaptureError
        If no calibration, or several, are found.
    """
    folder = Path(folder)
    canonical = folder / CANONICAL_NAME
    if canonical.is_file():
        return canonical
    candidates = _candidates(folder)
    rejected: list[str] = []
    if camera_names is not None:
        levels = {}
        for p in candidates:
            try:
                level = name_match_level(read_calibration(p, check=False).names, camera_names)
            except CalibrationError:
                level = None
            if level is None:
                rejected.append(p.name)
            else:
                levels[p] = level
        best = min(levels.values(), default=None)
        candidates = [p for p, level in levels.items() if level == best]
    if len(candidates) == 1:
        return candidates[0]
    hint = "pass --calibration PATH"
    if not candidates:
        also = f" ({', '.join(rejected)} do not match cameras {', '.join(camera_names or ())})" \
            if rejected else ""
        raise CaptureError(
            f"{folder}: no calibration found (looked for {CANONICAL_NAME}, *.toml, *.qca.txt and "
            f"intri.yml here and in calibration/){also}; {hint}"
        )
    raise CaptureError(
        f"{folder}: several calibrations found "
        f"({', '.join(str(p.relative_to(folder)) for p in candidates)}); {hint} to choose one"
    )
