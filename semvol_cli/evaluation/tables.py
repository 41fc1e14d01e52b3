"""The paper's Tables 1-4 on a synthetic TotalCapture-like split: rows, published numbers, cells, Markdown.

``benchmarks/paper_tables.py`` trains and evaluates every row; this module holds what does not
depend on how the numbers were made:

* :data:`TABLES` -- the four tables (Table 3 with a second part, ``3b``, the IoU beyond the paper)
  and their rows (:class:`RowSpec`), each with the numbers the paper prints for it where it prints
  any (the tables ``tab:totalcaptureResults``, ``tab:totalcaptureSplitResults``, ``tab:QuantTC`` and
  ``tab:H36mResults`` of ``shared/paper/semantic-3d-body-minimal-cameras.tex``; a test checks them);
* :func:`cells` -- a row's cells from per-capture contributions: the six columns seen (S1-S3) /
  unseen (S4-S5) x Walking / Freestyle / Acting (the paper's W2, FS3, A3, the held-out sequences of
  ``semvol synth dataset``) and the mean, each **pooled**: the sum of the per-item values over the
  number of items (joint errors over the (frame, joint) pairs scored, volume errors over the
  frames), as the paper's mean column is (21.4 mm while its six cells average 22.5);
* :func:`pose_contributions`, :func:`volume_contributions` -- those contributions from a
  ``metrics.json`` of ``semvol evaluate`` (:mod:`semvol_cli.evaluation.evaluate`);
  :func:`triangulation_contribution` from a triangulated joints CSV and the truth;
* :func:`target_checks` -- the issue's targets (the 2-camera model against the 2-camera
  triangulation, and the sign of every ablation step the paper reports);
* :func:`render_markdown` -- ``tables.md``, our number and the paper's in brackets in each cell.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from semvol_cli.imaging.mattes import MatteConfig
from semvol_cli.io.capture import load_capture
from semvol_cli.metrics.pose import summarize_pose
from semvol_cli.pipeline.jobs import run_jobs, single_thread
from semvol_cli.pipeline.label import write_label_store
from semvol_cli.pipeline.labellers import make_labeller
from semvol_cli.pipeline.mattes import write_mattes_store
from semvol_cli.pipeline.pvh import PVHStoreConfig, build_pvh_store
from semvol_cli.pipeline.triangulate import summary_path, triangulate_label_store
from semvol_cli.training.pairs import PairsConfig
from semvol_cli.volume.grid import GridConfig
from semvol_cli.volume.pvh import PVHConfig
from semvol_cli.volume.semantic import SemanticConfig, SemanticForm

__all__ = [
    "CELL_KEYS", "COLUMNS", "Check", "Contribution", "RowResult", "RowSpec", "TABLES", "TableSpec", "TestCaptureJob",
    "all_rows", "capture_views", "cells", "pose_contributions", "prepare_test_capture", "render_markdown",
    "render_table", "run_jobs", "single_thread", "target_checks", "triangulation_contribution",
    "volume_contributions",
]

#: (key, split, group, heading): the paper's six columns; "mean" pools them
COLUMNS: tuple[tuple[str, str, str, str], ...] = (
    ("seen_W2", "test_seen", "Walking", "W2"),
    ("seen_FS3", "test_seen", "Freestyle", "FS3"),
    ("seen_A3", "test_seen", "Acting", "A3"),
    ("unseen_W2", "test_unseen", "Walking", "W2"),
    ("unseen_FS3", "test_unseen", "Freestyle", "FS3"),
    ("unseen_A3", "test_unseen", "Acting", "A3"),
)
MEAN = "mean"
CELL_KEYS = tuple(c[0] for c in COLUMNS) + (MEAN,)
#: a row with numbers
OK = "ok"


@dataclass(frozen=True, kw_only=True)
class RowSpec:
    """One row of a table.

    Parameters
    ----------
    key : str
        Unique over all tables (``tables.json`` is keyed by it).
    label : str
        What the row is, as in our tables.
    cams : str
        Input cameras: a count, or ``"all"`` (every camera of the rig, 8 in ``ring8``).
    paper : tuple of (float or None), optional
        The paper's six cells and mean (:data:`CELL_KEYS` order), None where it prints none.
    paper_label : str, optional
        The paper's name of the row, where it differs.
    """

    key: str
    label: str
    cams: str
    paper: tuple[float | None, ...] | None = None
    paper_label: str | None = None

    def __post_init__(self) -> None:
        if self.paper is not None and len(self.paper) != len(CELL_KEYS):
            raise ValueError(f"row {self.key}: the paper's numbers need {len(CELL_KEYS)} values, got "
                             f"{len(self.paper)}")


@dataclass(frozen=True, kw_only=True)
class TableSpec:
    key: str
    title: str
    unit: str
    digits: int
    rows: tuple[RowSpec, ...]
    notes: tuple[str, ...] = ()


def _p(*values: float | None) -> tuple[float | None, ...]:
    return tuple(values)


TABLES: tuple[TableSpec, ...] = (
    TableSpec(
        key="1", title="Table 1: pose error against other approaches (paper Tab. 1)", unit="MPJPE (mm)", digits=1,
        rows=(
            RowSpec(key="t1_tri_2", label="Triangulation of cpm detections (DLT)", cams="2"),
            RowSpec(key="t1_tri_smooth_2", label="the same, smoothed in time as the fused joints", cams="2"),
            RowSpec(key="t1_tri_all", label="Triangulation of cpm detections (RANSAC)", cams="all",
                    paper=_p(45.7, 102.8, 71.9, 57.8, 142.9, 59.6, 80.1), paper_label="Tri-CPM-LSTM, 8 cams"),
            RowSpec(key="t1_encoder", label="PVH-only encoder (occupancy, per frame)", cams="2",
                    paper=_p(42.0, 120.5, 59.8, 58.4, 162.1, 103.4, 85.4), paper_label="Encoder of Tab. 2 (8-cam PVH)"),
            RowSpec(key="t1_ours_net_2", label="Ours: dual-loss GAN + LSTM (the network alone)", cams="2",
                    paper=_p(9.2, 30.3, 15.2, 13.3, 41.7, 25.3, 21.4), paper_label="Proposed DualLoss GAN, 2 cams"),
            RowSpec(key="t1_ours_2", label="Ours, fused with the 2D detections (`semvol infer` default)", cams="2"),
            RowSpec(key="t1_ours_net_all", label="Ours, the network alone fed all cameras", cams="all",
                    paper=_p(8.2, 30.5, 15.0, 10.2, 40.8, 24.7, 20.7), paper_label="GAN8cam of Tab. 2"),
            RowSpec(key="t1_ours_all", label="Ours, fed all cameras and fused with their detections", cams="all"),
        ),
        notes=("The paper's other rows (2D Matte-LSTM 121.1, 3D-PVH 70.0, AutoEnc 35.5, Fusion-RPSM 29 mm mean, all "
               "with 8 cameras) are methods we do not reimplement.",
               "The fused rows are beyond the paper: the network's joints fused with the same views' 2D detections "
               "and smoothed in time (docs/model.md, \"Fusing with the 2D detections\"); Table 2 scores the "
               "networks alone.",
               "Triangulated joints seen by fewer than 2 agreeing views are missing; their MPJPE is over the joints "
               "triangulated (the share is in `tables.json`, `coverage`), which flatters the baseline.")),
    TableSpec(
        key="2", title="Table 2: ablation (paper Tab. 2)", unit="MPJPE (mm)", digits=1,
        rows=(
            RowSpec(key="t2_encoder", label="Encoder (occupancy; encoder only, per frame)", cams="2",
                    paper=_p(42.0, 120.5, 59.8, 58.4, 162.1, 103.4, 85.4), paper_label="Encoder, 8-cam Occ"),
            RowSpec(key="t2_encoder_lstm", label="EncoderLSTM (occupancy; encoder + LSTM)", cams="2",
                    paper=_p(15.2, 65.7, 54.4, 17.8, 73.0, 50.6, 58.4), paper_label="EncoderLSTM, 8-cam Occ"),
            RowSpec(key="t2_autoenc_lstm", label="AutoEncLSTM (occupancy; encoder-decoder, dual loss, LSTM)",
                    cams="2", paper=_p(13.4, 49.8, 24.3, 22.0, 71.7, 40.7, 35.5), paper_label="AutoEncLSTM, 8-cam Occ"),
            RowSpec(key="t2_joint2d", label="2DJoint (semantic channels only; enc-dec, LSTM)", cams="2",
                    paper=_p(21.2, 123.1, 88.6, 105.7, 142.2, 97.7, 41.2), paper_label="2DJoint, 8-cam 2D joints"),
            RowSpec(key="t2_occ_joint2d", label="Occ+2DJoint (occupancy + semantic; enc-dec, LSTM)", cams="2",
                    paper=_p(10.2, 123.1, 88.6, 105.7, 142.2, 97.7, 31.1), paper_label="Occ+2DJoint, 8 cams"),
            RowSpec(key="t2_gan_all", label="GAN (occupancy + semantic; enc-dec, LSTM, discriminator)", cams="all",
                    paper=_p(8.2, 30.5, 15.0, 10.2, 40.8, 24.7, 20.7), paper_label="GAN8cam"),
            RowSpec(key="t2_gan_4", label="GAN, the same model", cams="4",
                    paper=_p(9.8, 29.9, 15.3, 13.5, 42.2, 24.9, 21.6), paper_label="GAN4cam"),
            RowSpec(key="t2_gan_2", label="GAN, the same model", cams="2",
                    paper=_p(9.2, 30.3, 15.2, 13.3, 41.7, 25.3, 21.4), paper_label="GAN2cam"),
        ),
        notes=("The paper's Encoder, EncoderLSTM, AutoEncLSTM, 2DJoint and Occ+2DJoint rows read 8-camera PVHs; ours "
               "read the input cameras shown (models trained on 2- and 4-camera inputs, as the GAN).",
               "As printed, the paper's 2DJoint and Occ+2DJoint rows share five of their six cells, and their means "
               "(41.2, 31.1) are far below those cells; they are copied as printed.",
               "GAN all / 4 / 2: one model fed PVHs of 8 (all), 4 or 2 neighbouring cameras, as in the paper.")),
    TableSpec(
        key="3", title="Table 3: volume error against the all-camera PVH (paper Tab. 3)", unit="MSE x 1e-3",
        digits=2,
        rows=(
            RowSpec(key="t3_input_2", label="Input PVH", cams="2",
                    paper=_p(19.1, 28.5, 23.9, 23.4, 27.5, 25.2, 24.6), paper_label="Input, 2 cams"),
            RowSpec(key="t3_input_4", label="Input PVH", cams="4",
                    paper=_p(11.4, 16.5, 12.5, 12.0, 15.2, 14.2, 11.6), paper_label="Input, 4 cams"),
            RowSpec(key="t3_ours_2", label="Ours (refined volume)", cams="2",
                    paper=_p(5.44, 9.94, 6.34, 5.16, 9.86, 8.49, 7.34), paper_label="Ours, 2 cams"),
            RowSpec(key="t3_ours_4", label="Ours (refined volume)", cams="4",
                    paper=_p(4.85, 9.32, 5.84, 4.83, 9.56, 8.03, 7.02), paper_label="Ours, 4 cams"),
        ),
        notes=("The paper also lists Gilbert et al. 2018 with 2 cameras: 5.43 10.03 6.70 5.34 10.05 8.71, mean "
               "7.71.",
               "The reference is the PVH of all the rig's cameras on each input's own per-frame grid; volumes are "
               "channel 0 (occupancy) on the model's grid.")),
    TableSpec(
        key="3b", title="Table 3b: IoU against the true occupancy (beyond the paper)", unit="IoU", digits=3,
        rows=(
            RowSpec(key="t3b_input_2", label="Input PVH", cams="2"),
            RowSpec(key="t3b_input_4", label="Input PVH", cams="4"),
            RowSpec(key="t3b_ours_2", label="Ours (refined volume)", cams="2"),
            RowSpec(key="t3b_ours_4", label="Ours (refined volume)", cams="4"),
            RowSpec(key="t3b_reference", label="All-camera PVH (the reference of Table 3)", cams="all"),
        ),
        notes=("Voxels >= 0.5 of the volume against the true occupancy resampled onto the same grid (>= 0.5).",)),
    TableSpec(
        key="4", title="Table 4: transfer to a Human3.6M-like 4-camera rig (paper Tab. 4)", unit="MPJPE (mm)",
        digits=1,
        rows=(
            RowSpec(key="t4_h36m_only", label="Trained only on the h36m4 set", cams="2",
                    paper=_p(None, None, None, None, None, None, 59.6), paper_label="Human3.6Model"),
            RowSpec(key="t4_direct", label="The model of Tables 1-3, applied directly", cams="2",
                    paper=_p(None, None, None, None, None, None, 54.7), paper_label="TCModel"),
            RowSpec(key="t4_finetune", label="The model of Tables 1-3, fine-tuned on h36m4", cams="2",
                    paper=_p(None, None, None, None, None, None, 30.5), paper_label="TCModel+FineTune(H36M)"),
        ),
        notes=("The paper's Table 4 is per Human3.6M action; only its mean is comparable. Our columns are the "
               "held-out sequences of a second synthetic set rendered with the `h36m4` rig (other subjects and "
               "studio); 'seen' are its own training subjects S1-S3.",
               "Fine-tuning: the paper's 2 epochs (the epochs per phase are in the header).")),
)


def all_rows() -> dict[str, RowSpec]:
    """Every row of :data:`TABLES` by key."""
    return {r.key: r for t in TABLES for r in t.rows}


# ------------------------------------------------------------------------------------ cells
@dataclass(frozen=True, kw_only=True)
class Contribution:
    """What one capture adds to a row: ``total`` (a sum of per-item values) over ``count`` items."""

    split: str
    group: str
    total: float
    count: int


@dataclass(frozen=True, kw_only=True)
class RowResult:
    """A row's numbers, or why it has none (``status`` other than ``"ok"``)."""

    key: str
    status: str = OK
    cells: dict[str, float | None] = field(default_factory=dict)
    detail: dict[str, Any] = field(default_factory=dict)

    @property
    def mean(self) -> float | None:
        return self.cells.get(MEAN)

    def to_dict(self) -> dict[str, Any]:
        return {"status": self.status, "cells": dict(self.cells), "detail": dict(self.detail)}


