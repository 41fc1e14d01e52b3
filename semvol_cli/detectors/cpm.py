"""The ``cpm`` backend: the built-in convolutional pose machine (:mod:`.cpm_model`) on person crops.

Per image:

1. **Person box**: the box of the matte's pixels >= 0.5 when a matte is given.  Without one
   the network first runs on the whole image (padded to a square) and the box of its confident
   keypoints (peak >= :data:`BOX_MIN_CONF`, grown by :data:`KEYPOINT_BOX_GROWTH`) is used for a
   second, final pass; with fewer than 4 confident keypoints the first pass is kept.
2. **Crop**: a square centred on the box, of side ``(1 + 2 margin)`` times its longer side
   (``margin`` 0.15), resized to ``input_size`` (64 px by default) by one affine warp; outside
   the image it is padded with black.
3. **Network** -> 26 joint maps on the ``input_size / 4`` grid.  With the flip test
   (``flip_test``, :data:`DEFAULT_FLIP_TEST`) the crop also runs mirrored, in the same pass, and
   its maps, mirrored back with Left and Right swapped, are averaged with the direct ones
   (:func:`~semvol_cli.detectors.cpm_model.flip_merged_maps`).  Left and right maps that peak at
   the same place are then pulled apart
   (:func:`~semvol_cli.imaging.side_peaks.separate_merged_sides`).
4. **Keypoints**: each map's peak refined to sub-cell (``decoder``, :data:`DEFAULT_DECODER`;
   :func:`~semvol_cli.detectors.cpm_model.decode_peaks`), mapped back to full-frame pixels;
   confidence = the peak value in [0, 1].  A peak that falls outside the frame is reported
   missing.
5. **Belief maps** resampled (bilinearly) from the same maps as the keypoints to a frame-covering
   grid whose cell is at most half a map cell, and zero outside the crop.

``benchmarks/cpm_precision.py`` measures the flip test and the decoders (docs/labels.md, "Flip
test and sub-cell decoding").

The network passes run on :data:`INFERENCE_THREADS` torch thread(s) by default, whatever torch's
global setting (restored after each pass): one 64-px crop is far too small a job to share, and
on a loaded 2-core machine two OpenMP threads ran it about 20 times slower than one (47 s against
2 s for 720 crops). Thread counts do not change the maps (measured bit for bit).

:meth:`CPMDetector.detect_many` (what the label stage calls for a frame's views) runs their crops
through the network in one pass, their second passes in another: 2 crops at once cost 60 % of two
single passes; the maps agree with one crop at a time to about 1e-6 (docs/performance.md, sixth step).

Weights files (``torch.save`` of a dict, read with ``weights_only=True``)::

    {"format": 1, "kind": "semvol-cpm", "config": CPMConfig.to_dict(), "state_dict": ...,
     "meta": {...training summary...}}

The packaged default is ``semvol_cli/data/models/cpm_default.pt`` (docs/labels.md says how it was
trained); ``semvol train-labeller`` writes new ones.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from semvol_cli.detectors import Detection
from semvol_cli.detectors.cpm_model import (
    CPM,
    DECODERS,
    STRIDE,
    CPMConfig,
    decode_peaks,
    flip_merged_maps,
    normalise_images,
)
from semvol_cli.errors import ConfigError, ModelFileError, ParameterError, check_shape
from semvol_cli.imaging.side_peaks import separate_merged_sides
from semvol_cli.io.atomic import atomic_file
from semvol_cli.io.torch_files import read_torch_file
from semvol_cli.joints import N_JOINTS

__all__ = [
    "BOX_MIN_CONF", "CPMDetector", "CPMPredictor", "CropResult", "DEFAULT_DECODER", "DEFAULT_FLIP_TEST",
    "DEFAULT_WEIGHTS", "INFERENCE_THREADS",
    "KEYPOINT_BOX_GROWTH", "MATTE_BOX_GROWTH", "MATTE_BOX_MIN_SHARE", "PACKAGED_NAME", "WEIGHTS_FORMAT",
    "WeightsError", "crop_transform", "frame_keypoints", "load_cpm", "matte_box", "save_cpm", "square_box",
    "torch_threads",
]

log = logging.getLogger(__name__)

#: the packaged default weights
DEFAULT_WEIGHTS = Path(__file__).resolve().parents[1] / "data" / "models" / "cpm_default.pt"
#: how far :func:`matte_box` looks for cut-off parts, on each side: this times the box's width (height)
MATTE_BOX_GROWTH = 1.5
#: regions of at least this share of the largest one's area are part of :func:`matte_box`'s subject
MATTE_BOX_MIN_SHARE = 0.1
#: how stores and summaries name the packaged weights (their sha256 identifies them)
PACKAGED_NAME = "semvol_cli/data/models/cpm_default.pt (packaged)"
WEIGHTS_FORMAT = 1
_KIND = "semvol-cpm"
#: keypoints with at least this peak define the person box of the second pass
BOX_MIN_CONF = 0.3
#: the box of keypoints is grown by this fraction of its longer side per side (keypoints lie
#: inside the body, the silhouette reaches beyond them)
KEYPOINT_BOX_GROWTH = 0.05
#: torch threads of the inference passes by default (module notes)
INFERENCE_THREADS = 1
#: whether crops also run mirrored by default (:class:`CPMPredictor` ``flip_test``; docs/labels.md measures it)
DEFAULT_FLIP_TEST = True
#: sub-cell decoder of the peaks by default (:func:`~semvol_cli.detectors.cpm_model.decode_peaks`)
DEFAULT_DECODER = "taylor"
_TRAIN_HINT = ("train one with `semvol train-labeller DATASET -o cpm.pt` on a `semvol synth dataset` "
               "and pass it with --model")


#: a cpm weights file is missing, unreadable or not a cpm model (the model-file error of :mod:`semvol_cli.errors`)
WeightsError = ModelFileError


@contextmanager
def torch_threads(threads: int | None) -> Iterator[None]:
    """Run the block on ``threads`` torch CPU threads, restoring the previous count after (None: as is)."""
    if not threads:
        yield
        return
    before = torch.get_num_threads()
    if before == threads:
        yield
        return
    torch.set_num_threads(int(threads))
    try:
        yield
    finally:
        torch.set_num_threads(before)


# ------------------------------------------------------------------------------------ weights
def save_cpm(path: Path, model: CPM, *, meta: Mapping[str, Any] | None = None) -> None:
    """Write ``model``'s config and weights to ``path`` atomically (temporary file + rename).

    Parameters
    ----------
    path : Path
    model : CPM
    meta : mapping, optional
        JSON-like summary stored beside the weights (training data, metrics).
    """
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    blob = {"format": WEIGHTS_FORMAT, "kind": _KIND, "config": model.config.to_dict(), "state_dict": state,
            "meta": dict(meta or {})}
    with atomic_file(Path(path)) as tmp:
        torch.save(blob, tmp)


def load_cpm(path: Path | None = None) -> tuple[CPM, dict[str, Any]]:
    """Read a weights file (the packaged default when ``path`` is None).

    Returns
    -------
    model : CPM
        In eval mode.
    meta : dict
        The stored summary, plus ``path`` and ``sha256`` of the file and ``recorded``, the name
        that stores and run summaries keep (:data:`PACKAGED_NAME` for the packaged weights, whose
        absolute path only holds on the machine that ran; the real path otherwise).

    Raises
    ------
    WeightsError
        If the file is absent (saying how to train one), unreadable or not a cpm model.
    """
    p = DEFAULT_WEIGHTS if path is None else Path(path)
    if not p.is_file():
        what = "the packaged cpm weights" if path is None else "cpm weights"
        raise WeightsError(f"{p}: {what} not found; {_TRAIN_HINT}")
    blob = read_torch_file(p, kinds=(_KIND,), what="a cpm weights file (written by `semvol train-labeller`)",
                           fix=_TRAIN_HINT, error=WeightsError)
    if int(blob.get("format", 0)) > WEIGHTS_FORMAT:
        raise WeightsError(f"{p}: cpm weights format {blob['format']} is newer than this semvol reads "
                           f"({WEIGHTS_FORMAT}); upgrade semvol")
    try:
        model = CPM(CPMConfig.from_dict(blob["config"]))
        model.load_state_dict(blob["state_dict"])
    except (ConfigError, KeyError, RuntimeError) as exc:
        raise WeightsError(f"{p}: cpm weights do not fit their config ({str(exc).splitlines()[0]}); "
                           "retrain with `semvol train-labeller`") from None
    model.eval()
    meta = dict(blob.get("meta") or {})
    meta["path"] = str(p)
    meta["recorded"] = PACKAGED_NAME if _is_packaged(p) else str(p)
    meta["sha256"] = hashlib.sha256(p.read_bytes()).hexdigest()
    return model, meta


def _is_packaged(path: Path) -> bool:
    try:
        return path.resolve() == DEFAULT_WEIGHTS.resolve()
    except OSError:
        return False


# ------------------------------------------------------------------------------------ crops
def matte_box(matte: np.ndarray, *, threshold: float = 0.5,
              grow: float = MATTE_BOX_GROWTH) -> tuple[float, float, float, float] | None:
    """Box ``(x0, y0, x1, y1)`` (pixel centres, inclusive) of the subject in a matte.

    The subject is every 8-connected region of pixels ``>= threshold`` of at least
    :data:`MATTE_BOX_MIN_SHARE` of the largest one's area (the legs of a costume that the matte cut
    at the waist are such regions) together with every smaller region within ``grow`` times their
    box's width left and right, and ``grow`` times its height up and down, of the box of what is
    joined so far (the feet or a hand that a matte too weak on the costume cut off), repeated until
    no more join. Small regions elsewhere (noise, a lit object at the frame's edge) are left out:
    one stray pixel used to stretch the box, and the crop, over the whole frame (51 of the 10 800
    computed mattes of the held-out synthetic captures were so stretched). None when no pixel
    reaches ``threshold``.
    """
    check_shape("matte", np.asarray(matte), (None, None))
    m = np.asarray(matte) >= threshold
    if not m.any():
        return None
    n, _, stats, _ = cv2.connectedComponentsWithStats(m.astype(np.uint8), connectivity=8)
    x0, y0 = stats[1:, cv2.CC_STAT_LEFT], stats[1:, cv2.CC_STAT_TOP]
    x1, y1 = x0 + stats[1:, cv2.CC_STAT_WIDTH] - 1, y0 + stats[1:, cv2.CC_STAT_HEIGHT] - 1
    area = stats[1:, cv2.CC_STAT_AREA]
    member = area >= MATTE_BOX_MIN_SHARE * area.max()
    # the reach comes from the large regions' box alone, so that what joins cannot widen it
    gx = grow * (x1[member].max() - x0[member].min() + 1)
    gy = grow * (y1[member].max() - y0[member].min() + 1)
    while True:
        bx0, by0, bx1, by1 = x0[member].min(), y0[member].min(), x1[member].max(), y1[member].max()
        meets = (x1 >= bx0 - gx) & (x0 <= bx1 + gx) & (y1 >= by0 - gy) & (y0 <= by1 + gy)
        if not np.any(meets & ~member):
            return float(bx0), float(by0), float(bx1), float(by1)
        member |= meets


def square_box(box: Sequence[float], *, margin: float) -> tuple[float, float, float]:
    """Square around a box: ``(cx, cy, side)`` with side = longer side x (1 + 2 margin), >= 8 px."""
    x0, y0, x1, y1 = (float(v) for v in box)
    side = max(x1 - x0, y1 - y0, 8.0) * (1.0 + 2.0 * margin)
    return 0.5 * (x0 + x1), 0.5 * (y0 + y1), side


def crop_transform(cx: float, cy: float, side: float, size: int, *, angle_deg: float = 0.0,
                   flip: bool = False) -> np.ndarray:
    """Affine map from full-frame pixels to crop pixels.

    The square of side ``side`` centred on ``(cx, cy)`` (rotated by ``angle_deg`` and mirrored
    if ``flip``) becomes the ``size x size`` crop; pixel centres map to pixel centres (the crop
    pixel ``(size - 1) / 2`` is the centre).

    Returns
    -------
    (2, 3) float64 ndarray
        ``crop = A @ (x, y, 1)``.
    """
    s = size / side
    a = np.deg2rad(angle_deg)
    rot = s * np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])
    if flip:
        rot[0] *= -1.0
    c = (size - 1) / 2.0
    t = np.array([c, c]) - rot @ np.array([cx, cy])
    return np.hstack([rot, t[:, None]])


def _invert(a: np.ndarray) -> np.ndarray:
    return cv2.invertAffineTransform(a)


def _check_decoder(decoder: str) -> None:
    if decoder not in DECODERS:
        raise ParameterError(f"decoder={decoder!r}: choose one of {', '.join(DECODERS)}")


def frame_keypoints(maps: np.ndarray, transform: np.ndarray, shape: tuple[int, int], *,
                    decoder: str = DEFAULT_DECODER) -> np.ndarray:
    """Keypoints in full-frame pixels of a crop's maps.

    Parameters
    ----------
    maps : (26, m, m) ndarray
        The crop's joint maps (as decoded: after any side separation).
    transform : (2, 3) ndarray
        Full-frame -> crop pixels (:func:`crop_transform`).
    shape : (int, int)
        The frame's ``(h, w)``.
    decoder : str
        See :func:`~semvol_cli.detectors.cpm_model.decode_peaks`.

    Returns
    -------
    (26, 3) float64 ndarray
        ``x, y`` and the peak value; ``NaN, NaN, 0`` where a map is empty or its peak lies outside the frame.
    """
    h, w = shape
    kp = decode_peaks(maps, decoder=decoder)
    inv = _invert(transform)
    xy = kp[:, :2] @ inv[:, :2].T + inv[:, 2]
    out = np.column_stack([xy, kp[:, 2]])
    outside = ~((xy[:, 0] >= -0.5) & (xy[:, 0] <= w - 0.5) & (xy[:, 1] >= -0.5) & (xy[:, 1] <= h - 0.5))
    out[outside] = (np.nan, np.nan, 0.0)
    return out


@dataclass(frozen=True, kw_only=True)
class CropResult:
    """One forward pass on one crop.

    Attributes
    ----------
    keypoints : (26, 3) ndarray
        Full-frame ``x, y`` and peak value; NaN, NaN, 0 where missing.
    maps : (26, m, m) float32 ndarray
        Joint maps of the last stage on the crop's output grid, clipped to [0, 1].
    transform : (2, 3) ndarray
        Full-frame -> crop pixels.
    """

    keypoints: np.ndarray
    maps: np.ndarray
    transform: np.ndarray


class CPMPredictor:
    """A loaded :class:`~semvol_cli.detectors.cpm_model.CPM` with its cropping and decoding.

    Parameters
    ----------
    model : CPM
    threads : int, optional
        torch CPU threads of the network passes (scoped, see :func:`torch_threads`); None: torch's
        current setting.
    separate_sides : bool
        Pull apart left and right maps that peak at the same place
        (:func:`~semvol_cli.imaging.side_peaks.separate_merged_sides`) before decoding.
    flip_test : bool
        Run every crop mirrored too, in the same network pass, and average its maps, mirrored back
        with Left and Right swapped, with the direct ones
        (:func:`~semvol_cli.detectors.cpm_model.flip_merged_maps`); twice the crops.
    decoder : {"parabola", "taylor", "dark", "softargmax"}
        Sub-cell refinement of the peaks (:func:`~semvol_cli.detectors.cpm_model.decode_peaks`).
    """

    def __init__(self, model: CPM, *, threads: int | None = INFERENCE_THREADS, separate_sides: bool = True,
                 flip_test: bool = DEFAULT_FLIP_TEST, decoder: str = DEFAULT_DECODER) -> None:
        _check_decoder(decoder)
        self.model = model.eval()
        self.config: CPMConfig = model.config
        self.threads = threads
        self.separate_sides = bool(separate_sides)
        self.flip_test = bool(flip_test)
        self.decoder = decoder

    def crop(self, image: np.ndarray, transform: np.ndarray) -> np.ndarray:
        """The ``(S, S, 3) uint8`` crop of ``image`` under ``transform`` (black padding)."""
        s = self.config.input_size
        return cv2.warpAffine(image, transform, (s, s), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                              borderValue=(0, 0, 0))

    @torch.inference_mode()
    def maps(self, crops: np.ndarray) -> np.ndarray:
        """Final-stage joint maps of ``(N, S, S, 3) uint8`` crops -> ``(N, 26, m, m)`` float32 in [0, 1]
        (with ``flip_test``, the crops and their mirror images in one pass, merged)."""
        crops = np.asarray(crops)
        n = len(crops)
        if self.flip_test:
            crops = np.concatenate([crops, crops[:, :, ::-1]])
        with torch_threads(self.threads):
            out = self.model(normalise_images(crops))[-1][:, :N_JOINTS]
        maps = out.clamp_(0.0, 1.0).numpy()
        return flip_merged_maps(maps[:n], maps[n:]) if self.flip_test else maps

    def predict_box(self, image: np.ndarray, box: Sequence[float] | None) -> CropResult:
        """One pass on the crop around ``box`` (``x0, y0, x1, y1``; None: the whole image).

        Parameters
        ----------
        image : (H, W, 3) uint8 ndarray
            BGR.
        box : (4,) sequence of float or None

        Returns
        -------
        CropResult
        """
        return self.predict_boxes([image], [box])[0]

    def predict_boxes(self, images: Sequence[np.ndarray], boxes: Sequence[Sequence[float] | None]) -> list[CropResult]:
        """:meth:`predict_box` of each image and box, the crops in one network pass.

        A batch of crops gives the maps of one crop at a time to within a few 1e-7 (the convolutions
        sum in another order): ``docs/performance.md`` (fast path, sixth step) measures what that moves.
        """
        transforms, crops = [], []
        for image, box in zip(images, boxes, strict=True):
            check_shape("image", image, (None, None, 3))
            h, w = image.shape[:2]
            if box is None:
                cx, cy, side = square_box((0.0, 0.0, w - 1.0, h - 1.0), margin=0.0)
            else:
                cx, cy, side = square_box(box, margin=self.config.margin)
            transforms.append(crop_transform(cx, cy, side, self.config.input_size))
            crops.append(self.crop(image, transforms[-1]))
        if not crops:
            return []
        maps = self.maps(np.stack(crops))
        return [self._decoded(m, a, image.shape[:2]) for m, a, image in zip(maps, transforms, images, strict=True)]

    def _decoded(self, maps: np.ndarray, a: np.ndarray, shape: tuple[int, int]) -> CropResult:
        """A crop's ``(26, m, m)`` maps -> its :class:`CropResult` in a ``shape`` ``(h, w)`` frame."""
        if self.separate_sides:
            maps = separate_merged_sides(maps).maps
        return CropResult(keypoints=frame_keypoints(maps, a, shape, decoder=self.decoder), maps=maps, transform=a)

    def predict(self, image: np.ndarray, matte: np.ndarray | None = None) -> CropResult:
        """Keypoints of the subject: crop by the matte, else two passes (module docstring)."""
        return self.predict_many([image], [matte])[0]

    def predict_many(self, images: Sequence[np.ndarray], mattes: Sequence[np.ndarray | None]) -> list[CropResult]:
        """:meth:`predict` of each image with its matte (or None), every first pass in one network pass
        and every second pass in another (:meth:`predict_boxes`)."""
        boxes = []
        for image, matte in zip(images, mattes, strict=True):
            if matte is not None:
                check_shape("matte", matte, image.shape[:2])
            boxes.append(None if matte is None else matte_box(matte))
        results = self.predict_boxes(images, boxes)
        again = [i for i, m in enumerate(mattes) if m is None and self._keypoint_box(results[i]) is not None]
        for i, res in zip(again, self.predict_boxes([images[i] for i in again],
                                                    [self._keypoint_box(results[i]) for i in again]), strict=True):
            results[i] = res
        return results

    @staticmethod
    def _keypoint_box(first: CropResult) -> tuple[float, float, float, float] | None:
        """The box of a first pass's confident keypoints, grown (None with fewer than 4)."""
        kp = first.keypoints
        ok = kp[:, 2] >= BOX_MIN_CONF
        if ok.sum() < 4:
            return None
        lo, hi = kp[ok, :2].min(axis=0), kp[ok, :2].max(axis=0)
        g = KEYPOINT_BOX_GROWTH * float(max(hi - lo))
        return lo[0] - g, lo[1] - g, hi[0] + g, hi[1] + g

    def frame_beliefs(self, result: CropResult, size: tuple[int, int]) -> np.ndarray:
        """Resample a crop's maps onto a grid covering the frame (zero outside the crop).

        Parameters
        ----------
        result : CropResult
        size : (int, int)
            Frame width and height.

        Returns
        -------
        (26, h, w) float32 ndarray
            Cell ``i`` at full-frame ``(i + 0.5) W / w - 0.5``; the grid's cell is at most half a
            map cell (and never finer than the frame).
        """
        w_img, h_img = size
        a = result.transform
        crop_px_per_frame_px = float(np.sqrt(abs(np.linalg.det(a[:, :2]))))
        scale = min(1.0, 2.0 * crop_px_per_frame_px / STRIDE)
        w, h = max(1, round(w_img * scale)), max(1, round(h_img * scale))
        # grid cell (u, v) -> frame pixel -> crop pixel -> map cell
        fx, fy = w_img / w, h_img / h
        to_frame = np.array([[fx, 0.0, 0.5 * fx - 0.5], [0.0, fy, 0.5 * fy - 0.5], [0.0, 0.0, 1.0]])
        to_crop = np.vstack([a, [0.0, 0.0, 1.0]])
        to_map = np.array([[1.0 / STRIDE, 0.0, 0.5 / STRIDE - 0.5], [0.0, 1.0 / STRIDE, 0.5 / STRIDE - 0.5],
                           [0.0, 0.0, 1.0]])
        m = (to_map @ to_crop @ to_frame)[:2]
        out = np.empty((N_JOINTS, h, w), dtype=np.float32)
        for j in range(N_JOINTS):
            out[j] = cv2.warpAffine(result.maps[j], m, (w, h), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                                    borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)
        return out


class CPMDetector:
    """The ``cpm`` backend of ``semvol label`` (module docstring).

    Parameters
    ----------
    model : Path, optional
        A weights file from ``semvol train-labeller`` (the packaged default otherwise).
    threads : int, optional
        torch CPU threads of the network passes, :data:`INFERENCE_THREADS` by default (scoped:
        torch's setting is restored after each pass, module notes); None: torch's current setting.
    beliefs : bool
        Return the belief maps too (the label stage then takes the labels from them, the paper's
        Eq. 1); only the keypoints otherwise (the stage renders maps from them).
    separate_sides, flip_test, decoder
        See :class:`CPMPredictor`.
    """

    name = "cpm"
    needs_frames = True

    def __init__(self, *, model: Path | None = None, threads: int | None = INFERENCE_THREADS,
                 beliefs: bool = True, separate_sides: bool = True, flip_test: bool = DEFAULT_FLIP_TEST,
                 decoder: str = DEFAULT_DECODER) -> None:
        _check_decoder(decoder)
        self.model_path = None if model is None else Path(model)
        self.threads = threads
        self.beliefs = bool(beliefs)
        self.separate_sides = bool(separate_sides)
        self.flip_test = bool(flip_test)
        self.decoder = decoder
        self.predictor: CPMPredictor | None = None
        self.meta: dict[str, Any] = {}

    def prepare(self, *, cameras: Sequence[str], sizes: Mapping[str, tuple[int, int]],
                frames: Sequence[int]) -> None:
        """Load the weights (once)."""
        if self.predictor is None:
            model, self.meta = load_cpm(self.model_path)
            self.predictor = CPMPredictor(model, threads=self.threads, separate_sides=self.separate_sides,
                                          flip_test=self.flip_test, decoder=self.decoder)
            log.info("cpm: %s (input %d px, %d stages)", self.meta["path"], model.config.input_size,
                     model.config.stages)

    def detect(self, frame: np.ndarray | None, *, camera: str, index: int,
               matte: np.ndarray | None = None) -> Detection:
        """Keypoints (26, 3) and belief maps of the subject in ``frame`` (``(H, W, 3) uint8`` BGR)."""
        return self.detect_many([frame], cameras=[camera], index=index, mattes=[matte])[0]

    def detect_many(self, frames: Sequence[np.ndarray | None], *, cameras: Sequence[str], index: int,
                    mattes: Sequence[np.ndarray | None]) -> list[Detection]:
        """:meth:`detect` of frame ``index`` in each camera, the crops in one network pass
        (:meth:`CPMPredictor.predict_many`)."""
        if self.predictor is None:
            self.prepare(cameras=list(cameras), sizes={}, frames=[index])
        if any(frame is None for frame in frames):
            raise ConfigError("the cpm detector needs the frames")
        images = [np.asarray(f) for f in frames]
        images = [cv2.cvtColor(im, cv2.COLOR_GRAY2BGR) if im.ndim == 2 else im for im in images]
        out = []
        for image, res in zip(images, self.predictor.predict_many(images, list(mattes)), strict=True):
            h, w = image.shape[:2]
            beliefs = self.predictor.frame_beliefs(res, (w, h)) if self.beliefs else None
            found = bool(np.any(res.keypoints[:, 2] >= BOX_MIN_CONF))
            out.append(Detection(keypoints=res.keypoints.astype(np.float32), beliefs=beliefs, people=int(found),
                                 dropped=0))
        return out

    @property
    def sides(self) -> str:
        """What the Left/Right keypoints mean (:class:`~semvol_cli.detectors.cpm_model.CPMConfig`
        ``sides``); ``"body"`` until the weights are loaded by :meth:`prepare`."""
        return self.predictor.config.sides if self.predictor is not None else "body"

    def describe(self) -> dict[str, Any]:
        d: dict[str, Any] = {"name": self.name, "sides": self.sides, "model": self.meta.get("recorded"),
                             "sha256": self.meta.get("sha256"), "beliefs": self.beliefs,
                             "separate_sides": self.separate_sides, "flip_test": self.flip_test,
                             "decoder": self.decoder}
        if self.predictor is not None:
            d["config"] = self.predictor.config.to_dict()
        for k in ("trained", "val_pck"):
            if k in self.meta:
                d[k] = self.meta[k]
        return d
