"""The ``build-pvh`` stage: mattes store + calibration -> PVH store (t, channel, z, y, x).

Store layout (format 1)::

    pvh.zarr/
      pvh          (t, c, z, y, x) float32  probability per channel; chunks (1, 1, nz, ny, nx), stored as
                                    uint8 255 p (:mod:`semvol_cli.io.codecs`; older stores float32)
      origin       (t, 3) float64  world (x, y, z) of the centre of voxel [0, 0, 0], metres
      present      (t,) bool       False where no subject was found (the volume is then zeros)
      frame_index  (t,) int64      frame of the take each t comes from
      attrs["semvol"]: stage "pvh", channel_names, cameras, voxel_size_m, grid_shape,
                       grid_size_m, axes, pvh config, semantic config, search box, sources

Channels: ``occupancy``, then the semantic channels of ``--semantic`` (``label`` for the dual
form, ``part:<group>`` per joint group for the parts form; docs/pvh.md).
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from semvol_cli.errors import CaptureError, ConfigError, NoSubjectError, ParameterError, StoreError
from semvol_cli.geometry.camera import held_camera
from semvol_cli.geometry.rig import Rig
from semvol_cli.imaging.joint_maps import keypoint_labels
from semvol_cli.imaging.mattes import dequantize_matte
from semvol_cli.io.capture import load_capture
from semvol_cli.io.codecs import array_options, create_unit_volume
from semvol_cli.io.schema import MattesMeta, check_same_rig
from semvol_cli.io.stores import (
    FINGERPRINT_KEY,
    Provenance,
    check_output_path,
    create_store,
    open_store,
    open_typed,
    recorded_path,
)
from semvol_cli.pipeline.pvh_people import PeopleExclusion
from semvol_cli.pipeline.selection import choose_views, parse_frames
from semvol_cli.profiling import stage
from semvol_cli.progress import Progress
from semvol_cli.resources import MemoryBudget
from semvol_cli.volume.grid import GridConfig, VoxelGrid
from semvol_cli.volume.locate import SearchBox, SubjectLocator
from semvol_cli.volume.pvh import Combine, Outside, PVHConfig
from semvol_cli.volume.semantic import (
    DEFAULT_SEMANTIC,
    DEFAULT_SEMANTIC_COMBINE,
    SemanticCombine,
    SemanticConfig,
    SemanticForm,
    SemanticPVHBuilder,
)

__all__ = ["AXES_NOTE", "BuildPVHRequest", "PVHStageResult", "PVHStoreConfig", "build_pvh_store", "check_pvh_size",
           "pvh_memory_bytes", "check_semantic_inputs", "read_grid", "run_build_pvh"]

log = logging.getLogger(__name__)

#: ``progress(description, total)`` -> a context manager giving ``advance(n)``

AXES_NOTE = ("volume axes (z, y, x); voxel [k, j, i] centre = origin + voxel_size_m * (i, j, k) "
             "in world (x, y, z) metres, Z up")

#: frames processed and written together (bounded memory: BLOCK x channels x grid floats)
BLOCK = 8
#: ... and at most this many bytes of volumes per block (many channels, fine grids)
BLOCK_BYTES = 1 << 27
#: cv2.remap takes maps of fewer than 32767 rows of 1024 voxels: the most voxels one lookup can hold
MAX_REMAP_VOXELS = 32766 * 1024
#: a frame's volumes, its mattes' lookups and the builder's work arrays: about this many copies of the volumes
_WORK_COPIES = 3


#: bytes per voxel of one frame's work besides its volumes: a camera's pixel map (2 float32) and its
#: homogeneous coordinates (3 float32)
_VOXEL_WORK_BYTES = 20


def pvh_memory_bytes(resolution: int, channels: int, cameras: int = 1, image_px: int = 0) -> int:
    """Estimated peak memory of ``build-pvh``: a frame's volumes (``channels x resolution³ x 4`` bytes, about
    :data:`_WORK_COPIES` copies at work) and per-voxel lookups, plus a block of :data:`BLOCK` frames of every
    camera's image planes (``image_px`` pixels each, one uint8 and one float32 plane per channel).

    Parameters
    ----------
    resolution : int
        Voxels along each edge.
    channels : int
        Volume channels (occupancy and the semantic ones).
    cameras : int
        Views combined.
    image_px : int
        Pixels of the largest image.
    """
    voxels = resolution ** 3
    return int(_WORK_COPIES * channels * voxels * 4 + _VOXEL_WORK_BYTES * voxels
               + BLOCK * cameras * image_px * (1 + 4 * channels))


def check_pvh_size(resolution: int, channels: int, *, cameras: int = 1, image_px: int = 0,
                   budget: MemoryBudget | None = None) -> None:
    """Refuse a grid that cannot be built: more voxels than one ``cv2.remap`` lookup holds, or a peak
    (:func:`pvh_memory_bytes`) beyond the memory budget (``--max-memory``; by default a share of the
    available memory, :class:`~semvol_cli.resources.MemoryBudget`).

    Raises
    ------
    ConfigError
        Naming ``--resolution``, the estimate and the largest value that fits.
    """
    voxels = resolution ** 3
    if voxels > MAX_REMAP_VOXELS:
        most = int(round(MAX_REMAP_VOXELS ** (1 / 3) - 0.5))
        raise ConfigError(f"--resolution {resolution}: {voxels:,} voxels per frame exceed the {MAX_REMAP_VOXELS:,} "
                          f"that OpenCV's remap takes at once; choose --resolution {most} or less")
    budget = budget or MemoryBudget.from_option()
    need = pvh_memory_bytes(resolution, channels, cameras, image_px)
    if budget.fits(need):
        return
    most = budget.largest(lambda r: pvh_memory_bytes(r, channels, cameras, image_px), 1, resolution)
    change = "use fewer views" if most is None else f"choose --resolution {most} or less"
    budget.refuse(need, what=f"--resolution {resolution}: a frame of {channels} channel(s) and {cameras} view(s)",
                  change=change)


@dataclass(frozen=True, kw_only=True)
class PVHStageResult:
    path: Path
    frames: int
    present: int
    cameras: tuple[str, ...]


def read_grid(group, t: int) -> VoxelGrid:
    """The voxel grid of entry ``t`` of a PVH (or result) store opened by :func:`~semvol_cli.io.stores.open_store`."""
    meta = group.meta
    return VoxelGrid(origin=np.asarray(group["origin"][t]), voxel_size=meta.voxel_size_m, shape=meta.grid_shape)


def _format_frames(frames: Sequence[int]) -> str:
    text = ", ".join(str(f) for f in frames[:5])
    return text + (f" and {len(frames) - 5} more" if len(frames) > 5 else "")


class _Labels:
    """The label images of the selected views and frames, from a ``labels`` store (at the frames' sizes,
    ``cameras``), at the sizes of the mattes they meet (``held``: the cameras scaled to them)."""

    def __init__(self, path: Path, cameras: Sequence, frames: Sequence[int], made_from: Provenance | None,
                 held: Sequence | None = None) -> None:
        self.group, meta = open_typed(path, "labels", made_from=made_from)
        names = list(meta.cameras)
        check_same_rig({c.name: tuple(c.size) for c in cameras}, meta, path=path, against="the calibration",
                       fix="run `semvol label` on this capture with those cameras")
        self.cameras, self.held = list(cameras), list(cameras if held is None else held)
        index = {int(f): t for t, f in enumerate(self.group["frame_index"][:])}
        absent = [int(f) for f in frames if int(f) not in index]
        if absent:
            raise StoreError(f"{path} has no labels for frame(s) {_format_frames(absent)} of the mattes; "
                             "run `semvol label` with the same --frames, or restrict --frames")
        self.path = path
        self.index = index
        self.cols = [names.index(c.name) for c in cameras]
        self.array = self.group["labels"]

    def read(self, frames: Sequence[int]) -> list[np.ndarray]:
        """Per camera, ``(len(frames), H, W)`` uint8 labels (padded to the store's largest frame); reduced
        (nearest label) to the held size of a camera whose mattes are held reduced, ``(len(frames), h, w)``."""
        blocks = _read_block(self.array, [self.index[int(f)] for f in frames], self.cols)
        for ci, (cam, held) in enumerate(zip(self.cameras, self.held, strict=True)):
            if held.size != cam.size:
                blocks[ci] = np.stack([cv2.resize(np.ascontiguousarray(b[:cam.height, :cam.width]), held.size,
                                                  interpolation=cv2.INTER_NEAREST) for b in blocks[ci]])
        return blocks

    def keypoints(self, frames: Sequence[int]) -> list[np.ndarray]:
        """Per camera, ``(len(frames), 26, 3)`` keypoints (pixels, confidence) of the labels."""
        return _read_block(self.group["keypoints"], [self.index[int(f)] for f in frames], self.cols)

    def relabel(self, frames: Sequence[int], mattes: Sequence[np.ndarray]) -> list[np.ndarray]:
        """Per camera, ``(len(frames), h, w)`` labels made again from the stored keypoints, gated by
        these mattes (:func:`~semvol_cli.imaging.joint_maps.keypoint_labels`): what a model trained on
        keypoint channels reads, whatever detector made the store. They are made at the mattes' held
        size (the keypoints' pixels scaled to it, and with them the belief width)."""
        kps = self.keypoints(frames)
        out = []
        for kp, m, cam, held in zip(kps, mattes, self.cameras, self.held, strict=True):
            kp = _scaled_keypoints(kp, cam, held)
            out.append(np.stack([keypoint_labels(kp[i], held.size,
                                                 matte=dequantize_matte(m[i, :held.height, :held.width]))[0]
                                 for i in range(len(frames))]))
        return out


def _scaled_keypoints(keypoints: np.ndarray, camera, held) -> np.ndarray:
    """``(..., 26, 3)`` keypoints (pixels of ``camera``'s frames, confidence) in the pixels of ``held`` (the same
    camera for its images resized; pixel centres: ``x' + 0.5 = s (x + 0.5)``)."""
    if held.size == camera.size:
        return keypoints
    out = np.array(keypoints, dtype=np.float64, copy=True)
    for axis, s in ((0, held.width / camera.width), (1, held.height / camera.height)):
        out[..., axis] = s * (out[..., axis] + 0.5) - 0.5
    return out


def _read_block(arr, positions: Sequence[int], cols: Sequence[int]) -> list[np.ndarray]:
    """One read per camera of ``arr[positions, col]`` (zarr decodes the chunks concurrently);
    basic slicing where the positions are evenly spaced, as zarr's integer-array selection is an
    order of magnitude slower."""
    steps = np.diff(positions)
    if len(positions) == 1 or (steps > 0).all() and (steps == steps[0]).all():
        sl = slice(positions[0], positions[-1] + 1, int(steps[0]) if len(steps) else 1)
        return [np.asarray(arr[sl, c]) for c in cols]
    return [np.stack([np.asarray(arr[p, c]) for p in positions]) for c in cols]


def _no_subject(mattes_path: Path, views: Sequence[str], n: int, foreground: float, grid_like: Path | None,
                box: SearchBox) -> str:
    """The message of a PVH without a subject in any frame, with its likely cause."""
    where = f"{mattes_path}: no subject in any of the {n} frame(s) seen by {', '.join(views)}"
    if grid_like is not None:
        return f"{where}: the --grid-like store {grid_like} has no subject in these frames; build it first"
    if foreground < 1e-3:
        return (f"{where}: their mattes are empty (under 0.1 % foreground); the clean plates may hold the subject "
                "or --threshold is too high: check the mattes (`semvol mattes`)")
    corners = ", ".join(f"{v:.2f}" for v in box.to_list())
    return (f"{where}: their silhouettes do not meet inside the search box ({corners}) m; check the calibration "
            "(`semvol inspect`) and --search-box")


@dataclass(frozen=True, kw_only=True)
class _MatteInput:
    """The mattes of the selected views and frames, from a ``mattes`` store."""

    path: Path
    meta: MattesMeta
    array: Any
    cols: list[int]
    frame_index: np.ndarray
    positions: list[int]
    cameras: list  # the calibration's cameras scaled to the mattes the store holds (its stored_sizes)
    full: list  # the calibration's cameras, at the frames' sizes
    exclude: PeopleExclusion | None = None

    @classmethod
    def open(cls, path: Path, rig: Rig, views: Sequence[str], frames: Sequence[int] | None,
             made_from: Provenance | None) -> _MatteInput:
        """Open and check the store: it holds ``views`` at the calibration's sizes, and ``frames``."""
        mattes, meta = open_typed(path, "mattes", made_from=made_from)
        m_cams = list(meta.cameras)
        sel = rig.subset(list(views))
        check_same_rig({c.name: tuple(c.size) for c in sel}, meta, path=path, against="the calibration",
                       fix="rerun `semvol mattes` on this capture with those cameras")
        m_frames = np.asarray(mattes["frame_index"][:])
        positions = list(range(len(m_frames))) if frames is None else list(frames)
        if positions and (min(positions) < 0 or max(positions) >= len(m_frames)):
            raise CaptureError(f"--frames selects beyond the {len(m_frames)} frames of {path}")
        held = [held_camera(c, meta.held_size(c.name)) for c in sel]
        return cls(path=path, meta=meta, array=mattes["matte"], cols=[m_cams.index(v) for v in views],
                   frame_index=m_frames, positions=positions, cameras=held, full=list(sel))

    def frames(self, positions: Sequence[int]) -> list[int]:
        """The take's frames at ``positions`` of the store."""
        return [int(self.frame_index[p]) for p in positions]

    def read(self, positions: Sequence[int]) -> list[np.ndarray]:
        """Per camera, ``(len(positions), H, W)`` uint8 mattes at the size the store holds (:attr:`cameras`';
        padded to its largest), the other people cleared when ``exclude`` says who they are."""
        blocks = _read_block(self.array, positions, self.cols)
        if self.exclude is not None:
            for block, cam in zip(blocks, self.cameras, strict=True):
                for bi, f in enumerate(self.frames(positions)):
                    block[bi, :cam.height, :cam.width] = self.exclude.apply(f, cam, block[bi, :cam.height, :cam.width])
        return blocks


def check_semantic_inputs(semantic: SemanticConfig, labels_path: Path | None, *, combine_given: bool = False) -> None:
    """A semantic form needs a labels store, and a labels store (or ``--semantic-combine``, when
    ``combine_given``) applies only to one."""
    if semantic.form is SemanticForm.NONE:
        if labels_path is not None:
            raise ConfigError(f"--labels {labels_path} needs --semantic parts or --semantic dual (the default is none)")
        if combine_given:
            raise ConfigError("--semantic-combine applies to the semantic channels; add --semantic parts or dual")
    elif labels_path is None:
        raise ConfigError(f"--semantic {semantic.form.value} needs --labels labels.zarr (from `semvol label`)")


def _like_origins(grid_like: Path, grid_config: GridConfig, mattes: _MatteInput,
                  made_from: Provenance | None) -> dict[int, np.ndarray | None]:
    """Per frame of ``mattes``, the grid origin of the ``grid_like`` PVH store (None without a subject)."""
    like, lb = open_typed(grid_like, "pvh", made_from=made_from)
    if lb.grid_shape != tuple(grid_config.shape) or abs(lb.voxel_size_m - grid_config.voxel_size) > 1e-9:
        raise StoreError(f"{grid_like}: its grid ({lb.grid_size_m} m, {list(lb.grid_shape)}) differs "
                         "from --size/--resolution; give the same grid options")
    lf = {int(f): i for i, f in enumerate(like["frame_index"][:])}
    lorig, lpres = like["origin"][:], like["present"][:]
    like_origin = {}
    for f in mattes.frames(mattes.positions):
        if f not in lf:
            raise StoreError(f"{grid_like} has no frame {f}; build it for the same --frames")
        like_origin[f] = lorig[lf[f]] if lpres[lf[f]] else None
    return like_origin


@dataclass(frozen=True, kw_only=True)
class _Framing:
    """Where each frame's grid goes: the ``grid_like`` store's origins, else the subject locator's centre."""

    grid_config: GridConfig
    like_origin: dict[int, np.ndarray | None] | None
    locator: SubjectLocator | None

    def grid(self, frame: int, images: Sequence[np.ndarray]) -> VoxelGrid | None:
        """The grid of ``frame`` seen in ``images`` (one matte per view), None without a subject."""
        if self.like_origin is not None:
            o = self.like_origin[frame]
            return None if o is None else VoxelGrid(origin=o, voxel_size=self.grid_config.voxel_size,
                                                    shape=self.grid_config.shape)
        centre = self.locator.locate(images)  # type: ignore[union-attr]
        return None if centre is None else self.grid_config.grid_at(centre)


def _pvh_attrs(*, builder: SemanticPVHBuilder, views: Sequence[str], grid_config: GridConfig, pvh_config: PVHConfig,
               semantic: SemanticConfig, labels_path: Path | None, labels_from_keypoints: bool, box: SearchBox,
               grid_like: Path | None, mattes: _MatteInput, capture_path: str,
               made_from: Provenance | None) -> dict:
    """The ``semvol`` block of the PVH store."""
    return {
        "channel_names": builder.channel_names,
        "cameras": list(views),
        "voxel_size_m": grid_config.voxel_size,
        "grid_size_m": grid_config.size_m,
        "grid_shape": list(grid_config.shape),
        "axes": AXES_NOTE,
        "pvh": pvh_config.to_dict(),
        "semantic": semantic.to_dict() | {"labels": recorded_path(labels_path)}
                    | ({"labels_from": "keypoints"} if labels_from_keypoints else {}),
        "grid": grid_config.to_dict(),
        "search_box_m": box.to_list(),
        "centre": "grid_like" if grid_like else "coarse-hull centroid",
        "grid_like": str(grid_like) if grid_like else None,
        "mattes": recorded_path(mattes.path),
        "capture": recorded_path(capture_path),
        FINGERPRINT_KEY: made_from.fingerprint if made_from is not None else mattes.meta.capture_fingerprint,
    }


@dataclass(kw_only=True)
class _Filled:
    """What the frames gave: grid origins, subject flags, and the most foreground seen while none had one."""

    origin: np.ndarray
    present: np.ndarray
    count: int = 0
    foreground: float = 0.0  # the largest fraction of foreground pixels in any view, while no frame has a subject


def _block_labels(labels: _Labels | None, frames: Sequence[int], mattes: list[np.ndarray],
                  from_keypoints: bool) -> list[np.ndarray] | None:
    """The label images of a block of frames at the mattes' held sizes: read, made again from the
    keypoints, or none."""
    if labels is None:
        return None
    if from_keypoints:
        return labels.relabel(frames, mattes)
    return labels.read(frames)


def _fill_pvh(pv, mattes: _MatteInput, *, builder: SemanticPVHBuilder, framing: _Framing, labels: _Labels | None,
              labels_from_keypoints: bool, views: Sequence[str], advance: Callable[[int], None] | None) -> _Filled:
    """Build the volumes of every selected frame, a block of frames at a time, into the array ``pv``."""
    positions, sel = mattes.positions, mattes.cameras
    n, nch, res = len(positions), len(builder.channel_names), framing.grid_config.resolution
    filled = _Filled(origin=np.full((n, 3), np.nan), present=np.zeros(n, dtype=bool))
    step = max(1, min(BLOCK, BLOCK_BYTES // (nch * res**3 * 4)))
    for b0 in range(0, n, step):
        block_pos = positions[b0:b0 + step]
        vols = np.zeros((len(block_pos), nch, res, res, res), dtype=np.float32)
        with stage("read stores"):
            raw = mattes.read(block_pos)
        block_frames = mattes.frames(block_pos)
        with stage("detector/labels"):
            raw_labels = _block_labels(labels, block_frames, raw, labels_from_keypoints)
        for bi, f in enumerate(block_frames):
            images = [raw[ci][bi, :cam.height, :cam.width] for ci, cam in enumerate(sel)]
            if not filled.count:  # what the views see, for the message when no frame has a subject
                filled.foreground = max(filled.foreground, max(float(np.mean(im > 127)) for im in images))
            with stage("pvh"):
                grid = framing.grid(f, images)
            if grid is None:
                log.warning("frame %d: no subject in view of %s; flagged, volume left empty", f, ", ".join(views))
                continue
            labs = None if raw_labels is None else [
                raw_labels[ci][bi, :cam.height, :cam.width] for ci, cam in enumerate(sel)]
            with stage("pvh"):
                vols[bi] = builder.build(grid, images, labs)
            filled.origin[b0 + bi] = grid.origin
            filled.present[b0 + bi] = True
            filled.count += 1
        with stage("write"):
            pv[b0:b0 + len(block_pos)] = vols
        if advance:
            advance(len(block_pos))
    return filled


def _write_pvh(g, mattes: _MatteInput, *, builder: SemanticPVHBuilder, framing: _Framing, labels: _Labels | None,
               labels_from_keypoints: bool, views: Sequence[str], advance: Callable[[int], None] | None,
               no_subject: Callable[[float], str]) -> int:
    """Create the arrays of the open PVH store ``g`` and fill them; returns the frames with a subject.

    Raises
    ------
    NoSubjectError
        When no frame has a subject (``no_subject(foreground)`` says why).
    """
    n, nch, res = len(mattes.positions), len(builder.channel_names), framing.grid_config.resolution
    # one chunk file per frame, its channels together: what infer and the pair stores read (a frame
    # at a time), 11 times fewer files for the semantic PVH than one per channel
    pv = create_unit_volume(g, "pvh", shape=(n, nch, res, res, res), chunks=(1, nch, res, res, res),
                            dimension_names=("t", "c", "z", "y", "x"))
    origin = g.create_array("origin", shape=(n, 3), chunks=(max(n, 1), 3), dtype="float64",
                            fill_value=float("nan"), dimension_names=("t", "xyz"), **array_options())
    present = g.create_array("present", shape=(n,), chunks=(max(n, 1),), dtype="bool",
                             fill_value=False, dimension_names=("t",), **array_options())
    findex = g.create_array("frame_index", shape=(n,), chunks=(max(n, 1),), dtype="int64",
                            fill_value=-1, dimension_names=("t",), **array_options())
    filled = _fill_pvh(pv, mattes, builder=builder, framing=framing, labels=labels,
                       labels_from_keypoints=labels_from_keypoints, views=views, advance=advance)
    if n and not filled.count:
        raise NoSubjectError(no_subject(filled.foreground))
    origin[:] = filled.origin
    present[:] = filled.present
    findex[:] = mattes.frame_index[mattes.positions] if n else np.zeros(0, dtype=np.int64)
    return filled.count


@dataclass(frozen=True, kw_only=True)
class PVHStoreConfig:
    """What a PVH store is built of: the views, the frames, the grid and the channels.

    Parameters
    ----------
    views : sequence of str
        Names of the cameras to combine (at least one, each once); kept as a tuple.
    grid_config, pvh_config
        Cube size/resolution and combination options.
    frames : sequence of int, optional
        Positions in the mattes store (all by default); kept as a tuple.
    search_box : SearchBox, optional
        Where to look for the subject (around the rig by default).
    grid_like : Path, optional
        Another PVH store whose per-frame grids are reused (e.g. an 8-view target for a 2-view
        input), instead of locating the subject from these views.
    labels_path : Path, optional
        A ``labels`` store (`semvol label`) of the same capture covering the cameras and frames;
        needed by the semantic forms, and only by them.
    semantic : SemanticConfig
        Semantic channels (none by default).
    labels_from_keypoints : bool
        Make each view's labels again from the labels store's keypoints and the mattes
        (:meth:`_Labels.relabel`) instead of reading its label images: the channels of a model
        trained on streamed samples (``semvol train --stream``), the same for every detector.
    exclude : PeopleExclusion, optional
        Other people to clear from every matte first (:mod:`~semvol_cli.pipeline.pvh_people`): the PVH
        of the subject alone; recorded as ``people_mask``. Mattes whose store records the same
        ``people_mask`` (``write_mattes_store(exclude=)``) are cleared already and used as they are.

    Raises
    ------
    ParameterError
        No view or a view given twice, a frame position that is not a whole number, a semantic form
        without ``labels_path`` (or ``labels_path`` without one), ``labels_from_keypoints`` without it.
    """

    views: Sequence[str]
    grid_config: GridConfig = GridConfig()
    pvh_config: PVHConfig = PVHConfig()
    frames: Sequence[int] | None = None
    search_box: SearchBox | None = None
    grid_like: Path | None = None
    labels_path: Path | None = None
    semantic: SemanticConfig = SemanticConfig()
    labels_from_keypoints: bool = False
    exclude: PeopleExclusion | None = None

    def __post_init__(self) -> None:
        views = tuple(self.views)
        if not views or not all(isinstance(v, str) for v in views):
            raise ParameterError(f"views={list(views)}: give the names of the cameras to combine", "views")
        if len(set(views)) < len(views):
            raise ParameterError(f"views={list(views)}: give each camera once", "views")
        object.__setattr__(self, "views", views)
        if self.frames is not None:
            if not all(isinstance(f, (int, np.integer)) and not isinstance(f, bool) for f in self.frames):
                raise ParameterError("frames=...: give positions in the mattes store as whole numbers", "frames")
            object.__setattr__(self, "frames", tuple(int(f) for f in self.frames))
        semantic = self.semantic.form is not SemanticForm.NONE
        if semantic and self.labels_path is None:
            raise ParameterError(f"semantic form {self.semantic.form.value!r} needs labels_path=LABELS (a labels "
                                 "store from `semvol label`)", "labels_path")
        if not semantic and self.labels_path is not None:
            raise ParameterError(f"labels_path={self.labels_path} is read by a semantic form only; give "
                                 "semantic=SemanticConfig(form='parts' or 'dual') or no labels", "labels_path")
        if self.labels_from_keypoints and self.labels_path is None:
            raise ParameterError("labels_from_keypoints=True needs labels_path=LABELS", "labels_from_keypoints")


def build_pvh_store(rig: Rig, mattes_path: Path, out: Path, config: PVHStoreConfig, *, overwrite: bool = False,
                    advance: Callable[[int], None] | None = None, capture_path: str = "",
                    made_from: Provenance | None = None, budget: MemoryBudget | None = None) -> PVHStageResult:
    """Build the PVH of the selected views for the selected frames and write a store.

    Parameters
    ----------
    rig : Rig
        Calibration of the capture (all cameras; the views are picked from it).
    mattes_path : Path
        A ``mattes`` store of the same capture.
    out : Path
        The PVH store to write.
    config : PVHStoreConfig
        The views, frames, grid and channels.
    overwrite : bool
        Replace an existing PVH store at ``out``.
    advance : callable, optional
        Called with the number of frames done, block by block.
    capture_path : str
        The capture folder, recorded in the store.
    made_from : Provenance, optional
        The capture of ``rig``: the mattes, labels and ``grid_like`` stores must come from it
        (:func:`~semvol_cli.io.stores.check_provenance`). The PVH store records its fingerprint, else
        the mattes store's.
    budget : MemoryBudget, optional
        The memory the run may take (default: a share of the available memory); a larger estimate
        (:func:`pvh_memory_bytes`) is refused before any frame is built.
    """
    views, grid = list(config.views), config.grid_config
    mattes = _MatteInput.open(mattes_path, rig, views, config.frames, made_from)
    if config.exclude is not None and mattes.meta.get("people_mask") != config.exclude.describe():
        mattes = dataclasses.replace(mattes, exclude=config.exclude)  # not cleared of them when they were made
    like_origin = None if config.grid_like is None else _like_origins(config.grid_like, grid, mattes, made_from)
    labels = None
    if config.semantic.form is not SemanticForm.NONE:
        labels = _Labels(Path(config.labels_path), mattes.full, mattes.frames(mattes.positions), made_from,
                         held=mattes.cameras)
    builder = SemanticPVHBuilder(mattes.cameras, config.pvh_config, config.semantic)
    check_pvh_size(grid.resolution, len(builder.channel_names), cameras=len(mattes.cameras),
                   image_px=max(int(c.size[0]) * int(c.size[1]) for c in mattes.cameras), budget=budget)
    box = config.search_box or SearchBox.around_rig(rig)
    locator = SubjectLocator(mattes.cameras, box, config=config.pvh_config) if like_origin is None else None
    framing = _Framing(grid_config=grid, like_origin=like_origin, locator=locator)
    attrs = _pvh_attrs(builder=builder, views=views, grid_config=grid, pvh_config=config.pvh_config,
                       semantic=config.semantic, labels_path=config.labels_path,
                       labels_from_keypoints=config.labels_from_keypoints, box=box, grid_like=config.grid_like,
                       mattes=mattes, capture_path=capture_path, made_from=made_from)
    if config.exclude is not None:
        attrs["people_mask"] = config.exclude.describe()
    n = len(mattes.positions)
    with create_store(out, stage="pvh", overwrite=overwrite, attrs=attrs) as g:
        present_count = _write_pvh(
            g, mattes, builder=builder, framing=framing, labels=labels,
            labels_from_keypoints=config.labels_from_keypoints, views=views, advance=advance,
            no_subject=lambda foreground: _no_subject(mattes_path, views, n, foreground, config.grid_like, box))
    log.info("read %s (%d frames, views %s)%s; wrote %s (%d frames, %d with a subject, %d^3 voxels of %.1f mm, "
             "channels %s)", mattes_path, n, ", ".join(views), f" and {config.labels_path}" if labels else "", out,
             n, present_count, grid.resolution, grid.voxel_size * 1000, ", ".join(builder.channel_names))
    return PVHStageResult(path=Path(out), frames=n, present=present_count, cameras=tuple(views))


def _parse_pvh_options(combine: str, outside: str, semantic: str | None,
                       semantic_combine: str | None) -> tuple[PVHConfig, SemanticConfig]:
    """``--combine``/``--outside`` and ``--semantic``/``--semantic-combine`` (defaults where not given)."""
    try:
        pvh_cfg = PVHConfig(combine=Combine(combine), outside=Outside(outside))
    except ValueError as exc:
        raise ConfigError(f"{exc}; --combine takes product|paper, --outside empty|ignore") from None
    choices = {"--semantic": (semantic, SemanticForm, DEFAULT_SEMANTIC),
               "--semantic-combine": (semantic_combine, SemanticCombine, DEFAULT_SEMANTIC_COMBINE)}
    picked = {}
    for flag, (value, kind, default) in choices.items():
        try:
            picked[flag] = kind(value or default)
        except ValueError:
            raise ConfigError(f"{flag} {value!r}: choose {'|'.join(k.value for k in kind)}") from None
    return pvh_cfg, SemanticConfig(form=picked["--semantic"], combine=picked["--semantic-combine"])


@dataclass(frozen=True, kw_only=True)
class BuildPVHRequest:
    """A checked ``semvol build-pvh`` request.

    The views (``cams``, ``start_view``, ``views``), ``frames`` and ``search_box`` stay the option
    text: :func:`run_build_pvh` resolves them against the capture and the mattes store.
    """

    capture: Path
    mattes: Path
    output: Path
    calibration: Path | None
    grid_config: GridConfig
    pvh_config: PVHConfig
    semantic: SemanticConfig
    labels: Path | None
    grid_like: Path | None
    cams: int | None
    start_view: str | None
    views: str | None
    frames: str | None
    search_box: str | None
    overwrite: bool
    budget: MemoryBudget
    exclude: PeopleExclusion | None = None

    @classmethod
    def from_options(cls, *, capture: Path, mattes: Path, output: Path, cams: int | None, start_view: str | None,
                     views: str | None, size: float, resolution: int, combine: str, outside: str,
                     frames: str | None, search_box: str | None, grid_like: Path | None, labels: Path | None,
                     semantic: str | None, semantic_combine: str | None, calibration: Path | None,
                     overwrite: bool, max_memory: float | None = None, subject_joints: Path | None = None,
                     other_joints: Sequence[Path] = ()) -> BuildPVHRequest:
        """Parse and check the option values (the output path first; each error names its flag)."""
        check_output_path(output, overwrite=overwrite, folder=True, replaces="store:pvh",
                          inputs=[p for p in (mattes, grid_like, capture) if p is not None])
        pvh_cfg, sem_cfg = _parse_pvh_options(combine, outside, semantic, semantic_combine)
        check_semantic_inputs(sem_cfg, labels, combine_given=semantic_combine is not None)
        exclude = PeopleExclusion.from_options(subject_joints, other_joints)
        return cls(exclude=exclude, capture=capture, mattes=mattes, output=output, calibration=calibration,
                   grid_config=GridConfig(size_m=size, resolution=resolution), pvh_config=pvh_cfg, semantic=sem_cfg,
                   labels=labels, grid_like=grid_like, cams=cams, start_view=start_view, views=views, frames=frames,
                   search_box=search_box, overwrite=overwrite, budget=MemoryBudget.from_option(max_memory))


def run_build_pvh(request: BuildPVHRequest, *, progress: Progress) -> PVHStageResult:
    """Read the capture's calibration, pick the views and frames, and build the PVH store."""
    m = open_store(request.mattes, stage="mattes")
    with load_capture(request.capture, calibration=request.calibration, frames=slice(0, None)) as cap:
        rig, provenance, frame_count = cap.rig, cap.provenance, cap.frame_count
    chosen = choose_views(rig, request.cams, request.start_view, request.views) or list(rig.names)
    positions = parse_frames(request.frames, m["frame_index"].shape[0])
    if request.exclude is not None:  # the people's CSVs of this take, a row for every frame to carve
        taken = np.asarray(m["frame_index"][:])[list(positions)]
        request.exclude.check_frames(taken.tolist(), take=request.capture, frame_count=frame_count)
    box = SearchBox.parse(request.search_box) if request.search_box else None
    with progress("build-pvh", len(positions)) as advance:
        config = PVHStoreConfig(views=chosen, grid_config=request.grid_config, pvh_config=request.pvh_config,
                                frames=positions, search_box=box, grid_like=request.grid_like,
                                labels_path=request.labels, semantic=request.semantic, exclude=request.exclude)
        return build_pvh_store(rig, request.mattes, request.output, config, overwrite=request.overwrite,
                               advance=advance, capture_path=str(request.capture), made_from=provenance,
                               budget=request.budget)
