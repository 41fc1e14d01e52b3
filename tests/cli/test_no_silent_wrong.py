"""Inputs that used to give a wrong result without a word (issue 20): each is now refused in one line
naming the file and the fix, or read with a warning."""

from __future__ import annotations

import shutil
import zlib
from pathlib import Path

import numpy as np
import pytest
import zarr

from semvol_cli.errors import ConfigError
from semvol_cli.resources import MemoryBudget
from semvol_cli.testing import edited_store, one_line_error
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
    _copy(stores / "mattes.zarr", tmp_path / "empty.zarr")
    with edited_store(tmp_path / "empty.zarr") as g:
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
    _copy(stores / "pvh.zarr", tmp_path / "none.zarr")
    with edited_store(tmp_path / "none.zarr") as g:
        g["present"][:] = False
    msg = one_line_error(run("infer", tmp_path / "none.zarr", "-o", tmp_path / "r.zarr"))
    assert "none.zarr: no subject in any of its 3 frame(s)" in msg and "semvol build-pvh" in msg
    assert not (tmp_path / "r.zarr").exists()


# ----------------------------------------------------------------------------- stores of another capture
def _other_capture(capture: Path, tmp_path: Path) -> Path:
    """A copy of ``capture`` whose cam_02 sits 2 cm further along x (still a sane calibration)."""
    from semvol_cli.geometry.camera import Camera
    from semvol_cli.geometry.rig import Rig
    from semvol_cli.io.calibration import read_calibration, write_calibration

    other = tmp_path / "other"
    shutil.copytree(capture, other)
    rig = read_calibration(other / "calibration.toml")
    c = rig.cameras[1]
    moved = Camera(name=c.name, size=c.size, matrix=c.matrix, distortions=c.distortions, rotation=c.rotation,
                   translation=c.translation - c.rotation @ [0.02, 0.0, 0.0])
    write_calibration(Rig(cameras=(rig.cameras[0], moved, *rig.cameras[2:])), other / "calibration.toml")
    return other


def test_stores_record_the_fingerprint_of_their_capture(capture, stores):
    from semvol_cli.io.capture import load_capture
    from semvol_cli.io.stores import capture_fingerprint

    with load_capture(capture) as cap:
        want = capture_fingerprint(cap.rig.cameras, 3)
        assert cap.fingerprint == want
    for name in ("mattes.zarr", "pvh.zarr"):
        assert zarr.open_group(str(stores / name), mode="r").attrs["semvol"]["capture_fingerprint"] == want


def test_a_mattes_store_of_another_capture_is_refused(capture, stores, tmp_path):
    other = _other_capture(capture, tmp_path)
    msg = one_line_error(run("build-pvh", other, "--mattes", stores / "mattes.zarr", "--resolution", "16",
                             "-o", tmp_path / "p.zarr"))
    assert f"{stores / 'mattes.zarr'} was made from another capture or calibration ({capture}, sha256:" in msg
    assert f"than {other} (sha256:" in msg and "`semvol mattes`" in msg
    assert not (tmp_path / "p.zarr").exists()


def test_a_store_of_an_older_semvol_is_read_with_one_warning(capture, stores, tmp_path):
    g = _copy(stores / "mattes.zarr", tmp_path / "old.zarr")
    block = dict(g.attrs["semvol"])
    del block["capture_fingerprint"]
    g.attrs["semvol"] = block
    text = ""
    for k in range(2):  # in one process (as a script calling the library twice would)
        r = run("build-pvh", capture, "--mattes", tmp_path / "old.zarr", "--resolution", "16",
                "-o", tmp_path / f"p{k}.zarr")
        assert r.exit_code == 0, r.output
        text += " ".join(r.output.split())
    assert text.count("old.zarr records no capture fingerprint (made by semvol") == 1
    assert f"cannot check that it comes from {capture}" in text


# ----------------------------------------------------------------------------- partial copies
def test_a_partial_copy_of_a_mattes_store_is_refused(capture, stores, tmp_path):
    _copy(stores / "mattes.zarr", tmp_path / "part.zarr")
    lost = sorted((tmp_path / "part.zarr" / "matte").rglob("*"))  # chunk files c.0.0.0.0 (or c/0/0/0/0 of old)
    next(f for f in lost if f.is_file() and f.name != "zarr.json").unlink()  # what an interrupted copy leaves
    msg = one_line_error(run("build-pvh", capture, "--mattes", tmp_path / "part.zarr", "-o", tmp_path / "p.zarr"))
    assert "part.zarr is incomplete: 1 chunk file(s) of array 'matte' are missing" in msg
    assert "rerun `semvol mattes`" in msg and not (tmp_path / "p.zarr").exists()
    _copy(stores / "pvh.zarr", tmp_path / "trunc.zarr")
    meta = tmp_path / "trunc.zarr" / "pvh" / "zarr.json"
    meta.write_bytes(meta.read_bytes()[:-30])
    msg = one_line_error(run("export-mesh", tmp_path / "trunc.zarr", "-o", tmp_path / "meshes"))
    assert "trunc.zarr: the metadata of its 'pvh' array (pvh/zarr.json) is damaged" in msg


