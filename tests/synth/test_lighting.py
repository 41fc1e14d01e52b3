"""Lighting, shading, floor shadows, compositing, sensor noise and JPEG."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.synth.appearance import random_appearance
from semvol_cli.synth.lighting import (
    Lighting,
    add_sensor_noise,
    colour_temperature_gain,
    compose,
    floor_shadow,
    jpeg,
    random_lighting,
    shade,
    soft_shadow,
    vertex_normals,
)
from semvol_cli.synth.raster import rasterize


def _legs_and_torso():
    """Two 0.8 m legs standing on the floor at x = +-0.12 and a box torso from 0.9 m to 1.5 m."""
    parts = []
    for x in (-0.12, 0.12):
        leg = trimesh.creation.cylinder(radius=0.06, height=0.8, sections=24)
        leg.apply_translation([x, 0.0, 0.4])
        parts.append(leg)
    torso = trimesh.creation.box(extents=(0.4, 0.25, 0.6))
    torso.apply_translation([0.0, 0.0, 1.2])
    parts.append(torso)
    mesh = trimesh.util.concatenate(parts)
    return np.asarray(mesh.vertices), np.asarray(mesh.faces)


def _floor_points(cam):
    u, v = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    d = cam.pixel_rays(np.stack([u, v], axis=-1).reshape(-1, 2))
    t = -cam.center[2] / np.minimum(d[:, 2], -1e-9)
    return (cam.center + np.where(t > 0, t, np.nan)[:, None] * d)[:, :2]


# ------------------------------------------------------------------------------------ shading
def test_vertex_normals_of_a_sphere_are_radial():
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=0.7)
    n = vertex_normals(sphere.vertices, sphere.faces)
    radial = np.asarray(sphere.vertices) / 0.7
    assert np.einsum("vk,vk->v", n, radial).min() > 0.999


def test_lambert_shading_of_a_sphere(look_camera):
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.5)
    centre = np.array([0.0, 0.0, 1.0])
    verts = np.asarray(sphere.vertices) + centre
    faces = np.asarray(sphere.faces)
    cam = look_camera(target=centre)
    light = Lighting(direction=(0.2, -0.7, 0.5), intensity=0.6, ambient=0.3, temperature_k=6500)
    fr = rasterize(cam, verts, faces)
    albedo = np.full((len(verts), 3), 150.0)
    img = shade(fr, vertex_normals(verts, faces), albedo, light)
    assert img.dtype == np.float32 and np.all(img[~fr.mask] == 0)
    normal = fr.interpolate(verts) - centre
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    expect = 150 * (0.3 + 0.6 * np.maximum(normal @ np.array(light.direction), 0))
    got = img.reshape(-1, 3)[fr.pixels()]
    np.testing.assert_allclose(got, expect[:, None] * light.gain, rtol=0.02, atol=0.5)
    # per-face and per-pixel albedo give the same image for a uniform colour
    face_albedo = np.full((len(faces), 3), 150.0)
    np.testing.assert_allclose(shade(fr, vertex_normals(verts, faces), face_albedo, light), img,
                               rtol=1e-5)
    pixel_albedo = np.full((cam.height, cam.width, 3), 150.0)
    np.testing.assert_allclose(shade(fr, vertex_normals(verts, faces), pixel_albedo, light), img,
                               rtol=1e-5)
    with pytest.raises(ShapeError, match="albedo"):
        shade(fr, vertex_normals(verts, faces), np.zeros((5, 3)), light)


def test_colour_temperature_tints_warm_and_cool():
    warm, neutral, cool = (colour_temperature_gain(k) for k in (3000, 6500, 8000))
    for g in (warm, neutral, cool):
        assert g.mean() == pytest.approx(1.0)
    assert warm[2] > warm[0]  # BGR: warm light is red
    assert cool[0] > cool[2]
    assert np.abs(neutral - 1).max() < 0.02


def test_lighting_is_seeded_and_validated():
    a = random_lighting(np.random.default_rng(1))
    assert a == random_lighting(np.random.default_rng(1))
    assert a.direction[2] > np.sin(np.deg2rad(34))
    b = a.varied(np.random.default_rng(2), 0.03)
    assert b != a and abs(b.exposure / a.exposure - 1) < 0.2
    with pytest.raises(ParameterError, match="upwards"):
        Lighting(direction=(0.0, 0.0, -1.0))
    with pytest.raises(ParameterError, match="intensity"):
        Lighting(intensity=-1.0)


# ------------------------------------------------------------------------------------ shadows
def test_shadows_only_darken_and_only_near_the_feet(look_camera):
    verts, faces = _legs_and_torso()
    light = Lighting(direction=(0.5, 0.3, 0.8))
    cam = look_camera()
    factor = soft_shadow(cam, verts, faces, light)
    assert factor.shape == (cam.height, cam.width) and factor.dtype == np.float32
    assert factor.max() <= 1.0 and factor.min() >= 1.0 - 0.55
    exact = floor_shadow(verts, faces, light).factor(cam, step=1)  # every pixel traced back
    assert np.abs(exact - factor).max() < 0.02
    dark = factor.reshape(-1) < 0.995
    assert dark.sum() > 200
    floor = _floor_points(cam)[dark]
    feet = np.array([[-0.12, 0.0], [0.12, 0.0]])
    dist = np.linalg.norm(floor[:, None, :] - feet[None], axis=2).min(axis=1)
    assert dist.max() < 0.7
    # darkest right next to the feet: the floor just around a leg
    ring = np.linalg.norm(_floor_points(cam) - feet[1], axis=1)
    near = (ring > 0.065) & (ring < 0.09)
    assert factor.reshape(-1)[near].min() < 0.75
    # the torso, high above the floor, casts nothing; a point cloud of the feet works too
    legs = verts[:, 2] < 0.85
    legs_only = floor_shadow(verts, faces[legs[faces].all(axis=1)], light).factor(cam)
    np.testing.assert_allclose(legs_only, factor, atol=1e-6)
    a, z = np.meshgrid(np.linspace(0, 2 * np.pi, 40, endpoint=False), np.arange(0, 0.8, 0.01))
    cloud = np.concatenate([np.column_stack([x + 0.06 * np.cos(a.ravel()),
                                             0.06 * np.sin(a.ravel()), z.ravel()])
                            for x in (-0.12, 0.12)])
    points = soft_shadow(cam, cloud, None, light)
    assert points.min() < 0.8 and np.all(points[factor > 0.999] > 0.97)


def test_shadow_is_in_the_frame_not_in_the_plate(look_camera):
    verts, faces = _legs_and_torso()
    cam = look_camera()
    light = Lighting(direction=(0.5, 0.3, 0.8))
    rng = np.random.default_rng(0)
    plate = rng.integers(60, 200, (cam.height, cam.width, 3), dtype=np.uint8)
    keep = plate.copy()
    fr = rasterize(cam, verts, faces)
    img = shade(fr, vertex_normals(verts, faces), np.full((len(verts), 3), 120.0), light)
    shadow = soft_shadow(cam, verts, faces, light)
    frame, mask = compose(plate, fr, img, shadow)
    np.testing.assert_array_equal(plate, keep)  # the plate is not touched
    np.testing.assert_array_equal(mask, fr.face >= 0)
    off = ~mask
    expect = np.clip(plate * shadow[..., None] + 0.5, 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(frame[off], expect[off])
    assert np.any(frame[off] < plate[off])
    assert np.all(frame[off] <= plate[off])
    np.testing.assert_array_equal(frame[mask], np.clip(img[mask] + 0.5, 0, 255).astype(np.uint8))
    plain, _ = compose(plate, fr, img)
    np.testing.assert_array_equal(plain[off], plate[off])
    brighter, _ = compose(plate, fr, img, plate_gain=1.1)
    assert np.all(brighter[off] >= plate[off])


# ------------------------------------------------------------------------------------ sensor
def test_sensor_noise_is_seeded_and_has_the_requested_spread():
    img = np.full((200, 200, 3), 128, dtype=np.uint8)
    a = add_sensor_noise(img, 3.0, np.random.default_rng(1))
    b = add_sensor_noise(img, 3.0, np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)
    assert a.dtype == np.uint8 and a.shape == img.shape
    assert (a.astype(float) - 128).std() == pytest.approx(3.0, rel=0.05)
    assert abs((a.astype(float) - 128).mean()) < 0.1
    wide = add_sensor_noise(img, 10.0, np.random.default_rng(2)).astype(float) - 128
    assert 0.63 < np.mean(np.abs(wide) <= 9) < 0.69  # Gaussian: |n| < 0.95 sigma is 65.8 %
    np.testing.assert_array_equal(add_sensor_noise(img, 0.0, np.random.default_rng(1)), img)
    shot = add_sensor_noise(img, 0.0, np.random.default_rng(1), shot=0.5)
    assert (shot.astype(float) - 128).std() == pytest.approx(8.0, rel=0.05)
    with pytest.raises(ParameterError):
        add_sensor_noise(img, -1.0, np.random.default_rng(1))


def test_jpeg_changes_the_image_but_keeps_its_size():
    rng = np.random.default_rng(0)
    img = (rng.random((90, 120, 3)) * 255).astype(np.uint8)
    low, high = jpeg(img, 30), jpeg(img, 95)
    assert low.shape == img.shape and low.dtype == np.uint8
    assert not np.array_equal(low, img)
    err = [np.abs(x.astype(int) - img).mean() for x in (low, high)]
    assert err[1] < err[0]
    assert jpeg(img[..., 0], 80).shape == (90, 120)
    with pytest.raises(ParameterError, match="quality"):
        jpeg(img, 0)
    with pytest.raises(ShapeError, match="uint8"):
        jpeg(img.astype(float), 80)


def test_a_whole_frame_is_deterministic_for_a_seed(look_camera):
    verts, faces = _legs_and_torso()
    cam = look_camera()
    regions = np.where(verts[:, 2] > 0.85, 1, 2)

    def frame(seed):
        rng = np.random.default_rng(seed)
        app, light = random_appearance(rng), random_lighting(rng)
        plate = np.full((cam.height, cam.width, 3), 140, dtype=np.uint8)
        fr = rasterize(cam, verts, faces)
        img = shade(fr, vertex_normals(verts, faces), app.pixel_albedo(fr, regions, verts),
                    light)
        out, _ = compose(plate, fr, img, soft_shadow(cam, verts, faces, light),
                         plate_gain=light.exposure)
        return jpeg(add_sensor_noise(out, 2.0, rng), 90)

    np.testing.assert_array_equal(frame(3), frame(3))
    assert not np.array_equal(frame(3), frame(4))
