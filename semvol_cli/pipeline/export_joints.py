"""The ``export-joints`` stage: a ``result`` store -> joints CSV (CONTRACT §3), OpenSim TRC, C3D or BVH;
and :func:`write_joints_file`, the writer registry it shares with ``semvol triangulate``."""

from __future__ import annotations

import logging
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.errors import ConfigError
from semvol_cli.geometry.joint_filters import fill_gaps
from semvol_cli.geometry.skeleton_fit import fit_skeleton
from semvol_cli.io.bvh_export import write_skeleton_bvh
from semvol_cli.io.c3d_export import write_c3d
from semvol_cli.io.joints_csv import write_joints_csv
from semvol_cli.io.stores import check_output_path, lstm_joints_name, open_typed
from semvol_cli.io.trc import write_trc
from semvol_cli.markers import MARKER_SETS, markers_from_joints
from semvol_cli.synth.body import BodyModel

__all__ = ["JOINT_FORMATS", "JOINT_KINDS", "export_joints", "joint_format", "result_joints", "write_joints_file"]

log = logging.getLogger(__name__)


def _csv(out: Path, frames: np.ndarray, joints: np.ndarray, fps: float, markers: str) -> None:
    write_joints_csv(out, frames, joints)


def _trc(out: Path, frames: np.ndarray, joints: np.ndarray, fps: float, markers: str) -> None:
    names, points = markers_from_joints(joints, markers)
    write_trc(out, frames, points, names, fps=fps)


def _c3d(out: Path, frames: np.ndarray, joints: np.ndarray, fps: float, markers: str) -> None:
    names, points = markers_from_joints(joints, markers)
    write_c3d(out, points, names, fps=fps, first_frame=int(frames[0]) if len(frames) else 0)


def _bvh(out: Path, frames: np.ndarray, joints: np.ndarray, fps: float, markers: str) -> None:
    held, _ = fill_gaps(joints, None, hold_edges=True)
    write_skeleton_bvh(out, fit_skeleton(held, BodyModel.default().rest_joints26), fps=fps)


#: ``--format`` -> writer(out, frames, joints (T, 26, 3), fps, marker set); TRC and C3D take ``--markers``
JOINT_WRITERS: dict[str, Callable[[Path, np.ndarray, np.ndarray, float, str], None]] = {
    "csv": _csv, "trc": _trc, "c3d": _c3d, "bvh": _bvh}
JOINT_FORMATS = tuple(JOINT_WRITERS)


def joint_format(out: Path, format: str | None) -> str:
    """The format asked (``--format``, else the file's suffix, else csv); refuses a contradiction."""
    suffix = Path(out).suffix.lower().lstrip(".")
    fmt = (format or (suffix if suffix in JOINT_FORMATS else "csv")).lower()
    if fmt not in JOINT_FORMATS:
        raise ConfigError(f"--format {format!r}: choose {', '.join(JOINT_FORMATS)}")
    if suffix in JOINT_FORMATS and suffix != fmt:
        raise ConfigError(f"--format {fmt} but {out} is named .{suffix}; name the file .{fmt} or leave --format out")
    return fmt


def write_joints_file(out: Path, frames: np.ndarray, joints: np.ndarray, *, format: str, fps: float | None = None,
                      markers: str = "semvol26") -> None:
    """Write 26 joints per frame in a format of :data:`JOINT_WRITERS`.

    Parameters
    ----------
    out : Path
    frames : (T,) int ndarray
    joints : (T, 26, 3) ndarray
        World metres, Z up; NaN where missing (BVH: gaps are bridged, edges held).
    format : str
    fps : float, optional
        Frame rate (TRC, C3D, BVH); 30 with a warning when unknown.
    markers : str
        A :data:`~semvol_cli.markers.MARKER_SETS` name for TRC and C3D.
    """
    if markers not in MARKER_SETS:
        raise ConfigError(f"--markers {markers!r}: choose {', '.join(MARKER_SETS)}")
    if format != "csv" and not fps:
        fps = 30.0
        log.warning("no frame rate known: the %s file says 30 fps; pass --fps for the take's", format.upper())
    JOINT_WRITERS[format](Path(out), np.asarray(frames), np.asarray(joints, dtype=np.float64), float(fps or 0),
                          markers)
