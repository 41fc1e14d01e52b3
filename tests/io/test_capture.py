"""Capture folders: discovery, calibration/frame matching, validation, clean plates, metadata."""

from __future__ import annotations

import logging
from pathlib import Path

import cv2
import numpy as np
import pytest

from semvol_cli.errors import CalibrationError, CaptureError, ConfigError, FrameReadError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.rig import Rig

calibration = pytest.importorskip("semvol_cli.io.calibration")
from semvol_cli.io.capture import Capture, CaptureMeta, load_capture  # noqa: E402

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
DEMO = SHARED / "pose2sim-demo" / "Demo_SinglePerson"

W, H = 64, 48


def make_camera(name: str, k: int, size=(W, H)) -> Camera:
    """Camera k of a ring of radius 3 m looking at the origin."""
    angle = 2 * np.pi * k / 4
    centre = np.array([3 * np.cos(angle), 3 * np.sin(angle), 1.5])
    z = -centre / np.linalg.norm(centre)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.stack([x, y, z])
    f = 0.9 * size[0]
    kmat = np.array([[f, 0, (size[0] - 1) / 2], [0, f, (size[1] - 1) / 2], [0, 0, 1]])
    return Camera(name=name, size=size, matrix=kmat, rotation=r, translation=-r @ centre)


def write_calib(root: Path, names, sizes=None, filename="calibration.toml") -> Path:
    sizes = sizes or [(W, H)] * len(names)
    pairs = enumerate(zip(names, sizes, strict=True))
    rig = Rig(cameras=tuple(make_camera(n, k, s) for k, (n, s) in pairs))
    path = root / filename
    calibration.write_calibration(rig, path)
    return path


def frame_image(cam: int, i: int, size=(W, H)) -> np.ndarray:
    img = np.full((size[1], size[0], 3), 40 + 20 * cam, np.uint8)
    img[0, 0] = (i, cam, 0)
    x = (3 * i) % max(1, size[0] - 8)
    img[10:18, x:x + 8] = (0, 0, 255)  # a small moving red square
    return img


def write_frames(root: Path, name: str, count: int, cam: int = 0, size=(W, H)) -> Path:
    folder = root / "images" / name
    folder.mkdir(parents=True)
    for i in range(count):
        cv2.imwrite(str(folder / f"{i:06d}.png"), frame_image(cam, i, size))
    return folder


def make_capture(root: Path, names=("cam01", "cam02", "cam03"), counts=None, calib_names=None,
                 frame_sizes=None, calib_sizes=None) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    counts = counts or [6] * len(names)
    frame_sizes = frame_sizes or [(W, H)] * len(names)
    for k, (name, n, size) in enumerate(zip(names, counts, frame_sizes, strict=True)):
        write_frames(root, name, n, k, size)
    write_calib(root, calib_names or names, calib_sizes)
    return root


# ======================================================================================= happy
def test_load_image_capture(tmp_path: Path) -> None:
    root = make_capture(tmp_path / "cap")
    (root / "capture.toml").write_text('fps = 30\nsubject = "S1"\nsequence = "walk"\n')
    cap = load_capture(root)
    assert isinstance(cap, Capture)
    assert cap.names == ("cam01", "cam02", "cam03") == tuple(cap.sources)
    assert cap.frame_count == 6 and cap.frames == range(6)
    assert cap.fps == 30.0
    assert cap.capture_meta == CaptureMeta(fps=30.0, subject="S1", sequence="walk")
    assert cap.calibration == root / "calibration.toml"
    assert all(cam.size == (W, H) for cam in cap.rig)
    got = list(cap.iter_frames("cam02", range(1, 6, 2)))
    assert [i for i, _ in got] == [1, 3, 5]
    for i, f in got:
        assert np.array_equal(f, frame_image(1, i))
    assert np.array_equal(cap.read("cam03", 4), frame_image(2, 4))
    with pytest.raises(CaptureError, match="no camera named 'cam09'.*cam01, cam02, cam03"):
        cap.read("cam09", 0)
    cap.close()


