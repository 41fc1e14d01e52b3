"""Clean-plate estimation by temporal median (numpy and OpenCV drawing, no I/O).

When a capture brings no ``background/<cam>.png``, the clean plate P of a camera is estimated as
the per-pixel, per-channel median of frames sampled evenly over the take. The median recovers
the background at every pixel that the moving subject covers in fewer than half of the sampled
frames; where the subject stands still for most of the take it stays in the plate (and so drops
out of the matte), which is why a real clean plate is better.

Where the performer's 2D detections are known (``semvol mattes --plate-labels``, ``semvol infer
--labels``), the median can leave the performer out: :func:`subject_mask` draws, per sampled frame,
the pixels the detected skeleton may cover (a capsule per bone, the torso's quadrilateral, a disc
around the head, all as wide as a share of the person's size in the image), and
:func:`estimate_clean_plate` given those masks takes each pixel's median over the frames where it is
not covered. A pixel covered in every sampled frame (a performer who never leaves a spot) is filled
from the background around it (``cv2.inpaint``): the plain median there would be the performer. On a
take where the performer stays in one place most of the time (the Pose2Sim balancing trial) the
plain median holds the performer's blurred body and the matte loses most of it; docs/mattes.md has
the measurement.
"""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from semvol_cli.errors import CaptureError, ParameterError, ShapeError
from semvol_cli.joints import BONES26, JOINT_NAMES, N_JOINTS

__all__ = ["DEFAULT_PLATE_FRAMES", "SubjectMaskConfig", "estimate_clean_plate", "plate_sample_frames",
           "subject_mask"]

#: frames sampled for a clean plate by default (about 156 MB at 1920x1080)
DEFAULT_PLATE_FRAMES = 25

