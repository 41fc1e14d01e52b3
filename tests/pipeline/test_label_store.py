"""``write_label_store`` (pipeline/label.py) with a belief-map backend and a mattes store: each image gets
its own camera's and frame's matte, and the stored labels are Eq. 1 of its maps under that matte,
whether the cameras' mattes are read together or one by one and however the frames are blocked."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from semvol_cli.detectors import Detection
from semvol_cli.imaging.joint_maps import DEFAULT_MIN_BELIEF, labels_from_beliefs
from semvol_cli.joints import N_JOINTS

cv2 = pytest.importorskip("cv2")

SIZE = (48, 36)
FRAMES = 5
CAMERAS = ("cam_01", "cam_02", "cam_03")


def _beliefs(camera: str, index: int) -> np.ndarray:
    """Fixed random maps at half resolution, different per camera and frame."""
    rng = np.random.default_rng(100 * CAMERAS.index(camera) + index)
    return rng.random((N_JOINTS, SIZE[1] // 2, SIZE[0] // 2)).astype(np.float32)


def _matte(c: int, t: int) -> np.ndarray:
    """uint8 matte of camera column ``c`` at frame ``t``: a box that moves with both."""
    m = np.zeros((SIZE[1], SIZE[0]), np.uint8)
    m[2 + t: 20 + t, 3 + 5 * c: 25 + 4 * c] = 255
    m[30, 40] = 100  # soft: background
    return m


class Backend:
    name, needs_frames = "test-maps", True

    def __init__(self) -> None:
        self.mattes: dict[tuple[str, int], np.ndarray] = {}

    def prepare(self, *, cameras, sizes, frames) -> None:
        pass

    def detect(self, frame, *, camera, index, matte=None) -> Detection:
        self.mattes[(camera, index)] = matte
        return Detection(beliefs=_beliefs(camera, index), people=1)

    def describe(self) -> dict:
        return {"name": self.name}


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> tuple[Path, Path]:
    """A 3-camera capture of blank frames and its mattes store."""
    from semvol_cli.io.calibration import write_calibration
    from semvol_cli.io.stores import create_store
    from semvol_cli.synth.rigs import ring_rig

    root = tmp_path_factory.mktemp("label") / "capture"
    rig = ring_rig(len(CAMERAS), size=SIZE)
    root.mkdir()
    write_calibration(rig, root / "calibration.toml")
    for cam in rig:
        (root / "images" / cam.name).mkdir(parents=True)
        for t in range(FRAMES):
            cv2.imwrite(str(root / "images" / cam.name / f"{t:04d}.png"), np.full((SIZE[1], SIZE[0], 3), 90, np.uint8))
    mattes = root.parent / "mattes.zarr"
    with create_store(mattes, stage="mattes", overwrite=False,
                      attrs={"cameras": list(rig.names), "image_sizes": [list(SIZE)] * len(CAMERAS)}) as g:
        g.create_array("matte", data=np.stack([np.stack([_matte(c, t) for c in range(len(CAMERAS))])
                                               for t in range(FRAMES)]), chunks=(1, 1, SIZE[1], SIZE[0]))
        g.create_array("frame_index", data=np.arange(FRAMES))
    assert list(rig.names) == list(CAMERAS)
    return root, mattes


@pytest.mark.parametrize("cameras", [None, ["cam_01", "cam_03"], ["cam_03", "cam_02"]])
@pytest.mark.parametrize("block", [2, 8])
def test_labels_are_eq1_of_each_images_maps_under_its_own_matte(capture, tmp_path, monkeypatch, cameras, block):
    from semvol_cli.io.capture import load_capture
    from semvol_cli.io.stores import open_store
    from semvol_cli.pipeline import label

    monkeypatch.setattr(label, "LABEL_BLOCK", block)  # 5 frames: full blocks and a partial one
    root, mattes = capture
    backend = Backend()
    with load_capture(root) as cap:
        label.write_label_store(cap, mattes, tmp_path / "labels.zarr", backend=backend, cameras=cameras)
    names = list(cameras or CAMERAS)
    g = open_store(tmp_path / "labels.zarr", stage="labels")
    labels = g["labels"][:]
    assert labels.shape == (FRAMES, len(names), SIZE[1], SIZE[0])
    for t in range(FRAMES):
        for c, name in enumerate(names):
            matte = _matte(CAMERAS.index(name), t).astype(np.float32) / 255.0
            np.testing.assert_array_equal(backend.mattes[(name, t)], matte)
            expected = labels_from_beliefs(_beliefs(name, t), min_belief=DEFAULT_MIN_BELIEF, matte=matte,
                                           size=SIZE)
            assert expected.any()
            np.testing.assert_array_equal(labels[t, c], expected)
    np.testing.assert_array_equal(g["people"][:], 1)
