"""What ``semvol evaluate`` reads beside a result store: its ground truth and its volumes.

* :func:`find_truth` -- the capture a result store was made from (recorded or given) and its true
  joints on the store's frames (``joints3d.csv``, CONTRACT §3), plus the true occupancy when the
  capture is synthetic;
* :class:`Volumes` -- per-frame volumes of a pvh / result / occupancy store, by take frame;
* :func:`build_pvhs` -- the all-camera reference PVH and the input-camera PVH on a result's own
  per-frame grids (mattes first), when they are not given.

Errors name the store and the fix (``--truth``, ``--reference``); :mod:`semvol_cli.evaluation.evaluate`
turns these into metrics.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from semvol_cli.errors import CalibrationError, CaptureError, FrameReadError, StoreError, frame_list
from semvol_cli.evaluation.evaluate_report import Progress
from semvol_cli.imaging.mattes import MatteConfig
from semvol_cli.io.capture import CAPTURE_TOML, load_capture, read_capture_meta
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.schema import ResultMeta
from semvol_cli.io.stores import create_store, open_store, open_typed, semvol_attrs
from semvol_cli.metrics.volume import to_probability
from semvol_cli.pipeline.mattes import write_mattes_store
from semvol_cli.pipeline.pvh import PVHStoreConfig, build_pvh_store
from semvol_cli.volume.grid import GridConfig, VoxelGrid
from semvol_cli.volume.pvh import PVHConfig

__all__ = ["Truth", "Volumes", "build_pvhs", "check_same_grids", "find_truth", "grid_like_store",
           "load_capture_or_skip", "recorded_capture"]

log = logging.getLogger(__name__)


@dataclass(frozen=True, kw_only=True)
class Truth:
    capture: Path
    source: str  # "recorded" or "given"
    joints_csv: Path
    joints: np.ndarray  # (t, 26, 3) aligned with the store's frames
    occupancy: Path | None
    sequence: str


def recorded_capture(store: Path, block: ResultMeta) -> Path | None:
    if block.capture:
        return Path(block.capture)
    src = block.source_pvh
    if src and Path(src).exists():
        try:
            cap = open_typed(Path(src), "pvh")[1].capture
        except StoreError:
            return None
        return Path(cap) if cap else None
    return None


def find_truth(store: Path, block: ResultMeta, frames: np.ndarray, given: Path | None) -> Truth:
    if given is not None:
        capture, source = Path(given), "given"
        if not capture.is_dir():
            raise CaptureError(f"--truth {capture}: no such capture folder; give the capture {store} was made from")
    else:
        capture, source = recorded_capture(store, block), "recorded"
        if capture is None:
            raise CaptureError(f"{store} records no capture folder; pass --truth CAPTURE_DIR (the capture it was "
                               "made from)")
        if not capture.is_dir():
            raise CaptureError(f"{store} was made from {capture}, which does not exist here; pass --truth "
                               "CAPTURE_DIR")
    csv = capture / "joints3d.csv"
    if not csv.is_file():
        raise CaptureError(f"{capture} has no joints3d.csv (ground-truth joints, CONTRACT §3); evaluate needs a "
                           "capture with ground truth, e.g. from `semvol synth capture`; for a take without it, "
                           "use `semvol evaluate-2d` with its 2D detections")
    gt_frames, gt = read_joints_csv(csv)
    lookup = {int(f): i for i, f in enumerate(gt_frames)}
    missing = np.array([int(f) for f in frames if int(f) not in lookup])
    if missing.size:
        raise CaptureError(f"{csv} has no row for frame(s) {frame_list(missing)} of {store}; pass --truth with "
                           "the capture the store was made from")
    joints = gt[[lookup[int(f)] for f in frames]] if len(frames) else np.zeros((0, 26, 3))
    occ = capture / "ground_truth" / "occupancy.zarr"
    meta = read_capture_meta(capture / CAPTURE_TOML)
    return Truth(capture=capture, source=source, joints_csv=csv, joints=joints,
                  occupancy=occ if occ.exists() else None, sequence=meta.sequence or capture.name)


class Volumes:
    """Per-frame volumes of a pvh/result/occupancy store, looked up by take frame."""

    def __init__(self, path: Path, stage: str, array: str) -> None:
        self.path = path
        self.group = open_store(path, stage=stage)
        self.block = semvol_attrs(self.group)
        self.array = self.group[array]
        self.origin = np.asarray(self.group["origin"][:])
        self.present = np.asarray(self.group["present"][:]).astype(bool)
        self.frames = np.asarray(self.group["frame_index"][:])
        self.index = {int(f): i for i, f in enumerate(self.frames)}
        self.voxel_size = float(self.block["voxel_size_m"])
        self.shape = tuple(int(s) for s in self.block["grid_shape"])

    def require(self, frames: np.ndarray, store: Path, fix: str) -> None:
        missing = np.array([int(f) for f in frames if int(f) not in self.index])
        if missing.size:
            raise StoreError(f"{self.path} has no frame(s) {frame_list(missing)} of {store}; {fix}")

    def grid(self, frame: int):
        i = self.index[int(frame)]
        if not self.present[i]:
            return None
        return VoxelGrid(origin=self.origin[i], voxel_size=self.voxel_size, shape=self.shape)

    def read(self, frame: int) -> np.ndarray:
        """Channel 0 of the frame as probability, ``(Z, Y, X)`` float32."""
        v = np.asarray(self.array[self.index[int(frame)]])
        return to_probability(v[0] if v.ndim == 4 else v)


def check_same_grids(vol: Volumes, result: Volumes, store: Path, option: str) -> None:
    if vol.shape != result.shape or abs(vol.voxel_size - result.voxel_size) > 1e-9:
        raise StoreError(f"{vol.path}: its grid ({vol.shape}, {vol.voxel_size * 1000:.1f} mm voxels) is not that of "
                         f"{store} ({result.shape}, {result.voxel_size * 1000:.1f} mm); {option}")
    for f in result.frames:
        i, j = vol.index[int(f)], result.index[int(f)]
        if result.present[j] and vol.present[i] and not np.allclose(vol.origin[i], result.origin[j], atol=1e-6):
            raise StoreError(f"{vol.path}: frame {int(f)} is on another grid than in {store} (origin "
                             f"{np.round(vol.origin[i], 4).tolist()} vs {np.round(result.origin[j], 4).tolist()}); "
                             f"{option}")


def load_capture_or_skip(capture: Path, required: bool, what: str):
    try:
        return load_capture(capture)
    except (CaptureError, CalibrationError, FrameReadError) as exc:
        if required:
            raise
        log.warning("%s: the capture cannot be loaded, so %s: skipped (%s)", capture, what, str(exc).splitlines()[0])
        return None


def grid_like_store(result: Volumes, path: Path) -> Path:
    """A bare ``pvh`` store holding only the result's per-frame grids (for ``grid_like``)."""
    n = len(result.frames)
    attrs = {"voxel_size_m": result.voxel_size, "grid_shape": list(result.shape),
             "grid_size_m": result.block.get("grid_size_m", result.voxel_size * result.shape[0]),
             "note": "per-frame grids of a result store, for semvol evaluate"}
    with create_store(path, stage="pvh", overwrite=True, attrs=attrs) as g:
        for name, data, dims in (("origin", result.origin, ("t", "xyz")), ("present", result.present, ("t",)),
                                 ("frame_index", result.frames, ("t",))):
            g.create_array(name, shape=data.shape, chunks=data.shape if n else (1,) * data.ndim, dtype=data.dtype,
                           dimension_names=dims)[:] = data
    return path


