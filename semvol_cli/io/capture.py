"""The capture folder (CONTRACT §1): calibration, per-camera frames, clean plates, metadata.

::

    CAPTURE/
      calibration.toml            or any calibration find_calibration() recognises
      videos/<cam>.mp4|.avi|.mov|.mkv    or    images/<cam>/<frame>.png|.jpg
      background/<cam>.png|.jpg   clean plates (optional: estimated by temporal median otherwise)
      capture.toml                optional: fps, up_axis, subject, sequence, notes

:func:`load_capture` pairs calibration cameras with frame sources, checks that they agree (every
camera has frames, image sizes, frame counts) and returns a :class:`Capture` whose rig uses the
frame sources' names. Frames are decoded lazily, one at a time.
"""

from __future__ import annotations

import hashlib
import logging
import math
import tomllib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import cv2
import numpy as np

from semvol_cli.errors import CaptureError, ConfigError, FrameReadError, ParameterError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.rig import Rig
from semvol_cli.geometry.sanity import require_sane_rig
from semvol_cli.imaging.background import (
    DEFAULT_PLATE_FRAMES,
    estimate_clean_plate,
    plate_sample_frames,
)
from semvol_cli.io.calibration import camera_key, find_calibration, read_calibration
from semvol_cli.io.frames import (
    IMAGE_SUFFIXES,
    VIDEO_SUFFIXES,
    FrameSource,
    check_image_size,
    check_regular_file,
    open_frame_source,
    truncated_image,
)
from semvol_cli.io.stores import Provenance, capture_fingerprint

__all__ = [
    "CAPTURE_TOML",
    "SIZE_TOLERANCE_PX",
    "Capture",
    "CaptureMeta",
    "discover_sources",
    "load_capture",
    "read_capture_meta",
]

logger = logging.getLogger(__name__)

CAPTURE_TOML = "capture.toml"
#: calibration and frame sizes may differ by this many pixels per dimension (codec crop/padding)
SIZE_TOLERANCE_PX = 16
#: relative difference of the x and y scale factors still read as "same aspect ratio"
_ASPECT_TOLERANCE = 0.01
_UP_AXES = ("x", "y", "z")


# ============================================================================== capture.toml
@dataclass(frozen=True, kw_only=True)
class CaptureMeta:
    """The optional ``capture.toml`` of a capture folder.

    Parameters
    ----------
    fps : float or None
        Frame rate in frames per second; overrides the videos' headers.
    up_axis : str
        World axis pointing up: ``"x"``, ``"y"`` or ``"z"`` (default, CONTRACT §2).
    subject, sequence, notes : str or None
        Free text.
    """

    fps: float | None = None
    up_axis: str = "z"
    subject: str | None = None
    sequence: str | None = None
    notes: str | None = None

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, source: str = CAPTURE_TOML) -> CaptureMeta:
        """Validate a parsed ``capture.toml``; unknown keys are logged and ignored."""
        # [synth] records how a synthetic capture was made (semvol synth); other tools may add
        # tables of their own, which are kept out of the way with a warning
        unknown = sorted(set(data) - {"fps", "up_axis", "subject", "sequence", "notes", "synth"})
        if unknown:
            logger.warning("%s: ignoring unknown key(s) %s", source, ", ".join(unknown))
        fps = data.get("fps")
        if fps is not None:
            is_number = isinstance(fps, (int, float)) and not isinstance(fps, bool)
            if not is_number or not math.isfinite(fps) or fps <= 0:
                raise CaptureError(
                    f"{source}: fps = {fps!r} must be a positive number of frames per second"
                )
            fps = float(fps)
        up = data.get("up_axis", "z")
        if not isinstance(up, str) or up.lower() not in _UP_AXES:
            raise CaptureError(
                f"{source}: up_axis = {up!r} must be one of {', '.join(map(repr, _UP_AXES))}"
            )
        text: dict[str, str | None] = {}
        for key in ("subject", "sequence", "notes"):
            value = data.get(key)
            if value is not None and not isinstance(value, str):
                raise CaptureError(f"{source}: {key} = {value!r} must be a string")
            text[key] = value
        return cls(fps=fps, up_axis=up.lower(), **text)

    def to_dict(self) -> dict[str, Any]:
        """Mapping of the fields that are set."""
        out = {"fps": self.fps, "up_axis": self.up_axis, "subject": self.subject,
               "sequence": self.sequence, "notes": self.notes}
        return {k: v for k, v in out.items() if v is not None}


