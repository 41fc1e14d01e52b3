"""The example capture folder against CONTRACT §1 and its own ground truth."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import CaptureError, OutputExistsError
from semvol_cli.synth.analytic import CapsuleBody, render
from semvol_cli.synth.example import (
    EXAMPLE_FPS,
    read_occupancy_params,
    write_example_capture,
)
from semvol_cli.synth.rigs import ring_rig

cv2 = pytest.importorskip("cv2")

SIZE = (64, 36)


def _read_calibration():
    try:
        from semvol_cli.io.calibration import read_calibration
    except ImportError:
        pytest.skip("semvol_cli.io.calibration.read_calibration is not available")
    return read_calibration


@pytest.fixture(scope="module")
def capture(tmp_path_factory):
    return write_example_capture(tmp_path_factory.mktemp("ex") / "capture", n_cameras=3,
                                 n_frames=2, size=SIZE, seed=1)


def _check_layout(root: Path, names: list[str], n_frames: int, size: tuple[int, int]) -> None:
    assert sorted(p.name for p in root.iterdir()) == [
        "background", "calibration.toml", "capture.toml", "ground_truth", "images"]
    assert sorted(p.name for p in (root / "images").iterdir()) == names
    assert sorted(p.name for p in (root / "background").iterdir()) == [f"{n}.png" for n in names]
    assert [p.name for p in (root / "ground_truth").iterdir()] == ["occupancy_params.json"]
    for name in names:
        frames = sorted(p.name for p in (root / "images" / name).iterdir())
        assert frames == [f"{i:04d}.jpg" for i in range(n_frames)]
        for path in [root / "images" / name / frames[0], root / "background" / f"{name}.png"]:
            img = cv2.imread(str(path), cv2.IMREAD_COLOR)
            assert img is not None and img.shape == (size[1], size[0], 3), path
    meta = tomllib.loads((root / "capture.toml").read_text(encoding="utf-8"))
    assert meta["fps"] == EXAMPLE_FPS and meta["up_axis"] == "z"
    assert {"subject", "sequence", "notes"} <= set(meta) and "capsule" in meta["notes"]


def test_capture_follows_the_contract(capture):
    _check_layout(capture, ["cam_01", "cam_02", "cam_03"], 2, SIZE)
    cal = tomllib.loads((capture / "calibration.toml").read_text(encoding="utf-8"))
    for name in ("cam_01", "cam_02", "cam_03"):
        section = next(v for v in cal.values() if v.get("name") == name)
        assert section["size"] == [64.0, 36.0] and section["fisheye"] is False
        assert len(section["distortions"]) in (4, 5)


def test_calibration_reads_back(capture):
    rig = _read_calibration()(capture / "calibration.toml")
    expected = ring_rig(3, size=SIZE, distortion=(-0.05, 0.01, 0.0, 0.0, 0.0))
    assert rig.names == expected.names
    for got, want in zip(rig, expected, strict=True):
        assert got.size == want.size
        np.testing.assert_allclose(got.matrix, want.matrix)
        np.testing.assert_allclose(got.distortions, want.distortions)
        np.testing.assert_allclose(got.rotation, want.rotation, atol=1e-12)
        np.testing.assert_allclose(got.translation, want.translation, atol=1e-12)


def test_ground_truth_is_the_rendered_body(capture):
    bodies = read_occupancy_params(capture)
    assert len(bodies) == 2
    pts = np.random.default_rng(0).uniform([-1, -1, 0], [1, 1, 1.8], (20_000, 3))
    for i, body in enumerate(bodies):
        truth = CapsuleBody.walking(i / EXAMPLE_FPS)
        np.testing.assert_array_equal(body.occupancy(pts), truth.occupancy(pts))
    # the frame on disk shows the body where its mask says, and the plate elsewhere
    cam = ring_rig(3, size=SIZE, distortion=(-0.05, 0.01, 0.0, 0.0, 0.0))["cam_02"]
    plate = cv2.imread(str(capture / "background" / "cam_02.png")).astype(int)
    frame = cv2.imread(str(capture / "images" / "cam_02" / "0001.jpg")).astype(int)
    _, mask = render(cam, bodies[1], plate.astype(np.uint8))
    diff = np.abs(frame - plate).sum(axis=-1)
    assert mask.sum() > 20
    assert np.median(diff[mask]) > 3 * np.median(diff[~mask])


def test_deterministic_and_refuses_to_overwrite(tmp_path, capture):
    again = write_example_capture(tmp_path / "again", n_cameras=3, n_frames=2, size=SIZE, seed=1)
    for path in sorted(capture.rglob("*")):
        if path.is_file():
            assert (again / path.relative_to(capture)).read_bytes() == path.read_bytes(), path
    with pytest.raises(OutputExistsError, match="overwrite"):
        write_example_capture(again, n_cameras=1, n_frames=1, size=SIZE)
    (again / "keep.txt").write_text("mine")
    write_example_capture(again, n_cameras=1, n_frames=1, size=SIZE, overwrite=True)
    assert (again / "keep.txt").read_text() == "mine"
    assert [p.name for p in (again / "images").iterdir()] == ["cam_01"]


def test_read_occupancy_params_names_the_problem(tmp_path):
    with pytest.raises(CaptureError, match="no analytic ground truth"):
        read_occupancy_params(tmp_path)
    bad = tmp_path / "x.json"
    bad.write_text('{"format": "other"}')
    with pytest.raises(CaptureError, match="not a semvol-capsule-body"):
        read_occupancy_params(bad)


# The bundled example capture is a `semvol synth` capture now (examples/make_example_capture.py);
# tests/cli/test_synth_cli.py::test_bundled_example_capture_is_synthetic checks it.
