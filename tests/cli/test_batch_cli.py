"""``semvol batch`` from the command line: a session without takes is one error line; a session whose
trials have detections but no frames writes a summary saying so and starts no cluster."""

from __future__ import annotations

from semvol_cli.pipeline import batch as batch_mod
from semvol_cli.testing import one_line_error
from semvol_cli.testing import run_cli as run


def test_a_folder_without_takes_is_one_error_line(tmp_path):
    (tmp_path / "session" / "notes").mkdir(parents=True)
    msg = one_line_error(run("batch", tmp_path / "session", "-o", tmp_path / "out"))
    assert "no take found" in msg and "docs/batch.md" in msg
    assert not (tmp_path / "out").exists()


def test_trials_without_frames_are_listed_not_run(tmp_path, monkeypatch):
    (tmp_path / "session" / "P00" / "T00" / "pose" / "cam01_json").mkdir(parents=True)

    def no_cluster(**kwargs):
        raise AssertionError("a cluster was started with nothing to run")

    monkeypatch.setattr(batch_mod, "batch_client", no_cluster)
    r = run("batch", tmp_path / "session", "-o", tmp_path / "out")
    assert r.exit_code == 0, r.output
    assert "1 take(s): 1 not run" in " ".join(r.output.split())
    md = (tmp_path / "out" / "summary.md").read_text()
    assert "| P00/T00 | not run | 0 |" in md and "no videos/ or images/" in md
