"""The table definitions, cells, checks and Markdown of ``semvol_cli.evaluation.tables``, and the script's plan."""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.evaluation import tables as tb

PAPER = Path(__file__).resolve().parents[3] / "shared" / "paper" / "semantic-3d-body-minimal-cameras.tex"


def _c(split: str, group: str, total: float, count: int) -> tb.Contribution:
    return tb.Contribution(split=split, group=group, total=total, count=count)


def test_cells_pool_the_items_of_each_column_and_of_the_mean():
    cells = tb.cells([_c("test_seen", "Walking", 30.0, 3), _c("test_seen", "Walking", 10.0, 1),
                      _c("test_unseen", "Acting", 100.0, 4), _c("test_seen", "Freestyle", 5.0, 0)])
    assert cells["seen_W2"] == pytest.approx(10.0)  # (30 + 10) / 4, not the mean of 10 and 10
    assert cells["unseen_A3"] == pytest.approx(25.0)
    assert cells["seen_FS3"] is None and cells["unseen_W2"] is None  # nothing scored there
    assert cells["mean"] == pytest.approx(140.0 / 8)  # pooled: not (10 + 25) / 2
    assert set(cells) == set(tb.CELL_KEYS)


def test_pose_and_volume_contributions_read_an_evaluate_report():
    metrics = {"stores": [
        {"result": "/x/a.zarr", "joints": {"mpjpe_mm": 20.0, "joints_scored": 52},
         "joints_raw": {"mpjpe_mm": 30.0, "joints_scored": 52},
         "volume": {"per_frame": {"mse": [0.01, None, 0.03], "iou": [0.5, 0.7, None]}}},
        {"result": "/x/b.zarr", "joints": {"mpjpe_mm": 40.0, "joints_scored": 26},
         "volume": {"per_frame": {"mse": [0.02]}}},
        {"result": "/x/unknown.zarr", "joints": {"mpjpe_mm": 99.0, "joints_scored": 26}},
    ]}
    places = {"/x/a.zarr": ("test_seen", "Walking"), "/x/b.zarr": ("test_unseen", "Walking")}
    pose = tb.cells(tb.pose_contributions(metrics, places))
    assert pose["seen_W2"] == pytest.approx(20.0) and pose["unseen_W2"] == pytest.approx(40.0)
    assert pose["mean"] == pytest.approx((20 * 52 + 40 * 26) / 78)
    raw = tb.cells(tb.pose_contributions(metrics, places, joints="joints_raw"))
    assert raw["mean"] == pytest.approx(30.0) and raw["unseen_W2"] is None
    # a report from before the fusion has no joints_lstm: its joints are the network's
    net = tb.cells(tb.pose_contributions(metrics, places, joints="joints_lstm"))
    assert net["mean"] == pytest.approx(pose["mean"])
    metrics["stores"][0]["joints_lstm"] = {"mpjpe_mm": 50.0, "joints_scored": 52}
    net = tb.cells(tb.pose_contributions(metrics, places, joints="joints_lstm"))
    assert net["seen_W2"] == pytest.approx(50.0) and net["unseen_W2"] == pytest.approx(40.0)
    mse = tb.cells(tb.volume_contributions(metrics, places, key="mse", scale=1e3))
    assert mse["seen_W2"] == pytest.approx(20.0) and mse["mean"] == pytest.approx(20.0)  # (10 + 30 + 20) / 3
    iou = tb.cells(tb.volume_contributions(metrics, places, key="iou"))
    assert iou["seen_W2"] == pytest.approx(0.6) and iou["unseen_W2"] is None


def test_triangulation_contribution_scores_what_was_triangulated_and_reports_coverage():
    rng = np.random.default_rng(0)
    truth = rng.normal(size=(5, 26, 3))
    est = truth + np.array([0.01, 0.0, 0.0])  # 10 mm off everywhere
    est[0, :13] = np.nan  # 13 of 130 joints not triangulated
    con, info = tb.triangulation_contribution(est, truth, split="test_unseen", group="Acting")
    assert con.count == 117 and con.total == pytest.approx(10.0 * 117)
    assert info["mpjpe_mm"] == pytest.approx(10.0) and info["coverage"] == pytest.approx(0.9)
    assert info["pck_100"] == pytest.approx(0.9)  # a missing joint counts as wrong


def test_checks_compare_means_with_their_factor_and_skip_rows_without_numbers():
    res = {"t1_ours_2": tb.RowResult(key="t1_ours_2", cells={"mean": 30.0}),
           "t1_tri_2": tb.RowResult(key="t1_tri_2", cells={"mean": 59.0}),
           "t1_tri_all": tb.RowResult(key="t1_tri_all", cells={"mean": 31.0}),
           "t2_joint2d": tb.RowResult(key="t2_joint2d", status="failed: no pairs")}
    checks = {c["name"]: c for c in tb.target_checks(res)}
    two = checks["2-camera model vs 2-camera triangulation, >= 2x lower MPJPE"]
    assert two["met"] is False and two["ratio"] == pytest.approx(59 / 30)  # 1.97x: not 2x
    assert checks["2-camera model vs all-camera triangulation"]["met"] is True
    assert checks["occupancy added to 2D joints: Occ+2DJoint < 2DJoint"]["met"] is None
    res["t1_tri_2"] = tb.RowResult(key="t1_tri_2", cells={"mean": 61.0})
    assert tb.target_checks(res)[0]["met"] is True