def cells(contributions: Iterable[Contribution]) -> dict[str, float | None]:
    """The six cells and the mean of a row (None where nothing was scored), pooled (module notes)."""
    sums: dict[str, list[float]] = {k: [0.0, 0.0] for k in CELL_KEYS}
    for c in contributions:
        if c.count <= 0 or not math.isfinite(c.total):
            continue
        keys = [k for k, split, group, _ in COLUMNS if (split, group) == (c.split, c.group)]
        for k in keys + [MEAN]:
            sums[k][0] += c.total
            sums[k][1] += c.count
    return {k: (t / n if n else None) for k, (t, n) in sums.items()}


def _finite(values: Sequence[Any]) -> list[float]:
    return [float(v) for v in values if v is not None and math.isfinite(float(v))]


def _record_place(record: Mapping[str, Any], places: Mapping[str, tuple[str, str]]) -> tuple[str, str] | None:
    for key in (record.get("result"), record.get("capture"), record.get("name")):
        if key is None:
            continue
        for cand in (str(key), str(Path(str(key)).resolve())):
            if cand in places:
                return places[cand]
    return None


def pose_contributions(metrics: Mapping[str, Any], places: Mapping[str, tuple[str, str]], *,
                       joints: str = "joints") -> list[Contribution]:
    """Per-store joint-error contributions of a ``semvol evaluate`` ``metrics.json``.

    Parameters
    ----------
    metrics : dict
        The parsed ``metrics.json``.
    places : dict
        ``(split, group)`` of each store, keyed by its result path (as given to ``evaluate``, or
        resolved), its capture path or its name.
    joints : {"joints", "joints_lstm", "joints_raw"}
        The final (fused) joints, the network's after the LSTM (``joints`` of a store from before
        the fusion), or per frame.
    """
    out = []
    for rec in metrics.get("stores", []):
        place = _record_place(rec, places)
        pose = rec.get(joints) or (rec.get("joints") if joints == "joints_lstm" else None) or {}
        m, n = pose.get("mpjpe_mm"), pose.get("joints_scored")
        if place is None or m is None or not n:
            continue
        out.append(Contribution(split=place[0], group=place[1], total=float(m) * int(n), count=int(n)))
    return out


