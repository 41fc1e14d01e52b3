"""``semvol train-refiner`` end to end on the packaged clip, its refusals, and ``infer --refiner``'s."""

from __future__ import annotations

from pathlib import Path

from semvol_cli.io.refiner_file import load_refiner
from semvol_cli.testing import one_line_error, run_cli

EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"


def test_a_short_run_writes_a_refiner_and_resumes(tmp_path):
    out = tmp_path / "run"
    result = run_cli("train-refiner", "-o", out, "--minutes", "0.05", "--batch", "2", "--window", "2",
                     "--threads", "1", "--val-windows", "4")
    assert result.exit_code == 0, result.output
    assert "refiner:" in result.output and "packaged clip only" in result.output
    _, meta = load_refiner(out / "refiner.pt")
    assert meta["steps"] >= 1 and meta["final"] is True
    again = one_line_error(run_cli("train-refiner", "-o", out, "--minutes", "0.05"))
    assert "already holds a run" in again and "--resume" in again
    resumed = run_cli("train-refiner", "-o", out, "--minutes", "0.02", "--batch", "2", "--window", "2", "--resume",
                      "--val-windows", "4")
    assert resumed.exit_code == 0, resumed.output
    assert load_refiner(out / "refiner.pt")[1]["steps"] > meta["steps"]
    both = one_line_error(run_cli("train-refiner", "-o", out, "--resume", "--init-from", out / "refiner.pt"))
    assert "give one" in both


def test_infer_refuses_a_refiner_that_is_not_one_before_any_stage(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a torch file")
    msg = one_line_error(run_cli("infer", EXAMPLE, "-o", tmp_path / "r.zarr", "--refiner", bad))
    assert str(bad) in msg and "refiner" in msg
    assert not (tmp_path / "r.zarr").exists()
    both = one_line_error(run_cli("infer", EXAMPLE, "-o", tmp_path / "r.zarr", "--refiner", bad, "--no-refine"))
    assert "--no-refine" in both
