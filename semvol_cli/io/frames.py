"""Streaming frame sources: one camera's frames from a video file or an image folder.

A :class:`FrameSource` decodes one frame at a time; no source ever holds all of its frames in
memory.  Frames are ``(H, W, 3) uint8`` arrays in OpenCV's BGR channel order, indexed from 0.

Two layouts are read (CONTRACT §1):

* a video file ``videos/<cam>.mp4`` (also ``.avi``, ``.mov``, ``.mkv``, ``.m4v``, ``.webm``),
  decoded with ``cv2.VideoCapture`` (FFmpeg backend; any codec FFmpeg knows, VP9 included);
* an image folder ``images/<cam>/<frame>.png|.jpg``, where ``<frame>`` is the frame index from 0,
  usually zero-padded (``000000.png``); a common prefix (``frame_0001.jpg``) is allowed.
"""

from __future__ import annotations

import logging
import os
import re
import stat
import time
from abc import ABC, abstractmethod
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from semvol_cli.errors import CaptureError, FrameReadError, ParameterError

__all__ = [
    "IMAGE_SUFFIXES",
    "MAX_IMAGE_PIXELS",
    "VIDEO_SUFFIXES",
    "FrameSource",
    "ImageFolderSource",
    "VideoSource",
    "check_image_size",
    "check_regular_file",
    "file_identity",
    "file_kind",
    "image_header_size",
    "open_frame_source",
    "truncated_image",
]

logger = logging.getLogger(__name__)

#: file suffixes read as videos (lower case)
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".m4v", ".webm")
#: file suffixes read as frames of an image folder (lower case)
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")

#: forward gaps up to this many frames are decoded through instead of seeking
_MAX_GRAB_AHEAD = 32

#: containers whose frame count OpenCV estimates from the duration (may be off by a frame)
_ESTIMATED_COUNT_SUFFIXES = (".mkv", ".webm")

_TRAILING_INT = re.compile(r"^(.*?)(\d+)$")

#: frame counts of the video files this process has checked, by (path, device, inode, size, mtime): a
#: file opened again unchanged is not decoded to its end again (a video with one keyframe decodes all
#: of it to reach its last frame)
_CHECKED_COUNTS: dict[tuple[str, int, int, int, int], int] = {}
#: a file written less long ago than this is checked at every opening (it may be written again within
#: the file system's timestamp resolution)
_SETTLED_NS = 2_000_000_000


