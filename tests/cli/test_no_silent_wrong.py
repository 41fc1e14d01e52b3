"""Inputs that used to give a wrong result without a word (issue 20): each is now refused in one line
naming the file and the fix, or read with a warning."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import zarr

from semvol_cli.testing import one_line_error
from semvol_cli.testing import run_cli as run


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    """A synthetic capture of 3 cameras and 3 frames (128x72)."""
    from semvol_cli.synth.example import write_example_capture

    root = tmp_path_factory.mktemp("cap") / "capture"
    write_example_capture(root, n_cameras=3, n_frames=3, size=(128, 72), seed=3)
    return root


@pytest.fixture(scope="module")
def stores(capture, tmp_path_factory) -> Path:
    """Its mattes and a 16³ PVH store."""
    out = tmp_path_factory.mktemp("stores")
    for args in (("mattes", capture, "-o", out / "mattes.zarr"),
                 ("build-pvh", capture, "--mattes", out / "mattes.zarr", "--resolution", 16, "-o", out / "pvh.zarr")):
        result = run(*args)
        assert result.exit_code == 0, result.output
    return out


def _copy(src: Path, dst: Path) -> zarr.Group:
    shutil.copytree(src, dst)
    return zarr.open_group(str(dst), mode="r+")


# ----------------------------------------------------------------------------- no subject anywhere
def test_build_pvh_without_a_subject_in_any_frame_exits_1_with_the_cause(capture, stores, tmp_path):
    g = _copy(stores / "mattes.zarr", tmp_path / "empty.zarr")
    g["matte"][:] = 0
    msg = one_line_error(run("build-pvh", capture, "--mattes", tmp_path / "empty.zarr", "--resolution", "16",
                             "-o", tmp_path / "p.zarr"))
    assert "empty.zarr: no subject in any of the 3 frame(s)" in msg and "their mattes are empty" in msg
    assert not (tmp_path / "p.zarr").exists()
    msg = one_line_error(run("build-pvh", capture, "--mattes", stores / "mattes.zarr", "--resolution", "16",
                             "--search-box", "20,20,0,22,22,2", "-o", tmp_path / "p.zarr"))
    assert "silhouettes do not meet inside the search box (20.00, 20.00, 0.00, 22.00, 22.00, 2.00) m" in msg
    assert "--search-box" in msg and not (tmp_path / "p.zarr").exists()


def test_infer_on_a_pvh_without_a_subject_exits_1(stores, tmp_path):
    g = _copy(stores / "pvh.zarr", tmp_path / "none.zarr")
    g["present"][:] = False
    msg = one_line_error(run("infer", tmp_path / "none.zarr", "-o", tmp_path / "r.zarr"))
    assert "none.zarr: no subject in any of its 3 frame(s)" in msg and "semvol build-pvh" in msg
    assert not (tmp_path / "r.zarr").exists()
