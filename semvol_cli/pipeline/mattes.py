"""The ``mattes`` stage: capture folder -> soft occupancy mattes store (t, camera, y, x).

Store layout (format 1)::

    mattes.zarr/
      matte        (t, camera, y, x) uint8  probability x 255; chunks (1, 1, H, W); cameras with
                                            smaller images are padded with zeros at the right/bottom
      frame_index  (t,) int64               frame of the take each t comes from
      attrs["semvol"]: stage "mattes", cameras, image_sizes [[w, h], ...] (the frames'), matte config,
                       computed_at {max_side, scale {camera: s}}, stored_sizes [[w, h], ...] (the mattes'
                       held, where reduced: ``max_side`` > 0; absent in older stores: the frames' sizes),
                       clean_plates {camera: file, "estimated" or "estimated, performer left out"},
                       plate_guide {labels, held_share {camera: share}} (with a guide), capture, calibration
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Sequence
from contextlib import closing
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from semvol_cli.errors import ConfigError, FrameReadError
from semvol_cli.geometry.camera import Camera, held_camera
from semvol_cli.geometry.sanity import rig_target
from semvol_cli.imaging.mattes import (
    MatteConfig,
    ReducedMatte,
    matte_memory_bytes,
    matte_scale,
    quantize_matte,
)
from semvol_cli.io.capture import Capture, load_capture
from semvol_cli.io.codecs import array_options
from semvol_cli.io.prefetch import prefetched
from semvol_cli.io.stores import FINGERPRINT_KEY, check_output_path, create_store, recorded_path
from semvol_cli.pipeline.plates import PlateGuide, guided_plate, read_plate_guide
from semvol_cli.pipeline.pvh import Progress
from semvol_cli.pipeline.pvh_people import PeopleExclusion
from semvol_cli.pipeline.selection import parse_frames, parse_names
from semvol_cli.profiling import stage, timed
from semvol_cli.resources import MemoryBudget

__all__ = ["AUTO_SIDE", "MAX_CLEAN_RADIUS", "MIN_REDUCTION", "MattesResult", "VOXEL_PX", "auto_matte_side",
           "parse_matte_side", "run_mattes", "voxel_pixels", "write_mattes_store"]

log = logging.getLogger(__name__)

#: ``--clean-radius`` is at most this many px: the opening and closing take time in proportion to the radius; on
#: the bundled example 12 px took 2.03x the default's CPU time, 10 px 1.8x (``benchmarks/option_ranges.py``)
MAX_CLEAN_RADIUS = 10

#: ``--matte-side auto``: the side chosen from the calibration (:func:`auto_matte_side`)
AUTO_SIDE = "auto"
#: the pixels a voxel spans in the reduced matte that ``auto`` keeps (at least): the Pose2Sim take's 1080 x 1920
#: views see a 69 mm voxel across 31-35 px, and mattes at 640 px (10-12 px a voxel) moved its fused joints 1.7 mm
#: on average (docs/performance.md)
VOXEL_PX = 10.0
#: ``auto`` reduces a camera's images only when that at least divides their sides by this: a smaller reduction
#: saves little and would still change the result (the bundled example, 4-5 px a voxel, is matted as it is)
MIN_REDUCTION = 2.0
#: ``auto`` rounds the long side up to a multiple of this many pixels
SIDE_STEP = 32


@dataclass(frozen=True, kw_only=True)
class MattesResult:
    path: Path
    frames: int
    cameras: tuple[str, ...]
    estimated_plates: tuple[str, ...]


def _check_memory(size: tuple[int, int], cameras: int, radius: int, budget: MemoryBudget) -> None:
    """Refuse a run whose estimated peak (:func:`~semvol_cli.imaging.mattes.matte_memory_bytes`) is beyond ``budget``,
    naming the ``--clean-radius`` that fits (or ``--views`` when none does)."""
    need = matte_memory_bytes(size, cameras, radius)
    if budget.fits(need):
        return
    most = budget.largest(lambda r: matte_memory_bytes(size, cameras, r), 0, radius)
    change = "use fewer cameras (--views)" if most is None else f"choose --clean-radius {most} or less"
    budget.refuse(need, what=f"mattes of {cameras} camera(s) of {size[0]}x{size[1]} px with --clean-radius {radius}",
                  change=change)


def parse_matte_side(value: int | str) -> int | str:
    """``--matte-side``: :data:`AUTO_SIDE`, or a number of pixels >= 0 (0: full resolution).

    Raises
    ------
    ConfigError
        For anything else (the message names the flag).
    """
    text = str(value).strip().lower()
    if text == AUTO_SIDE:
        return AUTO_SIDE
    try:
        side = int(text)
    except ValueError:
        side = -1
    if side < 0:
        raise ConfigError(f"--matte-side {value}: give {AUTO_SIDE} (chosen from the calibration), 0 (full "
                          "resolution) or a number of pixels")
    return side


def voxel_pixels(camera: Camera, voxel_m: float, point: np.ndarray) -> float:
    """How many pixels of ``camera`` a voxel of edge ``voxel_m`` metres at world ``point`` (3,) spans:
    ``f * voxel_m / Z``, with ``f`` the mean focal length (px) and ``Z`` the point's depth (m)."""
    depth = float(camera.world_to_camera(np.asarray(point, dtype=float)[None])[0, 2])
    focal = 0.5 * (float(camera.matrix[0, 0]) + float(camera.matrix[1, 1]))
    return focal * voxel_m / max(depth, 1e-6)