def test_markdown_shows_ours_with_the_papers_number_and_each_status():
    res = {"t1_ours_net_2": tb.RowResult(key="t1_ours_net_2", cells={k: None for k in tb.CELL_KEYS}
                                         | {"mean": 12.345, "seen_W2": 8.0}),
           "t2_joint2d": tb.RowResult(key="t2_joint2d", status="failed: no pairs")}
    md = tb.render_markdown(res, tables=("1", "2"), cams={"all": "8 (all)"}, checks=tb.target_checks(res),
                            header=["HEADER"], footer=["FOOTER"])
    assert "### Table 1" in md and "### Table 2" in md and "### Table 3" not in md and "### Table 4" not in md
    ours = next(line for line in md.splitlines() if line.startswith("| Ours: dual-loss GAN"))
    assert "| 8.0 (9.2) |" in ours and "| 12.3 (21.4) |" in ours and ours.endswith("| ok |")
    fused = next(line for line in md.splitlines() if line.startswith("| Ours, fused with the 2D detections"))
    assert fused.endswith("| not run |") and "(" not in fused.split("|")[3]  # beyond the paper: no number of its
    tri = next(line for line in md.splitlines() if line.startswith("| Triangulation of cpm detections (RANSAC)"))
    assert "| 8 (all) |" in tri and tri.endswith("| not run |") and "– (80.1)" in tri
    assert "failed: no pairs |" in md and "HEADER" in md and md.rstrip().endswith("FOOTER")
    assert "### Table 3b" in tb.render_markdown({}, tables=("3",))


def _tex_rows() -> list[tuple[str, list[float]]]:
    out = []
    for line in PAPER.read_text(encoding="utf-8").splitlines():
        if "&" in line and not line.lstrip().startswith("%"):
            nums = [float(x) for x in re.findall(r"(?<![\w.])\d+(?:\.\d+)?(?![\w.])", line.split("%")[0])]
            out.append((line, nums))
    return out


@pytest.mark.skipif(not PAPER.is_file(), reason="the paper's .tex is not present")
def test_the_published_numbers_are_those_of_the_papers_tables():
    rows = _tex_rows()
    checked = 0
    for spec in tb.all_rows().values():
        if spec.paper is None:
            continue
        word = spec.paper_label.split(",")[0].split(" ")[0]
        have = [(i, v) for i, v in enumerate(spec.paper) if v is not None]
        vals = [v for _, v in have]
        found = False
        for line, nums in rows:
            if word not in line:
                continue
            for s in range(len(nums) - len(vals) + 1):
                if all(math.isclose(a, b) for a, b in zip(nums[s:s + len(vals)], vals, strict=True)):
                    found = True
        assert found, f"{spec.key}: {vals} not in a line of the paper with {word!r}"
        checked += 1
    assert checked == 19


def test_every_row_has_a_source_and_every_source_a_row(paper_tables):
    rows = set(tb.all_rows())
    assert set(paper_tables.SOURCES) == rows
    for key, s in paper_tables.SOURCES.items():
        if s.run is not None:
            assert s.run in paper_tables.RUNS, key
    for name, spec in paper_tables.RUNS.items():
        for dep in (spec.branch, spec.init):
            assert dep is None or dep in paper_tables.RUNS, name
        if spec.branch:  # a branch continues after its root's encoder phase on the same pairs
            root = paper_tables.RUNS[spec.branch]
            assert root.phases == ("encoder",) and (root.semantic, root.semantic_only, root.data) == (
                spec.semantic, spec.semantic_only, spec.data), name
    assert paper_tables.rows_of(["3"]) == [r.key for t in tb.TABLES if t.key in ("3", "3b") for r in t.rows]


def test_captures_are_taken_in_turn(paper_tables):
    from types import SimpleNamespace as S

    train = [S(subject=f"S{k}", sequence=q) for q in ("ROM1", "Walking1", "Acting1") for k in (1, 2, 3)]
    order = paper_tables._rotated(train)
    first = order[:3]
    assert sorted(s.sequence for s in first) == ["Acting1", "ROM1", "Walking1"]  # every motion first
    assert len({s.subject for s in first}) == 3  # subjects rotate over them
    assert sorted((s.subject, s.sequence) for s in order) == sorted((s.subject, s.sequence) for s in train)
    held = [("test_seen", "Walking", "S1"), ("test_seen", "Walking", "S2"), ("test_unseen", "Walking", "S4"),
            ("test_seen", "Acting", "S1"), ("test_unseen", "Acting", "S5")]
    picked = paper_tables._in_turn(paper_tables._interleaved(held, lambda h: h[:2]), lambda h: h[:2], 3)
    assert picked == [("test_seen", "Walking", "S1"), ("test_unseen", "Walking", "S4"), ("test_seen", "Acting", "S1")]
    assert paper_tables._in_turn(held, lambda h: h[:2], None) == held


def test_command_line_overrides_the_scale(paper_tables, tmp_path):
    opts = paper_tables.parse_args([str(tmp_path / "o"), "--scale", "small", "--epochs", "1,2,3",
                                    "--steps-per-epoch", "0", "--starts", "4", "--tables", "2,4"])
    sc = opts.scale
    assert (sc.epochs, sc.steps_per_epoch, sc.starts, sc.dataset) == ((1, 2, 3), None, 4, "compact")
    assert opts.tables == ("2", "4") and opts.out == (tmp_path / "o").resolve()
    with pytest.raises(SystemExit):
        paper_tables.parse_args([str(tmp_path / "o"), "--tables", "5"])