# ----------------------------------------------------------------------------- unbounded options and images
def test_a_pvh_resolution_beyond_what_fits_is_refused_before_work(capture, stores, tmp_path):
    from semvol_cli.pipeline.pvh import MAX_REMAP_VOXELS, check_pvh_size

    msg = one_line_error(run("build-pvh", capture, "--mattes", stores / "mattes.zarr", "--resolution", "400",
                             "-o", tmp_path / "p.zarr"))
    assert "--resolution 400: 64,000,000 voxels per frame exceed the" in msg and "--resolution 322 or less" in msg
    assert 322 ** 3 <= MAX_REMAP_VOXELS < 323 ** 3 and not (tmp_path / "p.zarr").exists()
    # 150³: its cached block's lookup has more than 32766 rows, which cv2.remap refuses: looked up in pieces
    assert run("build-pvh", capture, "--mattes", stores / "mattes.zarr", "--resolution", "150", "--frames", "0:1",
               "-o", tmp_path / "p150.zarr").exit_code == 0
    gib = MemoryBudget(limit=1 << 30, source="--max-memory 1")
    with pytest.raises(ConfigError, match=r"--resolution 256: a frame of 11 channel\(s\) and 1 view\(s\) needs about "
                                          r"2.38 GiB, more than the 1.00 GiB this run may take \(--max-memory 1\); "
                                          r"choose --resolution 191 or less or raise --max-memory"):
        check_pvh_size(256, 11, budget=gib)
    check_pvh_size(191, 11, budget=gib)  # (3 copies x 11 x 4 B + 20 B) x 191³ = 1.060e9 B <= 2^30; 192 is over
    with pytest.raises(ConfigError):
        check_pvh_size(192, 11, budget=gib)


def test_a_clean_radius_beyond_a_quarter_of_the_image_is_refused(capture, tmp_path):
    msg = one_line_error(run("mattes", capture, "--clean-radius", "19", "-o", tmp_path / "m.zarr"))
    assert "--clean-radius 19 px is more than a quarter of the short side of cam_01's 72 px images" in msg
    assert "choose --clean-radius 10 or less" in msg and not (tmp_path / "m.zarr").exists()
    msg = one_line_error(run("mattes", capture, "--clean-radius", "11", "-o", tmp_path / "m.zarr"))
    assert "--clean-radius 11 px: at most 10 px" in msg and not (tmp_path / "m.zarr").exists()


def _png_header(width: int, height: int) -> bytes:
    ihdr = width.to_bytes(4, "big") + height.to_bytes(4, "big") + bytes([8, 2, 0, 0, 0])
    crc = zlib.crc32(b"IHDR" + ihdr).to_bytes(4, "big")
    return b"\x89PNG\r\n\x1a\n" + (13).to_bytes(4, "big") + b"IHDR" + ihdr + crc


def test_image_headers_are_read_without_decoding(tmp_path):
    import cv2

    from semvol_cli.io.frames import image_header_size

    img = np.zeros((37, 53, 3), np.uint8)
    for suffix in (".png", ".jpg"):
        ok, data = cv2.imencode(suffix, img)
        assert ok and image_header_size(data) == (53, 37)
    assert image_header_size(np.frombuffer(_png_header(20000, 10000), np.uint8)) == (20000, 10000)
    assert image_header_size(np.frombuffer(b"GIF89a....", np.uint8)) is None


def test_a_frame_that_declares_a_huge_image_is_refused_before_decoding(capture, tmp_path):
    cap = tmp_path / "cap"
    shutil.copytree(capture, cap)
    frame = sorted((cap / "images" / "cam_02").iterdir())[0]
    frame.write_bytes(_png_header(20000, 10000) + b"\0" * 64)  # 200 Mpx declared; the rest never read
    msg = one_line_error(run("mattes", cap, "-o", tmp_path / "m.zarr"))
    assert f"{frame.name}: frame 0 declares 20000x10000 pixels (200 Mpx), more than the 100 Mpx" in msg