def test_video_capture_fps_from_header(tmp_path: Path) -> None:
    root = tmp_path / "cap"
    (root / "videos").mkdir(parents=True)
    for k, name in enumerate(("cam01", "cam02")):
        path = str(root / "videos" / f"{name}.mp4")
        w = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"mp4v"), 50, (W, H))
        for i in range(8):
            w.write(frame_image(k, i))
        w.release()
    (root / "videos" / "notes.txt").write_text("ignored")
    write_calib(root, ["cam01", "cam02"])
    with load_capture(root) as cap:
        assert cap.fps == pytest.approx(50.0) and cap.frame_count == 8
        assert cap.sources["cam01"].size == (W, H)


def test_loose_name_matching_renames_cameras(tmp_path: Path, caplog) -> None:
    root = make_capture(tmp_path / "cap", names=("cam01", "cam02"),
                        calib_names=("Cam_01", "int_cam02_img"))
    with caplog.at_level(logging.INFO, logger="semvol_cli.io.capture"):
        cap = load_capture(root)
    assert cap.rig.names == ("cam01", "cam02")
    assert "'Cam_01'" in caplog.text and "images/cam01" in caplog.text


def test_calibration_order_and_explicit_file(tmp_path: Path) -> None:
    root = make_capture(tmp_path / "cap", names=("b", "a"))
    other = write_calib(tmp_path, ["a", "b"], filename="elsewhere.toml")
    cap = load_capture(root, calibration=other)
    assert cap.names == ("a", "b") and tuple(cap.sources) == ("a", "b")
    assert cap.calibration == other


def test_find_calibration_in_subfolder(tmp_path: Path) -> None:
    root = make_capture(tmp_path / "cap", names=("cam01", "cam02"))
    (root / "calibration").mkdir()
    (root / "calibration.toml").rename(root / "calibration" / "Calib_lab.toml")
    cap = load_capture(root)
    assert cap.calibration == root / "calibration" / "Calib_lab.toml"


# ==================================================================================== failures
def test_missing_folder_and_empty_capture(tmp_path: Path) -> None:
    with pytest.raises(CaptureError, match="no such capture folder"):
        load_capture(tmp_path / "nothere")
    (tmp_path / "empty" / "videos").mkdir(parents=True)
    write_calib(tmp_path / "empty", ["cam01"])
    with pytest.raises(CaptureError, match=r"empty: no frames found; .*videos/<cam>\.mp4"):
        load_capture(tmp_path / "empty")


def test_frames_without_calibration_camera(tmp_path: Path) -> None:
    root = make_capture(tmp_path / "cap", names=("cam01", "cam02", "cam03"),
                        calib_names=("cam01", "cam02", "cam03"))
    write_frames(root, "cam04", 6, 3)
    msg = r"calibration\.toml: no calibration camera for the frames of images/cam04"
    with pytest.raises(CaptureError, match=msg):
        load_capture(root)


def test_calibration_camera_without_frames(tmp_path: Path) -> None:
    root = tmp_path / "cap"
    write_frames(root, "cam01", 6, 0)
    write_frames(root, "cam02", 6, 1)
    write_calib(root, ["cam01", "cam02", "cam03"])
    msg = r"calibration\.toml: camera\(s\) cam03 have no frames.*videos/cam03\.mp4"
    with pytest.raises(CaptureError, match=msg):
        load_capture(root)


def test_no_calibration(tmp_path: Path) -> None:
    root = tmp_path / "cap"
    write_frames(root, "cam01", 3)
    with pytest.raises(CaptureError, match="no calibration found"):
        load_capture(root)
    with pytest.raises(CalibrationError, match="nothere.toml"):
        load_capture(root, calibration=tmp_path / "nothere.toml")


def test_two_sources_for_one_camera(tmp_path: Path) -> None:
    root = make_capture(tmp_path / "cap", names=("cam01",))
    (root / "videos").mkdir()
    (root / "videos" / "cam01.mp4").write_bytes(b"x")
    msg = r"'cam01' has two frame sources, videos/cam01\.mp4 and images/cam01"
    with pytest.raises(CaptureError, match=msg):
        load_capture(root)


