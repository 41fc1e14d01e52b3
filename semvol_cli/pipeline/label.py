"""The ``labels`` stage: capture (+ detections, + mattes) -> semantic joint labels store.

Store layout (format 1)::

    labels.zarr/
      labels       (t, camera, y, x) uint8      Eq. 1 label per pixel: 0 background, j + 1 joint j
                                                of joint_names; chunks (1, 1, H, W); cameras with
                                                smaller frames are padded with 0 at right/bottom
      keypoints    (t, camera, 26, 3) float32   x, y (full-frame pixels), confidence; NaN x, y
                                                and confidence 0 where missing
      people       (t, camera) int16            people the detector found (-1: not counted)
      beliefs      (t, camera, 26, h, w) float16   optional (--beliefs): belief maps at
                                                belief_scale of the largest frame; chunks
                                                (1, 1, 26, h, w)
      frame_index  (t,) int64                   frame of the take each t comes from
      attrs["semvol"]: stage "labels", cameras, image_sizes [[w, h], ...], joint_names,
                       label_encoding, detector {name, keypoint_format, mapping, sources, ...},
                       belief {sigma_rel, limbs, limb_falloff, min_belief, truncate_sigma},
                       belief_scale, people {camera: {several, dropped, no_subject}}, mattes,
                       capture, calibration, fps, sides {detector, resolved, ...}
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.detectors import Detection, Detector, create_detector
from semvol_cli.errors import ConfigError, FrameReadError, StoreError
from semvol_cli.geometry.people_tracking import check_subject
from semvol_cli.geometry.sides import resolve_sides
from semvol_cli.imaging.joint_maps import (
    DEFAULT_MIN_BELIEF,
    DEFAULT_SIGMA_REL,
    LIMB_FALLOFF,
    TRUNCATE,
    belief_maps,
    belief_peaks,
    keypoint_labels,
    labels_from_beliefs,
)
from semvol_cli.imaging.mattes import enlarge_matte
from semvol_cli.imaging.overlays import draw_labels
from semvol_cli.io.capture import Capture
from semvol_cli.io.codecs import array_options
from semvol_cli.io.detections import default_detections_dir, format_frames
from semvol_cli.io.schema import check_same_rig
from semvol_cli.io.stores import FINGERPRINT_KEY, Provenance, create_store, open_typed, recorded_path
from semvol_cli.joints import JOINT_NAMES, N_JOINTS, SIDE_CHAINS
from semvol_cli.pipeline.label_subject import SubjectKeypoints
from semvol_cli.profiling import stage, timed
from semvol_cli.resources import MemoryBudget

__all__ = ["LabelConfig", "LabelsResult", "MAX_BELIEF_SCALE", "SIDES_MODES", "check_belief_memory",
           "check_belief_scale", "default_belief_scale", "swap_permutation", "write_label_store"]

log = logging.getLogger(__name__)

#: stored belief maps are at most this many pixels along the longer side by default
BELIEF_MAX_SIDE = 256
#: frames of labels written to the store at once
LABEL_BLOCK = 8
#: ``--belief-scale`` is at most this: 1 stores the maps at the frames' own resolution (finer adds nothing)
MAX_BELIEF_SCALE = 1.0
#: ``--sigma`` is at most this fraction of the person's size (a blob a fifth of the body: wider says nothing)
MAX_SIGMA_REL = 0.2
#: the ``sides`` options of :func:`write_label_store`
SIDES_MODES = ("auto", "resolve", "keep")


@dataclass(frozen=True, kw_only=True)
class LabelsResult:
    path: Path
    frames: int
    cameras: tuple[str, ...]
    dropped: dict[str, int]
    no_subject: dict[str, int]


def default_belief_scale(sizes: Sequence[tuple[int, int]]) -> float:
    """Scale of stored belief maps: the largest frame's longer side becomes 256 px (at most 1)."""
    return min(1.0, BELIEF_MAX_SIDE / max(max(s) for s in sizes))


def _belief_bytes(scale: float, frame_size: tuple[int, int], cameras: int) -> int:
    """Memory one frame's belief maps take while a frame is labelled: the frame's float16 maps of every
    camera (written to the store together) and one image's float32 maps twice (rendered, resized)."""
    w, h = frame_size
    pixels = max(1, round(h * scale)) * max(1, round(w * scale))
    return N_JOINTS * pixels * (2 * cameras + 2 * 4)