def volume_contributions(metrics: Mapping[str, Any], places: Mapping[str, tuple[str, str]], *,
                         key: str = "mse", scale: float = 1.0) -> list[Contribution]:
    """Per-store volume contributions (``key`` of ``volume.per_frame``: ``mse``, ``iou``, ``input_mse``,
    ``input_iou`` or ``reference_iou``), over the frames where it is defined, times ``scale``."""
    out = []
    for rec in metrics.get("stores", []):
        place = _record_place(rec, places)
        per = ((rec.get("volume") or {}).get("per_frame") or {}).get(key)
        vals = _finite(per or [])
        if place is None or not vals:
            continue
        out.append(Contribution(split=place[0], group=place[1], total=float(np.sum(vals)) * scale, count=len(vals)))
    return out


def triangulation_contribution(estimate: np.ndarray, truth: np.ndarray, *, split: str, group: str,
                               ) -> tuple[Contribution, dict[str, float]]:
    """A triangulated sequence against its truth: the contribution and ``{mpjpe_mm, coverage, pck_100}``.

    Parameters
    ----------
    estimate, truth : (T, J, 3) ndarray
        World metres, the same frames; NaN where missing (a missing estimate is not scored, but
        lowers ``coverage``, the share of the true joints that were triangulated, and the PCK).
    """
    s = summarize_pose(estimate, truth, thresholds_mm=(100.0,))
    d = s.to_dict([f"j{i}" for i in range(s.errors_mm.shape[1])])
    n, have = int(d["joints_scored"]), int(d["joints_with_truth"])
    m = d["mpjpe_mm"]
    total = float(m) * n if n and m is not None and math.isfinite(m) else math.nan
    return (Contribution(split=split, group=group, total=total, count=n),
            {"mpjpe_mm": float(m) if n else math.nan, "coverage": n / have if have else math.nan,
             "pck_100": float(d["pck"]["100"])})


