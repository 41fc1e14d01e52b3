"""imaging/overlays.py: the mesh drawn where its camera sees it, near faces over far ones."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.geometry.camera import Camera
from semvol_cli.imaging.overlays import draw_mesh


def _camera() -> Camera:
    # at the origin looking down +z: world (x, y, z) -> pixel (50 + 100 x / z, 50 + 100 y / z)
    return Camera(name="a", size=(100, 100), matrix=[[100, 0, 50], [0, 100, 50], [0, 0, 1]])


def _square(z: float, half: float) -> tuple[np.ndarray, np.ndarray]:
    v = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def test_a_square_facing_the_camera_covers_its_projection_in_its_colour():
    frame = np.zeros((100, 100, 3), np.uint8)
    v, f = _square(2.0, 0.2)  # pixels 40..60
    out = draw_mesh(frame, v, f, _camera(), colour=(0, 0, 200), alpha=1.0)
    assert out[50, 50].tolist() == [0, 0, 200] and out[42, 58].tolist() == [0, 0, 200]  # square on: full colour
    assert out[30, 50].sum() == 0 and out[50, 70].sum() == 0  # outside the square: the frame
    assert frame.sum() == 0  # the input is not drawn on
    half = draw_mesh(np.full((100, 100, 3), 100, np.uint8), v, f, _camera(), colour=(0, 0, 200), alpha=0.5)
    assert half[50, 50].tolist() == [50, 50, 150]


def test_the_nearer_face_is_drawn_over_the_farther_and_faces_behind_the_camera_are_left_out():
    near, nf = _square(2.0, 0.1)   # pixels 45..55
    far, ff = _square(4.0, 0.4)    # pixels 40..60
    behind, bf = _square(-2.0, 0.4)
    v = np.concatenate([near, far, behind])
    f = np.concatenate([nf, ff + 4, bf + 8])
    out = draw_mesh(np.zeros((100, 100, 3), np.uint8), v, f, _camera(), alpha=1.0)
    only_far = draw_mesh(np.zeros((100, 100, 3), np.uint8), far, ff, _camera(), alpha=1.0)
    assert out[50, 50].tolist() == only_far[50, 50].tolist()  # both face the camera: the same colour
    assert out[42, 42].any() and not out[20, 20].any()
    edge_on = np.array([[0.0, -0.2, 1.8], [0.0, 0.2, 1.8], [0.0, 0.0, 2.2]])  # seen edge-on: the darkest shade
    dark = draw_mesh(np.zeros((100, 100, 3), np.uint8), edge_on, np.array([[0, 1, 2]]), _camera(), alpha=1.0)
    assert dark.max() <= 0.3 * 255
    with pytest.raises(ValueError, match="opacity"):
        draw_mesh(np.zeros((10, 10, 3), np.uint8), v, f, _camera(), alpha=2.0)