def auto_matte_side(cameras: Sequence[Camera], voxel_m: float, *, point: np.ndarray | None = None) -> int:
    """``--matte-side auto``: the long side the mattes of ``cameras`` are computed at, from the calibration.

    Each camera needs the long side at which a voxel at ``point`` spans :data:`VOXEL_PX` pixels
    (:func:`voxel_pixels`); the largest of these, rounded up to a multiple of :data:`SIDE_STEP`, is
    the answer, unless it would not divide some camera's long side by :data:`MIN_REDUCTION` or more:
    then 0 (full resolution, exactly the mattes of ``--matte-side 0``).

    Parameters
    ----------
    cameras : sequence of Camera
        The views to matte.
    voxel_m : float
        The grid's voxel edge, metres (cube size / resolution).
    point : (3,) array, optional
        Where the subject is, world metres (default: where the cameras look together,
        :func:`~semvol_cli.geometry.sanity.rig_target`).

    Returns
    -------
    int
        Pixels (0: full resolution).
    """
    cams = list(cameras)
    if point is None:
        point = rig_target(cams)
    if point is None or not cams:
        return 0
    side = 0
    for cam in cams:
        long_side = max(int(cam.size[0]), int(cam.size[1]))
        need = long_side * min(1.0, VOXEL_PX / voxel_pixels(cam, voxel_m, point))
        if need * MIN_REDUCTION > long_side:
            return 0
        side = max(side, SIDE_STEP * math.ceil(need / SIDE_STEP))
    return side


