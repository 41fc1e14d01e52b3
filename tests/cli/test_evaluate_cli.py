"""``semvol evaluate`` through the CLI: a run on a hand-built result store and the one-line errors."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from semvol_cli.testing import one_line_error, result_store_from_truth, run_cli

pytest.importorskip("cv2")
EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
FRAMES = [0, 1, 2]


def _store(path: Path, stage: str) -> Path:
    """A store on the truth: joints = truth + 20 mm, volume = true occupancy resampled on 16³ grids."""
    return result_store_from_truth(path, EXAMPLE, FRAMES, offset=(0.0, 0.0, 0.02), stage=stage, resolution=16)


@pytest.fixture(scope="module")
def result(tmp_path_factory) -> Path:
    return _store(tmp_path_factory.mktemp("cli") / "take.zarr", "result")


def test_evaluate_writes_the_report(result, tmp_path):
    out = tmp_path / "eval"
    r = run_cli("evaluate", result, "-o", out, "--no-reference", "--frames", "1", "--pck", "10,25", "--camera",
                "cam_05", "--resample", "nearest")
    assert r.exit_code == 0, r.output
    text = " ".join(r.output.split())
    assert "MPJPE 20.0 mm" in text and "IoU 1.000" in text
    md = (out / "summary.md").read_text()
    assert "PCK@10 (%) | PCK@25 (%)" in md and "| 20.0 | 0.0 | 0.0 | 100.0 | – | 1.000 |" in md
    m = json.loads((out / "metrics.json").read_text())
    assert m["options"]["resample"] == "nearest" and m["options"]["thresholds_mm"] == [10.0, 25.0]
    assert m["stores"][0]["result"] == str(result)
    assert sorted(p.name for p in (out / "take").iterdir()) == ["joints_f0001_cam_05.png", "per_frame_error.png",
                                                               "per_joint_error.png", "volumes_f0001.png"]
    # an existing output is kept unless --overwrite
    assert "--overwrite" in one_line_error(run_cli("evaluate", result, "-o", out, "--no-plots"))
    assert run_cli("evaluate", result, "-o", out, "--no-plots", "--no-reference", "--overwrite").exit_code == 0
    assert not (out / "take").exists()


def test_evaluate_frame_ranges(result, tmp_path):
    for text, rendered in (("0:3:2", [0, 2]), ("1:", [1, 2]), ("all", [0, 1, 2])):
        out = tmp_path / text.replace(":", "_")
        r = run_cli("evaluate", result, "-o", out, "--no-reference", "--frames", text, "--camera", "cam_05")
        assert r.exit_code == 0, r.output
        assert sorted(p.name for p in (out / "take").glob("volumes_*.png")) == [f"volumes_f{f:04d}.png"
                                                                               for f in rendered], text
    # the stop is checked against the last frame the stores hold (2); the syntax as in the other commands
    assert "does not fit a take of 3 frames" in one_line_error(run_cli("evaluate", result, "-o", tmp_path / "x",
                                                                       "--frames", "0:9"))
    assert "START:STOP" in one_line_error(run_cli("evaluate", result, "-o", tmp_path / "x", "--frames", "a:b"))
    assert not (tmp_path / "x").exists()


def test_evaluate_one_line_errors(result, tmp_path):
    out = tmp_path / "o"
    pvh = _store(tmp_path / "p.zarr", "pvh")
    msg = one_line_error(run_cli("evaluate", pvh, "-o", out))
    assert "p.zarr is a 'pvh' store; this command needs a 'result' store (made by `semvol infer`)" in msg
    msg = one_line_error(run_cli("evaluate", tmp_path / "none.zarr", "-o", out))
    assert "none.zarr does not exist" in msg
    msg = one_line_error(run_cli("evaluate", result, "-o", out, "--truth", tmp_path))
    assert "has no joints3d.csv" in msg and "semvol synth capture" in msg
    msg = one_line_error(run_cli("evaluate", result, "-o", out, "--truth", "a", "--truth", "b"))
    assert "given 2 times for 1 stores" in msg
    msg = one_line_error(run_cli("evaluate", result, "-o", out, "--frames", "9", "--no-reference"))
    assert "--frames 9" in msg and "has no such frame" in msg
    msg = one_line_error(run_cli("evaluate", result, "-o", out, "--pck", "5,x"))
    assert "--pck" in msg
    msg = one_line_error(run_cli("evaluate", result, "-o", out, "--camera", "cam_99", "--no-reference"))
    assert "cam_99" in msg and "cam_01" in msg
    msg = one_line_error(run_cli("evaluate", result, "-o", out, "--reference-pvh", result))
    assert "is a 'result' store; this command needs a 'pvh' store" in msg
    assert not out.exists()


def test_help_lists_evaluate():
    r = run_cli("--help")
    assert r.exit_code == 0 and "evaluate" in r.output