def build_pvhs(cap, result: Volumes, work: Path, reference_out: Path | None, input_out: Path | None,
                progress: Progress) -> None:
    """Mattes of the result's frames, then the all-camera reference and/or the input-camera PVH."""
    frames = [int(f) for f in result.frames]
    if not frames:
        return
    lo, hi = min(frames), max(frames)
    if hi >= cap.frame_count:
        raise CaptureError(f"{cap.root} has {cap.frame_count} frames but {result.path} holds frame {hi}; pass "
                           "--truth with the capture the store was made from")
    steps = np.diff(frames)
    span = range(lo, hi + 1, int(steps[0])) if len(steps) and (steps == steps[0]).all() and steps[0] > 0 \
        else range(lo, hi + 1)
    positions = [span.index(f) for f in frames]
    block = result.block
    grid = GridConfig(size_m=float(block.get("grid_size_m", result.voxel_size * result.shape[0])),
                      resolution=int(result.shape[0]))
    pvh_cfg = PVHConfig.from_dict(block["pvh"]) if block.get("pvh") else PVHConfig()
    rig = cap.rig
    views: dict[str, list[str]] = {}
    if reference_out is not None:
        views["reference"] = list(rig.names)
    if input_out is not None:
        cams = [c for c in block.get("cameras", []) if c in rig.names]
        if cams:
            views["input"] = cams
        else:
            log.warning("%s: its cameras %s are not in %s; the input PVH is not rebuilt", result.path,
                        block.get("cameras"), cap.calibration)
    if not views:
        return
    needed = [c for c in rig.names if any(c in v for v in views.values())]
    mattes = work / "mattes.zarr"
    with progress("mattes", len(span)) as advance:
        write_mattes_store(cap, mattes, config=MatteConfig(), cameras=needed, frames=span, overwrite=True,
                           advance=advance)
    like = grid_like_store(result, work / "grids.zarr")
    for key, out in (("reference", reference_out), ("input", input_out)):
        if out is None or key not in views:
            continue
        with progress(f"{key} PVH ({len(views[key])} views)", len(positions)) as advance:
            config = PVHStoreConfig(views=views[key], grid_config=grid, pvh_config=pvh_cfg, frames=positions,
                                    grid_like=like)
            build_pvh_store(rig, mattes, out, config, overwrite=True, advance=advance, capture_path=str(cap.root))
