"""``benchmarks/paper_tables.py`` at the ``tiny`` scale end to end: four tables with numbers, runs reused.

The tiny scale (``ring4`` rig, 4-frame captures, a 16³ network, 1-2 steps per epoch) says nothing
about accuracy; it checks that every row is trained, inferred, evaluated and tabulated, and that a
second call reuses every run and evaluation.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from semvol_cli.evaluation import tables as tb


def _mean_cell(md: str, label: str, cams: str) -> list[str]:
    """The Mean cells of the Markdown rows starting with ``label`` and showing ``cams`` cameras."""
    out = []
    for line in md.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 11 and cells[0] == label and cells[1] == cams:
            out.append(cells[8])
    return out


@pytest.mark.slow
def test_tiny_scale_makes_the_four_tables_and_reuses_its_runs(paper_tables, fusion_sweep, mocap, tmp_path):
    out = tmp_path / "tables"
    scale = paper_tables.SCALES["tiny"]
    assert scale.steps_per_epoch <= 2
    # one torch thread: on a busy 2-core machine two made the tiny steps several times slower
    opts = paper_tables.Options(out=out, scale=scale, mocap=mocap, device="cpu", threads=1)
    first = paper_tables.run_tables(opts, command="test")

    md = (out / "tables.md").read_text(encoding="utf-8")
    for title in ("Table 1", "Table 2", "Table 3", "Table 3b", "Table 4", "Targets"):
        assert f"### {title}" in md
    rows = first["rows"]
    assert set(rows) == set(tb.all_rows())
    for key, row in rows.items():
        assert row["status"] == tb.OK, (key, row["status"])
        assert math.isfinite(row["cells"]["mean"]), key
        spec = tb.all_rows()[key]
        mean = _mean_cell(md, spec.label, "4 (all)" if spec.cams in ("all", "4") else spec.cams)  # ring4
        assert mean and all(re.match(r"^\d+\.\d+", m) for m in mean), (key, mean)
    # the 2-cam input of Table 3 is a 2-view hull: further from the all-camera PVH than the all-camera PVH itself
    assert rows["t3_input_2"]["cells"]["mean"] > 0 == rows["t3_input_4"]["cells"]["mean"]  # 4 = all cams here
    assert 0 < rows["t1_tri_2"]["detail"]["coverage"] <= 1
    assert (out / "evals" / "gan__main__c2" / "eval" / "metrics.json").is_file()
    # the fused row is `semvol infer`'s fusion: benchmarks/fusion_sweep.py re-fuses the stores' network
    # joints with the same labels and gets every store's evaluated MPJPE back
    import json

    import numpy as np

    from semvol_cli.geometry.fusion import FusionConfig

    items = fusion_sweep.load(out)
    metrics = json.loads((out / "evals" / "gan__main__c2" / "eval" / "metrics.json").read_text(encoding="utf-8"))
    evaluated = {Path(r["result"]).stem: r["joints"]["mpjpe_mm"] for r in metrics["stores"]}
    again = fusion_sweep.capture_errors(items, FusionConfig())
    assert set(again) == set(evaluated) and again
    np.testing.assert_allclose([again[k] for k in sorted(again)], [evaluated[k] for k in sorted(again)], rtol=1e-6)
    assert rows["t1_ours_2"]["cells"]["mean"] != rows["t1_ours_net_2"]["cells"]["mean"]  # the fusion did something
    assert first["runs"] and all(r["this_call"] for r in first["runs"].values())

    # the second call reuses every run, store and evaluation: nothing below the runs, the test and
    # transfer sets or the evaluations is written again (checked by the files, not by the clock)
    def written() -> dict[Path, int]:
        kept = [d for d in out.iterdir() if d.is_dir()]
        return {f: f.stat().st_mtime_ns for d in kept for f in d.rglob("*") if f.is_file()}

    before = written()
    assert any(paper_tables.MARKER == f.name for f in before)
    second = paper_tables.run_tables(opts, command="test")
    assert not any(r["this_call"] for r in second["runs"].values())
    assert written() == before
    assert {k: r["cells"] for k, r in second["rows"].items()} == {k: r["cells"] for k, r in rows.items()}