# ------------------------------------------------------------------------------------ checks
@dataclass(frozen=True, kw_only=True)
class Check:
    """One target: ``better`` should be below ``worse`` (by ``factor`` with ``factor > 1``)."""

    name: str
    better: str
    worse: str
    factor: float = 1.0
    paper: str = ""

    def evaluate(self, results: Mapping[str, RowResult]) -> dict[str, Any]:
        b, w = results.get(self.better), results.get(self.worse)
        vb = b.mean if b is not None and b.status == OK else None
        vw = w.mean if w is not None and w.status == OK else None
        out: dict[str, Any] = {"name": self.name, "better": self.better, "worse": self.worse, "factor": self.factor,
                               "paper": self.paper, "better_value": vb, "worse_value": vw}
        if vb is None or vw is None:
            return out | {"met": None, "ratio": None}
        ratio = vw / vb if vb > 0 else math.inf
        return out | {"met": bool(vb * self.factor <= vw), "ratio": ratio}


CHECKS: tuple[Check, ...] = (
    Check(name="2-camera model vs 2-camera triangulation, >= 2x lower MPJPE", better="t1_ours_2", worse="t1_tri_2",
          factor=2.0, paper="the issue's target"),
    Check(name="2-camera model vs 2-camera triangulation, lower MPJPE", better="t1_ours_2", worse="t1_tri_2",
          paper="the volumetric network issue's target"),
    Check(name="2-camera model vs 2-camera triangulation smoothed the same way, lower MPJPE", better="t1_ours_2",
          worse="t1_tri_smooth_2", paper="beyond the paper: the fusion's smoothing given to the baseline too"),
    Check(name="2-camera network alone vs 2-camera triangulation, lower MPJPE", better="t1_ours_net_2",
          worse="t1_tri_2", paper="the paper's network: 21.4 (its triangulation baseline used 8 cams)"),
    Check(name="2-camera model vs all-camera triangulation", better="t1_ours_2", worse="t1_tri_all",
          paper="21.4 vs 80.1 (Tri-CPM-LSTM, 8 cams)"),
    Check(name="2-camera network within 15 % of the same network fed all cameras", better="t1_ours_net_2",
          worse="t1_ours_net_all", factor=1 / 1.15,
          paper="the issue's target; the paper: 2 cams 21.4 vs 8 cams 20.7 (Tab. 2)"),
    Check(name="2-camera result within 15 % of the result from all cameras (both fused)", better="t1_ours_2",
          worse="t1_ours_all", factor=1 / 1.15, paper="beyond the paper: what a user gains from more cameras"),
    Check(name="temporal LSTM: EncoderLSTM < Encoder", better="t2_encoder_lstm", worse="t2_encoder",
          paper="58.4 < 85.4"),
    Check(name="decoder + dual loss: AutoEncLSTM < EncoderLSTM", better="t2_autoenc_lstm", worse="t2_encoder_lstm",
          paper="35.5 < 58.4"),
    Check(name="2D-joint channels added to occupancy: Occ+2DJoint < AutoEncLSTM", better="t2_occ_joint2d",
          worse="t2_autoenc_lstm", paper="31.1 < 35.5"),
    Check(name="occupancy added to 2D joints: Occ+2DJoint < 2DJoint", better="t2_occ_joint2d", worse="t2_joint2d",
          paper="31.1 < 41.2"),
    Check(name="discriminator: GAN < Occ+2DJoint (same input cameras)", better="t2_gan_2", worse="t2_occ_joint2d",
          paper="21.4 (2 cams) < 31.1 (8 cams)"),
    Check(name="refined volume closer to the all-camera PVH than the 2-camera input", better="t3_ours_2",
          worse="t3_input_2", paper="7.34 < 24.6"),
    Check(name="refined volume closer to the all-camera PVH than the 4-camera input", better="t3_ours_4",
          worse="t3_input_4", paper="7.02 < 11.6"),
    Check(name="transfer: ring8 model (direct) < trained only on h36m4", better="t4_direct", worse="t4_h36m_only",
          paper="54.7 < 59.6"),
    Check(name="transfer: fine-tuned < direct", better="t4_finetune", worse="t4_direct", paper="30.5 < 54.7"),
)


