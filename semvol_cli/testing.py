"""Helpers for semvol's own tests and for users testing code built on semvol (as ``zarr.testing``).

Nothing here is imported by the tool itself.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.cli import app
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.skeleton_fit import SKELETON_NAMES, SkeletonMotion, fit_skeleton, forward_kinematics
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.keypoints import write_openpose_json
from semvol_cli.io.stores import create_store, open_store, record_manifest, semvol_attrs
from semvol_cli.joints import N_JOINTS
from semvol_cli.metrics.volume import resample_volume
from semvol_cli.synth.body import BodyModel
from semvol_cli.synth.config import DEFAULT_MOTION
from semvol_cli.volume.grid import GridConfig, VoxelGrid
from semvol_cli.volume.pvh import PVHConfig

__all__ = ["articulated_joints", "camera_ring", "edited_store", "one_line_error", "result_store_from_truth",
           "run_cli", "truth_joints", "truth_volumes", "write_dlc_csv", "write_openpose_take", "write_volume_store"]


def run_cli(*args: object):
    """Invoke the ``semvol`` CLI in-process (``typer.testing.CliRunner``); arguments are str()-ed."""
    from typer.testing import CliRunner


    return CliRunner().invoke(app, [str(a) for a in args])


@contextmanager
def edited_store(path: Path) -> Iterator[Any]:
    """Open a finished store for writing; when the block ends, record its manifest again
    (:func:`~semvol_cli.io.stores.record_manifest`): writing fill values deletes chunk files, which
    ``open_store`` would otherwise take for a partial copy."""
    import zarr

    yield zarr.open_group(str(path), mode="r+")
    record_manifest(Path(path))


def one_line_error(result) -> str:
    """Assert that a CLI result is a domain error (exit 1, one ``error:`` line, no traceback).

    Returns the whole output with white space folded, for ``in`` checks of the message.
    """
    assert result.exit_code == 1, (result.exit_code, result.output)
    lines = [ln for ln in result.output.splitlines() if ln.strip().startswith("error:")]
    assert len(lines) == 1, result.output
    assert "Traceback" not in result.output
    return " ".join(result.output.split())


def camera_ring(n: int, size: tuple[int, int] = (320, 240), radius: float = 4.0,
                distortion=(-0.15, 0.05, 0.001, -0.001, 0.0)) -> list[Camera]:
    """``n`` cameras ``cam_01``... on a ring of ``radius`` m at 1.6 m height, looking at (0, 0, 1).

    Focal length 260 px, principal point at the image centre, the given OpenCV distortion.
    """
    cams = []
    w, h = size
    for k in range(n):
        a = 2 * np.pi * k / n
        eye = np.array([radius * np.cos(a), radius * np.sin(a), 1.6])
        f = np.array([0.0, 0.0, 1.0]) - eye
        f /= np.linalg.norm(f)
        r = np.cross(f, [0.0, 0.0, 1.0])
        r /= np.linalg.norm(r)
        rot = np.stack([r, np.cross(f, r), f])
        k_mat = np.array([[260.0, 0, w / 2 - 0.5], [0, 260.0, h / 2 - 0.5], [0, 0, 1]])
        cams.append(Camera(name=f"cam_{k + 1:02d}", size=size, matrix=k_mat,
                           distortions=np.array(distortion), rotation=rot, translation=-rot @ eye))
    return cams


def truth_joints(capture: Path, frames: Sequence[int]) -> np.ndarray:
    """The true joints of ``frames`` from ``capture/joints3d.csv``, ``(T, 26, 3)`` in metres."""
    csv_frames, joints = read_joints_csv(Path(capture) / "joints3d.csv")
    row = {int(f): i for i, f in enumerate(csv_frames)}
    return joints[[row[int(f)] for f in frames]]


def truth_volumes(capture: Path, frames: Sequence[int], *, resolution: int = 24, size_m: float = 2.2,
                  shift: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A capture's true occupancy resampled onto per-frame result grids.

    Each frame's grid is a ``size_m`` cube of ``resolution``³ voxels centred on the centre of the
    truth's own grid plus ``shift`` metres on every axis (a shift moves it off the truth's lattice).

    Returns
    -------
    volume : (T, 1, R, R, R) float32 ndarray
        Occupancy probability, trilinearly resampled from ``ground_truth/occupancy.zarr``.
    origin : (T, 3) float64 ndarray
        Grid origins in metres.
    """
    occ = open_store(Path(capture) / "ground_truth" / "occupancy.zarr", stage="occupancy")
    b = semvol_attrs(occ)
    cfg = GridConfig(size_m=size_m, resolution=resolution)
    vols, origins = [], []
    for f in frames:
        src = VoxelGrid(origin=occ["origin"][f], voxel_size=b["voxel_size_m"], shape=tuple(b["grid_shape"]))
        g = cfg.grid_at(src.centre + shift)
        origins.append(g.origin)
        vols.append(resample_volume(occ["occupancy"][f], src, g))
    return np.stack(vols)[:, None], np.stack(origins)


