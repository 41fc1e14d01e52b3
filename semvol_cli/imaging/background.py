"""Clean-plate estimation by temporal median (pure numpy).

When a capture brings no ``background/<cam>.png``, the clean plate P of a camera is estimated as
the per-pixel, per-channel median of frames sampled evenly over the take. The median recovers
the background at every pixel that the moving subject covers in fewer than half of the sampled
frames; where the subject stands still for most of the take it stays in the plate (and so drops
out of the matte), which is why a real clean plate is better.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from semvol_cli.errors import ConfigError, ShapeError

__all__ = ["DEFAULT_PLATE_FRAMES", "estimate_clean_plate", "plate_sample_frames"]

#: frames sampled for a clean plate by default (about 156 MB at 1920x1080)
DEFAULT_PLATE_FRAMES = 25

#: rows of the frame stack reduced at a time (bounds the median's temporary memory)
_ROWS_PER_BLOCK = 64


def plate_sample_frames(frames: range | int, max_frames: int = DEFAULT_PLATE_FRAMES) -> range:
    """At most ``max_frames`` evenly spaced frame indices of a take, for a temporal median.

    Memory: the median holds every sampled frame, ``max_frames * H * W * 3`` bytes (25 frames of
    1920x1080 are 156 MB), plus a temporary of ``max_frames * 64 * W * 3`` bytes.

    Parameters
    ----------
    frames : range or int
        The take's frame indices (an ``int`` n means ``range(n)``).
    max_frames : int
        Upper bound on the number of indices (>= 1).

    Returns
    -------
    range
        A sub-range of ``frames`` with a constant stride, centred in the take (so that
        sequential decoding can skip between samples).

    Examples
    --------
    >>> plate_sample_frames(100, 25)
    range(1, 98, 4)
    >>> plate_sample_frames(range(10), 25)
    range(0, 10)
    """
    if isinstance(frames, int):
        frames = range(frames)
    if max_frames < 1:
        raise ConfigError(f"clean plate: max_frames must be >= 1, got {max_frames}")
    if frames.step < 1:
        raise ConfigError(f"clean plate: frames must be an increasing range, got {frames}")
    n = len(frames)
    if n == 0:
        raise ConfigError("clean plate: the take holds no frame to estimate it from")
    stride = -(-n // max_frames)  # ceil
    count = -(-n // stride)
    offset = (n - 1 - (count - 1) * stride) // 2
    picked = frames[offset::stride][:count]
    return range(picked.start, picked[-1] + 1, picked.step)


def estimate_clean_plate(frames: Iterable[np.ndarray]) -> np.ndarray:
    """Temporal median of frames: the clean plate of a static camera.

    Parameters
    ----------
    frames : iterable of (H, W, 3) uint8 ndarray
        Frames of one camera, all of the same size (consumed once; hold only the ones you want
        to sample, see :func:`plate_sample_frames`).

    Returns
    -------
    (H, W, 3) uint8 ndarray
        Per-pixel, per-channel median; for an even number of frames the mean of the two middle
        values, rounded half up.

    Raises
    ------
    ShapeError
        If no frame is given, or frames differ in shape or are not uint8 images.
    """
    stack: list[np.ndarray] = []
    for i, frame in enumerate(frames):
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
            raise ShapeError(
                f"clean plate: frame {i} must be a (H, W, 3) uint8 image, "
                f"got {frame.shape} {frame.dtype}"
            )
        if stack and frame.shape != stack[0].shape:
            raise ShapeError(
                f"clean plate: frame {i} has shape {frame.shape} but frame 0 has {stack[0].shape}"
            )
        stack.append(frame)
    if not stack:
        raise ShapeError("clean plate: no frame given")
    n = len(stack)
    h = stack[0].shape[0]
    plate = np.empty_like(stack[0])
    lo, hi = (n - 1) // 2, n // 2
    for top in range(0, h, _ROWS_PER_BLOCK):
        block = np.stack([f[top:top + _ROWS_PER_BLOCK] for f in stack])  # (n, b, W, 3) uint8
        part = np.partition(block, (lo, hi) if hi != lo else lo, axis=0)
        if hi == lo:
            plate[top:top + _ROWS_PER_BLOCK] = part[lo]
        else:
            total = part[lo].astype(np.uint16) + part[hi].astype(np.uint16) + 1
            plate[top:top + _ROWS_PER_BLOCK] = (total // 2).astype(np.uint8)
    return plate
