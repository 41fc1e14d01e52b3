"""Camera projection, distortion and validation against hand-computed values and OpenCV."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from semvol_cli.errors import CalibrationError
from semvol_cli.geometry.camera import Camera, held_camera, rodrigues, rodrigues_vector


def random_camera(rng: np.random.Generator, *, fisheye: bool = False, name: str = "cam") -> Camera:
    """A camera 3-6 m from the origin looking at it, with a realistic lens."""
    centre = rng.normal(size=3)
    centre *= rng.uniform(3.0, 6.0) / np.linalg.norm(centre)
    z = -centre / np.linalg.norm(centre)
    x = np.cross(z, rng.normal(size=3))
    x /= np.linalg.norm(x)
    rot = np.stack([x, np.cross(z, x), z])
    f = rng.uniform(600, 1800)
    k = np.array([[f, 0, rng.uniform(900, 1020)], [0, f * rng.uniform(0.98, 1.02),
                                                   rng.uniform(500, 580)], [0, 0, 1]])
    if fisheye:
        dist = np.r_[rng.uniform(-0.05, 0.1, 4), 0.0]
    else:
        dist = np.array([rng.uniform(-0.3, 0.1), rng.uniform(-0.05, 0.15), rng.uniform(-1e-3, 1e-3),
                         rng.uniform(-1e-3, 1e-3), rng.uniform(-0.02, 0.02)])
    return Camera(name=name, size=(1920, 1080), matrix=k, distortions=dist, rotation=rot,
                  translation=-rot @ centre, fisheye=fisheye)


def test_pinhole_projection_by_hand():
    cam = Camera(name="a", size=(1920, 1080), matrix=[[1000, 0, 960], [0, 1000, 540], [0, 0, 1]],
                 translation=[0.0, 0.0, 1.0])
    pix, depth = cam.project(np.array([[0.1, -0.2, 1.0], [0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(pix, [[1010.0, 440.0], [960.0, 540.0]])
    np.testing.assert_allclose(depth, [2.0, 1.0])
    np.testing.assert_allclose(cam.center, [0, 0, -1])


def test_distortion_by_hand():
    cam = Camera(name="a", size=(100, 100), matrix=[[100, 0, 50], [0, 100, 50], [0, 0, 1]],
                 distortions=[0.1, 0.0, 0.0, 0.0])
    # x = 0.5, y = 0: r^2 = 0.25, radial factor 1.025 -> u = 50 + 100 * 0.5125
    pix, _ = cam.project(np.array([0.5, 0.0, 1.0]))
    np.testing.assert_allclose(pix, [101.25, 50.0])


@pytest.mark.parametrize("seed", range(5))
def test_project_matches_opencv(seed):
    rng = np.random.default_rng(seed)
    cam = random_camera(rng)
    pts = rng.normal(scale=0.7, size=(200, 3))
    ours, depth = cam.project(pts)
    ref, _ = cv2.projectPoints(pts, cam.rvec, cam.translation, cam.matrix, cam.distortions)
    assert np.all(depth > 0)
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-8)


@pytest.mark.parametrize("seed", range(3))
def test_fisheye_projection_matches_opencv(seed):
    rng = np.random.default_rng(seed)
    cam = random_camera(rng, fisheye=True)
    pts = rng.normal(scale=0.7, size=(100, 3))
    ours, _ = cam.project(pts)
    ref, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), cam.rvec, cam.translation,
                                       cam.matrix, cam.distortions[:4])
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-8)


@pytest.mark.parametrize("fisheye", [False, True])
def test_undistort_inverts_distortion(fisheye):
    rng = np.random.default_rng(7)
    for _ in range(4):
        cam = random_camera(rng, fisheye=fisheye)
        xy = np.stack(np.meshgrid(np.linspace(-0.55, 0.55, 23), np.linspace(-0.3, 0.3, 13)), -1)
        back = cam.undistort_pixels(cam.normalized_to_pixels(xy))
        np.testing.assert_allclose(back, xy, atol=1e-12)


def test_undistort_matches_opencv():
    rng = np.random.default_rng(3)
    cam = random_camera(rng)
    pix = rng.uniform([0, 0], [1920, 1080], size=(300, 2))
    ref = cv2.undistortPoints(pix.reshape(-1, 1, 2), cam.matrix, cam.distortions,
                              criteria=(cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 100,
                                        1e-15))
    np.testing.assert_allclose(cam.undistort_pixels(pix), ref.reshape(-1, 2), atol=1e-9)


def test_undistort_keeps_nan_and_shape():
    cam = random_camera(np.random.default_rng(0))
    out = cam.undistort_pixels(np.array([[[np.nan, 1.0], [960.0, 540.0]]]))
    assert out.shape == (1, 2, 2)
    assert np.isnan(out[0, 0, 0]) and np.all(np.isfinite(out[0, 1]))


def test_pixel_rays_pass_through_points():
    rng = np.random.default_rng(11)
    cam = random_camera(rng)
    pts = rng.normal(scale=0.5, size=(50, 3))
    pix, _ = cam.project(pts)
    rays = cam.pixel_rays(pix)
    to_pts = pts - cam.center
    to_pts /= np.linalg.norm(to_pts, axis=1, keepdims=True)
    np.testing.assert_allclose(rays, to_pts, atol=1e-10)


def test_keypoint_rays_pass_through_points_and_keep_missing_ones_missing():
    rng = np.random.default_rng(12)
    cam = random_camera(rng)
    pts = rng.normal(scale=0.5, size=(4, 6, 3))
    pix, _ = cam.project(pts.reshape(-1, 3))
    pix = pix.reshape(4, 6, 2)
    pix[1, 2] = np.nan
    pix[3] = np.nan
    rays = cam.keypoint_rays(pix)
    assert rays.shape == (4, 6, 3)
    missing = ~np.isfinite(pix).all(axis=-1)
    assert np.isnan(rays[missing]).all() and np.isfinite(rays[~missing]).all()
    to_pts = pts - cam.center
    to_pts /= np.linalg.norm(to_pts, axis=-1, keepdims=True)
    np.testing.assert_allclose(rays[~missing], to_pts[~missing], atol=1e-10)
    assert cam.keypoint_rays(np.full((0, 2), np.nan)).shape == (0, 3)


def test_scaled_camera_uses_pixel_centres():
    cam = random_camera(np.random.default_rng(5))
    half = cam.scaled(0.5)
    pts = np.random.default_rng(6).normal(scale=0.5, size=(20, 3))
    full_px, _ = cam.project(pts)
    half_px, _ = half.project(pts)
    np.testing.assert_allclose(half_px + 0.5, (full_px + 0.5) * 0.5, atol=1e-9)
    assert half.size == (960, 540)


def test_held_camera_scales_each_side_to_the_size_held():
    cam = random_camera(np.random.default_rng(7))
    assert held_camera(cam, (1920, 1080)) is cam
    held = held_camera(cam, (640, 360))  # a third: --matte-side 640 of a 1920 x 1080 view
    assert held.size == (640, 360)
    pts = np.random.default_rng(8).normal(scale=0.5, size=(20, 3))
    full_px, _ = cam.project(pts)
    held_px, _ = held.project(pts)
    np.testing.assert_allclose(held_px + 0.5, (full_px + 0.5) / 3, atol=1e-9)
    odd = held_camera(cam, (641, 361))  # each side by its own ratio, as OpenCV resizes
    np.testing.assert_allclose(odd.project(pts)[0] + 0.5, (full_px + 0.5) * [641 / 1920, 361 / 1080], atol=1e-9)


def test_rodrigues_matches_opencv_and_round_trips():
    rng = np.random.default_rng(2)
    for _ in range(50):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        for theta in (rng.uniform(0, np.pi), np.pi - 10 ** rng.uniform(-10, -2), 1e-9):
            r = rodrigues(axis * theta)
            np.testing.assert_allclose(r, cv2.Rodrigues(axis * theta)[0], atol=1e-12)
            np.testing.assert_allclose(rodrigues(rodrigues_vector(r)), r, atol=1e-12)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"matrix": [[np.nan, 0, 1], [0, 1, 1], [0, 0, 1]]}, "NaN"),
        ({"matrix": [[0, 0, 1], [0, 1, 1], [0, 0, 1]]}, "singular"),
        ({"matrix": np.eye(2)}, "3x3"),
        ({"rotation": np.diag([1.0, 1.0, -1.0])}, "rotation"),
        ({"rotation": 2 * np.eye(3)}, "rotation"),
        ({"translation": [0.0, 1.0]}, "translation"),
        ({"distortions": np.zeros(6)}, "distortion"),
        ({"size": (0, 10)}, "size"),
    ],
)
def test_bad_cameras_raise(kwargs, message):
    args = {"name": "bad", "size": (10, 10), "matrix": np.eye(3)} | kwargs
    with pytest.raises(CalibrationError, match=message) as info:
        Camera(**args)
    assert "'bad'" in str(info.value) and "\n" not in str(info.value)
