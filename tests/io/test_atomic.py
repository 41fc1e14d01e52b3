"""Outputs written beside their target and moved into place only when complete."""

from __future__ import annotations

from semvol_cli.io.atomic import partial_dir, replace_dir


def test_a_stale_partial_folder_is_replaced_by_an_empty_one(tmp_path, caplog):
    dest = tmp_path / "out"
    stale = tmp_path / ".out.partial"
    stale.mkdir()
    (stale / "half.json").write_text("{")
    with caplog.at_level("WARNING", logger="semvol_cli.io.atomic"):
        tmp = partial_dir(dest)
    assert tmp == stale and tmp.is_dir() and not any(tmp.iterdir())
    assert "left by an interrupted run" in caplog.text
    assert not dest.exists()


def test_replace_dir_swaps_in_the_finished_output_and_drops_the_old_one(tmp_path):
    dest = tmp_path / "out"
    dest.mkdir()
    (dest / "old.txt").write_text("old")
    tmp = partial_dir(dest)
    (tmp / "new.txt").write_text("new")
    replace_dir(tmp, dest)
    assert sorted(p.name for p in dest.iterdir()) == ["new.txt"]
    assert not tmp.exists() and not (tmp_path / ".out.old").exists()
