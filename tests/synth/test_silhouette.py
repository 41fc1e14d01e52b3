"""Silhouettes without rendering: a sphere's mask against its analytic projected disc."""

from __future__ import annotations

import numpy as np
import trimesh

from semvol_cli.geometry.camera import Camera
from semvol_cli.synth.body import BodyModel
from semvol_cli.synth.silhouette import proxy_mesh, silhouette, working_scale


def _camera(size=(200, 150), f=300.0, distance=4.0) -> Camera:
    k = np.array([[f, 0, (size[0] - 1) / 2], [0, f, (size[1] - 1) / 2], [0, 0, 1.0]])
    return Camera(name="c", size=size, matrix=k, rotation=np.eye(3), translation=np.array([0.0, 0.0, distance]))


def test_sphere_mask_is_its_projected_disc():
    cam = _camera()
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.5)
    mask = silhouette(cam, sphere.vertices, sphere.faces)
    # a sphere of radius r at distance d projects to a disc of radius f r / sqrt(d^2 - r^2)
    r_px = 300.0 * 0.5 / np.sqrt(4.0**2 - 0.5**2)
    assert abs(mask.sum() / (np.pi * r_px**2) - 1) < 0.02
    ys, xs = np.nonzero(mask)
    assert abs(xs.mean() - 99.5) < 0.5 and abs(ys.mean() - 74.5) < 0.5


def test_behind_the_camera_draws_nothing():
    cam = _camera(distance=-4.0)
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.5)
    assert silhouette(cam, sphere.vertices, sphere.faces).sum() == 0


def test_proxy_body_silhouette_matches_the_full_mesh():
    body = BodyModel.default()
    idx, faces = proxy_mesh(body.vertices, body.faces)
    assert len(faces) < len(body.faces) / 4
    k = np.array([[400.0, 0, 100], [0, 400.0, 150], [0, 0, 1]])
    r = np.array([[0.0, 1, 0], [0, 0, -1], [-1, 0, 0]])  # on +x, looking at -x, z up
    cam = Camera(name="c", size=(200, 300), matrix=k, rotation=r, translation=-r @ np.array([4.0, 0, 1.0]))
    full = silhouette(cam, body.vertices, body.faces)
    proxy = silhouette(cam, body.vertices[idx], faces)
    assert full.sum() > 2000
    assert (full != proxy).sum() / full.sum() < 0.08


def test_working_scale_puts_a_voxel_on_the_asked_pixels():
    cam = _camera(f=1000.0)
    s = working_scale(cam, 0.1, 4.0, px_per_voxel=3.0)
    assert abs(1000.0 * s * 0.1 / 4.0 - 3.0) < 1e-9
    assert working_scale(_camera(f=10.0), 0.1, 4.0) == 1.0
