"""Real data: our joints on the Pose2Sim demo against its OpenPose detections and their triangulation.

The Pose2Sim balancing trial (``../shared/pose2sim-demo``: the ``Demo_SinglePerson`` videos, 4
portrait cameras, its Qualisys calibration, and the S00 OpenPose BODY_25B detections of the same
take) has no 3D ground truth. This script measures what can be measured:

1. **labels**: the OpenPose detections imported onto the 26 joints (``semvol label --detector
   keypoints``; no mattes, so the subject is the most complete and nearest person);
2. **reference**: their triangulation from all 4 cameras (``semvol triangulate``: confidence-weighted
   DLT, RANSAC over pairs of views, 15 px, confidence >= 0.3) -> ``triangulation.csv`` (+ ``.json``);
3. **ours**: the volumetric model (the packaged default unless ``--model``) on the PVH of 2
   neighbouring cameras (each start view, i.e. every pair around the ring, or ``--starts``) and of
   all 4, made as ``semvol infer CAPTURE`` makes it (mattes with the default options and an
   estimated clean plate, the PVH on the model's grid with its PVH options) but from one mattes
   store of the 4 cameras shared by all the view sets, and where a model's labeller labels the
   views, their plates estimated again with its detections left out, as ``infer`` does
   (``tests/benchmarks/test_pose2sim_agreement.py`` checks that this gives the same PVH as
   :func:`semvol_cli.pipeline.infer.build_capture_pvh`);
4. **report**: per camera, the median and 90th percentile reprojection error (px) of our joints
   (after the LSTM, ``joints``) against the confident detections (confidence > ``--min-conf``) on
   the joints that BODY_25B measures directly (the others are derived from them by the import and
   are left out: :func:`measured_joints`); the same for the triangulated joints (the floor); the
   agreement with the triangulation in mm (MPJPE over those joints, per joint for all 26,
   PA-MPJPE, the mean offset); and, to tell the model's error from its input's, the input hull's
   volume and how many triangulated joints lie in it;
5. **overlays**: OpenPose, the triangulation and ours reprojected on one frame of each camera.

Everything goes into the output folder: ``results.md``, ``results.json``, ``overlay_<camera>.png``
(one per camera), ``overlay_montage.png`` and ``cache/`` (the intermediate stores, keyed by the
frames and, for the results, by the model file: a rerun reuses them and takes seconds).

Run (100 frames, the defaults: 7.5 minutes of wall, 8.5 of CPU, on the nearly idle 2-core machine with
``OMP_NUM_THREADS=1``, 2026-12-24; a rerun from the cache takes seconds)::

    OMP_NUM_THREADS=1 nice -n 10 python benchmarks/pose2sim_agreement.py -o runs/pose2sim_agreement \
        [--frames 0:100] [--starts all|cam01,cam03|none] [--model model.pt] [--overlay-frame 50]
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before torch: the machine has 2 shared cores

import argparse
import hashlib
import json
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT.parent / "shared" / "pose2sim-demo"
CAPTURE = DEMO / "Demo_SinglePerson"
KEYPOINTS = DEMO / "S00_Demo_Session" / "S00_P00_SingleParticipant" / "S00_P00_T01_BalancingTrial" / "pose"
#: Pose2Sim's likelihood threshold for this demo
MIN_CONF = 0.3
THRESHOLD_PX = 15.0

log = logging.getLogger("pose2sim_agreement")

# overlay colours (BGR)
OPENPOSE_COLOUR = (0, 215, 255)
TRIANGULATION_COLOUR = (40, 170, 40)
OURS_ALL_COLOUR = (40, 40, 220)
OURS_PAIR_COLOUR = (200, 60, 200)
#: zlib level of the overlay PNGs (9 takes 6 times as long for files 2 % smaller)
OVERLAY_PNG_LEVEL = 6


@dataclass(frozen=True, kw_only=True)
class ViewSet:
    """Cameras the model sees: ``name`` for tables (``cam01+cam02``), ``tag`` for file names."""

    views: tuple[str, ...]

    @property
    def name(self) -> str:
        return "+".join(self.views)

    @property
    def tag(self) -> str:
        return "-".join(self.views)


@dataclass(frozen=True, kw_only=True)
class Stores:
    """The intermediate files of one run (module notes, steps 1-3)."""

    labels: Path
    mattes: Path
    triangulation: Path
    view_sets: tuple[ViewSet, ...]
    pvh: dict[str, Path]
    results: dict[str, Path]
    seconds: dict[str, float] = field(default_factory=dict)
    rebuilt: tuple[str, ...] = ()


# ----------------------------------------------------------------------------------- the stores
def view_sets(rig, starts: Sequence[str] | None, *, all_views: bool = True) -> list[ViewSet]:
    """2 neighbouring views from each start (every camera when ``starts`` is None), then all views.

    Parameters
    ----------
    rig : Rig
    starts : sequence of str or None
        Start views of the pairs (``Rig.neighbours(2, start)``, as ``--cams 2 --start-view``);
        an empty sequence gives no pair.
    all_views : bool
        Add the set of all the rig's cameras.
    """
    out = [ViewSet(views=tuple(rig.neighbours(2, s).names)) for s in (rig.names if starts is None else starts)]
    if all_views:
        out.append(ViewSet(views=tuple(rig.names)))
    return out


def frames_tag(frames: range) -> str:
    return f"frames_{frames.start}-{frames.stop}-{frames.step}"


def model_tag(path: Path) -> str:
    """``<stem>-<first 10 hex digits of the file's sha256>``: results are cached per model file."""
    return f"{Path(path).stem}-{hashlib.sha256(Path(path).read_bytes()).hexdigest()[:10]}"


