"""The calibration sanity check: every camera looks at the capture volume (geometry.sanity)."""

from __future__ import annotations

import importlib.util
import shutil
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import CalibrationError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.rig import Rig
from semvol_cli.geometry.sanity import check_rig, require_sane_rig, rig_target
from semvol_cli.io.calibration import read_calibration, write_calibration
from semvol_cli.synth.rigs import h36m_rig, ring_rig, totalcapture_rig
from semvol_cli.testing import camera_ring, one_line_error, run_cli

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "semvol_cli" / "data" / "example_capture"
DEMO = ROOT.parent / "shared" / "pose2sim-demo"


def pose_instead(cam: Camera) -> Camera:
    """``cam`` written camera -> world (rotation R^T and the centre as translation), the mistake."""
    return Camera(name=cam.name, size=cam.size, matrix=cam.matrix, distortions=cam.distortions,
                  rotation=cam.rotation.T, translation=cam.center)


def centre_as_t(cam: Camera) -> Camera:
    return Camera(name=cam.name, size=cam.size, matrix=cam.matrix, distortions=cam.distortions,
                  rotation=cam.rotation, translation=cam.center)


def turned(cam: Camera) -> Camera:
    """``cam`` turned 180 degrees about the vertical through its centre: it looks away."""
    flip = np.diag([-1.0, 1.0, -1.0])  # about the camera's y axis, which is near vertical
    rot = flip @ cam.rotation
    return Camera(name=cam.name, size=cam.size, matrix=cam.matrix, distortions=cam.distortions,
                  rotation=rot, translation=-rot @ cam.center)


def replaced(rig: Rig, index: int, cam: Camera) -> Rig:
    cams = list(rig.cameras)
    cams[index] = cam
    return Rig(cameras=tuple(cams), source="/caps/a/calibration.toml")


def known_rigs() -> dict[str, Rig]:
    rigs = {"example": read_calibration(EXAMPLE / "calibration.toml"), "ring2": ring_rig(2), "ring4": ring_rig(4),
            "ring8": ring_rig(8, size=(180, 320)), "totalcapture": totalcapture_rig(), "h36m": h36m_rig(),
            "camera_ring": Rig(cameras=tuple(camera_ring(5)))}
    for p in [*DEMO.rglob("Calib*.toml"), *DEMO.rglob("*.qca.txt")]:
        rigs[str(p.relative_to(DEMO))] = read_calibration(p)
    return rigs


@pytest.mark.parametrize("name", sorted(known_rigs()))
def test_known_good_rigs_pass(name):
    rig = known_rigs()[name]
    check = check_rig(rig)
    assert check.ok, check.message()
    assert all(c.depth > 0 and c.floor_depth > 0 for c in check.cameras)


def test_random_rigs_of_every_layout_pass():
    if importlib.util.find_spec("semvol_cli.synth.random_rig") is None:
        pytest.skip("semvol_cli.synth.random_rig is not on this branch")
    from semvol_cli.synth.random_rig import random_rig

    rng = np.random.default_rng(20)
    for _ in range(300):
        rig, layout = random_rig(rng)
        assert check_rig(rig).ok, (layout, check_rig(rig).message())


def test_the_target_of_a_ring_is_its_look_at_point():
    np.testing.assert_allclose(rig_target(ring_rig(6, look_at=(0.5, -0.3, 1.2)).cameras), [0.5, -0.3, 1.2],
                               atol=1e-6)
    assert rig_target(ring_rig(1).cameras) is None and check_rig(ring_rig(1)).ok  # one camera: nothing to compare


@pytest.mark.parametrize("rig", [ring_rig(3), ring_rig(8), totalcapture_rig()], ids=["ring3", "ring8", "tc"])
def test_one_camera_written_camera_to_world_is_named(rig):
    bad = replaced(rig, 1, pose_instead(rig.cameras[1]))
    with pytest.raises(CalibrationError) as err:
        require_sane_rig(bad)
    msg = str(err.value)
    assert msg.startswith(f"/caps/a/calibration.toml: {rig.names[1]} ") and "\n" not in msg
    assert "is its rotation camera-to-world?" in msg and "fix calibration.toml (CONTRACT §2: world -> camera" in msg
    assert [c.name for c in check_rig(bad).failed] == [rig.names[1]]


def test_a_translation_that_is_the_camera_centre_is_named():
    rig = ring_rig(8)
    msg = check_rig(replaced(rig, 4, centre_as_t(rig.cameras[4]))).message()
    assert "cam_05 " in msg and "is its translation the camera centre rather than t = -R C?" in msg


def test_a_camera_that_looks_away_is_named():
    rig = read_calibration(EXAMPLE / "calibration.toml")
    check = check_rig(replaced(rig, 2, turned(rig.cameras[2])))
    assert [c.name for c in check.failed] == ["cam_03"] and check.cameras[2].depth < 0
    assert "cam_03 looks away from the others (the capture volume is behind it)" in check.message()


def test_a_whole_file_written_camera_to_world_is_refused():
    rig = Rig(cameras=tuple(pose_instead(c) for c in totalcapture_rig()), source="calibration.toml")
    check = check_rig(rig)
    assert not check.ok and check.cause == "is its rotation camera-to-world?"
    assert "are the rotations camera-to-world?" in check.message()


def test_a_principal_point_far_off_the_image_is_refused():
    rig = ring_rig(4)
    cam = rig.cameras[0]
    k = cam.matrix.copy()
    k[0, 2] += 3 * cam.width  # the target lands far right of the image
    off = Camera(name=cam.name, size=cam.size, matrix=k, rotation=cam.rotation, translation=cam.translation)
    assert "cam_01 does not see the capture volume" in check_rig(replaced(rig, 0, off)).message()


# ----------------------------------------------------------------------------------- CLI
@pytest.fixture()
def flipped_capture(tmp_path) -> Path:
    """The example capture, 2 frames, with cam_03 written camera -> world."""
    cap = tmp_path / "cap"
    shutil.copytree(EXAMPLE, cap, ignore=shutil.ignore_patterns("ground_truth"))
    for cam in (cap / "images").iterdir():
        for f in sorted(cam.iterdir())[2:]:
            f.unlink()
    rig = read_calibration(cap / "calibration.toml")
    write_calibration(replaced(rig, 2, pose_instead(rig.cameras[2])), cap / "calibration.toml")
    return cap


def test_a_stage_refuses_a_camera_written_camera_to_world(flipped_capture, tmp_path):
    msg = one_line_error(run_cli("mattes", flipped_capture, "-o", tmp_path / "m.zarr"))
    assert "calibration.toml: cam_03 " in msg and "is its rotation camera-to-world? fix calibration.toml" in msg
    assert not (tmp_path / "m.zarr").exists()


def test_inspect_prints_the_check(flipped_capture):
    r = run_cli("inspect", flipped_capture)
    text = " ".join(r.output.split())
    assert "cam_03: FAILS" in text and "calibration check: FAILED" in text and "cam_01: ok" in text
    one_line_error(r)
    good = " ".join(run_cli("inspect", EXAMPLE).output.split())
    assert "calibration check: passed" in good and "FAILS" not in good