def read_capture_meta(path: Path) -> CaptureMeta:
    """Read ``capture.toml``; defaults when the file does not exist.

    Raises
    ------
    CaptureError
        If the file is not valid TOML or a value is invalid.
    """
    path = Path(path)
    if not path.is_file():
        return CaptureMeta()
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise CaptureError(
            f"{path}: cannot read capture metadata ({exc}); fix or delete the file"
        ) from exc
    return CaptureMeta.from_dict(data, source=str(path))


# ==================================================================================== Capture
@dataclass(frozen=True, kw_only=True)
class Capture:
    """A loaded capture folder.

    Attributes
    ----------
    root : Path
        The capture folder.
    rig : Rig
        The calibrated cameras, in calibration order, named like their frame sources, with sizes
        equal to the frame sizes.
    sources : Mapping[str, FrameSource]
        Frame source of each camera, in rig order.
    frame_count : int
        Number of frames common to every camera (all cameras have it unless ``frames`` was
        given to :func:`load_capture`).
    frames : range
        The frame indices selected for processing (absolute indices, default
        ``range(frame_count)``).
    fps : float or None
        Frames per second (``capture.toml``, else the video headers; None for bare images).
    capture_meta : CaptureMeta
    backgrounds : Mapping[str, Path]
        Clean-plate files found, by camera; cameras without one get an estimated plate.
    calibration : Path or None
        The calibration file that was read.
    """

    root: Path
    rig: Rig
    sources: Mapping[str, FrameSource]
    frame_count: int
    frames: range
    fps: float | None
    capture_meta: CaptureMeta
    backgrounds: Mapping[str, Path]
    calibration: Path | None = None
    _plates: dict[str, np.ndarray] = field(default_factory=dict, repr=False, compare=False)
    _masked_plates: dict[tuple[str, range, str], np.ndarray] = field(default_factory=dict, repr=False, compare=False)

    @property
    def names(self) -> tuple[str, ...]:
        """Camera names, in rig order."""
        return self.rig.names

    @property
    def fingerprint(self) -> str:
        """Digest of the calibration and the frame count (:func:`~semvol_cli.io.stores.capture_fingerprint`),
        recorded in the stores made from this capture."""
        return capture_fingerprint(self.rig.cameras, self.frame_count)

    @property
    def provenance(self) -> Provenance:
        """What a store made from this capture must record (``open_store(made_from=...)``)."""
        return Provenance(capture=str(self.root), fingerprint=self.fingerprint)

    def source(self, name: str) -> FrameSource:
        """The frame source of camera ``name``."""
        try:
            return self.sources[name]
        except KeyError:
            raise CaptureError(
                f"no camera named {name!r} in {self.root}; cameras: {', '.join(self.names)}"
            ) from None

    def read(self, name: str, index: int) -> np.ndarray:
        """Frame ``index`` of camera ``name``, ``(H, W, 3) uint8`` BGR."""
        return self.source(name).read(index)

    def iter_frames(
        self, name: str, frames: range | None = None
    ) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(index, (H, W, 3) uint8 BGR frame)`` of camera ``name``, streaming.

        Parameters
        ----------
        name : str
        frames : range, optional
            Absolute frame indices with a positive step; :attr:`frames` by default.
        """
        src = self.source(name)
        frames = self.frames if frames is None else frames
        if not isinstance(frames, range) or frames.step < 1:
            raise ParameterError(f"frames must be an increasing range, got {frames!r}")
        if len(frames) == 0:
            return iter(())
        return src.iter_frames(frames.start, frames[-1] + 1, frames.step)

    def has_clean_plate(self, name: str) -> bool:
        """Whether ``background/<name>.*`` exists (otherwise :meth:`clean_plate` estimates one)."""
        self.source(name)
        return name in self.backgrounds

    def clean_plate(self, name: str, *, max_frames: int = DEFAULT_PLATE_FRAMES) -> np.ndarray:
        """Clean plate P of camera ``name``, ``(H, W, 3) uint8`` BGR (cached).

        Read from ``background/<name>.png|.jpg``; when absent, estimated as the temporal median
        of at most ``max_frames`` frames spread over :attr:`frames` (a warning is logged).

        Raises
        ------
        CaptureError
            If the clean-plate file's size differs from the camera's frame size.
        FrameReadError
            If the file cannot be decoded.
        """
        src = self.source(name)
        if name in self._plates:
            return self._plates[name]
        path = self.backgrounds.get(name)
        if path is not None:
            data = np.fromfile(str(path), dtype=np.uint8)
            check_image_size(data, f"{path}: the clean plate")
            if data.size and truncated_image(data):
                raise FrameReadError(f"{path}: the clean plate is cut short (its image data ends early); replace it")
            plate = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
            if plate is None:
                raise FrameReadError(
                    f"{path}: the clean plate cannot be decoded as an image; replace it"
                )
            h, w = plate.shape[:2]
            if (w, h) != src.size:
                raise CaptureError(
                    f"{path}: clean plate is {w}x{h} but camera {name!r} has "
                    f"{src.size[0]}x{src.size[1]} frames ({src.path.name}); "
                    f"save the plate at {src.size[0]}x{src.size[1]}"
                )
        else:
            sample = plate_sample_frames(range(self.frame_count), max_frames)  # the whole take
            logger.warning(
                "%s: no clean plate background/%s.png; estimating one as the temporal median of %d "
                "frames (a subject that stays still stays in it: add an empty-scene frame there)",
                self.root, name, len(sample),
            )
            plate = estimate_clean_plate(f for _, f in self.iter_frames(name, sample))
        self._plates[name] = plate
        return plate

    def masked_plate(self, name: str, frames: range, masks: Sequence[np.ndarray | None]) -> np.ndarray:
        """Clean plate of camera ``name`` estimated from ``frames`` with each frame's ``masks`` left
        out (:func:`~semvol_cli.imaging.background.estimate_clean_plate`), ``(H, W, 3) uint8`` BGR.

        Cached by camera, frames and the masks' pixels: another view set whose detections draw the
        same masks (the same performer, its sides labelled the other way) reuses it.

        Parameters
        ----------
        name : str
        frames : range
            Absolute frame indices with a positive step (:meth:`iter_frames`).
        masks : sequence of (H, W) bool ndarray or None
            One per frame of ``frames``.
        """
        digest = hashlib.sha256()
        for m in masks:
            digest.update(b"-" if m is None else np.packbits(np.asarray(m, dtype=bool)).tobytes() + b"+")
        key = (name, frames, digest.hexdigest())
        if key not in self._masked_plates:
            self._masked_plates[key] = estimate_clean_plate((f for _, f in self.iter_frames(name, frames)),
                                                            masks=masks)
        return self._masked_plates[key]

    def close(self) -> None:
        """Release every frame source."""
        for src in self.sources.values():
            src.close()

    def __enter__(self) -> Capture:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ================================================================================== discovery
def discover_sources(root: Path) -> dict[str, Path]:
    """Frame sources of a capture folder: ``{camera name: video file or image folder}``.

    Looks in ``root/videos/`` for files with a video suffix and in ``root/images/`` for folders.
    Hidden entries are ignored; other files are logged and ignored.

    Raises
    ------
    CaptureError
        If a camera has two sources (``videos/cam01.mp4`` and ``videos/cam01.avi``, or a video
        and an image folder).
    """
    root = Path(root)
    found: dict[str, Path] = {}

    def add(name: str, path: Path) -> None:
        if name in found:
            raise CaptureError(
                f"camera {name!r} has two frame sources, {found[name].relative_to(root)} and "
                f"{path.relative_to(root)}; keep one"
            )
        found[name] = path

    videos = root / "videos"
    if videos.is_dir():
        for p in sorted(videos.iterdir()):
            if p.name.startswith("."):
                continue
            if p.suffix.lower() in VIDEO_SUFFIXES:
                check_regular_file(p, "a video file")
                add(p.stem, p)
            else:
                logger.info("%s: ignored (not a %s video)", p, "/".join(VIDEO_SUFFIXES))
    images = root / "images"
    if images.is_dir():
        for p in sorted(images.iterdir()):
            if p.is_dir() and not p.name.startswith("."):
                add(p.name, p)
    return found


def _match(cal_names: tuple[str, ...], source_names: list[str]) -> dict[str, str]:
    """``{calibration name: source name}``: exact names first, then a unique camera_key match."""
    mapping = {c: c for c in cal_names if c in source_names}
    free = [s for s in source_names if s not in mapping.values()]
    for cal in cal_names:
        if cal in mapping:
            continue
        cands = [s for s in free if camera_key(s) == camera_key(cal)]
        if len(cands) > 1:
            raise CaptureError(
                f"calibration camera {cal!r} matches several frame sources "
                f"({', '.join(cands)}); rename them"
            )
        if cands:
            mapping[cal] = cands[0]
            free.remove(cands[0])
    return mapping


def _fit_camera(cam: Camera, src: FrameSource, calibration: str) -> Camera:
    """The camera adjusted to its frames' size, or a CaptureError when they cannot agree."""
    (cw, ch), (fw, fh) = cam.size, src.size
    if (cw, ch) == (fw, fh):
        return cam
    where = (
        f"camera {src.name!r}: calibration size {cw}x{ch} ({Path(calibration).name}) "
        f"vs frames {fw}x{fh} ({src.path.name})"
    )
    if (cw, ch) == (fh, fw):
        raise CaptureError(
            f"{where}: the frames look rotated by 90 degrees; export them upright at {cw}x{ch} "
            "or recalibrate"
        )
    if abs(cw - fw) <= SIZE_TOLERANCE_PX and abs(ch - fh) <= SIZE_TOLERANCE_PX:
        logger.warning("%s: within %d px (codec crop or padding); keeping the intrinsics and "
                       "taking the frame size", where, SIZE_TOLERANCE_PX)
        return Camera(name=cam.name, size=(fw, fh), matrix=cam.matrix, distortions=cam.distortions,
                      rotation=cam.rotation, translation=cam.translation, fisheye=cam.fisheye)
    sx, sy = fw / cw, fh / ch
    if abs(sx - sy) <= _ASPECT_TOLERANCE * max(sx, sy):
        logger.warning("%s: same aspect ratio, scaling the intrinsics by %.4g", where, sx)
        scaled = cam.scaled(sx, sy)
        if scaled.size != (fw, fh):
            scaled = Camera(name=cam.name, size=(fw, fh), matrix=scaled.matrix,
                            distortions=cam.distortions, rotation=cam.rotation,
                            translation=cam.translation, fisheye=cam.fisheye)
        return scaled
    raise CaptureError(
        f"{where}: sizes differ; recalibrate at {fw}x{fh} or export the frames at {cw}x{ch}"
    )


