"""``--max-memory``: the stages estimate their peak memory before any work and refuse one beyond it."""

from __future__ import annotations

from pathlib import Path

import pytest

from semvol_cli import resources
from semvol_cli.errors import ConfigError
from semvol_cli.resources import MemoryBudget
from semvol_cli.testing import one_line_error
from semvol_cli.testing import run_cli as run


def test_the_default_budget_is_a_share_of_the_available_memory(monkeypatch):
    monkeypatch.setattr(resources, "available_memory_bytes", lambda: 10 << 30)
    budget = MemoryBudget.from_option()
    assert budget.limit == int(0.6 * (10 << 30)) and budget.source.startswith("60 % of the 10.0 GiB available")
    assert MemoryBudget.from_option(2).limit == 2 << 30
    monkeypatch.setattr(resources, "available_memory_bytes", lambda: None)
    assert MemoryBudget.from_option().fits(1 << 60)  # unknown: no check
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ConfigError, match="--max-memory"):
            MemoryBudget.from_option(bad)


def test_refuse_gives_the_estimate_the_budget_and_the_option_to_change():
    budget = MemoryBudget(limit=1 << 30, source="--max-memory 1")
    budget.refuse(1 << 30, what="x", change="y")  # exactly the budget fits
    with pytest.raises(ConfigError, match=r"^--opt 9: this needs about 1.50 GiB, more than the 1.00 GiB this run may "
                                          r"take \(--max-memory 1\); choose --opt 6 or less or raise --max-memory$"):
        budget.refuse(3 << 29, what="--opt 9: this", change="choose --opt 6 or less")
    assert budget.largest(lambda v: v * (1 << 28), 1, 100) == 4 and budget.largest(lambda v: 1 << 31, 1, 9) is None


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    from semvol_cli.synth.example import write_example_capture

    return write_example_capture(tmp_path_factory.mktemp("cap") / "capture", n_cameras=3, n_frames=2,
                                 size=(128, 72), seed=3)


@pytest.fixture(scope="module")
def stores(capture, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("stores")
    assert run("mattes", capture, "-o", out / "mattes.zarr").exit_code == 0
    return out


def test_mattes_beyond_max_memory_is_refused_naming_clean_radius(capture, tmp_path):
    # 3 cameras of 128x72: 3 x 9216 px x 13 B + 10 x 9216 px x 4 B = 0.73 MB, plus the padded images of the radius
    from semvol_cli.imaging.mattes import matte_memory_bytes

    limit = int(0.00077 * (1 << 30))
    most = max(r for r in range(11) if matte_memory_bytes((128, 72), 3, r) <= limit)
    assert 0 < most < 10
    msg = one_line_error(run("mattes", capture, "--clean-radius", "10", "--max-memory", "0.00077", "-o",
                             tmp_path / "m.zarr"))
    assert "mattes of 3 camera(s) of 128x72 px with --clean-radius 10 needs about 0.00 GiB, more than the" in msg
    assert f"(--max-memory 0.00077); choose --clean-radius {most} or less" in msg
    assert not (tmp_path / "m.zarr").exists()
    msg = one_line_error(run("mattes", capture, "--max-memory", "0.0001", "-o", tmp_path / "m.zarr"))
    assert "use fewer cameras (--views) or raise --max-memory" in msg and not (tmp_path / "m.zarr").exists()
    assert "--max-memory 0: give the memory" in one_line_error(run("mattes", capture, "--max-memory", "0", "-o",
                                                                   tmp_path / "m.zarr"))


def test_build_pvh_beyond_max_memory_is_refused_naming_resolution(capture, stores, tmp_path):
    from semvol_cli.pipeline.pvh import pvh_memory_bytes

    # (3 copies x 4 B + 20 B) x 128³ + 8 frames x 3 cameras x 9216 px x 5 B = 0.0625 GiB
    assert round(pvh_memory_bytes(128, 1, 3, 128 * 72) / (1 << 30), 2) == 0.06
    limit = int(0.05 * (1 << 30))
    assert pvh_memory_bytes(118, 1, 3, 128 * 72) <= limit < pvh_memory_bytes(119, 1, 3, 128 * 72)
    msg = one_line_error(run("build-pvh", capture, "--mattes", stores / "mattes.zarr", "--resolution", "128",
                             "--max-memory", "0.05", "-o", tmp_path / "p.zarr"))
    assert "--resolution 128: a frame of 1 channel(s) and 3 view(s) needs about 0.06 GiB, more than the 0.05 GiB" in msg
    assert "choose --resolution 118 or less or raise --max-memory" in msg and not (tmp_path / "p.zarr").exists()


def test_infer_beyond_max_memory_is_refused_before_any_frame(capture, tmp_path):
    msg = one_line_error(run("infer", capture, "--max-memory", "0.001", "--device", "cpu", "-o", tmp_path / "r.zarr"))
    assert "on one 32³ frame needs about" in msg and "choose a smaller model (--model) or raise --max-memory" in msg
    assert not (tmp_path / "r.zarr").exists() and not list(tmp_path.glob(".*"))
