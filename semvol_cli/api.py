"""semvol from Python: the library calls the ``semvol`` commands make, without Typer or Rich.

Each function takes plain values or the frozen configs the commands build from their options,
writes what the command of the same name writes (the same stores and files, CONTRACT.md) and
returns what it wrote. Errors are :class:`~semvol_cli.errors.SemvolError` subclasses with one line
naming the file and the fix; where an option is at fault the line names the command's flag
(``--tta``), which is the keyword of the same name here (``tta``). Progress is silent unless a
``progress(description, total)`` context manager giving ``advance(n)`` is passed.

A take from its capture folder to a result store, meshes and joints (docs/api.md)::

    from semvol_cli import api

    result = api.infer("capture", "result.zarr", cams=2)
    api.export_mesh(result.path, "meshes")
    api.export_joints(result.path, "joints.csv")
    frames, joints = api.read_joints(result.path)  # (T,), (T, 26, 3) world metres

Several people in view, one result store each (``result_P1.zarr``, ...)::

    for person in api.infer_people("capture", "result.zarr", ["joints_P1.csv", "joints_P2.csv"], cams=2):
        api.export_joints(person.path, person.path.with_suffix(".csv"))
"""

from __future__ import annotations

import dataclasses
import inspect
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.geometry.fusion import FusionConfig
from semvol_cli.imaging.mattes import MatteConfig
from semvol_cli.io.capture import load_capture
from semvol_cli.io.stores import open_store
from semvol_cli.pipeline.export_joints import export_joints as _export_joints
from semvol_cli.pipeline.export_joints import result_joints
from semvol_cli.pipeline.infer import InferResult
from semvol_cli.pipeline.infer_request import InferRequest, run_infer, run_infer_people
from semvol_cli.pipeline.joint_cleanup import CleanupConfig
from semvol_cli.pipeline.mattes import MattesResult, run_mattes
from semvol_cli.pipeline.mesh import MeshExportResult, export_mesh_frames
from semvol_cli.pipeline.pvh_people import PeopleExclusion
from semvol_cli.pipeline.triangulate import TriangulationResult
from semvol_cli.pipeline.triangulate_request import TriangulationOptions, run_triangulation
from semvol_cli.progress import Progress, no_progress
from semvol_cli.resources import MemoryBudget
from semvol_cli.volume.body_shape import BodyShapeConfig
from semvol_cli.volume.mesh import MeshConfig

__all__ = [
    "BodyShapeConfig", "CleanupConfig", "FusionConfig", "InferResult", "MatteConfig", "MattesResult", "MeshConfig",
    "MeshExportResult", "TriangulationResult", "export_joints", "export_mesh", "infer", "infer_people",
    "load_capture", "mattes", "no_progress", "read_joints", "triangulate",
]