def write_mattes_store(
    capture: Capture,
    out: Path,
    *,
    config: MatteConfig,
    cameras: Sequence[str] | None = None,
    frames: range | None = None,
    overwrite: bool = False,
    advance: Callable[[int], None] | None = None,
    max_side: int = 0,
    budget: MemoryBudget | None = None,
    plate_guide: PlateGuide | None = None,
    exclude: PeopleExclusion | None = None,
) -> MattesResult:
    """Compute the soft occupancy matte of every selected camera and frame and store them.

    Frames are decoded in lockstep, one frame of every camera at a time, so memory stays at one
    frame per camera whatever the length of the take.

    Parameters
    ----------
    capture : Capture
    out : Path
        Store to write.
    config : MatteConfig
    cameras : sequence of str, optional
        Cameras to process (all by default).
    frames : range, optional
        Absolute frame indices (``capture.frames`` by default).
    max_side : int
        Compute and store each camera's matte with the long side of its images reduced to this many
        pixels (:meth:`~semvol_cli.imaging.mattes.ReducedMatte.reduced`; the store records the sizes it
        holds as ``stored_sizes``, and its readers sample it with the camera scaled to them); 0
        (default) computes and stores it at full resolution.
    budget : MemoryBudget, optional
        The memory the run may take (default: a share of the available memory); a larger estimate
        (:func:`~semvol_cli.imaging.mattes.matte_memory_bytes`) is refused before any frame is read.
    plate_guide : PlateGuide, optional
        The performer's detections (:func:`~semvol_cli.pipeline.plates.read_plate_guide`): a camera
        without a clean-plate file has its plate estimated with them left out
        (:func:`~semvol_cli.pipeline.plates.guided_plate`).
    exclude : PeopleExclusion, optional
        Other people cleared from every matte (:mod:`~semvol_cli.pipeline.pvh_people`; ``infer
        --subject-joints``); recorded as ``people_mask``.
    """
    names = list(capture.names if cameras is None else cameras)
    for n in names:
        capture.source(n)  # raises a clear error for an unknown camera
    frames = capture.frames if frames is None else frames
    sizes = [capture.source(n).size for n in names]
    short, smallest = min((min(s), n) for s, n in zip(sizes, names, strict=True))
    most = min(short // 4, MAX_CLEAN_RADIUS)
    if config.clean_radius > short // 4:
        raise ConfigError(f"--clean-radius {config.clean_radius} px is more than a quarter of the short side of "
                          f"{smallest}'s {short} px images (the opening would erase the subject); choose "
                          f"--clean-radius {most} or less")
    if config.clean_radius > MAX_CLEAN_RADIUS:
        raise ConfigError(f"--clean-radius {config.clean_radius} px: at most {MAX_CLEAN_RADIUS} px (the clean-up's "
                          "time grows with the radius; for larger specks use --min-area); choose "
                          f"--clean-radius {most} or less")
    _check_memory((max(s[0] for s in sizes), max(s[1] for s in sizes)), len(names), config.clean_radius,
                  budget or MemoryBudget.from_option())
    scales = {n: matte_scale(s, max_side) for n, s in zip(names, sizes, strict=True)}
    plates, plate_src, held = _plates(capture, names, config, scales, plate_guide)
    stored = [plates[n].held_size for n in names]
    wmax, hmax = max(s[0] for s in stored), max(s[1] for s in stored)
    rig = {n: held_camera(capture.rig[n], size) for n, size in zip(names, stored, strict=True)}
    attrs = {
        "cameras": names,
        "image_sizes": [list(s) for s in sizes],
        "matte": config.to_dict(),
        "clean_plates": plate_src,
        "capture": recorded_path(capture.root),
        FINGERPRINT_KEY: capture.fingerprint,
        "calibration": str(capture.calibration) if capture.calibration else None,
        "fps": capture.fps,
        "encoding": "uint8 probability x 255",
        "computed_at": {"max_side": max_side, "scale": scales},
    }
    if stored != [tuple(s) for s in sizes]:
        attrs["stored_sizes"] = [list(s) for s in stored]
    if plate_guide is not None:
        attrs["plate_guide"] = {"labels": recorded_path(plate_guide.path), "held_share": held}
    if exclude is not None:
        attrs["people_mask"] = exclude.describe()
    t_count = len(frames)
    with create_store(out, stage="mattes", overwrite=overwrite, attrs=attrs) as g:
        arr = g.create_array("matte", shape=(t_count, len(names), hmax, wmax),
                             chunks=(1, 1, hmax, wmax), dtype="uint8", fill_value=0,
                             dimension_names=("t", "camera", "y", "x"), **array_options())
        fidx = g.create_array("frame_index", shape=(t_count,), chunks=(max(t_count, 1),),
                              dtype="int64", fill_value=-1, dimension_names=("t",), **array_options())
        iters = [capture.iter_frames(n, frames) for n in names]
        # frames matted into a block and written together: one store write per block, not per frame
        buf = np.zeros((_block_frames(len(names) * hmax * wmax), len(names), hmax, wmax), dtype=np.uint8)
        # the next frames decoded in a reader thread while these are matted and written
        reader = closing(prefetched(zip(*iters, strict=False), close=iters))
        with reader as decoded:
            done = _matte_frames(timed("read+decode", decoded), names, plates, rig, exclude, buf, arr, advance)
        if done != t_count:
            raise FrameReadError(f"{capture.root}: only {done} of {t_count} frames could be read from "
                                 "every camera; check the videos or pass --frames")
        fidx[:] = np.asarray(list(frames), dtype=np.int64)
    est = tuple(n for n in names if plate_src[n] == "estimated")
    log.info("read %d frames x %d cameras from %s; wrote mattes %s (%dx%d max)%s",
             t_count, len(names), capture.root, out, wmax, hmax,
             f"; clean plates estimated for {', '.join(est)}" if est else "")
    return MattesResult(path=Path(out), frames=t_count, cameras=tuple(names), estimated_plates=est)


#: bytes of mattes held before they are written (a block of frames, at least one)
WRITE_BLOCK_BYTES = 32 << 20


def _block_frames(frame_bytes: int) -> int:
    """Frames of ``frame_bytes`` (all cameras) in a write block: up to 16, within :data:`WRITE_BLOCK_BYTES`."""
    return int(max(1, min(16, WRITE_BLOCK_BYTES // max(frame_bytes, 1))))


def _matte_frames(decoded: Iterable, names: Sequence[str], plates: dict[str, ReducedMatte], rig: dict[str, Camera],
                  exclude: PeopleExclusion | None, buf: np.ndarray, arr, advance: Callable[[int], None] | None) -> int:
    """Matte each decoded frame of every camera (``(index, image)`` per camera) into the block ``buf``
    (``(k, cameras, h, w)``) and write each full block, and the last, as the store array ``arr``'s entries
    from ``t``; returns the frames done."""
    done, held = 0, 0
    for items in decoded:
        with stage("mattes"):
            for c, (n, (f, frame)) in enumerate(zip(names, items, strict=True)):
                m = quantize_matte(plates[n].reduced(frame))
                if exclude is not None:
                    m = exclude.apply(f, rig[n], m)
                buf[held, c, : m.shape[0], : m.shape[1]] = m
        held += 1
        done += 1
        if held == len(buf):
            with stage("write"):
                arr[done - held:done] = buf
            held = 0
        if advance:
            advance(1)
    if held:
        with stage("write"):
            arr[done - held:done] = buf[:held]
    return done


def _plates(capture: Capture, names: Sequence[str], config: MatteConfig, scales: dict[str, float],
            guide: PlateGuide | None) -> tuple[dict[str, ReducedMatte], dict[str, str], dict[str, float]]:
    """Each camera's prepared clean plate, where it comes from, and (with ``guide``) the share of the
    image the performer covered in every frame sampled for it."""
    plates, sources, held = {}, {}, {}
    for n in names:
        with stage("clean plates"):
            if n not in capture.backgrounds and guide is not None and n in guide.keypoints:
                estimate = guided_plate(capture, n, guide)
                plate, sources[n] = estimate.plate, "estimated, performer left out"
                held[n] = round(estimate.held_share, 4)
            else:
                plate = capture.clean_plate(n)
                sources[n] = str(capture.backgrounds[n]) if n in capture.backgrounds else "estimated"
            plates[n] = ReducedMatte.prepare(plate, config, scales[n])
    return plates, sources, held


def run_mattes(capture: Path, output: Path, *, progress: Progress, config: MatteConfig, views: str | None = None,
               frames: str | None = None, calibration: Path | None = None, max_memory: float | None = None,
               overwrite: bool = False, plate_labels: Path | None = None) -> MattesResult:
    """``semvol mattes``: the output path checked first, then :func:`write_mattes_store` of the
    capture folder's ``views`` (``a,b`` text; all by default) and ``frames`` (``START:STOP[:STEP]``
    text; all by default) under ``progress("mattes", count)``, in at most ``max_memory`` GiB; with
    ``plate_labels`` (a labels store) the estimated clean plates leave its detections out."""
    check_output_path(output, overwrite=overwrite, folder=True, replaces="store:mattes")
    budget = MemoryBudget.from_option(max_memory)
    sel = None if frames is None else (lambda n: parse_frames(frames, n))
    with load_capture(capture, calibration=calibration, frames=sel) as cap:
        names = parse_names(views)
        guide = None if plate_labels is None else read_plate_guide(plate_labels, cap, names or cap.names)
        with progress("mattes", len(cap.frames)) as advance:
            return write_mattes_store(cap, output, config=config, cameras=names, overwrite=overwrite,
                                      advance=advance, budget=budget, plate_guide=guide)
