"""The report side of ``semvol evaluate-2d``: summary.md, the overlays and the per-joint chart.

:mod:`semvol_cli.evaluation.evaluate_2d` scores the stores; this module turns the figures into files.
Drawing is done with OpenCV (:mod:`semvol_cli.imaging.plots`); colours are BGR.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.errors import ConfigError
from semvol_cli.evaluation.evaluate_report import write_png
from semvol_cli.imaging.plots import bar_chart, draw_skeleton, legend, tile, titled
from semvol_cli.joints import JOINT_NAMES

__all__ = ["overlay_image", "summary_markdown", "write_plots"]

log = logging.getLogger(__name__)

DETECTION_COLOUR = (0, 215, 255)
REFERENCE_COLOUR = (40, 170, 40)
BASELINE_COLOUR = (0, 120, 255)
OURS_COLOUR = (40, 40, 220)


# ------------------------------------------------------------------------------------ summary.md
def _num(v: Any, fmt: str = "{:.1f}") -> str:
    return "–" if v is None or not (isinstance(v, (int, float)) and math.isfinite(v)) else fmt.format(v)


def summary_markdown(metrics: dict[str, Any]) -> str:
    """The text of ``summary.md`` from the ``metrics.json`` dictionary: one table per store."""
    opts = metrics["options"]
    within = f"{opts['within_px']:g}"
    lines = ["# semvol evaluate-2d", "", f"Written {metrics['created']} by {metrics['software']}.", "",
             "Reprojection error (pixels) of each estimate's joints against the confident detections "
             f"(confidence > {opts['min_conf']:g}) of the cameras the result was made from (*input*) and of the "
             "others (*held out*: the estimate never saw them), and agreement (mm) with the triangulation of "
             "the detections of all cameras (the reference). No 3D ground truth is involved.", ""]
    for s in metrics["stores"]:
        held = ", ".join(s["held_out_views"]) or "none"
        lines += [f"## {s['name']}", "",
                  f"`{s['store']}`: {s['frames']} frames ({s['present']} with a subject), input views "
                  f"{', '.join(s['input_views']) or 'none'}, held out {held}; labels `{s['labels']}` "
                  f"({s['detector'] or 'unknown detector'}), {len(s['scored_joints'])} joints scored.", "",
                  "| estimate | input median (px) | held-out median (px) | held-out p90 (px) | "
                  f"held-out ≤{within} px | MPJPE vs reference (mm) | PA-MPJPE (mm) |",
                  "|---|---:|---:|---:|---:|---:|---:|"]
        for key in ("no_held_out", "no_reference"):
            if key in s:
                lines += [f"**Note:** {s[key]}.", ""]
        rows = [(metrics["estimates"][k], e) for k, e in s["estimates"].items()]
        if "reference" in s:
            rows.append((s["reference"]["what"] + " (reference)", {"reprojection": s["reference"]["reprojection"]}))
        for title, e in rows:
            rep, agr = e["reprojection"], e.get("agreement") or {}
            share = rep["held_out"]["within"]
            lines.append(f"| {title} | {_num(rep['input_views']['median_px'])} | {_num(rep['held_out']['median_px'])}"
                         f" | {_num(rep['held_out']['p90_px'])} | {_num(None if share is None else 100 * share)} %"
                         f" | {_num(agr.get('mpjpe_mm'))} | {_num(agr.get('pa_mpjpe_mm'))} |")
        lines += ["", "Per camera (median px, final joints): " + ", ".join(
            f"{c} {_num(v['median_px'])}" for c, v in s["estimates"]["joints"]["reprojection"]["per_camera"].items())]
        if s["plots"]:
            lines.append("Plots: " + ", ".join(f"[{Path(p).name}]({p})" for p in s["plots"]))
        lines.append("")
    lines += ["See docs/evaluation.md (“Without 3D ground truth”).", ""]
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------- plots
def overlay_image(image: np.ndarray, layers: Sequence[tuple[np.ndarray, tuple[int, int, int], str]], *,
                  side: int = 480) -> np.ndarray:
    """Skeletons drawn over a camera image, cropped around them, the crop's longer side ``side`` px.

    Parameters
    ----------
    image : (H, W, 3) uint8 ndarray
        The camera's frame (BGR).
    layers : sequence of ((26, 2) ndarray, BGR colour, marker)
        Pixel positions (NaN where missing), drawn in order; marker ``"dot"`` or ``"cross"``.
    side : int

    Returns
    -------
    (h, w, 3) uint8 ndarray
    """
    import cv2

    h, w = image.shape[:2]
    box = np.concatenate([np.asarray(uv, dtype=np.float64) for uv, _, _ in layers]) if layers else np.zeros((0, 2))
    box = box[np.isfinite(box).all(axis=1)]
    box = box[(box[:, 0] > -w) & (box[:, 0] < 2 * w) & (box[:, 1] > -h) & (box[:, 1] < 2 * h)]
    x0, y0, x1, y1 = 0, 0, w, h
    if len(box):
        lo, hi = box.min(axis=0), box.max(axis=0)
        pad = 0.2 * float((hi - lo).max()) + 20
        cx0, cy0 = (max(0, int(v)) for v in np.floor(lo - pad))
        cx1, cy1 = min(w, int(np.ceil(hi[0] + pad))), min(h, int(np.ceil(hi[1] + pad)))
        if cx1 - cx0 >= 8 and cy1 - cy0 >= 8:
            x0, y0, x1, y1 = cx0, cy0, cx1, cy1
    crop = image[y0:y1, x0:x1]
    s = side / max(crop.shape[:2])
    out = cv2.resize(crop, (max(1, round(crop.shape[1] * s)), max(1, round(crop.shape[0] * s))),
                     interpolation=cv2.INTER_LINEAR if s > 1 else cv2.INTER_AREA)
    offset = np.array([x0, y0], dtype=np.float64)
    for uv, colour, marker in layers:
        out = draw_skeleton(out, (np.asarray(uv, dtype=np.float64) - offset + 0.5) * s - 0.5, colour, marker=marker)
    return out


def _projected(cam, joints: np.ndarray | None) -> np.ndarray | None:
    if joints is None:
        return None
    uv, depth = cam.project(np.asarray(joints, dtype=np.float64))
    return np.where((depth > 0)[:, None], uv, np.nan)


def write_plots(folder: Path, name: str, cap, *, rig, names: Sequence[str], views: Sequence[str],
                frames: np.ndarray, present: np.ndarray, keypoints: np.ndarray,
                estimates: Mapping[str, np.ndarray], reference: np.ndarray | None, scored: Sequence[int],
                record: dict[str, Any], options: Any) -> list[str]:
    """Overlays of one frame per camera and the held-out per-joint chart; paths relative to the
    report folder (``<name>/...``)."""
    folder.mkdir(parents=True, exist_ok=True)
    written: list[str] = []
    if options.overlay_frame is not None:
        hits = np.flatnonzero(frames == options.overlay_frame)
        if not hits.size:
            raise ConfigError(f"--overlay-frame {options.overlay_frame} is not a frame of {record['store']} "
                              f"(it holds {int(frames.min())}..{int(frames.max())})" if len(frames) else
                              f"--overlay-frame: {record['store']} holds no frames")
        t = int(hits[0])
    else:
        shown = np.flatnonzero(present) if present.any() else np.arange(len(frames))
        t = int(shown[len(shown) // 2]) if len(shown) else -1
    cells = []
    if t >= 0:
        frame = int(frames[t])
        for i, cam_name in enumerate(names):
            cam = rig[cam_name]
            try:
                image = cap.read(cam_name, frame)
            except Exception as exc:  # noqa: BLE001 - a plot must not sink the report
                log.warning("%s: no overlay of %s frame %d (%s)", name, cam_name, frame, exc)
                continue
            det = keypoints[t, i, :, :2].copy()
            det[~(keypoints[t, i, :, 2] > options.min_conf)] = np.nan
            layers = [(det, DETECTION_COLOUR, "dot")]
            for joints, colour in ((reference, REFERENCE_COLOUR), (estimates.get("baseline"), BASELINE_COLOUR),
                                   (estimates["joints"], OURS_COLOUR)):
                uv = _projected(cam, None if joints is None else joints[t])
                if uv is not None:
                    layers.append((uv, colour, "cross"))
            role = "input" if cam_name in views else "held out"
            img = titled(overlay_image(image, layers), f"{cam_name} ({role}), frame {frame}")
            path = folder / f"overlay_{cam_name}.png"
            write_png(path, img)
            written.append(f"{name}/{path.name}")
            cells.append(img)
    if cells:
        entries = [("detections", DETECTION_COLOUR), ("reference", REFERENCE_COLOUR),
                   ("baseline", BASELINE_COLOUR), ("ours", OURS_COLOUR)]
        montage = tile([cells[k:k + 4] for k in range(0, len(cells), 4)])
        band = np.full((24, montage.shape[1], 3), 255, dtype=np.uint8)
        legend(band, entries if reference is not None else [e for e in entries if e[0] != "reference"], x=8, y=17)
        write_png(folder / "overlay_montage.png", np.concatenate([band, montage]))
        written.append(f"{name}/overlay_montage.png")
    per_joint = {k: e["reprojection"]["per_joint_median_px"] for k, e in record["estimates"].items()}
    labels = [JOINT_NAMES[j] for j in scored]
    series = [(title, np.array([np.nan if per_joint[k][n] is None else per_joint[k][n] for n in labels]), colour)
              for k, title, colour in (("joints", "ours", OURS_COLOUR), ("baseline", "baseline", BASELINE_COLOUR))
              if k in per_joint]
    where = "held-out" if record["held_out_views"] else "input (no held-out)"
    chart = bar_chart(labels, series, title=f"{name}: median reprojection error per joint, {where} views",
                      xlabel="pixels")
    chart_name = "held_out_per_joint.png" if record["held_out_views"] else "input_views_per_joint.png"
    write_png(folder / chart_name, chart)
    written.append(f"{name}/{chart_name}")
    return written
