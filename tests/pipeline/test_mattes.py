"""``--matte-side auto`` (:func:`semvol_cli.pipeline.mattes.auto_matte_side`): the side the mattes are
computed at, chosen from the calibration, against hand-computed answers, the bundled example (full
resolution) and the Pose2Sim take's calibration (640 px, the side docs/performance.md measured)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import zarr

from semvol_cli.errors import ConfigError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.sanity import rig_target
from semvol_cli.io.capture import load_capture
from semvol_cli.pipeline.mattes import AUTO_SIDE, auto_matte_side, parse_matte_side, voxel_pixels
from semvol_cli.synth.rigs import look_at_rotation

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "semvol_cli" / "data" / "example_capture"
POSE2SIM = ROOT.parent / "shared" / "pose2sim-demo" / "Demo_SinglePerson"
VOXEL = 2.2 / 32  # the default model's 32³ grid over 2.2 m


def _camera(focal: float, distance: float, size=(1920, 1080), angle: float = 0.0) -> Camera:
    """A level camera ``distance`` m from the world origin at ``angle`` rad about z, looking at it."""
    centre = np.array([distance * np.cos(angle), distance * np.sin(angle), 0.0])
    rot = look_at_rotation(centre, np.zeros(3))
    k = np.array([[focal, 0, size[0] / 2], [0, focal, size[1] / 2], [0, 0, 1.0]])
    return Camera(name=f"c{angle:.1f}", size=size, matrix=k, rotation=rot, translation=-rot @ centre)


def test_a_voxel_spans_focal_times_edge_over_depth():
    assert voxel_pixels(_camera(2000.0, 4.0), VOXEL, np.zeros(3)) == pytest.approx(2000 * VOXEL / 4.0)


def test_auto_keeps_ten_pixels_a_voxel_rounded_up_to_32():
    cams = [_camera(2000.0, 4.0), _camera(2000.0, 5.0, angle=1.5)]
    # 34.4 px a voxel at 4 m: 1920 * 10 / 34.4 = 558.5 -> 576; the camera at 5 m needs 698.2 -> 704
    assert auto_matte_side(cams[:1], VOXEL, point=np.zeros(3)) == 576
    assert auto_matte_side(cams, VOXEL, point=np.zeros(3)) == 704  # the most demanding camera decides
    assert auto_matte_side(cams, VOXEL) == 704  # default point: where the cameras look together


def test_auto_leaves_images_full_size_unless_it_halves_them():
    # 13.75 px a voxel: 10 px needs 1396 of 1920, less than a halving -> full resolution
    assert auto_matte_side([_camera(1000.0, 5.0)], VOXEL, point=np.zeros(3)) == 0
    # one camera that would not halve keeps every camera at full resolution
    assert auto_matte_side([_camera(2000.0, 4.0), _camera(1000.0, 5.0, angle=1.5)], VOXEL, point=np.zeros(3)) == 0
    assert auto_matte_side([_camera(2000.0, 4.0)], VOXEL) == 0  # one camera: no point it looks at with others


def test_the_bundled_example_is_matted_at_full_resolution():
    with load_capture(EXAMPLE, frames=slice(0, 1)) as cap:
        target = rig_target(list(cap.rig))
        assert auto_matte_side([cap.rig[n] for n in cap.rig.names], VOXEL, point=target) == 0
        px = [voxel_pixels(cap.rig[n], VOXEL, target) for n in cap.rig.names]
    assert 3.0 < min(px) and max(px) < 6.0  # 320 x 180 views: a voxel spans 4-5 px


@pytest.mark.skipif(not POSE2SIM.is_dir(), reason="../shared/pose2sim-demo is not here")
def test_the_pose2sim_take_is_matted_at_640():
    with load_capture(POSE2SIM, frames=slice(0, 1)) as cap:
        target = rig_target(list(cap.rig))
        for views in (["cam01", "cam02"], list(cap.rig.names)):
            assert auto_matte_side([cap.rig[n] for n in views], VOXEL, point=target) == 640


@pytest.mark.parametrize(("text", "want"), [("auto", AUTO_SIDE), (" AUTO ", AUTO_SIDE), ("0", 0), ("640", 640),
                                            (640, 640)])
def test_parse_matte_side(text, want):
    assert parse_matte_side(text) == want


@pytest.mark.parametrize("text", ["-1", "big", "6.5", ""])
def test_parse_matte_side_refuses_in_one_line(text):
    with pytest.raises(ConfigError, match=r"--matte-side .*give auto"):
        parse_matte_side(text)


def test_mattes_written_in_blocks_of_frames_are_the_frame_by_frame_ones(tmp_path, monkeypatch):
    """Blocks of 16 (all 12 frames at once), of 5 (the last one short) and of 1 frame give the same store."""
    import semvol_cli.pipeline.mattes as mattes_mod
    from semvol_cli.imaging.mattes import MatteConfig
    from semvol_cli.pipeline.mattes import write_mattes_store

    frame_bytes = 8 * 180 * 320  # the example's 8 cameras at 320 x 180
    stores = {}
    for frames_a_block in (16, 5, 1):
        monkeypatch.setattr(mattes_mod, "WRITE_BLOCK_BYTES", frames_a_block * frame_bytes)
        assert mattes_mod._block_frames(frame_bytes) == frames_a_block
        with load_capture(EXAMPLE, frames=slice(0, 12)) as cap:
            write_mattes_store(cap, tmp_path / f"m{frames_a_block}.zarr", config=MatteConfig())
        stores[frames_a_block] = zarr.open_group(str(tmp_path / f"m{frames_a_block}.zarr"), mode="r")
    one = np.asarray(stores[1]["matte"][:])
    assert one.shape == (12, 8, 180, 320) and one.any(axis=(1, 2, 3)).all()
    for k in (16, 5):
        np.testing.assert_array_equal(np.asarray(stores[k]["matte"][:]), one)
        np.testing.assert_array_equal(np.asarray(stores[k]["frame_index"][:]), np.arange(12))