def _valid(path: Path, stage: str, frames: Sequence[int]) -> bool:
    """Whether ``path`` is a finished ``stage`` store of exactly these frames."""
    from semvol_cli.errors import SemvolError
    from semvol_cli.io.stores import open_store

    try:
        g = open_store(path, stage=stage)
    except SemvolError:
        return False
    return list(np.asarray(g["frame_index"][:])) == list(frames)


def prepare_stores(cap, work: Path, *, loaded, sets: Sequence[ViewSet], keypoints_dir: Path = KEYPOINTS,
                   min_conf: float = MIN_CONF, threshold_px: float = THRESHOLD_PX) -> Stores:
    """Make (or reuse from ``work``) the labels, mattes, triangulation, PVH and result stores.

    Parameters
    ----------
    cap : Capture
        The demo capture with the frames to process selected.
    work : Path
        Cache folder for these frames; results go to ``work / model_tag(model)``.
    loaded : LoadedModel
        The volumetric model (:func:`semvol_cli.pipeline.infer.load_trained`).
    sets : sequence of ViewSet
    keypoints_dir : Path
        The OpenPose JSON folders, one per camera.
    min_conf, threshold_px : float
        Triangulation options (``semvol triangulate --min-conf --threshold-px``).

    Returns
    -------
    Stores
        A store is rebuilt when it is missing, of other frames, or made from a rebuilt input.
    """
    from semvol_cli.imaging.mattes import MatteConfig
    from semvol_cli.pipeline.infer import (
        infer_store,
        model_labeller,
        model_pvh_options,
        model_reads_keypoints,
        model_semantic,
    )
    from semvol_cli.pipeline.label import write_label_store
    from semvol_cli.pipeline.labellers import make_labeller
    from semvol_cli.pipeline.mattes import write_mattes_store
    from semvol_cli.pipeline.plates import read_plate_guide
    from semvol_cli.pipeline.pvh import PVHStoreConfig, build_pvh_store
    from semvol_cli.pipeline.triangulate import summary_path, triangulate_label_store

    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    frames = list(cap.frames)
    seconds: dict[str, float] = {}
    rebuilt: list[str] = []

    def step(key: str, path: Path, stage: str | None, inputs: Sequence[str], make) -> None:
        fresh = stage is None and path.is_file() and summary_path(path).is_file()
        fresh = fresh or (stage is not None and _valid(path, stage, frames))
        if fresh and not any(i in rebuilt for i in inputs):
            return
        t = time.perf_counter()
        make(path)
        seconds[key] = round(time.perf_counter() - t, 2)
        rebuilt.append(key)
        log.info("%s: %.1f s", key, seconds[key])

    labels, mattes, tri = work / "labels.zarr", work / "mattes.zarr", work / "triangulation.csv"
    step("labels", labels, "labels", (), lambda p: write_label_store(
        cap, None, p, keypoints_dir=keypoints_dir, overwrite=True))
    step("mattes", mattes, "mattes", (), lambda p: write_mattes_store(
        cap, p, config=MatteConfig(), overwrite=True))
    step("triangulation", tri, None, ("labels",), lambda p: triangulate_label_store(
        cap.rig, labels, p, min_conf=min_conf, threshold_px=threshold_px, overwrite=True))
    # the model's grid, PVH options and semantic channels, as build_capture_pvh takes them: a
    # semantic model's channels come from its own labeller on the view set's views (labelled and
    # their sides resolved together, as `semvol infer --cams 2` does), not from the OpenPose import
    grid, pvh_cfg = model_pvh_options(loaded)
    semantic, labeller = model_semantic(loaded), model_labeller(loaded)
    kp = "kp_" if model_reads_keypoints(loaded) else ""
    form = "" if labeller is None else f"{semantic.form.value}_{labeller}_{kp}"
    results_dir = work / model_tag(loaded.path)
    results_dir.mkdir(exist_ok=True)
    pvh, results = {}, {}
    for vs in sets:
        pvh[vs.name] = work / f"pvh_{form}{vs.tag}.zarr"
        results[vs.name] = results_dir / f"result_{vs.tag}.zarr"
        own = None
        if labeller is not None:
            own = work / f"labels_{labeller}_{vs.tag}.zarr"
            step(f"labels {labeller} {vs.name}", own, "labels", ("mattes",), lambda p, vs=vs: write_label_store(
                cap, mattes, p, backend=make_labeller(labeller, capture_root=cap.root), cameras=list(vs.views),
                overwrite=True))
        carved = mattes
        if own is not None and any(not cap.has_clean_plate(v) for v in vs.views):
            # as infer does without --labels: the plates estimated again, the labeller's performer left out
            carved = work / f"mattes_guided_{labeller}_{vs.tag}.zarr"
            step(f"mattes guided {vs.name}", carved, "mattes", (f"labels {labeller} {vs.name}",),
                 lambda p, vs=vs, own=own: write_mattes_store(
                     cap, p, config=MatteConfig(), cameras=list(vs.views), overwrite=True,
                     plate_guide=read_plate_guide(own, cap, list(vs.views))))
        step(f"pvh {vs.name}", pvh[vs.name], "pvh", ("mattes", f"labels {labeller} {vs.name}",
                                                      f"mattes guided {vs.name}"),
             lambda p, vs=vs, own=own, carved=carved: build_pvh_store(
                 cap.rig, carved, p, PVHStoreConfig(
                     views=vs.views, grid_config=grid, pvh_config=pvh_cfg, labels_path=own, semantic=semantic,
                     labels_from_keypoints=own is not None and model_reads_keypoints(loaded)),
                 capture_path=str(cap.root), overwrite=True))
        step(f"infer {vs.name}", results[vs.name], "result", (f"pvh {vs.name}",), lambda p, vs=vs: infer_store(
            pvh[vs.name], p, loaded=loaded, overwrite=True, fps=cap.fps, rig=cap.rig))
    return Stores(labels=labels, mattes=mattes, triangulation=tri, view_sets=tuple(sets), pvh=pvh,
                  results=results, seconds=seconds, rebuilt=tuple(rebuilt))