def check_belief_scale(scale: float | None) -> None:
    """Refuse a ``--belief-scale`` outside ``(0, MAX_BELIEF_SCALE]`` (None: the default scale).

    Raises
    ------
    ConfigError
    """
    if scale is not None and not (math.isfinite(scale) and 0 < scale <= MAX_BELIEF_SCALE):
        raise ConfigError(f"--belief-scale {scale:g}: choose a scale > 0 and <= {MAX_BELIEF_SCALE:g} (1 stores the "
                          "belief maps at the frames' resolution; by default their longer side is "
                          f"{BELIEF_MAX_SIDE} px)")


def check_belief_memory(scale: float, frame_size: tuple[int, int], cameras: int, *,
                        budget: MemoryBudget | None = None) -> None:
    """Refuse a ``--belief-scale`` whose belief maps of one frame (:func:`_belief_bytes`: frames are labelled
    and written one at a time) exceed the memory budget, before any frame is labelled.

    Parameters
    ----------
    scale : float
    frame_size : (int, int)
        Width and height of the largest frame.
    cameras : int
    budget : MemoryBudget, optional
        What the run may take (default: a share of the available memory,
        :meth:`~semvol_cli.resources.MemoryBudget.from_option`).

    Raises
    ------
    ConfigError
        Naming ``--belief-scale``, the estimate and the largest scale that fits.
    """
    budget = budget or MemoryBudget.from_option()
    need = _belief_bytes(scale, frame_size, cameras)
    if budget.fits(need):
        return
    w, h = frame_size
    most = math.floor(1000 * math.sqrt(budget.limit / (N_JOINTS * w * h * (2 * cameras + 8)))) / 1000
    while most > 0.001 and not budget.fits(_belief_bytes(most, frame_size, cameras)):  # rounded sizes
        most -= 0.001
    budget.refuse(need, what=f"--belief-scale {scale:g}: the belief maps of one frame of {cameras} camera(s) at "
                             f"{max(1, round(w * scale))}x{max(1, round(h * scale))} px",
                  change=f"choose --belief-scale {round(most, 3):g} or less")


class _Mattes:
    """Reads the mattes of the labelled frames and cameras from a mattes store."""

    def __init__(self, path: Path, cameras: Sequence[str], sizes: dict[str, tuple[int, int]],
                 frames: Sequence[int], made_from: Provenance) -> None:
        self.group, meta = open_typed(path, "mattes", made_from=made_from)
        names = list(meta.cameras)
        check_same_rig({c: sizes[c] for c in cameras}, meta, path=path, against="the capture's frames",
                       fix="run `semvol mattes` on the same capture")
        index = {int(f): t for t, f in enumerate(self.group["frame_index"][:])}
        absent = [f for f in frames if f not in index]
        if absent:
            raise StoreError(f"{path}: no mattes for frame(s) {format_frames(absent)}; run "
                             "`semvol mattes` with the same --frames, or restrict --frames")
        self.col = {c: names.index(c) for c in cameras}
        self.index, self.sizes = index, sizes
        self.held = {c: meta.held_size(c) for c in cameras}  # reduced in an ``infer --matte-side`` store
        self.array = self.group["matte"]  # opening it reads its metadata: once, not per image
        cols = sorted(self.col.values())
        # the cameras' columns as one slice when they are contiguous (the usual case: all of them)
        self._cols = slice(cols[0], cols[-1] + 1) if cols == list(range(cols[0], cols[-1] + 1)) else None

    def read(self, camera: str, frame: int) -> np.ndarray:
        """The ``(H, W)`` float32 matte in [0, 1] of one camera and frame (at the frame's size: one the
        store holds reduced is enlarged, :func:`~semvol_cli.imaging.mattes.enlarge_matte`)."""
        w, h = self.held[camera]
        m = self.array[self.index[frame], self.col[camera], :h, :w]
        return enlarge_matte(np.asarray(m, dtype=np.float32) / 255.0, self.sizes[camera])

    def read_frame(self, frame: int) -> dict[str, np.ndarray]:
        """The mattes of every camera at ``frame`` (as :meth:`read`), from one store read (zarr
        decodes the cameras' chunks concurrently)."""
        if self._cols is None:
            return {c: self.read(c, frame) for c in self.col}
        raw = np.asarray(self.array[self.index[frame], self._cols])
        out = {}
        for c, col in self.col.items():
            w, h = self.held[c]
            out[c] = enlarge_matte(np.asarray(raw[col - self._cols.start, :h, :w], dtype=np.float32) / 255.0,
                                   self.sizes[c])
        return out