def infer(capture: str | Path, output: str | Path, *, model: str | Path | None = None, cams: int | None = None,
          start_view: str | None = None, views: str | None = None, frames: str | None = None, device: str = "auto",
          calibration: str | Path | None = None, fusion: FusionConfig | None = FusionConfig(), tta: int = 1,
          labels: str | Path | None = None, matte_side: int | str = "auto", max_memory: float | None = None,
          subject_joints: str | Path | None = None, other_joints: Sequence[str | Path] = (),
          refine: bool | str | Path = True, overwrite: bool = False, progress: Progress = no_progress) -> InferResult:
    """``semvol infer``: a capture folder (or a PVH store) and a trained model -> a result store.

    Parameters
    ----------
    capture : path
        A capture folder (CONTRACT §1-2: its mattes, labels and PVH are made for the chosen views,
        as the model's training pairs were) or a PVH store (`semvol build-pvh`).
    output : path
        The result store to write (``result.zarr``; docs/results.md).
    model : path, optional
        A `semvol train` run folder or its ``model.pt``; the packaged model by default.
    cams, start_view, views : optional
        ``cams`` neighbouring views from ``start_view``, or ``views`` as ``"cam_01,cam_03"``;
        2 neighbouring views by default.
    frames : str, optional
        ``"START:STOP[:STEP]"`` frames of the take (all by default).
    device : {"auto", "cpu", "cuda"}
    calibration : path, optional
        Another calibration file than the capture's.
    fusion : FusionConfig or None
        The fusion of the network's joints with the 2D detections (the CLI's defaults); None keeps
        the network's joints (``--no-fuse``).
    tta : int
        Quarter turns of the input the network is averaged over (1 to 4).
    labels : path, optional
        A labels store to fuse with (default: the labels made for the model's semantic channels).
    matte_side : int or "auto"
        Mattes computed with the images' long side reduced to this many pixels (0: full size;
        "auto": chosen from the calibration so that a voxel spans 10 px or more, full size for small
        images; docs/performance.md).
    max_memory : float, optional
        GiB the run may take (default: 60 % of the available memory).
    subject_joints, other_joints : path, optional
        With several people in view: the subject's joints CSV and the other people's (``semvol
        triangulate --people all``); the others are cleared from the mattes (``--subject-joints``,
        ``--other-joints``; docs/pvh.md, "Several people").
    refine : bool or path
        The joint refiner (``joints_refined``): True the packaged one, a path a
        refiner file (``--refiner``), False none (``--no-refine``).
    overwrite : bool
        Replace an existing result store.
    progress : callable
        ``progress(description, total)`` -> context manager giving ``advance(n)``.

    Returns
    -------
    InferResult
        ``path`` (the result store), ``frames`` (its count) and ``present`` (frames with a subject).
    """
    options = {k: v for k, v in locals().items() if k not in ("capture", "output", "progress")}
    return run_infer(_infer_request(capture, output, (), options), progress=progress)


def infer_people(capture: str | Path, output: str | Path, people_joints: Sequence[str | Path], **options: Any
                 ) -> list[InferResult]:
    """``semvol infer --people-joints``: one result store per person in view of a capture folder.

    Each person in turn is the subject and the others are cleared from the mattes and painted over
    in the labeller's frames (docs/pvh.md, "Several people").

    Parameters
    ----------
    capture, output : path
        The capture folder; ``output`` names the stores: ``result.zarr`` with ``joints_P1.csv``,
        ``joints_P2.csv`` writes ``result_P1.zarr`` and ``result_P2.zarr`` (the CSVs' stems less the
        prefix they share).
    people_joints : sequence of path
        Every person's joints CSV (``semvol triangulate --people all``), two or more, each with a
        row for every frame of the take.
    **options
        Those of :func:`infer` but ``subject_joints`` and ``other_joints``.

    Returns
    -------
    list of InferResult
        One per person, in the order of ``people_joints``.
    """
    known = {k: p.default for k, p in inspect.signature(infer).parameters.items() if p.kind is p.KEYWORD_ONLY}
    wrong = sorted(set(options) - set(known) | {"subject_joints", "other_joints"} & set(options))
    if wrong:
        raise TypeError(f"infer_people() got unexpected keyword arguments {wrong} (those of infer() but "
                        "subject_joints and other_joints)")
    chosen = {**known, **options}
    request = _infer_request(capture, output, tuple(Path(p) for p in people_joints), chosen)
    return run_infer_people(request, progress=chosen.pop("progress"))


def _infer_request(capture: str | Path, output: str | Path, people: tuple[Path, ...], o: dict[str, Any]
                   ) -> InferRequest:
    """The request of :func:`infer` (``o``: its keyword arguments) or of :func:`infer_people` (``people``)."""
    return InferRequest(input=Path(capture), output=Path(output), model=_path(o["model"]), device=o["device"],
                        calibration=_path(o["calibration"]), cams=o["cams"], start_view=o["start_view"],
                        views=o["views"], frames=o["frames"], fusion=o["fusion"], tta=o["tta"],
                        labels=_path(o["labels"]), overwrite=o["overwrite"], matte_side=o["matte_side"],
                        budget=MemoryBudget.from_option(o["max_memory"]),
                        exclude=PeopleExclusion.from_options(_path(o["subject_joints"]),
                                                             [Path(p) for p in o["other_joints"]]), people=people,
                        refine=o["refine"] if isinstance(o["refine"], bool) else Path(o["refine"]))