# ------------------------------------------------------------------------------------ the metrics
def measured_joints(keypoint_format: str) -> list[int]:
    """Indices of the 26 joints that the joint set measures with one keypoint (the others are
    interpolated or extrapolated from them by the import, or missing)."""
    from semvol_cli.imaging.joint_sets import derived_joints
    from semvol_cli.joints import JOINT_NAMES

    derived = set(derived_joints(keypoint_format))
    return [j for j, name in enumerate(JOINT_NAMES) if name not in derived]


#: the share of the reprojection errors within this many pixels is reported (the triangulation's RANSAC threshold)
WITHIN_PX = THRESHOLD_PX


def _stats(values: np.ndarray) -> dict[str, Any]:
    from semvol_cli.metrics.reprojection import pixel_summary

    return pixel_summary(values, within_px=WITHIN_PX)


def reprojection_stats(rig, names: Sequence[str], joints3d: np.ndarray, keypoints: np.ndarray, *,
                       joints: Sequence[int], min_conf: float = MIN_CONF) -> dict[str, Any]:
    """Reprojection error of 3D joints against 2D detections, per camera and pooled
    (:func:`semvol_cli.metrics.reprojection.reprojection_errors_px` on ``joints``).

    Returns
    -------
    dict
        ``{camera: {n, mean_px, median_px, p90_px, within}, ..., "all": {...}, "errors": (T, C, J) ndarray}``
        (``within``: the share within :data:`WITHIN_PX`).
    """
    from semvol_cli.metrics.reprojection import reprojection_errors_px

    err = reprojection_errors_px([rig[n] for n in names], joints3d, keypoints, min_conf=min_conf)[:, :, list(joints)]
    out: dict[str, Any] = {name: _stats(err[:, i]) for i, name in enumerate(names)}
    out["all"] = _stats(err)
    out["errors"] = err
    return out


def agreement_mm(ours: np.ndarray, reference: np.ndarray, *, joints: Sequence[int]) -> dict[str, Any]:
    """:func:`semvol_cli.metrics.reprojection.agreement_mm` over ``joints``, plus ``mpjpe_all26_mm``."""
    from semvol_cli.metrics.pose import mpjpe
    from semvol_cli.metrics.reprojection import agreement_mm as agreement

    out = agreement(ours, reference, joints=joints)
    all26 = mpjpe(ours, reference)
    out["mpjpe_all26_mm"] = round(float(all26), 1) if math.isfinite(all26) else None
    return out