def target_checks(results: Mapping[str, RowResult], *, ablation_gan: str = "t2_gan_2") -> list[dict[str, Any]]:
    """Every :data:`CHECKS` entry evaluated (``met`` None where a row has no numbers).

    ``ablation_gan`` is the GAN row with the ablation rows' input cameras (``t2_gan_2`` for 2).
    """
    out = []
    for c in CHECKS:
        if c.better == "t2_gan_2" and c.worse == "t2_occ_joint2d":
            c = Check(name=c.name, better=ablation_gan, worse=c.worse, factor=c.factor, paper=c.paper)
        out.append(c.evaluate(results))
    return out


# ------------------------------------------------------------------------------------ Markdown
def _num(v: float | None, digits: int) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def _value(v: float) -> str:
    """A target's value: one decimal from 10 up (72.0, not 72), three significant digits below."""
    return f"{v:.1f}" if abs(v) >= 10 else f"{v:.3g}"


def _cell(ours: float | None, paper: float | None, digits: int) -> str:
    text = _num(ours, digits)
    return text if paper is None else f"{text} ({_num(paper, digits)})"


def render_table(spec: TableSpec, results: Mapping[str, RowResult], cams: Mapping[str, str] | None = None) -> str:
    """One table in Markdown: our cells with the paper's in brackets, and each row's status.

    ``cams`` maps ``"all"`` (and counts) to the text shown, e.g. ``{"all": "8 (all)"}``.
    """
    cams = cams or {}
    head = ["Approach", "Cams", *(f"{'Seen' if s == 'test_seen' else 'Unseen'} {h}" for _, s, _, h in COLUMNS),
            "Mean", "Paper row", "Status"]
    brackets = "in brackets: the paper's number" if any(r.paper for r in spec.rows) else "no numbers in the paper"
    lines = [f"### {spec.title}", "", f"{spec.unit}; {brackets}.", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in spec.rows:
        res = results.get(row.key) or RowResult(key=row.key, status="not run")
        paper = row.paper or (None,) * len(CELL_KEYS)
        vals = [_cell(res.cells.get(k) if res.status == OK else None, p, spec.digits)
                for k, p in zip(CELL_KEYS, paper, strict=True)]
        lines.append("| " + " | ".join([row.label, cams.get(row.cams, row.cams), *vals,
                                        row.paper_label or ("–" if row.paper is None else row.label),
                                        res.status]) + " |")
    lines.append("")
    lines += [f"* {n}" for n in spec.notes]
    return "\n".join(lines).rstrip() + "\n"


def render_markdown(results: Mapping[str, RowResult], *, tables: Sequence[str] | None = None,
                    cams: Mapping[str, str] | None = None, checks: Sequence[Mapping[str, Any]] = (),
                    header: Sequence[str] = (), footer: Sequence[str] = ()) -> str:
    """``tables.md``: ``header`` lines, the chosen tables (keys of :data:`TABLES`, all by default;
    ``"3"`` brings ``"3b"``), the targets and ``footer`` lines."""
    chosen = [t for t in TABLES if tables is None or t.key in tables or (t.key == "3b" and "3" in tables)]
    parts = ["# The paper's tables on the synthetic TotalCapture-like split", "", *header, ""]
    for t in chosen:
        parts.append(render_table(t, results, cams))
    if checks:
        parts += ["### Targets", "", "| Check | Ours (ratio) | Paper | Met |", "|---|---|---|---|"]
        for c in checks:
            b, w = c.get("better_value"), c.get("worse_value")
            ours = "–" if b is None or w is None else f"{_value(b)} vs {_value(w)} ({c['ratio']:.2f}x)"
            met = {True: "yes", False: "**no**", None: "–"}[c.get("met")]
            parts.append(f"| {c['name']} | {ours} | {c.get('paper', '')} | {met} |")
        parts.append("")
    parts += list(footer)
    return "\n".join(parts).rstrip() + "\n"


# ------------------------------------------------------------------------------------ test captures
@dataclass(frozen=True, kw_only=True)
class TestCaptureJob:
    """What :func:`prepare_test_capture` makes for one held-out capture (picklable, for worker processes).

    Parameters
    ----------
    capture, out : Path
        The capture folder and the folder for its stores.
    cams : tuple of int
        Input camera counts (the rig's count for "all"): ``pvh_c<C>.zarr`` of ``C`` neighbouring
        views from the calibration's first camera (the views ``semvol infer --cams C`` takes) and,
        below the rig's count, ``ref_c<C>.zarr``, the PVH of all cameras on its grids.
    triangulate : tuple of int
        Camera counts of the triangulation baseline (``tri_c<C>.csv`` from the same views).
    pairs : dict
        :meth:`~semvol_cli.training.pairs.PairsConfig.to_dict` of the models' pairs: grid, PVH and
        semantic options (the semantic channels need the ``labeller`` too).
    labeller : str, optional
        Labeller of the semantic channels and of the baseline (``cpm``); labels of every camera
        are made when it is given.
    """

    capture: Path
    out: Path
    cams: tuple[int, ...]
    triangulate: tuple[int, ...] = ()
    pairs: dict[str, Any] = field(default_factory=dict)
    labeller: str | None = None


def capture_views(rig: Any, count: int) -> list[str]:
    """The ``count`` neighbouring views from the calibration's first camera (all cameras for the rig's count)."""
    return list(rig.names) if count >= len(rig) else list(rig.neighbours(count).names)


def prepare_test_capture(job: TestCaptureJob) -> dict[str, Any]:
    """Mattes and labels of every camera, input and reference PVHs, triangulations (:class:`TestCaptureJob`).

    The inputs and the triangulation of ``C`` cameras read labels made from those ``C`` views
    only (``labels_c<C>.zarr``), as ``semvol infer --cams C`` makes them.  Every output is
    skipped when it exists (stores are written atomically; a triangulation is complete once its
    ``.json`` summary exists). Returns the paths made, keyed ``pvh_<C>``, ``ref_<C>`` (the input
    itself for all cameras) and ``tri_<C>``, and ``views_<C>``.
    """
    pcfg = PairsConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in job.pairs.items()})
    out = Path(job.out)
    out.mkdir(parents=True, exist_ok=True)
    mattes, labels = out / "mattes.zarr", out / "labels.zarr"
    made: dict[str, Any] = {}
    with load_capture(job.capture) as cap:
        rig = cap.rig
        if not mattes.exists():
            write_mattes_store(cap, mattes, config=MatteConfig())
        if job.labeller is not None and not labels.exists():
            write_label_store(cap, mattes, labels, backend=make_labeller(job.labeller, capture_root=cap.root))
        n = len(rig)
        # a subset's labels come from its own views only: the label stage makes left and right
        # consistent across the views it is given, and C cameras must not borrow the others'
        subset_labels: dict[int, Path] = {}
        for c in sorted({min(int(c), n) for c in (*job.cams, *job.triangulate)}):
            if job.labeller is None or c >= n:
                subset_labels[c] = labels
                continue
            subset_labels[c] = out / f"labels_c{c}.zarr"
            if not subset_labels[c].exists():
                write_label_store(cap, mattes, subset_labels[c], cameras=capture_views(rig, c),
                                  backend=make_labeller(job.labeller, capture_root=cap.root))
    semantic = pcfg.semantic_config() if job.labeller is not None else SemanticConfig()
    opts = {"grid_config": GridConfig(size_m=pcfg.size_m, resolution=pcfg.resolution),
            "pvh_config": PVHConfig(combine=pcfg.combine, outside=pcfg.outside)}
    for c in sorted({min(int(c), n) for c in job.cams}):
        views = capture_views(rig, c)
        pvh = out / f"pvh_c{c}.zarr"
        if not pvh.exists():
            sem = ({"labels_path": subset_labels[c], "semantic": semantic}
                   if semantic.form is not SemanticForm.NONE else {})
            build_pvh_store(rig, mattes, pvh, PVHStoreConfig(views=views, **opts, **sem),
                            capture_path=str(job.capture))
        ref = pvh if c >= n else out / f"ref_c{c}.zarr"
        if not ref.exists():
            build_pvh_store(rig, mattes, ref, PVHStoreConfig(views=rig.names, grid_like=pvh, **opts),
                            capture_path=str(job.capture))
        made |= {f"pvh_{c}": pvh, f"ref_{c}": ref, f"views_{c}": views}
    for c in sorted({min(int(c), n) for c in job.triangulate}):
        if job.labeller is None:
            raise ValueError("triangulation needs a labeller")
        csv = out / f"tri_c{c}.csv"
        if not summary_path(csv).exists():
            triangulate_label_store(rig, subset_labels[c], csv, views=capture_views(rig, c), overwrite=True)
        made[f"tri_{c}"] = csv
    return made