# ----------------------------------------------------------------------------- outputs that are not files
@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full")
def test_overwrite_onto_a_device_is_refused(capture):
    msg = one_line_error(run("mattes", capture, "-o", "/dev/full", "--overwrite"))
    assert "/dev/full is not a regular file or folder (a device, FIFO or socket)" in msg


def test_overwrite_of_a_file_inside_the_input_capture_is_refused(tmp_path):
    from semvol_cli.errors import OutputPathError
    from semvol_cli.io.stores import check_output_path

    capture = tmp_path / "capture"
    capture.mkdir()
    truth = capture / "joints3d.csv"  # the capture's ground truth (CONTRACT §1)
    truth.write_text("frame\n")
    with pytest.raises(OutputPathError, match=r"joints3d.csv is inside the input capture .*; choose an output "
                                              r"outside it \(replacing it would change the capture\)"):
        check_output_path(truth, overwrite=True, folder=False, replaces=(".csv",), within=[str(capture)])
    check_output_path(tmp_path / "j.csv", overwrite=True, folder=False, replaces=(".csv",), within=[str(capture)])


# ----------------------------------------------------------------------------- non-finite joints
def test_non_finite_joints_are_written_as_empty_fields_with_one_warning(tmp_path):
    from semvol_cli.io.joints_csv import read_joints_csv
    from semvol_cli.testing import write_volume_store

    joints = np.zeros((3, 26, 3))
    joints[0, 4] = np.inf  # a whole joint
    joints[1, 7, 2] = -np.inf  # one coordinate
    joints[2, 9, 0] = np.nan  # a NaN beside numbers
    joints[2, 11] = np.nan  # unestimated: empty, as always, without a word
    store = write_volume_store(tmp_path / "r.zarr", "result", np.zeros((3, 1, 4, 4, 4)), np.zeros((3, 3)), range(3),
                               joints=(joints, joints))
    r = run("export-joints", store, "-o", tmp_path / "j.csv")
    assert r.exit_code == 0, r.output
    text = " ".join(r.output.split())
    assert text.count("are not finite") == 1
    assert "j.csv: 3 joint(s) in 3 frame(s) are not finite (inf or a NaN coordinate); written as unestimated" in text
    assert "inf" not in (tmp_path / "j.csv").read_text()
    _, back = read_joints_csv(tmp_path / "j.csv")
    lost = np.isnan(back).any(axis=-1)
    assert np.isnan(back[lost]).all() and sorted(zip(*np.nonzero(lost), strict=True)) == [(0, 4), (1, 7), (2, 9),
                                                                                         (2, 11)]
    r = run("export-joints", store, "-o", tmp_path / "j.trc")
    assert r.exit_code == 0 and " ".join(r.output.split()).count("are not finite") == 1, r.output
    assert "inf" not in (tmp_path / "j.trc").read_text().lower()


def test_a_failing_run_prints_its_error_line_alone_without_a_progress_bar(capture, tmp_path):
    r = run("mattes", capture, "--clean-radius", "19", "-o", tmp_path / "m.zarr")  # fails inside the progress bar
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.exit_code == 1 and len(lines) == 1 and lines[0].startswith("error: --clean-radius 19 px"), r.stderr


def test_the_next_run_on_an_output_removes_the_work_folder_a_killed_run_left(capture, tmp_path):
    import subprocess
    import sys

    gone = subprocess.Popen([sys.executable, "-c", "pass"])
    gone.wait()
    left = tmp_path / f".m.zarr.work-{gone.pid}-k9x"  # what `infer` killed by kill -9 leaves beside its output
    (left / "mattes.zarr").mkdir(parents=True)
    result = run("mattes", capture, "-o", tmp_path / "m.zarr")
    assert result.exit_code == 0 and not left.exists() and (tmp_path / "m.zarr" / "zarr.json").is_file()
    assert f"left by pid {gone.pid}, which no longer runs" in " ".join(result.output.split())


def test_progress_bars_are_drawn_off_a_terminal_when_asked_for(capture, tmp_path, monkeypatch):
    r = run("mattes", capture, "-o", tmp_path / "m.zarr")
    assert r.exit_code == 0 and "━" not in r.stderr
    r = run("--progress", "mattes", capture, "-o", tmp_path / "m2.zarr")
    assert r.exit_code == 0 and "mattes" in r.stderr and "━" in r.stderr and "3/3" in r.stderr, r.stderr
    monkeypatch.setenv("SEMVOL_PROGRESS", "1")
    r = run("mattes", capture, "-o", tmp_path / "m3.zarr")
    assert r.exit_code == 0 and "━" in r.stderr and "3/3" in r.stderr, r.stderr