def hull_stats(pvh_group, reference: np.ndarray, *, joints: Sequence[int], level: float = 0.5) -> dict[str, Any]:
    """The input PVH: frames with a subject, its volume, and how many reference joints it holds.

    Parameters
    ----------
    pvh_group : zarr.Group
        A ``pvh`` store (occupancy in channel 0) of the same frames as ``reference``.
    reference : (T, 26, 3) ndarray
        Triangulated joints, world metres.
    joints : sequence of int
    level : float
        Occupancy threshold.

    Returns
    -------
    dict
        ``present`` (frames), ``volume_m3_median`` (occupied volume), ``joints_inside`` (share of
        the reference joints within one voxel of an occupied voxel, over the present frames).
    """
    from semvol_cli.io.stores import semvol_attrs

    block = semvol_attrs(pvh_group)
    vs, shape = float(block["voxel_size_m"]), tuple(block["grid_shape"])
    present = np.asarray(pvh_group["present"][:])
    origin = np.asarray(pvh_group["origin"][:])
    volumes, inside = [], []
    for t in np.flatnonzero(present):
        occ = np.asarray(pvh_group["pvh"][t, 0]) >= level
        volumes.append(occ.sum() * vs**3)
        for p in reference[t, list(joints)]:
            if not np.isfinite(p).all():
                continue
            i, j, k = np.round((p - origin[t]) / vs).astype(int)
            if not all(0 <= v < n for v, n in zip((k, j, i), shape, strict=True)):
                inside.append(False)  # outside the cube
                continue
            inside.append(bool(occ[max(k - 1, 0):k + 2, max(j - 1, 0):j + 2, max(i - 1, 0):i + 2].any()))
    return {"present": int(present.sum()), "frames": int(len(present)),
            "volume_m3_median": round(float(np.median(volumes)), 4) if volumes else None,
            "joints_inside": round(float(np.mean(inside)), 3) if inside else None}


