"""The library's silent progress (semvol_cli/progress.py)."""

from __future__ import annotations

from semvol_cli import api
from semvol_cli.progress import no_progress


def test_no_progress_gives_an_advance_that_does_nothing():
    with no_progress("frames", 3) as advance:
        assert advance() is None and advance(2) is None


def test_the_api_default_is_the_library_one():
    assert api.no_progress is no_progress