def write_volume_store(path: Path, stage: str, volume: np.ndarray, origin: np.ndarray, frames: Sequence[int], *,
                       joints: tuple[np.ndarray, np.ndarray] | None = None, present: Sequence[bool] | None = None,
                       capture: Path | None = None, size_m: float = 2.2, attrs: dict[str, Any] | None = None) -> Path:
    """A ``result`` (or ``pvh``) store holding the given arrays, as `semvol infer` (`build-pvh`) lays it out.

    Parameters
    ----------
    path : Path
    stage : str
        ``"result"`` (array ``volume``, plus ``joints`` and ``joints_raw``) or ``"pvh"`` (array ``pvh``).
    volume : (T, C, R, R, R) ndarray
        Stored as float32.
    origin : (T, 3) ndarray
        Grid origins in metres.
    frames : sequence of int
        ``frame_index``.
    joints : pair of (T, 26, 3) ndarray
        ``joints`` and ``joints_raw`` (result stores only).
    present : sequence of bool, optional
        Default: every frame.
    capture : Path, optional
        Recorded as the ``capture`` attribute.
    size_m : float
        Side of the grid cubes in metres.
    attrs : dict, optional
        Replace or add attributes of the ``semvol`` block (defaults: one ``occupancy`` channel,
        cameras ``cam_01`` and ``cam_02``, default PVH options).
    """
    n, res = len(frames), volume.shape[-1]
    block = {"channel_names": ["occupancy"], "voxel_size_m": size_m / res, "grid_size_m": size_m,
             "grid_shape": [res] * 3, "cameras": ["cam_01", "cam_02"], "pvh": PVHConfig().to_dict(),
             "capture": None if capture is None else str(capture)} | (attrs or {})
    present = np.ones(n, bool) if present is None else np.asarray(present)
    arrays = {"origin": origin, "present": present, "frame_index": np.asarray(frames, np.int64)}
    if stage == "result":
        arrays |= {"joints": joints[0], "joints_raw": joints[1]}
    with create_store(path, stage=stage, overwrite=True, attrs=block) as g:
        name = "volume" if stage == "result" else "pvh"
        g.create_array(name, shape=volume.shape, chunks=(1, 1) + volume.shape[2:], dtype="float32")[:] = volume
        for k, v in arrays.items():
            g.create_array(k, shape=v.shape, chunks=v.shape, dtype=v.dtype)[:] = v
    return path


def result_store_from_truth(path: Path, capture: Path, frames: Sequence[int], *, offset=(0.0, 0.0, 0.0),
                            raw_offset=None, stage: str = "result", resolution: int = 24, shift: float = 0.0,
                            attrs: dict[str, Any] | None = None) -> Path:
    """A store made from a capture's ground truth, with known answers for ``semvol evaluate``.

    The joints are the true joints plus ``offset`` (``joints_raw``: plus ``raw_offset``, by default
    ``offset``), in metres, so MPJPE is ``|offset|`` and PA-MPJPE 0; the volume is the true
    occupancy resampled onto the store's grids (:func:`truth_volumes`), so the IoU is 1. The store
    records ``capture`` as its ground truth.

    Parameters
    ----------
    path, capture : Path
        The store to write and the capture (with ``joints3d.csv`` and ``ground_truth/occupancy.zarr``).
    frames : sequence of int
    offset, raw_offset : (3,) array-like
    stage : str
        ``"result"``, or ``"pvh"`` for a PVH store of the same volumes (no joints).
    resolution : int
    shift : float
    attrs : dict, optional
        As in :func:`write_volume_store`.
    """
    volume, origin = truth_volumes(capture, frames, resolution=resolution, shift=shift)
    gt = truth_joints(capture, frames)
    raw = offset if raw_offset is None else raw_offset
    return write_volume_store(path, stage, volume, origin, frames, capture=capture, attrs=attrs,
                              joints=(gt + np.asarray(offset), gt + np.asarray(raw)))