def test_broken_video_names_file(tmp_path: Path) -> None:
    root = tmp_path / "cap"
    (root / "videos").mkdir(parents=True)
    (root / "videos" / "cam01.mp4").write_bytes(b"garbage" * 50)
    write_calib(root, ["cam01"])
    with pytest.raises(FrameReadError, match=r"videos/cam01\.mp4"):
        load_capture(root)


def test_different_frame_counts(tmp_path: Path, caplog) -> None:
    root = make_capture(tmp_path / "cap", counts=[6, 4, 6])
    msg = r"cam02: 4 frames; cam01, cam03: 6 frames.*--frames 0:4"
    with pytest.raises(CaptureError, match=msg):
        load_capture(root)
    with caplog.at_level(logging.WARNING):
        cap = load_capture(root, frames=range(0, 4))
    assert cap.frame_count == 4 and cap.frames == range(4)
    assert "different frame counts" in caplog.text
    assert load_capture(root, frames=slice(0, None)).frames == range(4)
    assert load_capture(root, frames=slice(1, None, 2)).frames == range(1, 4, 2)
    with pytest.raises(ConfigError, match=r"past the end of camera\(s\) cam02 \(4 frames\).*0:4"):
        load_capture(root, frames=range(0, 6))
    with pytest.raises(ConfigError, match="at least one frame"):
        load_capture(root, frames=range(3, 3))


def test_size_within_codec_crop_is_accepted(tmp_path: Path, caplog) -> None:
    root = make_capture(tmp_path / "cap", names=("cam01", "cam02"),
                        frame_sizes=[(W, H), (W - 8, H)])
    with caplog.at_level(logging.WARNING):
        cap = load_capture(root)
    cam = cap.rig["cam02"]
    assert cam.size == (W - 8, H)
    assert np.allclose(cam.matrix, make_camera("cam02", 1).matrix)  # intrinsics kept
    assert "cam02" in caplog.text and "within 16 px" in caplog.text


def test_scaled_frames_scale_the_camera(tmp_path: Path, caplog) -> None:
    root = make_capture(tmp_path / "cap", names=("cam01", "cam02"),
                        calib_sizes=[(W, H), (2 * W, 2 * H)])
    with caplog.at_level(logging.WARNING):
        cap = load_capture(root)
    cam = cap.rig["cam02"]
    ref = make_camera("cam02", 1, (2 * W, 2 * H))
    assert cam.size == (W, H)
    assert cam.matrix[0, 0] == pytest.approx(ref.matrix[0, 0] / 2)
    assert "scaling the intrinsics by 0.5" in caplog.text


@pytest.mark.parametrize("calib_size, hint", [((W + 40, H), "sizes differ;"), ((H, W), "rotated")])
def test_incompatible_sizes(tmp_path: Path, calib_size, hint: str) -> None:
    root = make_capture(tmp_path / "cap", names=("cam01", "cam02"),
                        calib_sizes=[(W, H), calib_size])
    msg = rf"camera 'cam02': calibration size .*vs frames {W}x{H}.*{hint}"
    with pytest.raises(CaptureError, match=msg):
        load_capture(root)


@pytest.mark.parametrize("text, match", [
    ("fps = -3", "fps = -3 must be a positive"),
    ('up_axis = "w"', "up_axis = 'w' must be one of"),
    ("subject = 3", "subject = 3 must be a string"),
    ("fps = [", "cannot read capture metadata"),
])
def test_bad_capture_toml(tmp_path: Path, text: str, match: str) -> None:
    root = make_capture(tmp_path / "cap", names=("cam01",))
    (root / "capture.toml").write_text(text + "\n")
    with pytest.raises(CaptureError, match=rf"capture\.toml: .*{match}"):
        load_capture(root)


# ================================================================================ clean plates
def test_clean_plate_from_file(tmp_path: Path) -> None:
    root = make_capture(tmp_path / "cap", names=("cam01", "cam02"))
    (root / "background").mkdir()
    plate = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    cv2.imwrite(str(root / "background" / "cam01.png"), plate)
    cap = load_capture(root)
    assert cap.has_clean_plate("cam01") and not cap.has_clean_plate("cam02")
    assert np.array_equal(cap.clean_plate("cam01"), plate)
    assert cap.clean_plate("cam01") is cap.clean_plate("cam01")  # cached