def file_identity(path: Path) -> tuple[str, int, int, int, int] | None:
    """``(resolved path, device, inode, size, mtime)`` of a file, to keep what was read from it while it
    stays unchanged (:data:`_CHECKED_COUNTS`); None for a file modified in the last 2 s."""
    st = path.stat()
    if time.time_ns() - st.st_mtime_ns < _SETTLED_NS:
        return None
    return (str(path.resolve()), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


class FrameSource(ABC):
    """The frames of one camera, decoded on demand.

    Attributes
    ----------
    name : str
        Camera name (the video's stem or the image folder's name).
    path : Path
        The video file or image folder.
    frame_count : int
        Number of frames, indexed ``0 .. frame_count - 1``.
    size : (int, int)
        Frame width and height in pixels.
    fps : float or None
        Frame rate from the video header; ``None`` for image folders.
    """

    name: str
    path: Path

    @property
    @abstractmethod
    def frame_count(self) -> int: ...

    @property
    @abstractmethod
    def size(self) -> tuple[int, int]: ...

    @property
    @abstractmethod
    def fps(self) -> float | None: ...

    @abstractmethod
    def read(self, index: int) -> np.ndarray:
        """Frame ``index`` as a ``(H, W, 3) uint8`` BGR array.

        Raises
        ------
        FrameReadError
            If the frame cannot be decoded.
        ParameterError
            If ``index`` is outside ``0 .. frame_count - 1``.
        """

    @abstractmethod
    def iter_frames(
        self, start: int = 0, stop: int | None = None, step: int = 1
    ) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(index, frame)`` for ``range(start, stop, step)``, one frame in memory at a time.

        Parameters
        ----------
        start, stop, step : int
            As for :class:`range`; ``stop=None`` means ``frame_count``.

        Yields
        ------
        index : int
        frame : (H, W, 3) uint8 ndarray
            BGR. The array is fresh for every frame (safe to keep).
        """

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release the decoder (a no-op for image folders)."""

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        w, h = self.size
        return (f"{type(self).__name__}({self.name!r}, {str(self.path)!r}, "
                f"{self.frame_count} frames, {w}x{h})")

    # ----------------------------------------------------------------- helpers
    def _range(self, start: int, stop: int | None, step: int) -> range:
        stop = self.frame_count if stop is None else stop
        if step < 1:
            raise ParameterError(f"{self.path}: frame step must be >= 1, got {step}")
        if not 0 <= start <= self.frame_count or not 0 <= stop <= self.frame_count:
            raise ParameterError(
                f"{self.path}: frames {start}:{stop} are outside 0:{self.frame_count} "
                f"(this source has {self.frame_count} frames)"
            )
        return range(start, stop, step)

    def _check_index(self, index: int) -> int:
        index = int(index)
        if not 0 <= index < self.frame_count:
            raise ParameterError(
                f"{self.path}: frame {index} does not exist (frames 0 to {self.frame_count - 1})"
            )
        return index

    def _check_frame(self, frame: np.ndarray, index: int, where: Path) -> np.ndarray:
        h, w = frame.shape[:2]
        if (w, h) != self.size or frame.ndim != 3 or frame.shape[2] != 3:
            raise FrameReadError(
                f"{where}: frame {index} is {w}x{h} but the source is "
                f"{self.size[0]}x{self.size[1]}; every frame of a camera must have the same size"
            )
        return frame


# ============================================================================== file kinds
def file_kind(path: Path) -> str | None:
    """What ``path`` is when it is not a regular file (following links): ``"a directory"``, ``"a FIFO (named
    pipe)"``, ``"a dangling symbolic link (to T)"``, ...; None for a regular file or a link to one, and
    ``"missing"`` when nothing is there."""
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        if path.is_symlink():
            return f"a dangling symbolic link (to {os.readlink(path)})"
        return "missing"
    except OSError as exc:
        return f"unreadable ({exc.strerror})"
    if stat.S_ISREG(mode):
        return None
    kinds = {stat.S_ISDIR: "a directory", stat.S_ISFIFO: "a FIFO (named pipe)", stat.S_ISSOCK: "a socket",
             stat.S_ISCHR: "a character device", stat.S_ISBLK: "a block device"}
    return next((what for test, what in kinds.items() if test(mode)), "not a regular file")


def check_regular_file(path: Path, what: str, *, error: type[Exception] = CaptureError) -> None:
    """Raise ``error`` unless ``path`` is a regular file (or a link to one), saying what it is instead:
    "PATH is a directory, not an image file; ..." (``what``: "an image file", "a video file")."""
    kind = file_kind(path)
    if kind is not None:
        raise error(f"{path} is {kind}, not {what}; replace it with {what} or remove it")


# =================================================================================== videos
def _ffmpeg_backend() -> int:
    try:
        if cv2.videoio_registry.hasBackend(cv2.CAP_FFMPEG):
            return cv2.CAP_FFMPEG
    except AttributeError:  # pragma: no cover - very old OpenCV
        pass
    return cv2.CAP_ANY  # pragma: no cover


class VideoSource(FrameSource):
    """Frames of a video file, decoded sequentially with ``cv2.VideoCapture``.

    Reading frames in increasing order decodes each frame once; a backward jump or a forward jump
    of more than 32 frames seeks. The frame count is the one in the container header (counted by
    decoding when the header has none, or when a Matroska/WebM estimate overshoots). Opening
    checks that the last announced frame decodes, so a truncated file fails at once (once per process
    for a file unchanged since: the count is kept by its path, inode, size and mtime); a decode
    that still ends before the announced count raises :class:`FrameReadError` saying at which
    frame it ended and that the file looks truncated.

    Parameters
    ----------
    path : Path
        The video file.
    name : str, optional
        Camera name; the file's stem by default.

    Raises
    ------
    FrameReadError
        If the file does not exist, cannot be opened, holds no frame, or its first or last
        frame does not decode (truncated).
    """

    def __init__(self, path: Path, *, name: str | None = None) -> None:
        self.path = Path(path)
        self.name = self.path.stem if name is None else name
        if file_kind(self.path) == "missing":
            raise FrameReadError(f"{self.path}: video file does not exist")
        check_regular_file(self.path, "a video file", error=FrameReadError)
        self._cap: cv2.VideoCapture | None = None
        self._next = 0  # index of the frame the next cap.read() returns
        cap = self._open()
        count = int(round(cap.get(cv2.CAP_PROP_FRAME_COUNT)))
        fps = float(cap.get(cv2.CAP_PROP_FPS))
        ok, first = cap.read()
        if not ok or first is None:
            self.close()
            raise FrameReadError(
                f"{self.path}: no frame could be decoded (zero frames, or not a video); "
                "check that the file plays, or re-encode it as H.264 MP4"
            )
        self._size = (int(first.shape[1]), int(first.shape[0]))
        self._next = 1
        self._seeked = False
        self._fps = fps if np.isfinite(fps) and fps > 0 else None
        key = file_identity(self.path)
        if key is None:
            self._count = self._checked_count(count)
        else:
            if key not in _CHECKED_COUNTS:
                _CHECKED_COUNTS[key] = self._checked_count(count)
            self._count = _CHECKED_COUNTS[key]

    def _checked_count(self, count: int) -> int:
        """The frame count, given the header's ``count``: checked by decoding the last frame (a truncated
        file raises :class:`FrameReadError`), or counted by decoding where the header has none or
        overestimates."""
        self._count = count
        if count <= 0:
            count = self._count_by_decoding()
            logger.info("%s: the header gives no frame count; decoded %d frames", self.path, count)
        elif count > 1 and not self._last_frame_decodes():
            decoded = self._count_by_decoding()
            if self.path.suffix.lower() in _ESTIMATED_COUNT_SUFFIXES and decoded > 0:
                # Matroska/WebM headers hold a duration, and the count is estimated from it
                logger.info("%s: header estimates %d frames, %d decode", self.path, count, decoded)
                count = decoded
            else:
                self.close()
                raise self._ended(decoded)
        return count

    def _open(self) -> cv2.VideoCapture:
        self.close()
        cap = cv2.VideoCapture(str(self.path), _ffmpeg_backend())
        if not cap.isOpened():
            cap.release()
            raise FrameReadError(
                f"{self.path}: cannot open the video (not a video, an unsupported codec, or a "
                "truncated file whose index is missing); check that it plays, or re-export it"
            )
        self._cap = cap
        self._next = 0
        self._seeked = False
        return cap

    def _count_by_decoding(self) -> int:
        cap = self._open()
        n = 0
        while cap.grab():
            n += 1
        self._open()
        return n

    def _last_frame_decodes(self) -> bool:
        cap = self._cap if self._cap is not None else self._open()
        ok = cap.set(cv2.CAP_PROP_POS_FRAMES, float(self._count - 1)) and cap.read()[0]
        self._open()
        return bool(ok)

    @property
    def frame_count(self) -> int:
        return self._count

    @property
    def size(self) -> tuple[int, int]:
        return self._size

    @property
    def fps(self) -> float | None:
        return self._fps

    def close(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None

    def __del__(self) -> None:  # release the decoder even without close()
        try:
            self.close()
        except Exception:  # pragma: no cover - interpreter shutdown
            pass

    # ----------------------------------------------------------------- decoding
    def _ended(self, index: int) -> FrameReadError:
        return FrameReadError(
            f"{self.path}: decoding ended at frame {index} but the header announces "
            f"{self._count} frames; the file looks truncated (copy or export it again)"
        )

    def _grab_to(self, index: int) -> None:
        cap = self._cap if self._cap is not None else self._open()
        while self._next < index:
            if not cap.grab():
                ended = self._next
                self._open()
                raise self._ended(ended)
            self._next += 1

    def _seek(self, index: int) -> None:
        if self._cap is None:
            self._open()
        if index == self._next:
            return
        if self._next < index <= self._next + _MAX_GRAB_AHEAD:
            self._grab_to(index)
        elif index == 0 or not self._cap.set(cv2.CAP_PROP_POS_FRAMES, float(index)):
            self._open()  # rewind (or the backend cannot seek): decode from the start
            self._grab_to(index)
        else:
            self._next = index
            self._seeked = True

    def _decode_next(self) -> np.ndarray:
        cap = self._cap if self._cap is not None else self._open()
        index = self._next
        ok, frame = cap.read()
        if not ok or frame is None:
            ended = index
            if self._seeked:  # a seek past the decodable end: the decoder knows where it stopped
                pos = int(cap.get(cv2.CAP_PROP_POS_FRAMES))
                ended = pos if 0 <= pos < index else index
            self._open()  # leave the decoder usable
            raise self._ended(ended)
        self._next = index + 1
        self._seeked = False
        return self._check_frame(frame, index, self.path)

    def read(self, index: int) -> np.ndarray:
        index = self._check_index(index)
        self._seek(index)
        return self._decode_next()

    def iter_frames(
        self, start: int = 0, stop: int | None = None, step: int = 1
    ) -> Iterator[tuple[int, np.ndarray]]:
        for index in self._range(start, stop, step):
            self._seek(index)
            yield index, self._decode_next()


# ============================================================================= image folders
def _frame_number(path: Path) -> tuple[str, int] | None:
    m = _TRAILING_INT.match(path.stem)
    return (m.group(1), int(m.group(2))) if m else None


class ImageFolderSource(FrameSource):
    """Frames stored as one image per frame in a folder (``images/<cam>/<frame>.png|.jpg``).

    File names end in the frame index (``000000.png``, ``frame_0001.jpg``); indices run from 0
    with no gap. Every image must have the size of the first.

    Parameters
    ----------
    folder : Path
    name : str, optional
        Camera name; the folder's name by default.

    Raises
    ------
    CaptureError
        If the folder holds no image, file names do not end in a frame number or mix prefixes,
        a frame number repeats, or a frame is missing (the message names the first one).
    FrameReadError
        If the first image cannot be decoded.
    """

    def __init__(self, folder: Path, *, name: str | None = None) -> None:
        self.path = Path(folder)
        self.name = self.path.name if name is None else name
        if not self.path.is_dir():
            raise CaptureError(f"{self.path}: image folder does not exist")
        images = sorted(
            p for p in self.path.iterdir() if not p.name.startswith(".") and p.suffix.lower() in IMAGE_SUFFIXES
        )
        for p in images:  # a frame that is a folder, a FIFO (reading it would block) or a dangling link
            check_regular_file(p, "an image file")
        if not images:
            raise CaptureError(
                f"{self.path}: no .png or .jpg frame in the folder; "
                "name frames 000000.png, 000001.png, ..."
            )
        numbered: dict[int, Path] = {}
        prefixes: set[str] = set()
        for p in images:
            parsed = _frame_number(p)
            if parsed is None:
                raise CaptureError(
                    f"{p}: the file name does not end in a frame number; "
                    "name frames 000000.png, 000001.png, ..."
                )
            prefix, number = parsed
            prefixes.add(prefix)
            if number in numbered:
                raise CaptureError(
                    f"{p}: frame {number} is also {numbered[number].name}; keep one of them"
                )
            numbered[number] = p
        if len(prefixes) > 1:
            raise CaptureError(
                f"{self.path}: frame file names mix prefixes {sorted(prefixes)}; "
                "keep one sequence per folder"
            )
        count = max(numbered) + 1
        if count != len(numbered):
            missing = next(i for i in range(count) if i not in numbered)
            example = numbered[min(numbered)].name
            raise CaptureError(
                f"{self.path}: frame {missing} is missing ({len(numbered)} images numbered up to "
                f"{count - 1}, e.g. {example}); frames must be numbered from 0 without gaps"
            )
        self._files = [numbered[i] for i in range(count)]
        first = self._imread(self._files[0], 0)
        self._size = (int(first.shape[1]), int(first.shape[0]))

    @staticmethod
    def _imread(path: Path, index: int) -> np.ndarray:
        try:
            data = np.fromfile(str(path), dtype=np.uint8)
        except OSError as exc:
            raise FrameReadError(f"{path}: frame {index} cannot be read ({exc.strerror}); replace the file") from None
        check_image_size(data, f"{path}: frame {index}")
        if data.size and truncated_image(data):
            raise FrameReadError(f"{path}: frame {index} is cut short (its image data ends early, as in an "
                                 "interrupted copy); replace the file")
        frame = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
        if frame is None:
            raise FrameReadError(
                f"{path}: frame {index} cannot be decoded as an image; replace the file"
            )
        return frame

    @property
    def files(self) -> tuple[Path, ...]:
        """The image files, in frame order."""
        return tuple(self._files)

    @property
    def frame_count(self) -> int:
        return len(self._files)

    @property
    def size(self) -> tuple[int, int]:
        return self._size

    @property
    def fps(self) -> float | None:
        return None

    def read(self, index: int) -> np.ndarray:
        index = self._check_index(index)
        path = self._files[index]
        return self._check_frame(self._imread(path, index), index, path)

    def iter_frames(
        self, start: int = 0, stop: int | None = None, step: int = 1
    ) -> Iterator[tuple[int, np.ndarray]]:
        for index in self._range(start, stop, step):
            yield index, self.read(index)


# ==================================================================================== opening
def open_frame_source(path: Path, *, name: str | None = None) -> FrameSource:
    """Open a video file or an image folder as a :class:`FrameSource`.

    Parameters
    ----------
    path : Path
        A video file (``.mp4``, ``.avi``, ``.mov``, ``.mkv``, ``.m4v``, ``.webm``) or a folder of
        numbered images.
    name : str, optional
        Camera name; by default the video's stem or the folder's name.

    Returns
    -------
    FrameSource

    Raises
    ------
    FrameReadError
        If the path does not exist, has an unsupported suffix, or the video is unreadable.
    CaptureError
        If an image folder is empty or its numbering has a gap.
    """
    path = Path(path)
    if path.is_dir():
        return ImageFolderSource(path, name=name)
    if file_kind(path) == "missing":
        raise FrameReadError(f"{path}: no such video file or image folder")
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise FrameReadError(
            f"{path}: unsupported video suffix {path.suffix!r}; "
            f"supported: {', '.join(VIDEO_SUFFIXES)}"
            " (or a folder of numbered .png/.jpg frames)"
        )
    return VideoSource(path, name=name)


#: how far from a file's end its end-of-image marker may lie (trailing padding some writers add)
_END_MARKER_TAIL = 64
#: an image declaring more pixels than this is refused before it is decoded (a 100 Mpx BGR frame is 300 MB)
MAX_IMAGE_PIXELS = 100_000_000
#: JPEG start-of-frame markers (SOF0-SOF15 but DHT, JPG and DAC), which hold the image size
_SOF = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def image_header_size(data: np.ndarray) -> tuple[int, int] | None:
    """``(width, height)`` that PNG or JPEG bytes declare in their header (PNG IHDR, JPEG SOF marker),
    read without decoding; None for another format or a header that cannot be parsed."""
    raw = data[:1 << 16].tobytes()
    if raw[:8] == b"\x89PNG\r\n\x1a\n" and raw[12:16] == b"IHDR" and len(raw) >= 24:
        return int.from_bytes(raw[16:20], "big"), int.from_bytes(raw[20:24], "big")
    if raw[:2] != b"\xff\xd8":
        return None
    i = 2
    while i + 9 <= len(raw):
        if raw[i] != 0xFF:
            return None
        marker = raw[i + 1]
        if marker == 0xFF:  # fill byte
            i += 1
            continue
        if marker in _SOF:
            return int.from_bytes(raw[i + 7:i + 9], "big"), int.from_bytes(raw[i + 5:i + 7], "big")
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # no length
            i += 2
            continue
        i += 2 + int.from_bytes(raw[i + 2:i + 4], "big")
    return None


def check_image_size(data: np.ndarray, where: str) -> None:
    """Refuse image bytes whose header declares more than :data:`MAX_IMAGE_PIXELS`, before decoding.

    Raises
    ------
    FrameReadError
        ``where`` (the file and what it is) and the declared size.
    """
    size = image_header_size(data)
    if size is not None and size[0] * size[1] > MAX_IMAGE_PIXELS:
        w, h = size
        raise FrameReadError(f"{where} declares {w}x{h} pixels ({w * h / 1e6:.0f} Mpx), more than the "
                             f"{MAX_IMAGE_PIXELS / 1e6:.0f} Mpx semvol decodes; resize the image")


def truncated_image(data: np.ndarray) -> bool:
    """Whether JPEG or PNG bytes end before their end-of-image marker (a decoder fills the missing
    rows with grey and only warns, so a half-copied frame would pass as an image)."""
    head, tail = data[:8].tobytes(), data[-_END_MARKER_TAIL:].tobytes()
    if head[:2] == b"\xff\xd8":
        return b"\xff\xd9" not in tail
    if head == b"\x89PNG\r\n\x1a\n":
        return b"IEND" not in tail
    return False
