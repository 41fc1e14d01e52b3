"""End-to-end CLI tests: every subcommand on a small synthetic capture, and each bad input."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from semvol_cli.io.stores import open_store
from semvol_cli.testing import edited_store, one_line_error
from semvol_cli.testing import run_cli as run

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Path:
    from semvol_cli.synth.example import write_example_capture

    root = tmp_path_factory.mktemp("cap") / "capture"
    write_example_capture(root, n_cameras=4, n_frames=3, size=(192, 108), seed=1)
    return root


@pytest.fixture()
def cap_copy(capture, tmp_path) -> Path:
    dst = tmp_path / "capture"
    shutil.copytree(capture, dst)
    return dst


@pytest.fixture(scope="module")
def stores(capture, tmp_path_factory):
    out = tmp_path_factory.mktemp("stores")
    r = run("mattes", capture, "-o", out / "mattes.zarr")
    assert r.exit_code == 0, r.output
    r = run("build-pvh", capture, "--mattes", out / "mattes.zarr", "--cams", "2", "-o", out / "pvh.zarr")
    assert r.exit_code == 0, r.output
    return out


def test_version_and_help():
    r = run("--version")
    assert r.exit_code == 0 and re.match(r"semvol \d+\.\d+", r.output)
    r = run("--help")
    assert r.exit_code == 0
    for cmd in ("inspect", "mattes", "build-pvh", "export-mesh", "demo"):
        assert cmd in r.output


def test_help_imports_nothing_heavy():
    code = ("import sys, semvol_cli.cli; heavy = {'cv2', 'zarr', 'torch', 'skimage', 'trimesh'}; "
            "print(sorted(heavy & set(sys.modules)))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_inspect(capture):
    r = run("inspect", capture)
    assert r.exit_code == 0, r.output
    for name in ("cam_01", "cam_04", "baselines", "ring order"):
        assert name in r.output


def test_mattes_store_layout(stores):
    import zarr

    g = zarr.open_group(str(stores / "mattes.zarr"), mode="r")
    block = g.attrs["semvol"]
    assert block["stage"] == "mattes" and block["complete"] and block["format"] == 1
    assert block["cameras"] == ["cam_01", "cam_02", "cam_03", "cam_04"]
    m = g["matte"]
    assert m.shape == (3, 4, 108, 192) and m.dtype == np.uint8
    assert tuple(m.metadata.dimension_names) == ("t", "camera", "y", "x")
    # the subject is foreground, most of the image is not
    frac = (m[0] > 127).mean()
    assert 0.005 < frac < 0.3


def test_build_pvh_store_layout(stores, capture):

    g = open_store(stores / "pvh.zarr", stage="pvh", arrays=("pvh",))
    block = g.attrs["semvol"]
    assert block["stage"] == "pvh" and block["channel_names"] == ["occupancy"]
    assert len(block["cameras"]) == 2
    assert block["voxel_size_m"] == pytest.approx(2.2 / 64)
    pv = g["pvh"]
    assert pv.shape == (3, 1, 64, 64, 64) and pv.chunks == (1, 1, 64, 64, 64)
    assert tuple(pv.metadata.dimension_names) == ("t", "c", "z", "y", "x")
    assert g["present"][:].all()
    assert np.isfinite(g["origin"][:]).all()
    assert list(g["frame_index"][:]) == [0, 1, 2]
    # the subject's true centre (capsule parameters) is inside each frame's cube
    from semvol_cli.synth.example import read_occupancy_params

    bodies = read_occupancy_params(capture / "ground_truth" / "occupancy_params.json")
    for t in range(3):
        o = g["origin"][t]
        pts = np.concatenate([np.stack([c.p0, c.p1]) for c in bodies[t].capsules])
        assert ((pts > o - 0.05) & (pts < o + 2.2)).all()


def test_build_pvh_options(stores, capture, tmp_path):
    import zarr

    r = run("build-pvh", capture, "--mattes", stores / "mattes.zarr", "--views", "cam_01,cam_03",
            "--frames", "1:3", "--combine", "paper", "--outside", "empty", "--resolution", "32",
            "-o", tmp_path / "p.zarr")
    assert r.exit_code == 0, r.output
    g = open_store(tmp_path / "p.zarr", stage="pvh", arrays=("pvh",))
    assert g.attrs["semvol"]["cameras"] == ["cam_01", "cam_03"]
    assert g["pvh"].shape == (2, 1, 32, 32, 32)
    v = g["pvh"][:]
    # Eq. 4 range, up to the store's rounding to 1/255 (semvol_cli.io.codecs)
    assert v.min() >= 0.25 - 0.5 / 255 and v.max() <= (1 / (1 + np.exp(-1))) ** 2 + 0.5 / 255
    # grids reused from another store
    r = run("build-pvh", capture, "--mattes", stores / "mattes.zarr", "--cams", "4",
            "--grid-like", stores / "pvh.zarr", "-o", tmp_path / "p8.zarr")
    assert r.exit_code == 0, r.output
    g8 = open_store(tmp_path / "p8.zarr", stage="pvh", arrays=("pvh",))
    np.testing.assert_allclose(g8["origin"][:], zarr.open_group(str(stores / "pvh.zarr"))["origin"][:])
    # more views carve more: the 4-view hull is smaller than the 2-view one
    g2 = open_store(stores / "pvh.zarr", stage="pvh", arrays=("pvh",))
    assert (g8["pvh"][:] > 0.5).sum() < (g2["pvh"][:] > 0.5).sum()


@pytest.mark.parametrize("fmt", ["obj", "ply"])
def test_export_mesh(stores, tmp_path, fmt):
    import zarr

    out = tmp_path / "meshes"
    r = run("export-mesh", stores / "pvh.zarr", "-o", out, "--format", fmt, "--smooth", "3")
    assert r.exit_code == 0, r.output
    files = sorted(out.glob(f"*.{fmt}"))
    assert [f.name for f in files] == [f"frame_{i:06d}.{fmt}" for i in range(3)]
    meta = json.loads((out / "export-mesh.json").read_text())
    assert meta["channel"] == "occupancy" and meta["mesh"]["smooth_iterations"] == 3
    mesh = trimesh.load(files[0], force="mesh")
    o = zarr.open_group(str(stores / "pvh.zarr"), mode="r")["origin"][0]
    # world metres: the mesh lies inside frame 0's cube and stands on the floor
    assert (mesh.bounds[0] >= o - 0.05).all() and (mesh.bounds[1] <= o + 2.25).all()
    assert mesh.bounds[0][2] < 0.5 and 1.4 < mesh.bounds[1][2] < 2.1


def _pin_demo():
    """``tools/pin_demo.py`` imported as a module (the tools are not part of the package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("pin_demo_script", ROOT / "tools" / "pin_demo.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_demo_checks_cams_first_a_failed_demo_leaves_no_folder_and_a_demo_overwrites_its_own(tmp_path, monkeypatch):
    demo = tmp_path / "demo"
    for bad in ("0", "1", "9"):
        r = run("demo", "-o", demo, "--cams", bad)
        assert r.exit_code == 1 and f"--cams {bad}" in r.output and not demo.exists()

    held = []

    def fail(*args, **kwargs):
        held.append(sorted(p.name for p in demo.iterdir()))
        raise KeyboardInterrupt

    # interrupted after the mattes, where the PVHs would start (the PVHs and meshes are not made:
    # the folder already holds a finished mattes store, which the failed demo must take away)
    monkeypatch.setattr("semvol_cli.cli.demo._demo_pvh", fail)
    r = run("demo", "-o", demo)
    assert r.exit_code != 0 and not demo.exists() and held == [["mattes.zarr"]]
    monkeypatch.undo()
    # where the failed demo was, the whole demo (--cams 2 by default)
    r = run("demo", "-o", demo)
    assert r.exit_code == 0, r.output
    assert len(list((demo / "meshes_2cams").glob("*.obj"))) == 30
    from semvol_cli.pipeline.infer import DEFAULT_MODEL

    if DEFAULT_MODEL.is_file():  # the packaged network ran too: joints and refined meshes
        from semvol_cli.io.joints_csv import read_joints_csv

        frames, joints = read_joints_csv(demo / "joints.csv")
        assert joints.shape == (30, 26, 3) and np.isfinite(joints).all()
        assert len(list((demo / "meshes_refined").glob("*.obj"))) == 30
        body = sorted((demo / "meshes_body").glob("*.obj"))
        assert len(body) == 30 and trimesh.load(body[0], force="mesh").is_watertight
        # the pin (tools/pin_demo.py): a change that is not meant to move the demo's output does not
        pin = _pin_demo()
        expected = json.loads(pin.PIN.read_text())
        got = pin.demo_pin(demo)
        assert got["frames"] == expected["frames"]
        # the CSV holds micrometres: a change of 1e-7 m may flip its last digit, hence 1.5e-6
        np.testing.assert_allclose(joints, np.asarray(expected["joints"]), rtol=0, atol=1.5e-6)
        assert got["vertices"] == expected["vertices"]
    assert "pass --overwrite" in one_line_error(run("demo", "-o", demo))  # its own folder: only with --overwrite
    r = run("demo", "-o", demo, "--overwrite", "--cams", "2")  # the same folder again
    assert r.exit_code == 0, r.output
    assert len(list((demo / "meshes_2cams").glob("*.obj"))) == 30


def test_example_capture(tmp_path):
    r = run("example-capture", tmp_path / "ex")
    assert r.exit_code == 0 and (tmp_path / "ex" / "calibration.toml").exists()


# --------------------------------------------------------------------------- bad input
def _drop_section(toml: Path, name: str) -> None:
    text = toml.read_text()
    parts = re.split(r"(?m)^(?=\[)", text)
    toml.write_text("".join(p for p in parts if not p.startswith(f"[{name}]")))


def test_calibration_missing_a_camera_with_frames(cap_copy, tmp_path):
    _drop_section(cap_copy / "calibration.toml", "cam_02")
    msg = one_line_error(run("mattes", cap_copy, "-o", tmp_path / "m.zarr"))
    assert "cam_02" in msg
    assert not (tmp_path / "m.zarr").exists()


def test_calibration_camera_without_frames(cap_copy, tmp_path):
    shutil.rmtree(cap_copy / "images" / "cam_04")
    msg = one_line_error(run("mattes", cap_copy, "-o", tmp_path / "m.zarr"))
    assert "cam_04" in msg


def test_different_frame_counts_suggest_frames(cap_copy, tmp_path):
    last = sorted((cap_copy / "images" / "cam_03").iterdir())[-1]
    last.unlink()
    msg = one_line_error(run("mattes", cap_copy, "-o", tmp_path / "m.zarr"))
    assert "cam_03" in msg and "--frames" in msg
    r = run("mattes", cap_copy, "-o", tmp_path / "m.zarr", "--frames", "0:2")
    assert r.exit_code == 0, r.output


def _to_videos(cap: Path) -> None:
    import cv2

    for cam_dir in sorted((cap / "images").iterdir()):
        frames = sorted(cam_dir.iterdir())
        first = cv2.imread(str(frames[0]))
        (cap / "videos").mkdir(exist_ok=True)
        w = cv2.VideoWriter(str(cap / "videos" / f"{cam_dir.name}.avi"), cv2.VideoWriter_fourcc(*"MJPG"),
                            30, (first.shape[1], first.shape[0]))
        for f in frames:
            w.write(cv2.imread(str(f)))
        w.release()
    shutil.rmtree(cap / "images")


def test_videos_work_and_unreadable_video_is_refused(cap_copy, tmp_path):
    _to_videos(cap_copy)
    r = run("mattes", cap_copy, "-o", tmp_path / "ok.zarr")
    assert r.exit_code == 0, r.output
    (cap_copy / "videos" / "cam_02.avi").write_bytes(b"this is not a video" * 100)
    msg = one_line_error(run("mattes", cap_copy, "-o", tmp_path / "m.zarr"))
    assert "cam_02.avi" in msg


def test_truncated_video_is_refused(cap_copy, tmp_path):
    _to_videos(cap_copy)
    v = cap_copy / "videos" / "cam_01.avi"
    data = v.read_bytes()
    v.write_bytes(data[: len(data) // 2])
    msg = one_line_error(run("mattes", cap_copy, "-o", tmp_path / "m.zarr"))
    assert "cam_01.avi" in msg
    assert not (tmp_path / "m.zarr").exists()


def test_clean_plate_of_wrong_size(cap_copy, tmp_path):
    import cv2

    plate = next((cap_copy / "background").glob("cam_01.*"))
    cv2.imwrite(str(plate), np.zeros((50, 60, 3), np.uint8))
    msg = one_line_error(run("mattes", cap_copy, "-o", tmp_path / "m.zarr"))
    assert plate.name in msg and "192x108" in msg


@pytest.mark.parametrize("bad", ["nan", "singular"])
def test_corrupt_calibration(cap_copy, tmp_path, bad):
    toml = cap_copy / "calibration.toml"
    text = toml.read_text()
    if bad == "nan":
        text = re.sub(r"translation = \[ *([-0-9.e]+)", "translation = [ nan", text, count=1)
    else:
        text = re.sub(r"matrix = \[ *\[ *([-0-9.e]+)", "matrix = [ [ 0.0", text, count=1)
    toml.write_text(text)
    msg = one_line_error(run("inspect", cap_copy))
    assert "calibration.toml" in msg


def test_empty_capture_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    msg = one_line_error(run("inspect", tmp_path / "empty"))
    assert "empty" in msg


def test_output_exists_needs_overwrite(stores, capture):
    msg = one_line_error(run("mattes", capture, "-o", stores / "mattes.zarr"))
    assert "--overwrite" in msg


def test_store_from_another_stage(stores, capture, tmp_path):
    msg = one_line_error(run("build-pvh", capture, "--mattes", stores / "pvh.zarr", "-o", tmp_path / "x.zarr"))
    assert "pvh" in msg and "semvol mattes" in msg
    msg = one_line_error(run("export-mesh", stores / "mattes.zarr", "-o", tmp_path / "m"))
    assert "mattes" in msg
    assert not (tmp_path / "m").exists() and not (tmp_path / "x.zarr").exists()


def test_newer_or_incomplete_store(stores, tmp_path):
    import zarr

    for key, value, words in (("format", 99, "newer"), ("complete", False, "incomplete")):
        copy = tmp_path / f"{key}.zarr"
        shutil.copytree(stores / "pvh.zarr", copy)
        g = zarr.open_group(str(copy), mode="r+")
        block = dict(g.attrs["semvol"])
        block[key] = value
        g.attrs["semvol"] = block
        msg = one_line_error(run("export-mesh", copy, "-o", tmp_path / f"out_{key}"))
        assert words in msg


def test_bad_options(stores, capture, tmp_path):
    msg = one_line_error(run("build-pvh", capture, "--mattes", stores / "mattes.zarr", "--cams", "9",
                             "-o", tmp_path / "x.zarr"))
    assert "--cams 9" in msg
    msg = one_line_error(run("build-pvh", capture, "--mattes", stores / "mattes.zarr", "--views", "cam_99",
                             "-o", tmp_path / "x.zarr"))
    assert "cam_99" in msg
    msg = one_line_error(run("export-mesh", stores / "pvh.zarr", "-o", tmp_path / "m", "--frames", "5:9"))
    assert "--frames" in msg


def test_frame_without_subject_is_flagged(stores, capture, tmp_path):

    m = tmp_path / "m.zarr"
    shutil.copytree(stores / "mattes.zarr", m)
    with edited_store(m) as g:
        g["matte"][1] = 0  # nobody in view at frame 1
    r = run("build-pvh", capture, "--mattes", m, "--cams", "4", "-o", tmp_path / "p.zarr")
    assert r.exit_code == 0, r.output
    assert "frame 1" in " ".join(r.output.split())
    p = open_store(tmp_path / "p.zarr", stage="pvh", arrays=("pvh",))
    assert list(p["present"][:]) == [True, False, True]
    assert np.isnan(p["origin"][1]).all() and p["pvh"][1].max() == 0
    r = run("export-mesh", tmp_path / "p.zarr", "-o", tmp_path / "meshes")
    assert r.exit_code == 0, r.output
    assert sorted(f.name for f in (tmp_path / "meshes").glob("*.obj")) == ["frame_000000.obj", "frame_000002.obj"]


def test_usage_errors_are_one_line_and_exit_1_from_the_console_entry_point(tmp_path):
    def semvol(*args):
        return subprocess.run([sys.executable, "-m", "semvol_cli", *map(str, args)], capture_output=True, text=True,
                              timeout=120)

    for args, message in ((("infer", tmp_path, "-o", tmp_path / "r.zarr", "--tta", "abc"), "'--tta'"),
                          (("evaluate", tmp_path, "-o", tmp_path / "e", "--resample", "foo"), "'--resample'"),
                          (("infer",), "Missing argument"), (("nosuchcmd",), "No such command")):
        r = semvol(*args)
        lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
        assert r.returncode == 1 and len(lines) == 1 and lines[0].startswith("error:") and message in lines[0], r
        assert "--help" in lines[0]
    r = semvol()
    assert r.returncode == 0 and "Usage" in r.stdout
    r = semvol("--version")
    assert r.returncode == 0 and r.stdout.startswith("semvol ")
