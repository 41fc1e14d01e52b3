"""The report side of ``semvol evaluate``: summary.md and the PNG plots of each store.

:mod:`semvol_cli.evaluation.evaluate` reads the stores and the ground truth and computes the metrics;
this module turns them into files:

* :func:`summary_markdown` — the Markdown tables of ``summary.md``, from the ``metrics.json``
  dictionary;
* :func:`write_plots` — per store: MPJPE per frame and per joint, and for each rendered frame the
  volume projections (:func:`volumes_image`) and the joints reprojected on a camera image
  (:func:`reprojection_image`).

Drawing is done with OpenCV (:mod:`semvol_cli.imaging.plots`); colours are BGR.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Mapping, Sequence
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from semvol_cli.errors import FrameReadError
from semvol_cli.imaging.plots import bar_chart, draw_skeleton, legend, line_chart, tile, titled, volume_mip
from semvol_cli.joints import JOINT_NAMES
from semvol_cli.metrics.pose import PoseSummary

__all__ = ["Progress", "VolumeSource", "reprojection_image", "summary_markdown", "volumes_image", "write_plots",
           "write_png", "write_report"]

log = logging.getLogger(__name__)

#: ``progress(description, total)`` -> context manager yielding ``advance(n)``
Progress = Callable[[str, int], AbstractContextManager[Callable[[int], None]]]
_TRUE_COLOUR = (40, 170, 40)
_EST_COLOUR = (40, 40, 220)
_RAW_COLOUR = (0, 140, 255)
_LSTM_COLOUR = (200, 120, 0)


class VolumeSource(Protocol):
    """Per-frame volumes of a store, looked up by take frame (``evaluate_inputs.Volumes``)."""

    index: dict[int, int]
    shape: tuple[int, ...]

    def grid(self, frame: int) -> Any: ...  # VoxelGrid, or None where the frame has no subject

    def read(self, frame: int) -> np.ndarray: ...  # (Z, Y, X) float32 probability


# ------------------------------------------------------------------------------------ summary.md
def _pose_row(p: dict[str, Any], keys: list[str]) -> list[str]:
    def num(v, fmt="{:.1f}"):
        return "–" if v is None or not math.isfinite(v) else fmt.format(v)

    return [num(p["mpjpe_mm"]), num(p["pa_mpjpe_mm"])] + [num(100 * p["pck"][k]) for k in keys]


def summary_markdown(metrics: dict[str, Any]) -> str:
    """The text of ``summary.md``: one table row per store and the pooled frames, then the inputs.

    Parameters
    ----------
    metrics : dict
        The ``metrics.json`` content (JSON-ready: missing values are None).
    """
    keys = [f"{t:g}" for t in metrics["options"]["thresholds_mm"]]

    def num(v, fmt):
        return "–" if v is None or not (isinstance(v, (int, float)) and math.isfinite(v)) else fmt.format(v)

    head = ["store", "sequence", "frames", "MPJPE (mm)", "PA-MPJPE (mm)"] + [f"PCK@{k} (%)" for k in keys]
    lines = ["# semvol evaluate", "", f"Written {metrics['created']} by {metrics['software']}.", "",
             "## Final joints (`joints`: fused with the 2D detections where the store did) and volumes", "",
             "| " + " | ".join(head + ["volume MSE ×10⁻³", "IoU"]) + " |",
             "|" + "|".join(["---"] * 2 + ["---:"] * (len(head) - 2 + 2)) + "|"]
    rows = [(s["name"], s["sequence"], s["frames"]["scored"], s["joints"], s["volume"]) for s in metrics["stores"]]
    o = metrics["overall"]
    rows.append(("**all (pooled frames)**", "", o["frames_scored"], o["joints"], o["volume"]))
    for name, seq, n, pj, vol in rows:
        lines.append("| " + " | ".join([name, seq, str(n)] + _pose_row(pj, keys) +
                                       [num(vol["mse_x1e3"], "{:.3f}"), num(vol["iou"], "{:.3f}")]) + " |")
    for key, title in (("joints_lstm", "The network's joints (`joints_lstm`, after the LSTM, before the fusion)"),
                       ("joints_raw", "Raw joints (`joints_raw`, before the LSTM)")):
        lines += ["", f"## {title}", "",
                  "| " + " | ".join(head) + " |", "|" + "|".join(["---"] * 2 + ["---:"] * (len(head) - 2)) + "|"]
        rows = [(s["name"], s["sequence"], s["frames"]["scored"], s[key]) for s in metrics["stores"]]
        rows.append(("**all (pooled frames)**", "", o["frames_scored"], o[key]))
        for name, seq, n, pj in rows:
            lines.append("| " + " | ".join([name, seq, str(n)] + _pose_row(pj, keys)) + " |")
    lines += ["", "## Inputs", ""]
    for s in metrics["stores"]:
        ref = s["reference_pvh"]
        ref_txt = {"given": f"given: {ref['path']}", "built": "built from the capture with all cameras"
                   + (f" (kept: {ref['path']})" if ref["path"] else "")}.get(ref["source"], "none (no volume MSE)")
        v = s["volume"]
        occ = f"`{s['occupancy']}`" if s["occupancy"] else "none (no IoU)"
        in_mse = None if v["input_pvh_mse"] is None else v["input_pvh_mse"] * 1e3
        lines += [f"- **{s['name']}**: `{s['result']}` against `{s['capture']}` ({s['truth']}); "
                  f"{s['frames']['total']} frames, {s['frames']['present']} with a subject, {s['frames']['scored']} "
                  f"scored; reference PVH: {ref_txt}; true occupancy: {occ}; input PVH: MSE ×10⁻³ "
                  f"{num(in_mse, '{:.3f}')}, IoU {num(v['input_pvh_iou'], '{:.3f}')}; reference PVH IoU "
                  f"{num(v['reference_pvh_iou'], '{:.3f}')}"]
        if s["plots"]:
            lines.append("  - plots: " + ", ".join(f"[{Path(p).name}]({p})" for p in s["plots"]))
    lines += ["", "MPJPE and PA-MPJPE in millimetres over the frames with a subject; PCK: share of the joints within "
              "each distance; volume MSE of the refined occupancy against the all-camera PVH on the same grids; IoU "
              f"at {metrics['options']['iou_threshold']} against the true occupancy "
              f"({metrics['options']['resample']} resampling). See docs/evaluation.md.", ""]
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------- plots
def write_report(folder: Path, metrics: dict[str, Any], markdown: str) -> None:
    """``metrics.json`` (strict JSON: undefined values must already be None) and ``summary.md`` of a report."""
    import json

    (folder / "metrics.json").write_text(json.dumps(metrics, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    (folder / "summary.md").write_text(markdown, encoding="utf-8")


def write_png(path: Path, image: np.ndarray) -> Path:
    """Write a BGR image as PNG (a :class:`~semvol_cli.errors.FrameReadError` if OpenCV cannot encode it)."""
    import cv2

    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise FrameReadError(f"{path}: OpenCV could not encode the plot")
    path.write_bytes(buf.tobytes())
    return path


def _panels(frame: int, result: VolumeSource, truth_volumes: Mapping[int, np.ndarray],
            reference: VolumeSource | None, source_pvh: VolumeSource | None) -> list[tuple[str, np.ndarray | None]]:
    """The volumes shown for a frame, by title; None where one is not available."""
    grid = result.grid(frame)
    panels: list[tuple[str, np.ndarray | None]] = []
    for title, src in (("input PVH", source_pvh), ("refined", result), ("truth", None), ("reference PVH", reference)):
        if title == "truth":
            vol = truth_volumes.get(frame)
        elif src is not None and grid is not None and src.grid(frame) is not None:
            vol = src.read(frame)
        else:
            vol = None
        panels.append((title, vol))
    return panels


def volumes_image(name: str, frame: int, panels: Sequence[tuple[str, np.ndarray | None]],
                  shape: tuple[int, int, int]) -> np.ndarray:
    """Side-by-side maximum projections of a frame's volumes, front (x, z) over side (y, z).

    Parameters
    ----------
    name, frame : str, int
        For the caption.
    panels : sequence of (str, (Z, Y, X) ndarray or None)
        Title and probability volume of each column. A missing ``"reference PVH"`` is left
        out; any other missing volume is drawn empty with ``(n/a)`` in its title.
    shape : tuple of int
        ``(Z, Y, X)`` of the empty volume drawn for a missing one.

    Returns
    -------
    (H, W, 3) uint8 ndarray
    """
    cols = []
    for title, vol in panels:
        if vol is None:
            if title == "reference PVH":
                continue
            vol = np.zeros(shape, np.float32)
            title += " (n/a)"
        front, side = volume_mip(vol, axis="y"), volume_mip(vol, axis="x")
        cols.append(titled(tile([[front], [side]], gap=2), title))
    return titled(tile([cols]), f"{name} frame {frame}: max. projections, front (x, z) over side (y, z); "
                                "0 black, 1 yellow")


def reprojection_image(image: np.ndarray, cam, truth: np.ndarray, joints: np.ndarray, raw: np.ndarray, *,
                       side: int = 480) -> np.ndarray:
    """The three skeletons projected on the camera image, cropped around them and scaled so that the
    crop's longer side is ``side`` pixels.

    Parameters
    ----------
    image : (H, W, 3) uint8 ndarray
        The camera's frame (BGR).
    cam : Camera
        Projects world points (``cam.project``).
    truth, joints, raw : (26, 3) ndarray
        True, estimated (after the LSTM) and raw joints in metres; NaN where missing.
    side : int
        Pixels of the crop's longer side.

    Returns
    -------
    (h, w, 3) uint8 ndarray
    """
    import cv2

    projected = []
    for pts in (truth, raw, joints):
        uv, depth = cam.project(np.asarray(pts, dtype=np.float64))
        projected.append(np.where((depth > 0)[:, None], uv, np.nan))
    h, w = image.shape[:2]
    box = np.concatenate(projected)
    box = box[np.isfinite(box).all(axis=1)]
    box = box[(box[:, 0] > -w) & (box[:, 0] < 2 * w) & (box[:, 1] > -h) & (box[:, 1] < 2 * h)]
    if len(box):
        lo, hi = box.min(axis=0), box.max(axis=0)
        pad = 0.25 * float((hi - lo).max()) + 20
        x0, y0 = (max(0, int(v)) for v in np.floor(lo - pad))
        x1, y1 = min(w, int(np.ceil(hi[0] + pad))), min(h, int(np.ceil(hi[1] + pad)))
        if x1 - x0 < 8 or y1 - y0 < 8:
            x0, y0, x1, y1 = 0, 0, w, h
    else:
        x0, y0, x1, y1 = 0, 0, w, h
    crop = image[y0:y1, x0:x1]
    s = side / max(crop.shape[:2])
    out = cv2.resize(crop, (max(1, round(crop.shape[1] * s)), max(1, round(crop.shape[0] * s))),
                     interpolation=cv2.INTER_LINEAR if s > 1 else cv2.INTER_AREA)
    offset = np.array([x0, y0], dtype=np.float64)
    # the truth last and thin, so that it shows over estimates close to it
    for k, colour, marker in ((1, _RAW_COLOUR, "cross"), (2, _EST_COLOUR, "cross"), (0, _TRUE_COLOUR, "dot")):
        out = draw_skeleton(out, (projected[k] - offset + 0.5) * s - 0.5, colour, marker=marker,
                            thickness=1 if k == 0 else None)
    return out


def write_plots(store_dir: Path, name: str, *, frames: np.ndarray, scored: np.ndarray,
                pose: Mapping[str, PoseSummary], render: Sequence[int], result: VolumeSource,
                truth_volumes: Mapping[int, np.ndarray], reference: VolumeSource | None,
                source_pvh: VolumeSource | None, capture, camera: str | None, estimates: Mapping[str, np.ndarray],
                truth_joints: np.ndarray, progress: Progress) -> list[Path]:
    """Write the PNG plots of one store into ``store_dir``.

    Parameters
    ----------
    store_dir : Path
        Existing folder of the store's plots.
    name : str
        The store's name in the report (captions).
    frames : (T,) int ndarray
        The store's ``frame_index``.
    scored : (T,) bool ndarray
        Frames scored by ``pose``.
    pose : mapping
        ``"joints"``, ``"joints_lstm"`` and ``"joints_raw"`` summaries over the scored frames.
    render : sequence of int
        Take frames to render (volumes and, with a ``capture`` and ``camera``, reprojections).
    result, reference, source_pvh : VolumeSource
        Refined, reference (optional) and input PVH (optional) volumes.
    truth_volumes : mapping
        Take frame -> true occupancy on the result's grid, ``(Z, Y, X)``, for the rendered frames.
    capture : Capture or None
        Where the camera images come from; None draws no reprojection.
    camera : str or None
        Camera of the reprojection.
    estimates : mapping
        ``"joints"`` and ``"joints_raw"``, ``(T, 26, 3)`` in metres.
    truth_joints : (T, 26, 3) ndarray
        True joints aligned with ``frames``.
    progress : Progress

    Returns
    -------
    list of Path
        The files written.
    """
    written = []
    x = frames[scored].astype(np.float64)
    img = line_chart(x, [("joints", np.asarray(pose["joints"].mpjpe("frame")), _EST_COLOUR),
                         ("joints_lstm", np.asarray(pose["joints_lstm"].mpjpe("frame")), _LSTM_COLOUR),
                         ("joints_raw", np.asarray(pose["joints_raw"].mpjpe("frame")), _RAW_COLOUR)],
                     title=f"{name}: MPJPE per frame", xlabel="frame", ylabel="mm")
    written.append(write_png(store_dir / "per_frame_error.png", img))
    img = bar_chart(list(JOINT_NAMES), [("joints", np.asarray(pose["joints"].mpjpe("joint")), _EST_COLOUR),
                                        ("joints_lstm", np.asarray(pose["joints_lstm"].mpjpe("joint")), _LSTM_COLOUR),
                                        ("joints_raw", np.asarray(pose["joints_raw"].mpjpe("joint")), _RAW_COLOUR)],
                    title=f"{name}: MPJPE per joint", xlabel="mm")
    written.append(write_png(store_dir / "per_joint_error.png", img))

    with progress(f"renders {name}", len(render)) as advance:
        for f in render:
            t = result.index[f]
            img = volumes_image(name, f, _panels(f, result, truth_volumes, reference, source_pvh), result.shape)
            written.append(write_png(store_dir / f"volumes_f{f:04d}.png", img))
            if capture is not None and camera is not None:
                cam = capture.rig[camera]
                image = capture.read(camera, f)
                img = reprojection_image(image, cam, truth_joints[t], estimates["joints"][t],
                                         estimates["joints_raw"][t])
                legend(img, [("truth", _TRUE_COLOUR), ("joints", _EST_COLOUR), ("joints_raw", _RAW_COLOUR)],
                       x=8, y=img.shape[0] - 8)
                written.append(write_png(store_dir / f"joints_f{f:04d}_{camera}.png",
                                          titled(img, f"{name} frame {f}, camera {camera}")))
            advance(1)
    log.info("drew %d plots of %s", len(written), name)
    return written