def export_mesh(store: str | Path, output: str | Path, *, format: str = "obj", shape: str | None = None,
                channel: str | None = None, mesh: MeshConfig | None = None, body: BodyShapeConfig | None = None,
                frames: str | None = None, overwrite: bool = False, point_cache: bool = False,
                joints: str = "final", progress: Progress = no_progress) -> MeshExportResult:
    """``semvol export-mesh``: one mesh file per frame of a result (or PVH) store, world metres.

    Parameters
    ----------
    store : path
        A result store (`infer`) or a PVH store (`semvol build-pvh`).
    output : path
        The folder to write, ``frame_<index:06d>.<format>`` and ``export-mesh.json``.
    format : {"obj", "ply"}
    shape : {"body", "skinned", "volume"}, optional
        ``body`` (result stores' default): one watertight body around the joints; ``skinned``: the
        body model's own surface posed by the joints; ``volume``: the store's volume by marching cubes.
    channel : str, optional
        With ``shape="volume"``: the channel to mesh (the first, occupancy, by default).
    mesh : MeshConfig, optional
        Iso-level, smoothing, decimation, upsampling, largest piece (the CLI's defaults).
    body : BodyShapeConfig, optional
        The body's voxel edge (metres).
    frames : str, optional
        ``"START:STOP[:STEP]"`` of the store's entries (all by default).
    point_cache : bool
        With ``shape="skinned"``: also ``meshes.pc2``, every frame's vertices in one PC2 point cache.
    joints : {"final", "refined", "lstm", "raw"}
        The result's joints the body shapes are made of (as :func:`export_joints`).

    Returns
    -------
    MeshExportResult
        ``path`` (the folder), ``written`` (the mesh files) and ``skipped`` (frames with nothing to mesh).
    """
    return export_mesh_frames(Path(store), Path(output), progress=progress, frames=frames, format=format,
                              channel=channel, config=mesh, shape=shape, body=body, overwrite=overwrite,
                              point_cache=point_cache, joints=joints)


def export_joints(store: str | Path, output: str | Path, *, joints: str = "final", format: str | None = None,
                  fps: float | None = None, markers: str = "semvol26", overwrite: bool = False) -> Path:
    """``semvol export-joints``: a result store's joints as CSV (CONTRACT §3), TRC, C3D or BVH.

    Parameters
    ----------
    store : path
        A result store (`infer`).
    output : path
        The file to write; its suffix picks the format unless ``format`` is given.
    joints : {"final", "refined", "lstm", "raw"}
        Fused with the 2D detections (default), the network's after the LSTM and the joint refiner,
        after the LSTM, or per frame.
    fps : float, optional
        Frame rate of a TRC, C3D or BVH (default: the capture's).
    markers : str
        Marker names of a TRC or C3D (:data:`~semvol_cli.markers.MARKER_SETS`).

    Returns
    -------
    Path
        The file written.
    """
    return _export_joints(Path(store), Path(output), which=joints, format=format, fps=fps, markers=markers,
                          overwrite=overwrite)


def read_joints(store: str | Path, *, joints: str = "final") -> tuple[np.ndarray, np.ndarray]:
    """A result store's joints as arrays (what :func:`export_joints` writes).

    Returns
    -------
    frames : (T,) int64 ndarray
        The take's frame numbers.
    joints : (T, 26, 3) float ndarray
        World metres, Z up, in CONTRACT §3's joint order (:data:`semvol_cli.joints.JOINT_NAMES`);
        NaN where a joint was not estimated.
    """
    return result_joints(open_store(Path(store), stage="result"), joints)


