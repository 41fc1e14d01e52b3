"""Fixtures of the CLI tests: the mattes of the real Pose2Sim demo, made once per session.

``semvol mattes`` on the demo (4 portrait mp4 views) spends most of its time estimating the clean
plates; the tests that build a PVH from the same frames share one mattes store (read only).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from semvol_cli.testing import run_cli

DEMO = Path(__file__).resolve().parents[2].parent / "shared" / "pose2sim-demo" / "Demo_SinglePerson"
DEMO_FRAMES = "0:100:33"


@pytest.fixture(scope="session")
def pose2sim_mattes(tmp_path_factory) -> Path:
    """``semvol mattes`` of the demo's frames 0, 33, 66 and 99 (skipped where the demo is absent): read it only."""
    if not DEMO.is_dir():
        pytest.skip("shared Pose2Sim demo not available")
    out = tmp_path_factory.mktemp("p2s_mattes") / "m.zarr"
    r = run_cli("mattes", DEMO, "-o", out, "--frames", DEMO_FRAMES)
    assert r.exit_code == 0, r.output
    return out