#: pixels around a pixel the performer covered in every frame that :func:`estimate_clean_plate` fills it from
_INPAINT_RADIUS = 5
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
        raise ParameterError(f"clean plate: max_frames must be >= 1, got {max_frames}")
    if frames.step < 1:
        raise ParameterError(f"clean plate: frames must be an increasing range, got {frames}")
    n = len(frames)
    if n == 0:
        raise CaptureError("clean plate: the take holds no frame to estimate it from")
    stride = -(-n // max_frames)  # ceil
    count = -(-n // stride)
    offset = (n - 1 - (count - 1) * stride) // 2
    picked = frames[offset::stride][:count]
    return range(picked.start, picked[-1] + 1, picked.step)


def estimate_clean_plate(frames: Iterable[np.ndarray], *, masks: Sequence[np.ndarray | None] | None = None
                         ) -> np.ndarray:
    """Temporal median of frames: the clean plate of a static camera.

    Parameters
    ----------
    frames : iterable of (H, W, 3) uint8 ndarray
        Frames of one camera, all of the same size (consumed once; hold only the ones you want
        to sample, see :func:`plate_sample_frames`).
    masks : sequence of (H, W) bool ndarray or None, optional
        One per frame: the pixels where the performer may be (:func:`subject_mask`), left out of
        that pixel's median; None for a frame leaves it out entirely (no detection: the performer
        may be anywhere). A pixel masked in every frame is filled from the unmasked pixels around it
        (``cv2.inpaint``, Telea's method): the median of all frames there would be the performer.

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
    if masks is None:
        return _median(stack)
    masks = _checked_masks(masks, len(stack), stack[0].shape[:2])
    held = np.logical_and.reduce(masks, axis=0)
    # the plain median only where every frame is masked (cv2.inpaint starts from it there), the masked median
    # elsewhere from the frames with a mask (a frame masked everywhere adds no sample)
    plate = _median(stack, where=held)
    drawn = [i for i, m in enumerate(masks) if not m.all()]
    _masked_median([stack[i] for i in drawn], masks[drawn], plate)
    if held.any() and not held.all():
        plate = cv2.inpaint(plate, held.astype(np.uint8), _INPAINT_RADIUS, cv2.INPAINT_TELEA)
    return plate


def _median(stack: list[np.ndarray], *, where: np.ndarray | None = None) -> np.ndarray:
    """Per-pixel, per-channel median of equal-shaped uint8 frames (:func:`estimate_clean_plate`);
    with ``where`` ((H, W) bool), only within each block's columns that hold a pixel of it (the rest
    are left unset)."""
    n = len(stack)
    h, w = stack[0].shape[:2]
    plate = np.empty_like(stack[0])
    lo, hi = (n - 1) // 2, n // 2
    network = _selection_network(n, (lo, hi))
    for top in range(0, h, _ROWS_PER_BLOCK):
        rows, cols = slice(top, top + _ROWS_PER_BLOCK), slice(0, w)
        if where is not None:
            used = np.flatnonzero(where[rows].any(axis=0))
            if used.size == 0:
                continue
            cols = slice(int(used[0]), int(used[-1]) + 1)
        values = _compare_exchange(list(np.stack([f[rows, cols] for f in stack])), network)  # (b, w, 3) each
        if hi == lo:
            plate[rows, cols] = values[lo]
        else:
            total = values[lo].astype(np.uint16) + values[hi].astype(np.uint16) + 1
            plate[rows, cols] = (total // 2).astype(np.uint8)
    return plate


def _compare_exchange(values: list[np.ndarray], network: Sequence[tuple[int, int]]) -> list[np.ndarray]:
    """Apply a comparison network to equal-shaped arrays, elementwise: after each ``(a, b)``,
    ``values[a] <= values[b]`` (the arrays are overwritten; returns the list)."""
    for a, b in network:
        smaller = np.minimum(values[a], values[b])
        np.maximum(values[a], values[b], out=values[b])
        values[a] = smaller
    return values


@functools.cache
def _selection_network(n: int, ranks: tuple[int, ...]) -> tuple[tuple[int, int], ...]:
    """Compare-exchanges ``(a, b)``, ``a < b``, after which wires ``ranks`` of ``n`` hold those order statistics
    (the ``ranks``-th smallest values, from 0): Batcher's odd-even merge sort of ``n`` wires, less the
    comparisons whose outputs do not reach those wires. Elementwise ``np.minimum``/``np.maximum`` over whole
    images, it selects the median many times faster than ``np.partition`` along the frames."""
    pairs = []
    p = 1
    while p < n:
        k = p
        while k >= 1:
            for j in range(k % p, n - k, 2 * k):
                for i in range(min(k, n - j - k)):
                    if (i + j) // (2 * p) == (i + j + k) // (2 * p):
                        pairs.append((i + j, i + j + k))
            k //= 2
        p *= 2
    needed, kept = set(ranks), []
    for a, b in reversed(pairs):
        if a in needed or b in needed:
            kept.append((a, b))
            needed |= {a, b}
    return tuple(reversed(kept))


def _checked_masks(masks: Sequence[np.ndarray | None], n: int, shape: tuple[int, int]) -> np.ndarray:
    """``(n, H, W)`` bool: the masks, a None frame masked everywhere; shapes checked."""
    if len(masks) != n:
        raise ShapeError(f"clean plate: {len(masks)} masks for {n} frames")
    out = np.ones((n, *shape), dtype=bool)
    for i, m in enumerate(masks):
        if m is None:
            continue
        m = np.asarray(m)
        if m.shape != shape:
            raise ShapeError(f"clean plate: mask {i} has shape {m.shape}, the frames {shape}")
        out[i] = m.astype(bool)
    return out


def _masked_median(stack: list[np.ndarray], masks: np.ndarray, plate: np.ndarray) -> None:
    """Replace ``plate``'s pixels that some frame leaves unmasked by their median over those frames
    (the mean of the two middle values, rounded half up, for an even count)."""
    if not stack:
        return
    h = stack[0].shape[0]
    for top in range(0, h, _ROWS_PER_BLOCK):
        rows = slice(top, top + _ROWS_PER_BLOCK)
        free = ~masks[:, rows]  # (n, b, W)
        count = free.sum(axis=0)
        if not count.any():
            continue
        block = np.stack([f[rows] for f in stack]).astype(np.uint16)  # (n, b, W, 3)
        block[~free] = np.iinfo(np.uint16).max  # masked samples sort last
        block = np.stack(_compare_exchange(list(block), _selection_network(len(stack), tuple(range(len(stack))))))
        c = np.maximum(count, 1)[None, ..., None]
        lo = np.take_along_axis(block, np.broadcast_to((c - 1) // 2, (1, *block.shape[1:])), axis=0)[0]
        hi = np.take_along_axis(block, np.broadcast_to(c // 2, (1, *block.shape[1:])), axis=0)[0]
        value = ((lo.astype(np.uint32) + hi + 1) // 2).astype(np.uint8)
        plate[rows] = np.where((count > 0)[..., None], value, plate[rows])


@dataclass(frozen=True, kw_only=True)
class SubjectMaskConfig:
    """How wide :func:`subject_mask` draws the performer, as shares of the person's size in the
    image (the diagonal of the box of its confident keypoints, pixels).

    Parameters
    ----------
    limb : float
        Radius of the capsule along each bone (a thigh is about 0.05 of the body's height; the
        default leaves room for clothing and for the detection's error).
    head : float
        Radius of the disc around the head joints.
    min_confidence : float
        Keypoints below it are not drawn.
    min_keypoints : int
        A detection with fewer confident keypoints is no detection (the frame is left out).
    """

    limb: float = 0.07
    head: float = 0.1
    min_confidence: float = 0.1
    min_keypoints: int = 4

    def __post_init__(self) -> None:
        for name in ("limb", "head"):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0 < value <= 1):
                raise ParameterError(f"subject mask {name} {value}: give a share of the person's size in (0, 1]")
        if not 0 <= self.min_confidence <= 1:
            raise ParameterError(f"subject mask min_confidence {self.min_confidence}: give a confidence in [0, 1]")
        if self.min_keypoints < 2:
            raise ParameterError(f"subject mask min_keypoints {self.min_keypoints}: give 2 or more")


_HEAD = tuple(JOINT_NAMES.index(n) for n in ("Head", "HeadEnd"))
_TORSO = tuple(JOINT_NAMES.index(n) for n in ("LeftShoulder", "RightShoulder", "RightUpLeg", "LeftUpLeg"))


def subject_mask(keypoints: np.ndarray, size: tuple[int, int], *,
                 config: SubjectMaskConfig = SubjectMaskConfig()) -> np.ndarray | None:
    """The pixels a detected person may cover in one image, for :func:`estimate_clean_plate`.

    Parameters
    ----------
    keypoints : (26, 3) ndarray
        Pixels (x, y) and confidence of the 26 joints (NaN or confidence 0 where missing).
    size : (int, int)
        The image's (width, height), pixels.
    config : SubjectMaskConfig

    Returns
    -------
    (H, W) bool ndarray or None
        True where the person may be; None when fewer than ``config.min_keypoints`` keypoints are
        confident (no detection: the performer may be anywhere).
    """
    kp = np.asarray(keypoints, dtype=np.float64)
    if kp.shape != (N_JOINTS, 3):
        raise ShapeError(f"keypoints: expected shape ({N_JOINTS}, 3), got {kp.shape}")
    w, h = int(size[0]), int(size[1])
    ok = np.isfinite(kp).all(axis=1) & (kp[:, 2] >= config.min_confidence) & (kp[:, 2] > 0)
    if ok.sum() < config.min_keypoints:
        return None
    xy = kp[ok, :2]
    scale = float(np.linalg.norm(xy.max(axis=0) - xy.min(axis=0)))
    limb = max(2, round(config.limb * scale))
    canvas = np.zeros((h, w), dtype=np.uint8)
    pts = np.where(ok[:, None], np.nan_to_num(np.round(kp[:, :2])), 0).astype(np.int64)
    for a, b in BONES26:
        if ok[a] and ok[b]:
            cv2.line(canvas, tuple(map(int, pts[a])), tuple(map(int, pts[b])), 1, thickness=2 * limb)
    for j in np.flatnonzero(ok):
        cv2.circle(canvas, tuple(map(int, pts[j])), limb, 1, thickness=-1)
    if all(ok[list(_TORSO)]):
        cv2.fillConvexPoly(canvas, pts[list(_TORSO)].astype(np.int32), 1)
    for j in _HEAD:
        if ok[j]:
            cv2.circle(canvas, tuple(map(int, pts[j])), max(2, round(config.head * scale)), 1, thickness=-1)
    return canvas.astype(bool)