def mattes(capture: str | Path, output: str | Path, *, config: MatteConfig | None = None, views: str | None = None,
           frames: str | None = None, calibration: str | Path | None = None, max_memory: float | None = None,
           overwrite: bool = False, plate_labels: str | Path | None = None,
           progress: Progress = no_progress) -> MattesResult:
    """``semvol mattes``: a capture folder -> a mattes store (soft occupancy per camera and frame).

    ``views`` is ``"cam_01,cam_02"`` (all by default), ``frames`` ``"START:STOP[:STEP]"``; ``config``
    the matte's thresholds (the CLI's defaults); ``plate_labels`` a labels store of the performer's
    detections, left out of the clean plates estimated for cameras without one (``--plate-labels``).
    Returns a ``MattesResult`` (``path``, ``frames``, ``cameras``, ``estimated_plates``).
    """
    return run_mattes(Path(capture), Path(output), progress=progress, config=config or MatteConfig(), views=views,
                      frames=frames, calibration=_path(calibration), max_memory=max_memory, overwrite=overwrite,
                      plate_labels=_path(plate_labels))


def triangulate(capture: str | Path | None, output: str | Path, *, labels: str | Path | None = None,
                keypoints: str | Path | None = None, keypoint_format: str = "auto", cams: int | None = None,
                start_view: str | None = None, views: str | None = None, min_conf: float = 0.3,
                threshold_px: float = 15.0, frames: str | None = None, resolve_sides: bool = False,
                cleanup: CleanupConfig | Callable[[float | None], CleanupConfig] | None = None,
                calibration: str | Path | None = None,
                markers: str = "semvol26", people: str | None = None, subject: str | None = None,
                overwrite: bool = False) -> list[TriangulationResult]:
    """``semvol triangulate``: 2D joints (a labels store, or detection files) + calibration -> joints CSV.

    Parameters
    ----------
    capture : path or None
        The capture folder; None with ``keypoints`` and ``calibration``.
    output : path
        The joints CSV (CONTRACT §3); a ``.trc``, ``.c3d`` or ``.bvh`` name writes it and the CSV beside.
    labels, keypoints : path
        A labels store (`semvol label`), or a folder of detections (OpenPose JSON, MMPose, COCO,
        DeepLabCut, SLEAP) in ``keypoint_format``.
    min_conf : float
        Detections below this confidence are ignored.
    threshold_px : float
        RANSAC inlier reprojection error with more than 2 views, pixels.
    cleanup : CleanupConfig or callable, optional
        Outlier rejection, gap filling and filtering (none by default); its ``fps``, when None, is
        the capture's. A filter needs a frame rate when it is made: pass a function of the capture's
        frame rate (None when unknown), ``lambda fps: CleanupConfig(filter="butterworth", fps=fps)``.
    people, subject : str, optional
        ``"all"``, or one person (``"largest"``, ``"centre"``, an ID), of detections with several
        people per view.

    Returns
    -------
    list of TriangulationResult
        One per joints CSV written (``path``, ``summary_path``, ``frames``, ``views``, ``summary``).
    """
    given = cleanup or CleanupConfig()
    make = given if callable(given) else (lambda rate: dataclasses.replace(given, fps=given.fps or rate))
    options = TriangulationOptions(keypoint_format=keypoint_format, cams=cams, start_view=start_view, views=views,
                                   min_conf=min_conf, threshold_px=threshold_px, frames=frames,
                                   resolve_sides=resolve_sides, cleanup=make, markers=markers, people=people,
                                   subject=subject)
    return run_triangulation(capture=_path(capture), output=Path(output), labels=_path(labels),
                             keypoints=_path(keypoints), calibration=_path(calibration), options=options,
                             overwrite=overwrite)


def _path(value: str | Path | None) -> Path | None:
    return None if value is None else Path(value)