def _select_frames(
    frames: range | slice | Callable[[int], range] | None, counts: dict[str, int], root: Path
) -> tuple[int, range]:
    common = min(counts.values())
    asked = not (isinstance(frames, slice) and frames == slice(0, None))  # slice(0, None): the common range
    if callable(frames):
        frames = frames(common)
    if frames is None:
        if len(set(counts.values())) > 1:
            groups: dict[int, list[str]] = {}
            for name, n in counts.items():
                groups.setdefault(n, []).append(name)
            listing = "; ".join(
                f"{', '.join(names)}: {n} frames" for n, names in sorted(groups.items())
            )
            raise CaptureError(
                f"{root}: cameras have different frame counts ({listing}); frame i must be the "
                f"same instant in every camera: trim the videos, or pass --frames 0:{common} to "
                "use the common range"
            )
        return common, range(common)
    if isinstance(frames, slice):
        start = 0 if frames.start is None else frames.start
        stop = common if frames.stop is None else frames.stop
        step = 1 if frames.step is None else frames.step
        if min(start, stop) < 0:
            raise ParameterError(f"frames {start}:{stop}: negative indices are not allowed")
        frames = range(start, stop, step)
    if not isinstance(frames, range):
        raise ParameterError(f"frames must be a range or a slice, got {type(frames).__name__}")
    if frames.step < 1 or frames.start < 0 or len(frames) == 0:
        raise ParameterError(f"frames {frames.start}:{frames.stop}:{frames.step}: select at least one "
                             f"frame, increasing, within 0:{common}")
    short = [f"{n} ({c} frames)" for n, c in counts.items() if frames[-1] >= c]
    if short:
        raise ConfigError(
            f"frames {frames.start}:{frames.stop} go past the end of camera(s) {', '.join(short)}; "
            f"use --frames within 0:{common}"
        )
    if len(set(counts.values())) > 1:
        listing = ", ".join(f"{n} {c}" for n, c in counts.items())
        logger.warning("%s: cameras have different frame counts (%s); using frames %d:%d%s", root, listing,
                       frames.start, frames.stop, " as asked" if asked else ", the frames every camera has")
    return common, frames