def test_clean_plate_estimated_with_warning(tmp_path: Path, caplog) -> None:
    root = make_capture(tmp_path / "cap", names=("cam01",), counts=[9])
    cap = load_capture(root)
    with caplog.at_level(logging.WARNING, logger="semvol_cli.io.capture"):
        plate = cap.clean_plate("cam01")
    assert "no clean plate background/cam01.png" in caplog.text
    expected = np.full((H, W, 3), 40, np.uint8)  # the moving square and the stamp pixel are gone
    expected[0, 0] = plate[0, 0]
    assert np.array_equal(plate, expected)


def test_clean_plate_wrong_size(tmp_path: Path) -> None:
    root = make_capture(tmp_path / "cap", names=("cam01",))
    (root / "background").mkdir()
    cv2.imwrite(str(root / "background" / "cam01.jpg"), np.zeros((H, W + 2, 3), np.uint8))
    cap = load_capture(root)
    msg = rf"background/cam01\.jpg: clean plate is {W + 2}x{H} but camera 'cam01' has {W}x{H}"
    with pytest.raises(CaptureError, match=msg):
        cap.clean_plate("cam01")


def test_clean_plate_unreadable_and_duplicates(tmp_path: Path) -> None:
    root = make_capture(tmp_path / "cap", names=("cam01",))
    (root / "background").mkdir()
    (root / "background" / "cam01.png").write_bytes(b"nope")
    with pytest.raises(FrameReadError, match=r"cam01\.png: the clean plate cannot be decoded"):
        load_capture(root).clean_plate("cam01")
    (root / "background" / "cam01.jpg").write_bytes(b"nope")
    with pytest.raises(CaptureError, match="two clean plates"):
        load_capture(root)


# ==================================================================================== real data
@pytest.mark.skipif(not DEMO.is_dir(), reason="shared Pose2Sim demo not available")
def test_pose2sim_demo_with_explicit_calibration(caplog) -> None:
    with caplog.at_level(logging.WARNING):
        cap = load_capture(DEMO, calibration=DEMO / "calibration" / "Calib.qca.txt")
    assert cap.names == ("cam01", "cam02", "cam03", "cam04")
    assert cap.frame_count == 100 and cap.fps == pytest.approx(60.0)
    sizes = [(1080, 1920), (1080, 1920), (1088, 1920), (1088, 1920)]
    assert [s.size for s in cap.sources.values()] == sizes == [c.size for c in cap.rig]
    assert "cam01" in caplog.text and "within 16 px" in caplog.text  # 1088 calibrated, 1080 coded
    assert cap.read("cam02", 99).shape == (1920, 1080, 3)  # the VP9 one
    cap.close()


@pytest.mark.skipif(not DEMO.is_dir(), reason="shared Pose2Sim demo not available")
def test_pose2sim_demo_finds_its_calibration() -> None:
    # no calibration.toml: find_calibration must pick calibration/Calib.qca.txt
    cap = load_capture(DEMO)
    assert cap.calibration is not None and cap.calibration.name == "Calib.qca.txt"
    assert cap.names == ("cam01", "cam02", "cam03", "cam04") and cap.frame_count == 100


def test_frames_may_be_chosen_from_the_common_frame_count_without_a_second_load():
    from semvol_cli.io.capture import load_capture

    example = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"
    seen = []

    def pick(n: int) -> range:
        seen.append(n)
        return range(1, n, 7)

    with load_capture(example, frames=pick) as cap:
        assert list(cap.frames) == [1, 8, 15, 22, 29] and seen == [30]


def test_the_common_range_is_not_reported_as_asked(tmp_path: Path, caplog) -> None:
    root = make_capture(tmp_path / "cap", counts=[6, 5, 6])
    with caplog.at_level("WARNING"):
        load_capture(root, frames=slice(0, None)).close()  # what inspect asks: the frames every camera has
    assert "using frames 0:5, the frames every camera has" in caplog.text and "as asked" not in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING"):
        load_capture(root, frames=range(0, 4)).close()
    assert "using frames 0:4 as asked" in caplog.text