def mocap_folder(tmp_root: Path) -> Path:
    """``../shared/mocap`` beside the repository when it has its MANIFEST, else three copies of the
    bundled walk in ``tmp_root`` (a folder of BVH files the dataset builder accepts)."""
    import shutil


    shared = Path(__file__).resolve().parents[1].parent / "shared" / "mocap"
    if (shared / "MANIFEST.csv").is_file():
        return shared
    tmp_root.mkdir(parents=True, exist_ok=True)
    for name in ("a_walk.bvh", "b_walk.bvh", "c_walk.bvh"):
        shutil.copy(DEFAULT_MOTION, tmp_root / name)
    return tmp_root


def articulated_joints(frames: int = 12, seed: int = 0) -> np.ndarray:
    """(T, 26, 3) metres: the body model's skeleton with random joint rotations up to 35 degrees,
    moving 1 m along x (a known articulated motion for the skeleton fit and its exports)."""
    from scipy.spatial.transform import Rotation


    rest = BodyModel.default().rest_joints26
    zero = fit_skeleton(rest[None], rest)
    n = len(SKELETON_NAMES)
    local = Rotation.from_rotvec(np.random.default_rng(seed).uniform(-0.6, 0.6, (frames * n, 3)))
    root = np.stack([np.linspace(0, 1, frames), np.zeros(frames), np.full(frames, rest[0, 2])], -1)
    return forward_kinematics(SkeletonMotion(offsets=zero.offsets, root=root,
                                             local=local.as_matrix().reshape(frames, n, 3, 3)))[:, :N_JOINTS]


def write_dlc_csv(path: Path, xy: np.ndarray, conf: np.ndarray, parts: Sequence[str],
                  individuals: Sequence[str] | None = None) -> None:
    """A DeepLabCut CSV of ``xy`` (T, P, N, 2) and ``conf`` (T, P, N) pixels/likelihoods of the body
    ``parts``; NaN written as an empty cell (DeepLabCut's missing); an ``individuals`` row when given."""
    t, p, n, _ = xy.shape
    ids = individuals or [f"ind{i + 1}" for i in range(p)]
    cols = [(ids[i], parts[j], c) for i in range(p) for j in range(n) for c in ("x", "y", "likelihood")]
    lines = ["scorer," + ",".join("DLC_resnet50" for _ in cols)]
    if individuals is not None:
        lines.append("individuals," + ",".join(c[0] for c in cols))
    lines += ["bodyparts," + ",".join(c[1] for c in cols), "coords," + ",".join(c[2] for c in cols)]
    for f in range(t):
        vals = []
        for i in range(p):
            for j in range(n):
                trip = (*xy[f, i, j], conf[f, i, j])
                vals += ["" if not np.isfinite(v) else repr(float(v)) for v in trip]
        lines.append(f"{f}," + ",".join(vals))
    path.write_text("\n".join(lines) + "\n")


def write_openpose_take(folder: Path, cameras: Sequence[str], detections: Sequence[Sequence[np.ndarray]]) -> Path:
    """OpenPose JSON files of the 26 joints (``keypoint_format`` semvol26) as Pose2Sim lays them out:
    ``folder/<cam>_json/<cam>.<frame:04d>.json`` holding every person of ``detections[frame][view]``
    ((P, 26, 3) each, e.g. :func:`semvol_cli.synth.people.detect_people`). Returns ``folder``."""
    for v, cam in enumerate(cameras):
        sub = Path(folder) / f"{cam}_json"
        sub.mkdir(parents=True, exist_ok=True)
        for f, views in enumerate(detections):
            write_openpose_json(sub / f"{cam}.{f:04d}.json", views[v], keypoint_format="semvol26")
    return Path(folder)