def _choose_fps(meta: CaptureMeta, sources: Mapping[str, FrameSource], root: Path) -> float | None:
    rates = {n: s.fps for n, s in sources.items() if s.fps is not None}
    if meta.fps is not None:
        off = [n for n, r in rates.items() if abs(r - meta.fps) > 0.01 * meta.fps]
        if off:
            said = ", ".join(f"{rates[n]:g}" for n in off)
            logger.warning("%s: capture.toml says %g fps but video(s) %s say %s; using %g", root,
                           meta.fps, ", ".join(off), said, meta.fps)
        return meta.fps
    if not rates:
        return None
    values = sorted(rates.values())
    fps = values[len(values) // 2]
    if values[-1] - values[0] > 0.01 * fps:
        listing = ", ".join(f"{n} {r:g}" for n, r in rates.items())
        logger.warning("%s: videos have different frame rates (%s); using %g fps (set fps in "
                       "capture.toml)", root, listing, fps)
    return fps


def _find_backgrounds(root: Path, names: list[str]) -> dict[str, Path]:
    folder = root / "background"
    if not folder.is_dir():
        return {}
    out: dict[str, Path] = {}
    for p in sorted(folder.iterdir()):
        if p.name.startswith(".") or p.suffix.lower() not in IMAGE_SUFFIXES:
            continue
        check_regular_file(p, "an image file")
        match = p.stem if p.stem in names else None
        if match is None:
            cands = [n for n in names if camera_key(n) == camera_key(p.stem)]
            match = cands[0] if len(cands) == 1 else None
        if match is None:
            logger.warning("%s: no camera of this name (cameras: %s); ignored", p, ", ".join(names))
            continue
        if match in out:
            raise CaptureError(
                f"camera {match!r} has two clean plates, {out[match]} and {p}; keep one"
            )
        out[match] = p
    return out


def load_capture(
    root: Path,
    *,
    calibration: Path | None = None,
    frames: range | slice | Callable[[int], range] | None = None,
    check_calibration: bool = True,
) -> Capture:
    """Load and check a capture folder (CONTRACT §1).

    Parameters
    ----------
    root : Path
        The capture folder.
    calibration : Path, optional
        Calibration file (any format :func:`read_calibration` reads); by default
        ``root/calibration.toml``, else the one :func:`find_calibration` finds for the cameras.
    frames : range or slice, optional
        Frames to process (absolute indices). Without it every camera must have the same number
        of frames. With it, cameras may differ in length as long as every selected frame exists in
        every camera; a slice is resolved against the common number of frames (``slice(0, None)``
        is the common range), and so is a function of that number that returns the range (how
        the CLI applies ``--frames START:STOP[:STEP]`` without opening the capture twice).
    check_calibration : bool
        Refuse a calibration whose cameras do not look at the capture volume
        (:func:`~semvol_cli.geometry.sanity.require_sane_rig`: a camera that looks away from the
        others, a rotation given camera -> world); ``inspect`` turns it off to print the check.

    Returns
    -------
    Capture

    Raises
    ------
    CaptureError
        Empty folder; a frame source without a calibration camera or a calibration camera
        without frames; different frame counts (without ``frames``); calibration and frame sizes
        that disagree beyond a codec crop or a uniform scale; a bad ``capture.toml``.
    CalibrationError
        If the calibration cannot be read, or (with ``check_calibration``) a camera does not look at
        the capture volume.
    FrameReadError
        If a video cannot be decoded.
    ConfigError
        If ``frames`` does not fit every camera.
    """
    root = Path(root)
    if not root.is_dir():
        raise CaptureError(f"{root}: no such capture folder")
    if (root / "zarr.json").is_file() or root.suffix == ".zarr":
        what = "a zarr store" if (root / "zarr.json").is_file() else "a damaged zarr store (no zarr.json)"
        raise CaptureError(f"{root} is {what}, not a capture folder; give the capture folder (videos/ or images/ "
                           "and a calibration) here, or a store this command reads")
    found = discover_sources(root)
    if not found:
        raise CaptureError(
            f"{root}: no frames found; put one video per camera in videos/<cam>.mp4 or one image "
            "folder per camera in images/<cam>/ (CONTRACT §1)"
        )
    calib_path = Path(calibration) if calibration is not None else (
        root / "calibration.toml" if (root / "calibration.toml").is_file()
        else find_calibration(root, list(found))
    )
    rig = read_calibration(calib_path)
    mapping = _match(rig.names, list(found))
    orphans = [s for s in found if s not in mapping.values()]
    if orphans:
        raise CaptureError(
            f"{calib_path}: no calibration camera for the frames of "
            f"{', '.join(str(found[s].relative_to(root)) for s in orphans)} (calibration cameras: "
            f"{', '.join(rig.names)}); add the camera to the calibration or remove its frames"
        )
    missing = [c for c in rig.names if c not in mapping]
    if missing:
        raise CaptureError(
            f"{calib_path}: camera(s) {', '.join(missing)} have no frames in {root} (expected "
            f"videos/{missing[0]}.mp4 or images/{missing[0]}/; found {', '.join(found)}); add the "
            "frames or remove the camera from the calibration"
        )
    for cal, src in mapping.items():
        if cal != src:
            logger.info("calibration camera %r (%s) is %s", cal, calib_path.name,
                        found[src].relative_to(root))

    sources: dict[str, FrameSource] = {}
    try:
        for cal in rig.names:
            name = mapping[cal]
            sources[name] = open_frame_source(found[name], name=name)
        cameras = tuple(
            _fit_camera(rig[cal].renamed(mapping[cal]), sources[mapping[cal]], str(calib_path))
            for cal in rig.names
        )
        counts = {n: s.frame_count for n, s in sources.items()}
        common, selected = _select_frames(frames, counts, root)
        meta = read_capture_meta(root / CAPTURE_TOML)
        fps = _choose_fps(meta, sources, root)
        backgrounds = _find_backgrounds(root, list(sources))
        rig = Rig(cameras=cameras, source=str(calib_path))
        if check_calibration:
            require_sane_rig(rig, up_axis=meta.up_axis)
    except BaseException:
        for s in sources.values():
            s.close()
        raise
    missing_plates = [n for n in sources if n not in backgrounds]
    if missing_plates:
        logger.info("%s: no clean plate for %s in background/; it will be estimated",
                    root, ", ".join(missing_plates))
    return Capture(
        root=root, rig=rig,
        sources=MappingProxyType(sources), frame_count=common, frames=selected, fps=fps,
        capture_meta=meta, backgrounds=MappingProxyType(backgrounds), calibration=calib_path,
    )
