"""`semvol synth capture` and `semvol synth dataset` from the command line, and their bad inputs."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from semvol_cli.synth.config import DEFAULT_MOTION
from semvol_cli.testing import one_line_error
from semvol_cli.testing import run_cli as run

SMALL = ("--rig", "ring4", "--size", "96x54", "--frames", "2", "--no-masks")






def test_help_is_instant_and_lists_the_commands():
    code = ("import sys, semvol_cli.cli; "
            "heavy = [m for m in ('cv2', 'zarr', 'torch', 'semvol_cli.synth.scene') if m in sys.modules]; "
            "print(heavy)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
    r = run("synth", "--help")
    assert r.exit_code == 0 and "capture" in r.output and "dataset" in r.output


def test_capture_with_the_bundled_motion(tmp_path):
    r = run("synth", "capture", "-o", tmp_path / "cap", *SMALL, "--seed", "5", "--png")
    assert r.exit_code == 0, r.output
    cap = tmp_path / "cap"
    assert sorted(p.name for p in (cap / "images" / "cam_01").iterdir()) == ["0000.png", "0001.png"]
    meta = tomllib.loads((cap / "capture.toml").read_text(encoding="utf-8"))
    assert meta["synth"]["seed"] == 5 and meta["synth"]["config"]["jpeg_quality"] == 0
    r = run("inspect", cap)
    assert r.exit_code == 0 and "cam_04" in r.output
    r = run("synth", "capture", "-o", cap, *SMALL)
    assert "--overwrite" in one_line_error(r)
    r = run("synth", "capture", "-o", cap, *SMALL, "--overwrite", "--jpeg", "80")
    assert r.exit_code == 0, r.output
    assert (cap / "images" / "cam_01" / "0000.jpg").is_file() and not (cap / "images" / "cam_01" / "0000.png").exists()


def test_capture_with_a_bvh_and_a_calibration_file(tmp_path):
    bvh = tmp_path / "walk.bvh"
    shutil.copy(DEFAULT_MOTION, bvh)
    r = run("synth", "capture", bvh, "-o", tmp_path / "a", *SMALL)
    assert r.exit_code == 0, r.output
    calib = tmp_path / "a" / "calibration.toml"
    r = run("synth", "capture", bvh, "-o", tmp_path / "b", "--rig", calib, "--size", "192x108", "--frames", "1",
            "--no-masks")
    assert r.exit_code == 0, r.output
    from semvol_cli.io.calibration import read_calibration

    a, b = read_calibration(calib), read_calibration(tmp_path / "b" / "calibration.toml")
    assert b.names == a.names and b.cameras[0].size == (192, 108)
    assert b.cameras[0].matrix[0, 0] == pytest.approx(2 * a.cameras[0].matrix[0, 0])


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (("synth", "capture", "missing.bvh", "-o", "{tmp}/x"), "no such BVH file"),
        (("synth", "capture", "-o", "{tmp}/x", "--rig", "ring-of-fire"), "unknown rig"),
        (("synth", "capture", "-o", "{tmp}/x", "--rig", "{tmp}/none.toml"), "no such calibration file"),
        (("synth", "capture", "-o", "{tmp}/x", "--size", "640by360"), "WIDTHxHEIGHT"),
        (("synth", "capture", "-o", "{tmp}/x", "--size", "8x8"), "WIDTHxHEIGHT"),
        (("synth", "capture", "-o", "{tmp}/x", "--jpeg", "0"), "--jpeg 0"),
        (("synth", "capture", "-o", "{tmp}/x", "--frames", "2", "--start", "5000"), "beyond the clip"),
        (("synth", "dataset", "{tmp}/d", "--mocap", "{tmp}/nowhere"), "no such mocap folder"),
        (("synth", "dataset", "{tmp}/d", "--mocap", "{tmp}", "--size-preset", "huge"), "size-preset"),
    ],
)
def test_bad_inputs_exit_1_with_one_line(tmp_path, args, expected):
    r = run(*[a.replace("{tmp}", str(tmp_path)) for a in args])
    assert expected in one_line_error(r)
    assert not (tmp_path / "x").exists()


def test_a_calibration_outside_the_room_is_refused(tmp_path):
    r = run("synth", "capture", "-o", tmp_path / "a", *SMALL)
    assert r.exit_code == 0, r.output
    toml = tmp_path / "a" / "calibration.toml"
    text = toml.read_text()
    start = text.index("translation = [")
    end = text.index("]", start)
    far = tmp_path / "far.toml"
    far.write_text(text[:start] + "translation = [ 0.0, 0.0, 40.0 ]" + text[end + 1:])
    r = run("synth", "capture", "-o", tmp_path / "b", "--rig", far, "--frames", "1")
    assert "outside the synthetic room" in one_line_error(r)


def test_dataset_dry_run_and_tiny_run(tmp_path):
    mocap = tmp_path / "mocap"
    mocap.mkdir()
    for name in ("a.bvh", "b.bvh"):
        shutil.copy(DEFAULT_MOTION, mocap / name)
    r = run("synth", "dataset", tmp_path / "ds", "--mocap", mocap, "--size-preset", "tiny", "--dry-run")
    assert r.exit_code == 0, r.output
    assert "test_unseen" in r.output and not (tmp_path / "ds").exists()
    r = run("synth", "dataset", tmp_path / "ds", "--mocap", mocap, "--size-preset", "tiny")
    assert r.exit_code == 0, r.output
    meta = tomllib.loads((tmp_path / "ds" / "dataset.toml").read_text(encoding="utf-8"))
    assert meta["complete"] and len(meta["captures"]) == 8
    r = run("synth", "dataset", tmp_path / "ds", "--mocap", mocap, "--size-preset", "tiny")
    assert r.exit_code == 0 and "skipped 8" in " ".join(r.output.split())
    r = run("synth", "dataset", tmp_path / "ds", "--mocap", mocap, "--size-preset", "tiny", "--seed", "3")
    assert "--overwrite" in one_line_error(r)


def test_bundled_example_capture_is_synthetic():
    root = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
    meta = tomllib.loads((root / "capture.toml").read_text(encoding="utf-8"))
    assert meta["synth"]["config"]["max_frames"] == 30 and meta["synth"]["config"]["size"] == [320, 180]
    assert len(list((root / "images").iterdir())) == 8
    assert all(len(list((root / "images" / f"cam_{i:02d}").iterdir())) == 30 for i in range(1, 9))
    assert (root / "joints3d.csv").is_file() and (root / "ground_truth" / "occupancy.zarr").is_dir()
    total = sum(p.stat().st_size for p in root.rglob("*") if p.is_file())
    assert total < 3.0e6


def test_outputs_inside_a_file_or_onto_a_file_are_refused_before_rendering(tmp_path):
    a_file = tmp_path / "joints.csv"
    a_file.write_text("mine")
    out = one_line_error(run("synth", "capture", "-o", a_file / "take", *SMALL))
    assert f"{a_file} is a file" in out
    out = one_line_error(run("synth", "capture", "-o", a_file, *SMALL, "--overwrite"))
    assert "writes a folder" in out
    bvh_dir = tmp_path / "mocap"
    bvh_dir.mkdir()
    shutil.copy(DEFAULT_MOTION, bvh_dir / DEFAULT_MOTION.name)
    for target in (a_file, a_file / "ds"):
        out = one_line_error(run("synth", "dataset", target, "--mocap", bvh_dir, "--size-preset", "tiny"))
        assert str(a_file) in out and "file" in out
    assert a_file.read_text() == "mine"


def test_a_calibration_rig_of_huge_frames_or_one_camera_is_refused(tmp_path):
    import re

    from semvol_cli.testing import one_line_error as one_line

    example = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture" / "calibration.toml"
    huge = tmp_path / "huge.toml"
    huge.write_text(re.sub(r"size = \[[^\]]*\]", "size = [ 100000.0, 50000.0 ]", example.read_text()))
    out = one_line(run("synth", "capture", "-o", tmp_path / "a", "--rig", huge, "--frames", "2", "--no-masks"))
    assert "100000x50000" in out and "--size" in out
    out = one_line(run("synth", "capture", "-o", tmp_path / "b", "--rig", "ring1", "--frames", "2"))
    assert "2-64 cameras" in out
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_a_dataset_clip_of_an_unknown_skeleton_gets_the_datasets_fix(tmp_path):
    from semvol_cli.testing import one_line_error as one_line

    mocap = tmp_path / "mocap"
    mocap.mkdir()
    (mocap / "odd.bvh").write_text(
        "HIERARCHY\nROOT Pelvis\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation "
        "Yrotation\n  JOINT Chest\n  {\n    OFFSET 0 10 0\n    CHANNELS 3 Zrotation Xrotation Yrotation\n"
        "    End Site\n    {\n      OFFSET 0 10 0\n    }\n  }\n}\nMOTION\nFrames: 2\nFrame Time: 0.033333\n"
        + "0 0 0 0 0 0 0 0 0\n" * 2)
    out = one_line(run("synth", "dataset", tmp_path / "ds", "--mocap", mocap, "--size-preset", "tiny", "--dry-run"))
    assert "odd.bvh" in out and "move the file out of --mocap" in out and "pass it with --bvh-map" not in out