def _frames_lockstep(capture: Capture, names: Sequence[str], frames: range, decode: bool,
                     ) -> Iterator[tuple[int, list[np.ndarray | None]]]:
    if not decode:
        for f in frames:
            yield f, [None] * len(names)
        return
    iters = [capture.iter_frames(n, frames) for n in names]
    done = 0
    for items in zip(*iters, strict=False):
        yield items[0][0], [img for _, img in items]
        done += 1
    if done != len(frames):
        raise FrameReadError(f"{capture.root}: only {done} of {len(frames)} frames could be read "
                             "from every camera; check the videos or pass --frames")


def _resize_maps(maps: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    import cv2

    h, w = shape
    if maps.shape[1:] == (h, w):
        return maps.astype(np.float32, copy=False)
    return np.stack([cv2.resize(np.ascontiguousarray(m, dtype=np.float32), (w, h),
                                interpolation=cv2.INTER_LINEAR) for m in maps])


@dataclass(frozen=True, kw_only=True)
class LabelConfig:
    """How :func:`write_label_store` labels (every field a keyword of that function too).

    Parameters
    ----------
    keypoints_dir : Path, optional
        Detections folder for the ``"keypoints"`` backend (default
        :func:`~semvol_cli.io.detections.default_detections_dir`).
    keypoint_format : str
        ``"auto"`` or a joint set name (:data:`~semvol_cli.imaging.joint_sets.JOINT_SETS`).
    beliefs : bool
        Also store the belief maps (float16) at ``belief_scale`` (default
        :func:`default_belief_scale`).
    belief_scale : float, optional
    sigma_rel : float
        Belief Gaussian sigma as a fraction of the subject's size in each image
        (:func:`~semvol_cli.imaging.joint_maps.person_scale_px`); for keypoint backends.
    min_belief : float
        Pixels whose best belief is below this are background.
    limbs : bool
        Half-bone ridges in the belief maps (docs/labels.md).
    cameras : sequence of str, optional
        Cameras to label (all by default).
    frames : range, optional
        Absolute frame indices (``capture.frames`` by default).
    preview_dir : Path, optional
        Write ``<camera>/<frame>.png`` overlays (longer side at most 960 px).
    sides : {"auto", "resolve", "keep"}
        Make the left and right limbs consistent across the cameras and with the body
        (:func:`~semvol_cli.geometry.sides.resolve_sides`; keypoints, labels and belief maps of the
        swapped views are exchanged before the store is finished).  ``"auto"``: when the detector
        reports image-ordered sides (the ``cpm`` weights trained with ``--sides image``) and at
        least 2 cameras are labelled; ``"resolve"``: always (2+ cameras); ``"keep"``: never.
    max_memory : float, optional
        GiB the run may take (``--max-memory``; default: a share of the available memory,
        :class:`~semvol_cli.resources.MemoryBudget`): belief maps beyond it are refused before any frame.
    subject : str, optional
        ``largest``, ``centre`` or an ID: with keypoint files holding several people, label only that
        person, followed over the views and frames (:class:`~semvol_cli.pipeline.label_subject.SubjectKeypoints`).
    """

    keypoints_dir: Path | None = None
    keypoint_format: str = "auto"
    beliefs: bool = False
    belief_scale: float | None = None
    sigma_rel: float = DEFAULT_SIGMA_REL
    min_belief: float = DEFAULT_MIN_BELIEF
    limbs: bool = True
    cameras: Sequence[str] | None = None
    frames: range | None = None
    preview_dir: Path | None = None
    sides: str = "auto"
    max_memory: float | None = None
    subject: str | None = None

    def __post_init__(self) -> None:
        if self.subject is not None:
            check_subject(self.subject)
        if self.sides not in SIDES_MODES:
            raise ConfigError(f"--sides {self.sides!r}: choose one of {', '.join(SIDES_MODES)}")
        check_belief_scale(self.belief_scale)
        if not (math.isfinite(self.sigma_rel) and 0 < self.sigma_rel <= MAX_SIGMA_REL):
            raise ConfigError(f"--sigma {self.sigma_rel:g}: give the belief Gaussian's sigma as a fraction of the "
                              f"person's size, > 0 and <= {MAX_SIGMA_REL:g} (default {DEFAULT_SIGMA_REL:g})")
        if not (math.isfinite(self.min_belief) and 0 <= self.min_belief <= 1):
            raise ConfigError(f"--min-belief {self.min_belief:g}: give a belief from 0 to 1 (default "
                              f"{DEFAULT_MIN_BELIEF:g})")
        MemoryBudget.from_option(self.max_memory)  # a bad --max-memory, before any work


@dataclass(kw_only=True)
class _LabelJob:
    """One labelling run: what it reads, and the keypoints, people counts and statistics it gathers."""

    capture: Capture
    config: LabelConfig
    backend: Detector
    names: list[str]
    sizes: dict[str, tuple[int, int]]
    frame_size: tuple[int, int]  # (W, H) of the largest frame: the labels array pads the others to it
    frames: range
    mattes: _Mattes | None
    scale: float | None
    keypoints: np.ndarray
    people: np.ndarray
    stats: dict[str, dict[str, int]]

    @property
    def belief_shape(self) -> tuple[int, int] | None:
        """``(h, w)`` of the stored belief maps, None without them."""
        wmax, hmax = self.frame_size
        return (max(1, round(hmax * self.scale)), max(1, round(wmax * self.scale))) if self.scale else None


def _start_job(capture: Capture, mattes_store: Path | None, backend: Detector | str, config: LabelConfig) -> _LabelJob:
    """Check the cameras, make and prepare the backend, open the mattes and the preview folders."""
    names = list(capture.names if config.cameras is None else config.cameras)
    for n in names:
        capture.source(n)
    frames = capture.frames if config.frames is None else config.frames
    sizes = {n: capture.source(n).size for n in names}
    frame_size = max(s[0] for s in sizes.values()), max(s[1] for s in sizes.values())
    if isinstance(backend, str):
        opts: dict[str, Any] = {}
        if backend == "keypoints":
            opts = {"keypoints_dir": config.keypoints_dir or default_detections_dir(capture.root),
                    "keypoint_format": config.keypoint_format}
        backend = create_detector(backend, **opts)
    if config.subject is not None:
        backend = SubjectKeypoints(backend, rig=capture.rig, subject=config.subject)
    scale = (config.belief_scale or default_belief_scale(list(sizes.values()))) if config.beliefs else None
    if scale is not None:
        check_belief_memory(scale, frame_size, len(names), budget=MemoryBudget.from_option(config.max_memory))
    backend.prepare(cameras=names, sizes=sizes, frames=list(frames))
    mattes = _Mattes(mattes_store, names, sizes, list(frames), capture.provenance) if mattes_store else None
    if config.preview_dir is not None:
        for n in names:
            (Path(config.preview_dir) / n).mkdir(parents=True, exist_ok=True)
    t_count, c_count = len(frames), len(names)
    return _LabelJob(capture=capture, config=config, backend=backend, names=names, sizes=sizes, frame_size=frame_size,
                     frames=frames, mattes=mattes, scale=scale,
                     keypoints=np.full((t_count, c_count, N_JOINTS, 3), np.nan, dtype=np.float32),
                     people=np.zeros((t_count, c_count), dtype=np.int16),
                     stats={n: {"several": 0, "dropped": 0, "no_subject": 0} for n in names})


def _label_attrs(job: _LabelJob, mattes_store: Path | None) -> dict[str, Any]:
    """The ``semvol`` block of the labels store at its creation."""
    capture, config = job.capture, job.config
    return {
        "cameras": job.names,
        "image_sizes": [list(job.sizes[n]) for n in job.names],
        "joint_names": list(JOINT_NAMES),
        "label_encoding": "uint8: 0 background, j + 1 = joint j of joint_names",
        "detector": {},
        "belief": {"sigma_rel": config.sigma_rel, "limbs": config.limbs, "limb_falloff": LIMB_FALLOFF,
                   "min_belief": config.min_belief, "truncate_sigma": TRUNCATE},
        "belief_scale": job.scale,
        "mattes": recorded_path(mattes_store),
        "capture": recorded_path(capture.root),
        FINGERPRINT_KEY: capture.fingerprint,
        "calibration": str(capture.calibration) if capture.calibration else None,
        "fps": capture.fps,
    }


def _label_frame(job: _LabelJob, t: int, f: int, images: Sequence[np.ndarray | None], row: np.ndarray,
                 bel_buf: np.ndarray | None) -> None:
    """Detect and label every camera of frame ``f`` (position ``t``) into ``row`` and ``bel_buf``."""
    config = job.config
    with stage("read stores"):
        frame_mattes = job.mattes.read_frame(f) if job.mattes else {}
    mattes = [frame_mattes.get(n) for n in job.names]
    many = getattr(job.backend, "detect_many", None)  # a backend that batches a frame's views
    dets = many(list(images), cameras=job.names, index=f, mattes=mattes) if many is not None else [
        job.backend.detect(image, camera=n, index=f, matte=m) for n, image, m in zip(job.names, images, mattes,
                                                                                   strict=True)]
    for c, (n, image, matte, det) in enumerate(zip(job.names, images, mattes, dets, strict=True)):
        w, h = job.sizes[n]
        kp, lab, maps = _label_one(det, (w, h), matte, sigma_rel=config.sigma_rel,
                                   min_belief=config.min_belief, limbs=config.limbs, scale=job.scale)
        job.keypoints[t, c] = kp
        job.people[t, c] = det.people
        row[c, :h, :w] = lab
        s = job.stats[n]
        s["several"] += det.people > 1
        s["dropped"] += det.dropped
        s["no_subject"] += not np.any(kp[:, 2] > 0)
        if bel_buf is not None and maps is not None:
            hb, wb = max(1, round(h * job.scale)), max(1, round(w * job.scale))
            bel_buf[c, :, :hb, :wb] = _resize_maps(maps, (hb, wb))
        if config.preview_dir is not None and image is not None:
            _write_preview(Path(config.preview_dir) / n / f"{f:06d}.png", image, lab, kp)


def _write_labels(job: _LabelJob, g, advance: Callable[[int], None] | None) -> tuple[Any, Any]:
    """Create the ``labels`` (and ``beliefs``) arrays of the open store ``g`` and label every frame into them."""
    t_count, c_count = len(job.frames), len(job.names)
    wmax, hmax = job.frame_size
    bshape = job.belief_shape
    lab_arr = g.create_array("labels", shape=(t_count, c_count, hmax, wmax),
                             chunks=(1, 1, hmax, wmax), dtype="uint8", fill_value=0,
                             dimension_names=("t", "camera", "y", "x"), **array_options())
    bel_arr = None
    if bshape:
        bel_arr = g.create_array("beliefs", shape=(t_count, c_count, N_JOINTS, *bshape),
                                 chunks=(1, 1, N_JOINTS, *bshape), dtype="float16",
                                 fill_value=0.0, dimension_names=("t", "camera", "joint", "y", "x"),
                                 **array_options())
    decode = job.backend.needs_frames or job.config.preview_dir is not None
    # labels are written LABEL_BLOCK frames at a time (zarr writes the chunks concurrently);
    # belief maps (large) one frame of every camera at a time
    step = max(1, min(LABEL_BLOCK, t_count))
    buf = np.zeros((step, c_count, hmax, wmax), dtype=np.uint8)
    bel_buf = np.zeros((c_count, N_JOINTS, *bshape), dtype=np.float16) if bel_arr is not None else None
    t0 = 0
    for t, (f, images) in enumerate(timed("read+decode", _frames_lockstep(job.capture, job.names, job.frames,
                                                                           decode))):
        row = buf[t - t0]
        row[:] = 0
        if bel_buf is not None:
            bel_buf[:] = 0
        with stage("detector/labels"):
            _label_frame(job, t, f, images, row, bel_buf)
        with stage("write"):
            if bel_buf is not None:
                bel_arr[t] = bel_buf
            if t + 1 - t0 == step:
                lab_arr[t0:t + 1] = buf
                t0 = t + 1
        if advance:
            advance(1)
    if t0 < t_count:  # the last, partial block (_frames_lockstep raises if frames are missing)
        lab_arr[t0:] = buf[:t_count - t0]
    return lab_arr, bel_arr


def _store_sides(job: _LabelJob, lab_arr: Any, bel_arr: Any) -> dict[str, Any]:
    """Resolve the left and right sides as ``config.sides`` asks; what was done, for the store's block."""
    detector_sides = getattr(job.backend, "sides", "body")
    side_info: dict[str, Any] = {"detector": detector_sides, "resolved": False}
    sides = job.config.sides
    if sides == "resolve" or (sides == "auto" and detector_sides == "image"):
        if len(job.names) >= 2:
            side_info = _resolve_store_sides(job.capture, job.names, job.keypoints, lab_arr, bel_arr)
            side_info["detector"] = detector_sides
        else:
            log.warning("labels: one camera only, the detector's left and right limbs are kept as they are "
                        "(%s sides)", detector_sides)
    return side_info


def _finish_labels(job: _LabelJob, g, side_info: dict[str, Any]) -> None:
    """Write the keypoints, people and frame index arrays and complete the ``semvol`` block."""
    t_count, c_count = len(job.frames), len(job.names)
    g.create_array("keypoints", data=job.keypoints, chunks=(min(max(t_count, 1), 1024), c_count,
                                                             N_JOINTS, 3),
                   dimension_names=("t", "camera", "joint", "value"), **array_options())
    g.create_array("people", data=job.people, dimension_names=("t", "camera"), **array_options())
    g.create_array("frame_index", data=np.asarray(list(job.frames), dtype=np.int64),
                   dimension_names=("t",), **array_options())
    block = dict(g.attrs["semvol"])
    block["detector"] = job.backend.describe()
    block["people"] = job.stats
    block["sides"] = side_info
    g.attrs["semvol"] = block


def write_label_store(
    capture: Capture,
    mattes_store: Path | None,
    out: Path,
    *,
    backend: Detector | str = "keypoints",
    config: LabelConfig | None = None,
    overwrite: bool = False,
    advance: Callable[[int], None] | None = None,
    **options: Any,
) -> LabelsResult:
    """Label every selected frame and camera and write a ``labels`` store.

    Parameters
    ----------
    capture : Capture
    mattes_store : Path or None
        A mattes store of the same capture covering the frames: labels outside the matte are
        background and the subject is chosen among several people by the matte.
    out : Path
        Store to write.
    backend : Detector or str
        A backend object, or a registered name (:data:`~semvol_cli.detectors.DETECTORS`);
        ``"keypoints"`` is built with ``config.keypoints_dir`` and ``config.keypoint_format``.
    config : LabelConfig, optional
        How to label (the defaults of :class:`LabelConfig` by default).
    overwrite : bool
    advance : callable, optional
        Called with 1 after each frame (progress).
    **options
        Fields of :class:`LabelConfig` (``cameras=``, ``frames=``, ``sides=`` ...), replacing
        those of ``config``.

    Raises
    ------
    KeypointError
        Missing or broken detections (naming the camera, the frames and the file).
    StoreError
        Mattes that do not cover the cameras and frames.
    """
    config = LabelConfig(**options) if config is None else dataclasses.replace(config, **options)
    job = _start_job(capture, mattes_store, backend, config)
    with create_store(out, stage="labels", overwrite=overwrite, attrs=_label_attrs(job, mattes_store)) as g:
        lab_arr, bel_arr = _write_labels(job, g, advance)
        _finish_labels(job, g, _store_sides(job, lab_arr, bel_arr))
    _log_people(job.stats, len(job.frames), followed=isinstance(job.backend, SubjectKeypoints))
    return LabelsResult(path=Path(out), frames=len(job.frames), cameras=tuple(job.names),
                        dropped={n: s["dropped"] for n, s in job.stats.items()},
                        no_subject={n: s["no_subject"] for n, s in job.stats.items()})


def swap_permutation(bits: np.ndarray) -> np.ndarray:
    """Joint permutation that exchanges the flagged chains of :data:`~semvol_cli.joints.SIDE_CHAINS`.

    Parameters
    ----------
    bits : (K,) bool ndarray

    Returns
    -------
    (26,) int ndarray
    """
    perm = np.arange(N_JOINTS)
    for bit, (lefts, rights) in zip(np.asarray(bits, dtype=bool), SIDE_CHAINS.values(), strict=True):
        if bit:
            perm[list(lefts)], perm[list(rights)] = list(rights), list(lefts)
    return perm


def _resolve_store_sides(capture: Capture, names: Sequence[str], keypoints: np.ndarray, lab_arr: Any,
                         bel_arr: Any) -> dict[str, Any]:
    """Resolve the sides (:mod:`semvol_cli.geometry.sides`) and rewrite the swapped views in place."""
    cams = [capture.rig[n] for n in names]
    res = resolve_sides(cams, keypoints)
    keypoints[:] = res.keypoints.astype(np.float32)
    _swap_stored(res.swaps, lab_arr, bel_arr)
    score = res.handedness
    info = {"resolved": True, "chains": list(res.chains),
            "swapped_view_frames": {k: round(float(res.swaps[..., i].mean()), 4) for i, k in enumerate(res.chains)},
            "handedness_median_m": {k: (round(float(np.nanmedian(score[:, i])), 4)
                                        if np.isfinite(score[:, i]).any() else None)
                                    for i, k in enumerate(res.chains)}}
    log.info("labels: sides resolved over %d cameras; swapped %s of the view-frames", len(names),
             ", ".join(f"{k} {100 * v:.0f} %" for k, v in info["swapped_view_frames"].items()))
    return info


def _swap_stored(swaps: np.ndarray, lab_arr: Any, bel_arr: Any) -> None:
    """Exchange the sides of the stored labels (and beliefs) of every view-frame with a ``(T, C, chains)``
    swap: the labels LABEL_BLOCK frames per zarr read and write (one call per view-frame cost 5.6 ms a frame
    of the example), the belief maps (large) a view-frame at a time."""
    swapped = swaps.any(axis=2)
    for t0 in range(0, swapped.shape[0], LABEL_BLOCK):
        t1 = min(t0 + LABEL_BLOCK, swapped.shape[0])
        if not swapped[t0:t1].any():
            continue
        block = np.asarray(lab_arr[t0:t1])
        for t, c in zip(*np.nonzero(swapped[t0:t1]), strict=True):
            perm = swap_permutation(swaps[t0 + t, c])
            lut = np.arange(256, dtype=np.uint8)
            lut[1:N_JOINTS + 1] = (perm + 1).astype(np.uint8)
            block[t, c] = lut[block[t, c]]
            if bel_arr is not None:
                bel_arr[t0 + t, c] = np.asarray(bel_arr[t0 + t, c])[perm]
        lab_arr[t0:t1] = block


def _label_one(det: Detection, size: tuple[int, int], matte: np.ndarray | None, *,
               sigma_rel: float, min_belief: float, limbs: bool, scale: float | None,
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Keypoints ``(26, 3)``, labels ``(H, W)`` and belief maps (if wanted) of one image."""
    if det.beliefs is not None:
        kp = det.keypoints if det.keypoints is not None else belief_peaks(det.beliefs, size=size)
        lab = labels_from_beliefs(det.beliefs, min_belief=min_belief, matte=matte, size=size)
        return np.asarray(kp, dtype=np.float32), lab, det.beliefs if scale else None
    kp = np.asarray(det.keypoints, dtype=np.float64)
    lab, sigma = keypoint_labels(kp, size, sigma_rel=sigma_rel, limbs=limbs, min_belief=min_belief, matte=matte)
    maps = belief_maps(kp, size, sigma_px=sigma, limbs=limbs, scale=scale) if scale else None
    return kp.astype(np.float32), lab, maps


def _write_preview(path: Path, image: np.ndarray, labels: np.ndarray, kp: np.ndarray) -> None:
    import cv2

    overlay = draw_labels(image, labels, kp, max_side=960)
    if not cv2.imwrite(str(path), overlay):
        raise FrameReadError(f"{path}: cannot write the preview image; check the folder")


def _log_people(stats: dict[str, dict[str, int]], frames: int, *, followed: bool) -> None:
    """Log the people counts; several people without ``--subject`` (``followed``) is a warning: each
    view and frame then keeps its own choice, which may be another person from view to view."""
    for n, s in stats.items():
        if s["several"] and not followed:
            log.warning("%s: several people in %d of %d frames; each view and frame kept its own choice (the "
                        "matte's, else the largest), which may be another person; pass --subject "
                        "largest|centre|ID to follow one person", n, s["several"], frames)
        elif s["several"] or s["dropped"]:
            log.info("%s: several people in %d of %d frames; kept the subject, dropped %d "
                     "detection(s)", n, s["several"], frames, s["dropped"])
        if s["no_subject"]:
            log.warning("%s: no subject in %d of %d frames (labels empty there)", n,
                        s["no_subject"], frames)