#: ``--joints`` choices and the result store's array of each
JOINT_KINDS = {"final": "joints", "refined": "joints_refined", "lstm": "joints_lstm", "raw": "joints_raw"}


def result_joints(group: Any, which: str = "final") -> tuple[np.ndarray, np.ndarray]:
    """The frame numbers and joints of an opened result store (:func:`export_joints`'s ``which``).

    Returns
    -------
    frames : (T,) int ndarray
        The take's frame numbers.
    joints : (T, 26, 3) float ndarray
        World metres, Z up (CONTRACT §3's joint order); NaN where a joint was not estimated.
    """
    if which not in JOINT_KINDS:
        raise ConfigError(f"--joints {which!r}: choose {', '.join(JOINT_KINDS)}")
    return np.asarray(group["frame_index"][:]), np.asarray(group[_array_of(group, which)][:])


def _array_of(group: Any, which: str) -> str:
    """The array of ``--joints which``; a store from before the refiner gives its LSTM's for ``refined``."""
    if which == "lstm" or (which == "refined" and "joints_refined" not in group):
        return lstm_joints_name(group)
    return JOINT_KINDS[which]


def export_joints(store: Path, out: Path, *, which: str = "final", format: str | None = None,
                  fps: float | None = None, markers: str = "semvol26", overwrite: bool = False) -> Path:
    """Write the joints of a result store.

    Parameters
    ----------
    store : Path
        A ``result`` store (`semvol infer`).
    out : Path
        The file to write.
    which : {"final", "refined", "lstm", "raw"}
        ``joints`` (fused with the 2D detections where `semvol infer` did), ``joints_refined`` (the
        network's after the LSTM and the joint refiner), ``joints_lstm`` (the
        network's after the LSTM; ``joints`` of a store from before the fusion) or ``joints_raw``
        (per frame, from the bottleneck).
    format : str, optional
        ``csv`` (CONTRACT §3), ``trc`` (OpenSim/Pose2Sim, Y up), ``c3d`` or ``bvh`` (the skeleton's
        rotations, :mod:`~semvol_cli.geometry.skeleton_fit`); by default the file's suffix, else csv.
        A format that contradicts a known suffix is refused.
    fps : float, optional
        Frame rate for TRC, C3D and BVH (the store's, else 30).
    markers : str
        Marker names for TRC and C3D (:data:`~semvol_cli.markers.MARKER_SETS`).
    """
    out = Path(out)
    fmt = joint_format(out, format)
    if markers not in MARKER_SETS:
        raise ConfigError(f"--markers {markers!r}: choose {', '.join(MARKER_SETS)}")
    if fps is not None and fmt == "csv":
        log.warning("--fps applies to TRC only; the CSV is per frame (CONTRACT §3)")
    if which not in JOINT_KINDS:
        raise ConfigError(f"--joints {which!r}: choose {', '.join(JOINT_KINDS)}")
    if fps is not None and not (np.isfinite(fps) and fps > 0):
        raise ConfigError(f"--fps {fps:g}: give the take's frame rate, a number > 0")
    check_output_path(out, overwrite=overwrite, folder=False, replaces=tuple(f".{f}" for f in JOINT_FORMATS))
    g, meta = open_typed(store, "result")
    check_output_path(out, overwrite=overwrite, folder=False, replaces=tuple(f".{f}" for f in JOINT_FORMATS),
                      within=[meta.capture])
    frames, joints = result_joints(g, which)
    name = _array_of(g, which)
    if frames.size and not np.isfinite(joints).any():
        log.warning("%s has no %s joints in any of its %d frames (no subject found, or a damaged store): the "
                    "file's fields are empty", store, which, len(frames))
    rate = fps or meta.fps
    write_joints_file(out, frames, joints, format=fmt, fps=rate, markers=markers)
    log.info("read %s (%d frames); wrote its %s (%s joints) to %s", store, len(frames), name, which, out)
    return out