# ----------------------------------------------------------------------------------- the overlays
def overlay_image(image: np.ndarray, cam, detections: np.ndarray, layers: Sequence[tuple[str, np.ndarray, tuple]],
                  *, min_conf: float = MIN_CONF, side: int = 480) -> np.ndarray:
    """OpenPose's keypoints and 3D joints reprojected on a camera image, cropped around them.

    Parameters
    ----------
    image : (H, W, 3) uint8 ndarray
        BGR frame of ``cam``.
    cam : Camera
    detections : (26, 3) ndarray
        The detections mapped onto the 26 joints (``x, y``, confidence); those at or below
        ``min_conf`` are not drawn.
    layers : sequence of (str, (26, 3) ndarray, BGR tuple)
        3D joints (world metres) to project, drawn in order with crosses.
    side : int
        Pixels of the crop's longer side.

    Returns
    -------
    (h, w, 3) uint8 ndarray
        The crop, darkened, with the skeletons (no legend: :func:`legend_band`).
    """
    import cv2

    from semvol_cli.errors import check_shape
    from semvol_cli.imaging.plots import draw_skeleton

    check_shape("image", image, (None, None, 3))
    det = np.asarray(detections, dtype=np.float64)
    check_shape("detections", det, (26, 3))
    h, w = image.shape[:2]
    uv_det = np.where((det[:, 2] > min_conf)[:, None], det[:, :2], np.nan)
    projected = []
    for _, pts, _ in layers:
        uv, depth = cam.project(np.asarray(pts, dtype=np.float64))
        projected.append(np.where((depth > 0)[:, None], uv, np.nan))
    box = np.concatenate([uv_det, *projected])
    box = box[np.isfinite(box).all(axis=1) & (np.abs(box) < 4 * max(h, w)).all(axis=1)]
    x0, y0, x1, y1 = 0, 0, w, h
    if len(box):
        lo, hi = box.min(axis=0), box.max(axis=0)
        pad = 0.12 * float((hi - lo).max()) + 20
        x0, y0 = max(0, int(lo[0] - pad)), max(0, int(lo[1] - pad))
        x1, y1 = min(w, int(hi[0] + pad) + 1), min(h, int(hi[1] + pad) + 1)
        if x1 - x0 < 8 or y1 - y0 < 8:
            x0, y0, x1, y1 = 0, 0, w, h
    crop = image[y0:y1, x0:x1]
    s = side / max(crop.shape[:2])
    out = cv2.resize(crop, (max(1, round(crop.shape[1] * s)), max(1, round(crop.shape[0] * s))),
                     interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
    out = (0.75 * out).astype(np.uint8)  # darker, so that the skeletons show
    offset = np.array([x0, y0], dtype=np.float64)

    def to_crop(uv: np.ndarray) -> np.ndarray:
        return (uv - offset + 0.5) * s - 0.5

    thick = max(2, round(side / 240))
    out = draw_skeleton(out, to_crop(uv_det), OPENPOSE_COLOUR, marker="dot", thickness=thick)
    for (_, _, colour), uv in zip(layers, projected, strict=True):
        out = draw_skeleton(out, to_crop(uv), colour, marker="cross", thickness=thick)
    return out


def legend_band(width: int, entries: Sequence[tuple[str, tuple]], *, per_row: int) -> np.ndarray:
    """A white band of ``(label, colour)`` legend entries, ``per_row`` to a row."""
    from semvol_cli.imaging.plots import legend

    rows = [entries[i:i + per_row] for i in range(0, len(entries), per_row)]
    band = np.full((18 * len(rows) + 6, width, 3), 255, np.uint8)
    for r, row in enumerate(rows):
        legend(band, list(row), x=6, y=18 * (r + 1))
    return band


def _posterize(image: np.ndarray, levels: int = 24) -> np.ndarray:
    """Fewer grey levels per channel: a much smaller PNG of a photo, for the docs."""
    step = 256 / levels
    return (np.floor(image / step) * step + step / 2).clip(0, 255).astype(np.uint8)


def write_overlays(cap, stores: Stores, out: Path, *, frame: int, pair: ViewSet | None, min_conf: float = MIN_CONF,
                   side: int = 480) -> list[Path]:
    """``overlay_<camera>.png`` for every camera at take frame ``frame`` and ``overlay_montage.png``.

    Draws OpenPose (mapped onto the 26 joints), the triangulation and ours from all views and, when
    ``pair`` is given, from that pair of views.
    """
    import cv2

    from semvol_cli.imaging.overlays import montage
    from semvol_cli.imaging.plots import titled
    from semvol_cli.io.joints_csv import read_joints_csv
    from semvol_cli.io.stores import open_store, semvol_attrs

    lab = open_store(stores.labels, stage="labels")
    names = list(semvol_attrs(lab)["cameras"])
    stored = [int(f) for f in np.asarray(lab["frame_index"][:])]
    if frame not in stored:
        raise ValueError(f"--overlay-frame {frame} is not among the frames processed ({stored[0]}..{stored[-1]})")
    t = stored.index(frame)
    _, tri = read_joints_csv(stores.triangulation)
    everything = next(vs for vs in stores.view_sets if len(vs.views) == len(names))
    layers = [(f"triangulation ({len(names)} views)", tri[t], TRIANGULATION_COLOUR)]
    for vs, colour in ((everything, OURS_ALL_COLOUR), (pair, OURS_PAIR_COLOUR)):
        if vs is not None:
            joints = np.asarray(open_store(stores.results[vs.name], stage="result")["joints"][t])
            layers.append((f"ours ({vs.name})" if vs is pair else f"ours ({len(vs.views)} views)", joints, colour))
    entries = [("OpenPose (mapped to the 26)", OPENPOSE_COLOUR)] + [(label, colour) for label, _, colour in layers]
    written, views = [], []
    for c, name in enumerate(names):
        img = overlay_image(cap.read(name, frame), cap.rig[name], np.asarray(lab["keypoints"][t, c]), layers,
                            min_conf=min_conf, side=side)
        img = titled(img, f"{name}, frame {frame}")
        views.append(img)
        img = np.concatenate([img, legend_band(img.shape[1], entries, per_row=1)])
        path = out / f"overlay_{name}.png"
        cv2.imwrite(str(path), img, [cv2.IMWRITE_PNG_COMPRESSION, OVERLAY_PNG_LEVEL])
        written.append(path)
    row = montage(views)
    row = np.concatenate([row, legend_band(row.shape[1], entries, per_row=len(entries))])
    path = out / "overlay_montage.png"
    cv2.imwrite(str(path), row, [cv2.IMWRITE_PNG_COMPRESSION, OVERLAY_PNG_LEVEL])
    written.append(path)
    return written


def write_docs_image(montage_path: Path, out: Path, *, height: int = 380, max_bytes: int = 300_000) -> Path:
    """The montage downscaled to ``height`` and posterized, as a small PNG for the docs."""
    import cv2

    img = cv2.imread(str(montage_path), cv2.IMREAD_COLOR)
    for h in (height, int(height * 0.85), int(height * 0.7)):
        small = cv2.resize(img, (round(img.shape[1] * h / img.shape[0]), h), interpolation=cv2.INTER_AREA)
        ok, buf = cv2.imencode(".png", _posterize(small), [cv2.IMWRITE_PNG_COMPRESSION, 9])
        if ok and len(buf) <= max_bytes:
            break
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(buf.tobytes())
    return out


# ------------------------------------------------------------------------------------- the report
def evaluate(cap, stores: Stores, *, min_conf: float = MIN_CONF) -> dict[str, Any]:
    """Step 4: the reprojection and agreement figures of every view set (JSON-ready)."""
    from semvol_cli.io.joints_csv import read_joints_csv
    from semvol_cli.io.stores import open_store, semvol_attrs
    from semvol_cli.joints import JOINT_NAMES
    from semvol_cli.pipeline.fuse import fuse_with_labels
    from semvol_cli.pipeline.infer import lstm_joints_name
    from semvol_cli.pipeline.triangulate import summary_path, triangulate_keypoints

    lab = open_store(stores.labels, stage="labels")
    block = semvol_attrs(lab)
    names = list(block["cameras"])
    kp = np.asarray(lab["keypoints"][:], dtype=np.float64)
    frames = np.asarray(lab["frame_index"][:])
    fmt = block["detector"].get("keypoint_format", "body25b")
    measured = measured_joints(fmt)
    tri_frames, tri = read_joints_csv(stores.triangulation)
    if list(tri_frames) != list(frames):
        raise RuntimeError(f"{stores.triangulation} is not of the labels' frames; delete the cache")

    def strip(stats: dict[str, Any]) -> dict[str, Any]:
        return {k: v for k, v in stats.items() if k != "errors"}

    floor = reprojection_stats(cap.rig, names, tri, kp, joints=measured, min_conf=min_conf)
    per_joint_floor = {JOINT_NAMES[j]: _stats(floor["errors"][:, :, i])["median_px"] for i, j in enumerate(measured)}
    sets = {}
    for vs in stores.view_sets:
        res = open_store(stores.results[vs.name], stage="result")
        ours = np.asarray(res["joints"][:])
        raw = np.asarray(res["joints_raw"][:])
        net = np.asarray(res[lstm_joints_name(res)][:])
        rep = reprojection_stats(cap.rig, names, ours, kp, joints=measured, min_conf=min_conf)
        # what `semvol infer --labels` gives: the network's joints fused with the OpenPose detections of the views
        op = fuse_with_labels(net, np.asarray(res["frame_index"][:]), labels=stores.labels, rig=cap.rig,
                              views=list(vs.views), fps=cap.fps)
        rep_op = reprojection_stats(cap.rig, names, op.joints, kp, joints=measured, min_conf=min_conf)
        # the baseline a Pose2Sim user has with these views alone: triangulating their OpenPose detections
        cols = [names.index(v) for v in vs.views]
        tri_vs, _, _ = triangulate_keypoints(cap.rig.subset(list(vs.views)), kp[:, cols], min_conf=min_conf,
                                             threshold_px=THRESHOLD_PX)
        rep_tri = reprojection_stats(cap.rig, names, tri_vs, kp, joints=measured, min_conf=min_conf)
        sets[vs.name] = {
            "triangulation_of_views": {"reprojection": strip(rep_tri),
                                       "agreement": {k: v for k, v in agreement_mm(tri_vs, tri, joints=measured).items()
                                                     if k != "per_joint_mm"}},
            "with_openpose": {"reprojection": strip(rep_op),
                              "agreement": {k: v for k, v in agreement_mm(op.joints, tri, joints=measured).items()
                                            if k != "per_joint_mm"},
                              "fusion": op.record},
            "views": list(vs.views),
            "present": int(np.asarray(res["present"][:]).sum()),
            "reprojection": strip(rep),
            "reprojection_per_joint_median_px": {JOINT_NAMES[j]: _stats(rep["errors"][:, :, i])["median_px"]
                                                 for i, j in enumerate(measured)},
            "agreement": agreement_mm(ours, tri, joints=measured),
            "agreement_raw": {k: v for k, v in agreement_mm(raw, tri, joints=measured).items()
                              if k != "per_joint_mm"},
            "agreement_network": {k: v for k, v in agreement_mm(net, tri, joints=measured).items()
                                  if k != "per_joint_mm"},
            "fusion": semvol_attrs(res).get("fusion"),
            "hull": hull_stats(open_store(stores.pvh[vs.name], stage="pvh"), tri, joints=measured),
        }
    tri_summary = json.loads(summary_path(stores.triangulation).read_text(encoding="utf-8"))
    return {
        "frames": [int(f) for f in frames],
        "cameras": names,
        "keypoint_format": fmt,
        "min_conf": min_conf,
        "measured_joints": [JOINT_NAMES[j] for j in measured],
        "excluded_joints": [n for j, n in enumerate(JOINT_NAMES) if j not in measured],
        "detections_scored": {name: int(((kp[:, c, measured, 2] > min_conf)).sum()) for c, name in enumerate(names)},
        "triangulation": {"reprojection": strip(floor), "reprojection_per_joint_median_px": per_joint_floor,
                          "joint_frames": tri_summary["overall"]["joint_frames"], "of": tri_summary["overall"]["of"],
                          "inlier_views": {k: tri_summary["overall"][k] for k in ("median_px", "p90_px")},
                          "method": tri_summary["method"], "threshold_px": tri_summary["threshold_px"]},
        "view_sets": sets,
    }


def _num(v: Any, fmt: str = "{:.1f}") -> str:
    return "–" if v is None else fmt.format(v)


def results_markdown(results: dict[str, Any]) -> str:
    """``results.md``: the tables of :func:`evaluate`'s figures plus the run's inputs."""
    names = results["cameras"]
    sets = results["view_sets"]
    cfg = results["config"]
    lines = ["# Pose2Sim demo: our joints against OpenPose and its triangulation", "",
             f"Capture `{cfg['capture']}`, detections `{cfg['keypoints']}` ({results['keypoint_format']}), "
             f"calibration `{cfg['calibration']}`; frames {cfg['frames']} ({len(results['frames'])}); model "
             f"`{cfg['model']}` (sha256 {cfg['model_sha256'][:12]}); written {cfg['created']}.", "",
             f"Scored: the detections with confidence > {results['min_conf']} of the "
             f"{len(results['measured_joints'])} joints BODY_25B measures directly "
             f"({', '.join(results['measured_joints'])}); left out, as the import derives them from the others: "
             f"{', '.join(results['excluded_joints'])}. Detections scored per camera: "
             + ", ".join(f"{k} {v}" for k, v in results["detections_scored"].items()) + ".", "",
             "## Reprojection error against the OpenPose detections", "",
             f"Pixels, median / 90th percentile (share within {WITHIN_PX:g} px).", "",
             "| joints | " + " | ".join(names) + " | all |", "|---|" + "---:|" * (len(names) + 1)]

    def row(label: str, rep: dict[str, Any], used: Sequence[str] = ()) -> str:
        def cell(r: dict[str, Any]) -> str:
            share = _num(None if r["within"] is None else 100 * r["within"], "{:.0f}")
            return f"{_num(r['median_px'])} / {_num(r['p90_px'])} ({share} %)"

        cells = [cell(rep[n]) + (" *" if n in used else "") for n in names]
        return f"| {label} | " + " | ".join(cells) + f" | {cell(rep['all'])} |"

    tri = results["triangulation"]
    lines.append(row(f"triangulation, {len(names)} views (the floor)", tri["reprojection"]))
    for name, s in sets.items():
        lines.append(row(f"ours, {name}", s["reprojection"], s["views"] if len(s["views"]) < len(names) else ()))
    for key, label in (("triangulation_of_views", "OpenPose triangulated from"), ("with_openpose",
                                                                                "ours fused with OpenPose")):
        for name, s in sets.items():
            if key in s and len(s["views"]) < len(names):
                lines.append(row(f"{label} {name}", s[key]["reprojection"], s["views"]))
    lines += ["", "\\* a camera the model saw (pairs). The triangulation is scored on every confident detection, "
              f"also those its RANSAC rejected; on the views it kept (all 26 joints): median "
              f"{_num(tri['inlier_views']['median_px'])} px, 90th percentile {_num(tri['inlier_views']['p90_px'])} "
              f"px; {tri['joint_frames']} of {tri['of']} joint-frames triangulated.", "",
              "## Agreement with the triangulation (mm, our final joints: fused with the cpm's detections)", "",
              "| view set | frames | MPJPE | median | 90th pct | PA-MPJPE | MPJPE all 26 | network alone "
              "| raw MPJPE | mean offset x, y, z | input hull: present, m³ | reference joints in the hull |",
              "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|---|---:|"]
    for name, s in sets.items():
        a, h = s["agreement"], s["hull"]
        off = ", ".join(_num(v, "{:.0f}") for v in a["offset_mm"]) if a["offset_mm"] else "–"
        lines.append(f"| {name} | {a['frames']} | {_num(a['mpjpe_mm'])} | {_num(a['median_mm'])} | "
                     f"{_num(a['p90_mm'])} | {_num(a['pa_mpjpe_mm'])} | {_num(a['mpjpe_all26_mm'])} | "
                     f"{_num((s.get('agreement_network') or {}).get('mpjpe_mm'))} | "
                     f"{_num(s['agreement_raw']['mpjpe_mm'])} "
                     f"| {off} | {h['present']}/{h['frames']}, {_num(h['volume_m3_median'], '{:.3f}')} | "
                     f"{_num(None if h['joints_inside'] is None else 100 * h['joints_inside'], '{:.0f}')} % |")
    for key, label in (("triangulation_of_views", "OpenPose triangulated from these views alone"),
                       ("with_openpose", "ours fused with OpenPose")):
        for name, s in sets.items():
            if key not in s or (key == "triangulation_of_views" and len(s["views"]) == len(names)):
                continue
            a = s[key]["agreement"]
            lines.append(f"| {name}, {label} | {a['frames']} | {_num(a['mpjpe_mm'])} | "
                         f"{_num(a['median_mm'])} | {_num(a['p90_mm'])} | {_num(a['pa_mpjpe_mm'])} | "
                         f"{_num(a['mpjpe_all26_mm'])} | – | – | – | – | – |")
    lines += ["", "MPJPE, median, 90th percentile, PA-MPJPE and the offset over the measured joints; "
              "'network alone': the LSTM's joints before the fusion (`joints_lstm`); 'fused with OpenPose': the "
              "same joints fused with the OpenPose detections of the view set's cameras instead (`semvol infer "
              "--labels`), which the reference triangulates too, so that row is not independent of it — the "
              "reprojection into the cameras outside the view set (no *) is; "
              "'raw': before the LSTM; hull: frames with a subject, median occupied volume (≥ 0.5; an adult is "
              "about 0.07 m³) and the share of the triangulated measured joints within one voxel of it.", "",
              "## Per joint", "",
              "| joint | measured | triangulation reprojection (px) | "
              + " | ".join(f"ours {n}: reprojection (px), MPJPE (mm)" for n in sets) + " |",
              "|---|---|---:|" + "---:|" * len(sets)]
    for joint in list(next(iter(sets.values()))["agreement"]["per_joint_mm"]) if sets else []:
        m = joint in results["measured_joints"]
        cells = [_num(tri["reprojection_per_joint_median_px"].get(joint))]
        cells += [f"{_num(s['reprojection_per_joint_median_px'].get(joint))}, "
                  f"{_num(s['agreement']['per_joint_mm'][joint])}" for s in sets.values()]
        lines.append(f"| {joint} | {'yes' if m else 'no'} | " + " | ".join(cells) + " |")
    lines += ["", "Reprojection: median over the cameras and frames; MPJPE: mean over the frames (all 26 joints, the "
              "derived ones against the triangulation of the derived detections).", ""]
    if results.get("overlays"):
        lines += ["## Overlays", ""] + [f"![{Path(p).stem}]({Path(p).name})" for p in results["overlays"]] + [""]
    if results.get("seconds"):
        lines += ["## Time", "", "Steps run this time (s): "
                  + ", ".join(f"{k} {v}" for k, v in results["seconds"].items()) + "; the rest came from "
                  "`cache/`.", ""]
    return "\n".join(lines)


def run(cap, out: Path, *, loaded, starts: Sequence[str] | None = None, all_views: bool = True,
        keypoints_dir: Path = KEYPOINTS, overlay_frame: int | None = None, min_conf: float = MIN_CONF,
        threshold_px: float = THRESHOLD_PX) -> dict[str, Any]:
    """Steps 1-5 on an open capture: stores (cached in ``out/cache``), figures, overlays, report.

    Returns
    -------
    dict
        The content of ``results.json``.
    """
    import datetime

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sets = view_sets(cap.rig, starts, all_views=all_views)
    if not any(len(vs.views) == len(cap.rig) for vs in sets):
        raise ValueError("the overlays and the report need the all-views set")
    t0 = time.perf_counter()
    stores = prepare_stores(cap, out / "cache" / frames_tag(cap.frames), loaded=loaded, sets=sets,
                            keypoints_dir=keypoints_dir, min_conf=min_conf, threshold_px=threshold_px)
    results = evaluate(cap, stores, min_conf=min_conf)
    frame = overlay_frame if overlay_frame is not None else cap.frames[len(cap.frames) // 2]
    pairs = [vs for vs in sets if len(vs.views) == 2]
    overlays = write_overlays(cap, stores, out, frame=frame, pair=pairs[0] if pairs else None, min_conf=min_conf)
    results["config"] = {
        "capture": str(cap.root), "keypoints": str(keypoints_dir), "calibration": str(cap.calibration),
        "frames": f"{cap.frames.start}:{cap.frames.stop}:{cap.frames.step}", "model": str(loaded.path),
        "model_sha256": hashlib.sha256(Path(loaded.path).read_bytes()).hexdigest(),
        "triangulation": {"min_conf": min_conf, "threshold_px": threshold_px},
        "overlay_frame": int(frame), "created": datetime.datetime.now().isoformat(timespec="seconds"),
        "load_average": [round(v, 2) for v in os.getloadavg()],
    }
    results["overlays"] = [str(p.relative_to(out)) for p in overlays]
    results["seconds"] = stores.seconds | {"total": round(time.perf_counter() - t0, 1)}
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    (out / "results.md").write_text(results_markdown(results), encoding="utf-8")
    log.info("wrote %s and %s", out / "results.md", out / "results.json")
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", "--output", type=Path, default=ROOT.parent / "runs" / "pose2sim_agreement")
    ap.add_argument("--capture", type=Path, default=CAPTURE)
    ap.add_argument("--keypoints", type=Path, default=KEYPOINTS)
    ap.add_argument("--frames", default=None, help="START:STOP[:STEP] (default: all 100)")
    ap.add_argument("--starts", default="all", help="start views of the 2-view pairs: all, none, or a,b")
    ap.add_argument("--model", type=Path, default=None, help="weights (default: the packaged model)")
    ap.add_argument("--overlay-frame", type=int, default=None, help="take frame of the overlays (default: middle)")
    ap.add_argument("--min-conf", type=float, default=MIN_CONF)
    ap.add_argument("--docs-image", type=Path, default=None, help="also write the montage, small, here")
    ap.add_argument("--nice", type=int, default=10, help="added niceness (0: none)")
    args = ap.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s", datefmt="%H:%M:%S")
    if args.nice:
        os.nice(args.nice)
    import torch

    from semvol_cli.io.capture import load_capture
    from semvol_cli.pipeline.infer import load_trained
    from semvol_cli.pipeline.selection import parse_frames

    torch.set_num_threads(1)
    with load_capture(args.capture, frames=slice(0, None)) as probe:
        frames = parse_frames(args.frames, probe.frame_count)
    starts = None if args.starts == "all" else [] if args.starts == "none" else args.starts.split(",")
    loaded = load_trained(args.model, device="cpu")
    with load_capture(args.capture, frames=frames) as cap:
        results = run(cap, args.output, loaded=loaded, starts=starts, keypoints_dir=args.keypoints,
                      overlay_frame=args.overlay_frame, min_conf=args.min_conf)
    if args.docs_image:
        path = write_docs_image(args.output / "overlay_montage.png", args.docs_image)
        log.info("%s: %.0f kB", path, path.stat().st_size / 1e3)
    print(results_markdown(results))


if __name__ == "__main__":
    main()
