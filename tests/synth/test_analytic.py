"""The analytic capsule scene against its own exact geometry."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import ShapeError
from semvol_cli.synth.analytic import (
    Capsule,
    CapsuleBody,
    Ellipsoid,
    intersect_rays,
    render,
    textured_background,
)
from semvol_cli.synth.rigs import default_focal_px, ring_rig

DISTORTION = (-0.25, 0.08, 0.002, -0.001, 0.0)


def _pixels(cam):
    u, v = np.meshgrid(np.arange(cam.width, dtype=float), np.arange(cam.height, dtype=float))
    return np.stack([u, v], axis=-1).reshape(-1, 2)


def _inside_samples(body, n=120_000, seed=0):
    lo, hi = body.bounds()
    pts = np.random.default_rng(seed).uniform(lo, hi, (n, 3))
    return pts[body.occupancy(pts)]


@pytest.fixture(scope="module")
def body():
    return CapsuleBody.walking(0.2)


# ------------------------------------------------------------------------------------ rigs
def test_ring_rig_cameras_are_proper_and_look_at_the_target():
    target = np.array([0.2, -0.1, 1.0])
    rig = ring_rig(8, look_at=target, distortion=DISTORTION)
    assert rig.names == tuple(f"cam_{i:02d}" for i in range(1, 9))
    heights = rig.centers[:, 2]
    assert heights.min() == pytest.approx(1.5) and heights.max() == pytest.approx(2.5)
    for cam in rig:
        r = cam.rotation
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        towards = (target - cam.center) / np.linalg.norm(target - cam.center)
        assert cam.optical_axis @ towards == pytest.approx(1.0)
        assert r[1] @ [0.0, 0.0, 1.0] < -0.9  # image y points down in the world
        assert abs(r[0, 2]) < 1e-12  # no roll: image x is horizontal
        uv, depth = cam.project(target)
        np.testing.assert_allclose(uv, [(cam.width - 1) / 2, (cam.height - 1) / 2], atol=1e-9)
        assert depth > 0
        assert cam.width > cam.height
    np.testing.assert_allclose(np.hypot(*(rig.centers[:, :2] - target[:2]).T), 4.0)
    ring = rig.ring_order()  # counter-clockwise from cam_01: a cyclic shift of the name order
    assert ring == [(ring[0] + k) % 8 for k in range(8)]


def test_default_focal_length_frames_a_person():
    cam = ring_rig(1, height=0.9, look_at=(0, 0, 0.9), size=(320, 180))["cam_01"]
    assert cam.matrix[0, 0] == pytest.approx(default_focal_px(180, 4.0))
    (_, top), (_, bottom) = cam.project(np.array([[0, 0, 1.8], [0, 0, 0.0]]))[0]
    assert 0.60 <= (bottom - top) / 180 <= 0.70


def test_fixed_height():
    rig = ring_rig(3, height=2.0)
    np.testing.assert_allclose(rig.centers[:, 2], 2.0)


# ------------------------------------------------------------------------------------ body
def test_occupancy_of_known_points():
    cap = Capsule(name="c", p0=[0, 0, 1], p1=[0, 0, 2], radius=0.1, colour=(1, 2, 3))
    head = Ellipsoid(name="h", centre=[3, 0, 1], radii=[0.1, 0.2, 0.3], colour=(4, 5, 6))
    b = CapsuleBody(capsules=(cap,), head=head)
    inside = [[0.099, 0, 1.5], [0, 0, 0.905], [0.07, 0.07, 2.0], [3, 0.199, 1], [3, 0, 1.299]]
    outside = [[0.101, 0, 1.5], [0, 0, 0.895], [0.08, 0.08, 2.0], [3, 0.201, 1], [3.1, 0, 1.29]]
    assert b.occupancy(np.array(inside)).all()
    assert not b.occupancy(np.array(outside)).any()
    assert b.occupancy(np.zeros((2, 4, 3))).shape == (2, 4)
    with pytest.raises(ShapeError):
        b.occupancy(np.zeros((5, 2)))


def test_walking_body_is_a_plausible_person(body):
    names = body.part_names
    for part in ("head", "neck", "torso_l", "upper_arm_r", "lower_arm_l", "upper_leg_l",
                 "lower_leg_r", "foot_l"):
        assert part in names
    lo, hi = body.bounds()
    assert lo[2] == pytest.approx(0.005)  # standing on the floor
    assert 1.6 < hi[2] <= 1.75
    for c in body.capsules:  # capsule midpoints are inside
        assert body.occupancy((c.p0 + c.p1) / 2)
    assert body.occupancy(body.head.centre)
    centre = (lo + hi) / 2
    far = np.array([[centre[0], centre[1], 2.5], [3, 3, 1], [centre[0], centre[1], -0.01]])
    assert not body.occupancy(far).any()
    pts = np.random.default_rng(1).uniform(lo - 0.5, hi + 0.5, (20_000, 3))
    inside = body.occupancy(pts)
    assert not inside[np.any((pts < lo) | (pts > hi), axis=1)].any()  # bounds are bounds
    volume = inside.mean() * np.prod(hi - lo + 1.0)
    assert 0.04 < volume < 0.09  # a 1.75 m adult is about 0.065 m^3


def test_motion_moves_the_subject_and_keeps_it_on_the_floor():
    bodies = [CapsuleBody.walking(i / 30) for i in range(12)]
    centres = np.array([b.bounds().mean(axis=0) for b in bodies])
    steps = np.linalg.norm(np.diff(centres[:, :2], axis=0), axis=1)
    assert np.linalg.norm(centres[-1, :2] - centres[0, :2]) > 0.2
    assert steps.max() < 0.1
    for b in bodies:
        assert b.bounds()[0, 2] >= 0.0
    wrist = [b.capsules[b.part_names.index("lower_arm_l")].p1 for b in bodies]
    assert np.ptp(np.array(wrist)[:, 2]) > 0.01  # the arms swing
    assert bodies[3].posed(0.5).bounds() == pytest.approx(CapsuleBody.walking(0.5).bounds())
    tall = CapsuleBody.walking(0.0, height=2.0)
    assert tall.posed(0.3).height == 2.0


def test_dict_round_trip(body):
    again = CapsuleBody.from_dict(body.to_dict())
    pts = np.random.default_rng(2).uniform(*body.bounds(), (5000, 3))
    np.testing.assert_array_equal(again.occupancy(pts), body.occupancy(pts))
    assert again.part_names == body.part_names and again.time == body.time


# ------------------------------------------------------------------------------------ rendering
@pytest.mark.parametrize("distortion", [None, DISTORTION], ids=["pinhole", "distorted"])
def test_mask_is_the_projection_of_the_occupancy(body, distortion):
    rig = ring_rig(4, distortion=distortion)
    pts = _inside_samples(body)
    assert len(pts) > 10_000
    for cam in rig:
        _, mask = render(cam, body, np.zeros((cam.height, cam.width, 3), np.uint8))
        uv, depth = cam.project(pts)
        assert cam.in_image(uv, depth).all()
        ij = np.rint(uv).astype(int)
        assert mask[ij[:, 1], ij[:, 0]].mean() >= 0.99
        # every interior point lies within one pixel of the mask (rounding at the silhouette)
        grown = mask.copy()
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                grown |= np.roll(np.roll(mask, dy, 0), dx, 1)
        assert grown[ij[:, 1], ij[:, 0]].all()


@pytest.mark.parametrize("distortion", [None, DISTORTION], ids=["pinhole", "distorted"])
def test_rays_hit_exactly_where_the_body_is(body, distortion):
    cam = ring_rig(8, distortion=distortion)["cam_03"]
    rays = cam.pixel_rays(_pixels(cam))
    depth, part, normal = intersect_rays(body, cam.center, rays)
    hit = part >= 0
    assert 0.01 < hit.mean() < 0.2
    surface = cam.center + depth[hit, None] * rays[hit]
    assert body.occupancy(surface + 1e-7 * rays[hit]).all()  # just past the hit: inside
    assert not body.occupancy(surface - 1e-7 * rays[hit]).any()  # just before: outside
    np.testing.assert_allclose(np.linalg.norm(normal[hit], axis=1), 1.0)
    assert (np.einsum("ij,ij->i", normal[hit], rays[hit]) < 1e-9).all()  # front faces
    # misses next to the silhouette: no inside point anywhere along the ray
    mask = hit.reshape(cam.height, cam.width)
    band = np.zeros_like(mask)
    for dy in (-2, 0, 2):
        for dx in (-2, 0, 2):
            band |= np.roll(np.roll(mask, dy, 0), dx, 1)
    misses = np.flatnonzero((band & ~mask).ravel())
    misses = np.random.default_rng(3).choice(misses, size=min(300, misses.size), replace=False)
    t = np.arange(2.5, 6.5, 0.002)
    along = cam.center + t[None, :, None] * rays[misses, None, :]
    assert not body.occupancy(along).any()


def test_background_pixels_are_the_plate_and_the_shadow_darkens_the_floor(body):
    cam = ring_rig(8)["cam_01"]
    plate = textured_background(cam, seed=4)
    image, mask = render(cam, body, plate, noise_sigma=0.0)
    same = np.all(image == plate, axis=-1)
    assert same[mask].mean() < 0.01
    grown = mask.copy()  # edge pixels blend sub-rays on both sides of the silhouette
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            grown |= np.roll(np.roll(mask, dy, 0), dx, 1)
    assert same[~grown].mean() > 0.9  # the rest is the soft shadow
    assert (image.astype(int) <= plate.astype(int))[~grown].all()  # shadows only darken
    # far from the body (outside its projected box, dilated) every pixel is the plate
    lo, hi = body.bounds()
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    uv, _ = cam.project(corners)
    u0, v0 = np.floor(uv.min(axis=0)).astype(int) - 40
    u1, v1 = np.ceil(uv.max(axis=0)).astype(int) + 40
    far = np.ones_like(mask)
    far[max(v0, 0):v1, max(u0, 0):u1] = False
    assert far.any() and same[far].all()
    # contact shadow: floor pixels right beside the feet are darker than the plate
    darker = (~grown) & (image.astype(int).sum(-1) < plate.astype(int).sum(-1) - 30)
    assert darker.sum() > 5
    rows = np.flatnonzero(darker.any(axis=1))
    feet_rows = np.flatnonzero(mask.any(axis=1))[-10:]
    assert rows.min() > feet_rows.min() - 15  # the shadow is on the floor, low in the image


def test_render_is_deterministic_for_a_seed(body):
    cam = ring_rig(8, size=(160, 90))["cam_02"]
    plate = textured_background(cam, seed=7)
    np.testing.assert_array_equal(plate, textured_background(cam, seed=7))
    assert not np.array_equal(plate, textured_background(cam, seed=8))
    a, ma = render(cam, body, plate, seed=5)
    b, mb = render(cam, body, plate, seed=5)
    c, mc = render(cam, body, plate, seed=6)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ma, mc)
    assert not np.array_equal(a, c)
    noise = a.astype(float) - render(cam, body, plate, noise_sigma=0.0)[0]
    assert 1.0 < noise[~ma].std() < 3.0


def test_distortion_is_honoured(body):
    plain = ring_rig(8)["cam_05"]
    bent = ring_rig(8, distortion=DISTORTION)["cam_05"]
    img_p, mask_p = render(plain, body, textured_background(plain), noise_sigma=0)
    img_b, mask_b = render(bent, body, textured_background(bent), noise_sigma=0)
    assert not np.array_equal(img_p, img_b)
    assert (mask_p != mask_b).sum() > 10
    pts = _inside_samples(body, n=40_000)
    for cam, mask in ((plain, mask_p), (bent, mask_b)):
        ij = np.rint(cam.project(pts)[0]).astype(int)
        assert mask[ij[:, 1], ij[:, 0]].mean() >= 0.99


def test_views_of_the_room_agree():
    """The floor is textured in world coordinates: one floor point looks alike in two views."""
    rig = ring_rig(8)
    a, b = rig["cam_01"], rig["cam_04"]
    pa, pb = textured_background(a, 3), textured_background(b, 3)
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-1.5, 1.5, (400, 2)), np.zeros(400)])
    (ua, za), (ub, zb) = a.project(pts), b.project(pts)
    seen = a.in_image(ua, za) & b.in_image(ub, zb)
    assert seen.sum() > 100
    ua, ub = np.rint(ua[seen]).astype(int), np.rint(ub[seen]).astype(int)
    diff = np.abs(pa[ua[:, 1], ua[:, 0]].astype(int) - pb[ub[:, 1], ub[:, 0]].astype(int))
    shuffled = np.abs(pa[ua[:, 1], ua[:, 0]].astype(int) - pb[ub[::-1, 1], ub[::-1, 0]].astype(int))
    assert np.median(diff) < 0.5 * np.median(shuffled)


def test_render_refuses_a_plate_of_the_wrong_size(body):
    cam = ring_rig(1)["cam_01"]
    with pytest.raises(ShapeError, match="background_bgr"):
        render(cam, body, np.zeros((10, 10, 3), np.uint8))
