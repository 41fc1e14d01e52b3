"""Frame sources: videos and image folders, streaming order, random access, broken files."""

from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from semvol_cli.errors import CaptureError, FrameReadError, ParameterError
from semvol_cli.io.frames import (
    ImageFolderSource,
    VideoSource,
    open_frame_source,
    truncated_image,
)

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
DEMO_VIDEOS = SHARED / "pose2sim-demo" / "Demo_SinglePerson" / "videos"

W, H = 64, 48
LEVEL_STEP = 12  # grey level of frame i is 12 i: easy to tell frames apart after lossy coding


def level_frame(i: int) -> np.ndarray:
    frame = np.full((H, W, 3), (LEVEL_STEP * i) % 256, np.uint8)
    frame[:, :4] = (255, 0, 0)  # a fixed blue strip: checks the BGR channel order survives
    return frame


def write_video(path: Path, count: int, *, fourcc: str = "mp4v", fps: float = 25.0) -> Path:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*fourcc), fps, (W, H))
    assert writer.isOpened(), f"cannot write {fourcc} video here"
    for i in range(count):
        writer.write(level_frame(i))
    writer.release()
    return path


def frame_level(frame: np.ndarray) -> float:
    return float(frame[8:, 8:].mean())


def write_images(folder: Path, indices, *, pattern: str = "{:06d}.png", size=(W, H)) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    for i in indices:
        img = rng.integers(0, 256, (size[1], size[0], 3), dtype=np.uint8)
        img[0, 0] = (i, i, i)
        cv2.imwrite(str(folder / pattern.format(i)), img)
    return folder


# ===================================================================================== videos
@pytest.fixture(scope="module")
def mp4(tmp_path_factory) -> Path:
    return write_video(tmp_path_factory.mktemp("vid") / "cam01.mp4", 20)


def test_video_metadata(mp4: Path) -> None:
    src = open_frame_source(mp4)
    assert isinstance(src, VideoSource)
    assert src.name == "cam01" and src.path == mp4
    assert src.frame_count == 20
    assert src.size == (W, H)
    assert src.fps == pytest.approx(25.0)
    assert "cam01" in repr(src)


def test_video_streams_in_order(mp4: Path) -> None:
    with open_frame_source(mp4) as src:
        it = src.iter_frames()
        first_index, first = next(it)  # lazy: one frame decoded, not all of them
        assert first_index == 0 and first.shape == (H, W, 3) and first.dtype == np.uint8
        rest = list(it)
    indices = [0] + [i for i, _ in rest]
    assert indices == list(range(20))
    levels = [frame_level(first)] + [frame_level(f) for _, f in rest]
    assert np.allclose(levels, LEVEL_STEP * np.arange(20), atol=8)
    # BGR order: the strip written as blue is blue
    b, g, r = first[:, :4].reshape(-1, 3).mean(axis=0)
    assert b > 200 and g < 40 and r < 40
    # frames are fresh arrays, not one reused buffer
    assert not np.shares_memory(rest[0][1], rest[1][1])


def test_video_random_access_matches_sequential(mp4: Path) -> None:
    src = open_frame_source(mp4)
    seq = [f for _, f in src.iter_frames()]
    for i in (19, 3, 3, 4, 11, 0, 18, 7):  # backwards, repeated, forward, rewind
        assert np.array_equal(src.read(i), seq[i]), i
    picked = list(src.iter_frames(2, 17, 5))
    assert [i for i, _ in picked] == [2, 7, 12]
    for i, f in picked:
        assert np.array_equal(f, seq[i])
    assert list(src.iter_frames(5, 5)) == []


def test_video_index_errors(mp4: Path) -> None:
    src = open_frame_source(mp4)
    with pytest.raises(ParameterError, match="frame 20 does not exist"):
        src.read(20)
    with pytest.raises(ParameterError, match="outside"):
        list(src.iter_frames(0, 21))
    with pytest.raises(ParameterError, match="step"):
        list(src.iter_frames(0, 10, 0))


def test_truncated_avi_says_where_it_ended(tmp_path: Path) -> None:
    full = write_video(tmp_path / "full.avi", 30, fourcc="MJPG")
    data = full.read_bytes()
    cut = tmp_path / "cam02.avi"
    cut.write_bytes(data[: int(len(data) * 0.6)])  # the header still announces 30 frames
    msg = r"cam02\.avi: decoding ended at frame \d+ .*30 frames.*truncated"
    with pytest.raises(FrameReadError, match=msg):
        open_frame_source(cut)


def test_truncated_mp4_names_the_file(mp4: Path, tmp_path: Path) -> None:
    data = mp4.read_bytes()
    cut = tmp_path / "cut.mp4"
    cut.write_bytes(data[: len(data) // 2])  # OpenCV writes the index (moov) last: it is gone
    with pytest.raises(FrameReadError, match=r"cut\.mp4: .*truncated"):
        open_frame_source(cut)


def test_an_unchanged_video_is_decoded_to_its_end_once_and_a_changed_or_new_one_at_every_opening(
        tmp_path: Path, monkeypatch) -> None:
    import os

    checked, decodes = [], VideoSource._last_frame_decodes
    monkeypatch.setattr(VideoSource, "_last_frame_decodes", lambda s: checked.append(s.path.name) or decodes(s))
    old = write_video(tmp_path / "old.avi", 30, fourcc="MJPG")
    os.utime(old, ns=(old.stat().st_atime_ns, old.stat().st_mtime_ns - 10**10))  # written 10 s ago
    new = write_video(tmp_path / "new.avi", 30, fourcc="MJPG")  # just written: may be written again
    for _ in range(3):
        for path in (old, new):
            src = open_frame_source(path)
            last = frame_level(src.read(29))
            assert src.frame_count == 30 and last == pytest.approx(frame_level(level_frame(29)), abs=3)
            src.close()
    assert checked == ["old.avi", "new.avi", "new.avi", "new.avi"]
    data = old.read_bytes()
    old.write_bytes(data[: int(len(data) * 0.6)])  # cut short in place, dated back again: checked again
    os.utime(old, ns=(old.stat().st_atime_ns, old.stat().st_mtime_ns - 10**10))
    with pytest.raises(FrameReadError, match=r"old\.avi: decoding ended at frame \d+ .*30 frames.*truncated"):
        open_frame_source(old)

@pytest.mark.parametrize("content", [b"", b"this is not a video\n" * 100])
def test_garbage_video_is_refused(tmp_path: Path, content: bytes) -> None:
    bad = tmp_path / "cam09.mp4"
    bad.write_bytes(content)
    with pytest.raises(FrameReadError, match=r"cam09\.mp4"):
        open_frame_source(bad)


def test_missing_and_unsupported_paths(tmp_path: Path) -> None:
    with pytest.raises(FrameReadError, match="no such video"):
        open_frame_source(tmp_path / "nothere.mp4")
    txt = tmp_path / "cam01.txt"
    txt.write_text("x")
    with pytest.raises(FrameReadError, match=r"unsupported video suffix '\.txt'.*\.mp4"):
        open_frame_source(txt)


@pytest.mark.skipif(not DEMO_VIDEOS.is_dir(), reason="shared Pose2Sim demo not available")
@pytest.mark.parametrize("cam, width", [("cam01", 1080), ("cam02", 1080), ("cam03", 1088)])
def test_demo_videos_decode(cam: str, width: int) -> None:
    # cam02 is VP9, the others H.264
    with open_frame_source(DEMO_VIDEOS / f"{cam}.mp4") as src:
        assert (src.frame_count, src.size, src.fps) == (100, (width, 1920), pytest.approx(60.0))
        last = src.read(99)
        assert last.shape == (1920, width, 3) and last.std() > 10
        first = src.read(0)
        assert not np.array_equal(first, last)


@pytest.mark.skipif(not DEMO_VIDEOS.is_dir(), reason="shared Pose2Sim demo not available")
def test_demo_vp9_truncated(tmp_path: Path) -> None:
    # cam02.mp4 has its index (moov) before the data: a cut file still opens, claiming 100 frames
    data = (DEMO_VIDEOS / "cam02.mp4").read_bytes()
    cut = tmp_path / "cam02.mp4"
    cut.write_bytes(data[: len(data) // 2])
    msg = r"decoding ended at frame \d+ but the header announces 100"
    with pytest.raises(FrameReadError, match=msg):
        open_frame_source(cut)


# ============================================================================== image folders
def test_image_folder(tmp_path: Path) -> None:
    folder = write_images(tmp_path / "images" / "cam01", range(12))
    src = open_frame_source(folder)
    assert isinstance(src, ImageFolderSource)
    assert (src.name, src.frame_count, src.size, src.fps) == ("cam01", 12, (W, H), None)
    frames = list(src.iter_frames())
    assert [i for i, _ in frames] == list(range(12))
    for i, f in frames:
        assert np.array_equal(f, cv2.imread(str(folder / f"{i:06d}.png")))  # PNG is lossless
        assert int(f[0, 0, 0]) == i
    assert [i for i, _ in src.iter_frames(1, None, 4)] == [1, 5, 9]
    assert np.array_equal(src.read(7), frames[7][1])


def test_image_folder_prefixed_and_unpadded_names(tmp_path: Path) -> None:
    folder = write_images(tmp_path / "camA", range(11), pattern="frame_{}.jpg")
    src = open_frame_source(folder)
    assert src.frame_count == 11
    assert src.files[10].name == "frame_10.jpg" and src.files[2].name == "frame_2.jpg"


def test_image_folder_gap_names_missing_frame(tmp_path: Path) -> None:
    folder = write_images(tmp_path / "cam01", [0, 1, 2, 4, 5])
    with pytest.raises(CaptureError, match="frame 3 is missing"):
        open_frame_source(folder)


def test_image_folder_must_start_at_zero(tmp_path: Path) -> None:
    folder = write_images(tmp_path / "cam01", [1, 2, 3])
    with pytest.raises(CaptureError, match="frame 0 is missing"):
        open_frame_source(folder)


def test_image_folder_bad_contents(tmp_path: Path) -> None:
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(CaptureError, match="no .png or .jpg"):
        open_frame_source(empty)
    dup = write_images(tmp_path / "dup", [0, 1])
    write_images(dup, [1], pattern="{:06d}.jpg")
    with pytest.raises(CaptureError, match="frame 1 is also"):
        open_frame_source(dup)
    unnumbered = write_images(tmp_path / "unnumbered", [0])
    (unnumbered / "background.png").write_bytes((unnumbered / "000000.png").read_bytes())
    msg = "background.png: the file name does not end in a frame number"
    with pytest.raises(CaptureError, match=msg):
        open_frame_source(unnumbered)


def test_image_folder_unreadable_or_resized_frame(tmp_path: Path) -> None:
    folder = write_images(tmp_path / "cam01", range(3))
    write_images(folder, [1], size=(W + 2, H))
    (folder / "000002.png").write_bytes(b"not a png")
    src = open_frame_source(folder)
    msg = r"000001\.png: frame 1 is 66x48 but the source is 64x48"
    with pytest.raises(FrameReadError, match=msg):
        src.read(1)
    with pytest.raises(FrameReadError, match=r"000002\.png: frame 2 cannot be decoded"):
        src.read(2)


def test_video_in_copied_location_keeps_name(mp4: Path, tmp_path: Path) -> None:
    copy = tmp_path / "Cam_07.MP4"
    shutil.copy(mp4, copy)
    src = open_frame_source(copy, name="cam07")
    assert src.name == "cam07" and src.frame_count == 20


@pytest.mark.parametrize("suffix", [".jpg", ".png"])
def test_an_image_cut_short_is_refused_not_read_grey(tmp_path: Path, suffix: str) -> None:
    """A decoder fills a truncated JPEG's missing rows with grey and only warns: refuse it by name."""
    folder = write_images(tmp_path / "cam01", range(3), pattern="{:06d}" + suffix)
    src = open_frame_source(folder)
    assert src.read(1).shape == (H, W, 3)
    data = (folder / f"000001{suffix}").read_bytes()
    (folder / f"000001{suffix}").write_bytes(data[: len(data) // 2])
    with pytest.raises(FrameReadError, match=r"000001\.(jpg|png): frame 1 is cut short"):
        open_frame_source(folder).read(1)
    assert truncated_image(np.frombuffer(data, np.uint8)) is False
    # trailing padding after the end marker, as some writers add, is fine
    assert truncated_image(np.frombuffer(data + b"\0" * 16, np.uint8)) is False


@pytest.mark.parametrize("kind", ["directory", "FIFO", "dangling"])
def test_a_frame_that_is_not_a_file_is_named_for_what_it_is(tmp_path: Path, kind: str) -> None:
    import os
    import re

    folder = write_images(tmp_path / "cam_01", [0, 1, 2, 4], pattern="{:04d}.png")
    frame = folder / "0003.png"
    {"directory": frame.mkdir, "FIFO": lambda: os.mkfifo(frame),
     "dangling": lambda: frame.symlink_to(tmp_path / "gone.png")}[kind]()
    what = {"directory": "a directory", "FIFO": "a FIFO (named pipe)",
            "dangling": f"a dangling symbolic link (to {tmp_path / 'gone.png'})"}[kind]
    with pytest.raises(CaptureError, match=re.escape(f"cam_01/0003.png is {what}, not an image file")):
        ImageFolderSource(folder)  # not "frame 3 is missing" (and a FIFO is not read: that would block)
    video = tmp_path / "videos" / "cam_02.mp4"
    video.parent.mkdir()
    {"directory": video.mkdir, "FIFO": lambda: os.mkfifo(video),
     "dangling": lambda: video.symlink_to(tmp_path / "gone.mp4")}[kind]()
    with pytest.raises(FrameReadError, match="cam_02.mp4 is .*, not a video file"):
        VideoSource(video)


def test_a_capture_frame_or_clean_plate_that_is_not_a_file_is_named(tmp_path: Path) -> None:
    import os

    from semvol_cli.io.capture import load_capture
    from semvol_cli.synth.example import write_example_capture

    cap = write_example_capture(tmp_path / "cap", n_cameras=3, n_frames=2, size=(64, 36), seed=1)
    plate = cap / "background" / "cam_01.png"
    plate.parent.mkdir(exist_ok=True)
    plate.unlink(missing_ok=True)
    os.mkfifo(plate)
    with pytest.raises(CaptureError, match="background/cam_01.png is a FIFO .named pipe., not an image file"):
        load_capture(cap)
    plate.unlink()
    shutil.rmtree(cap / "images" / "cam_02")
    (cap / "videos").mkdir()
    (cap / "videos" / "cam_02.mp4").mkdir()
    with pytest.raises(CaptureError, match="videos/cam_02.mp4 is a directory, not a video file"):
        load_capture(cap)
