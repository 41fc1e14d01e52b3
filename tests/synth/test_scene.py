"""Studio rigs, the synth config, and a synthetic take against its own ground truth."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from semvol_cli.errors import CalibrationError, ConfigError
from semvol_cli.geometry.camera import Camera
from semvol_cli.synth.config import SynthConfig, stream
from semvol_cli.synth.ground_truth import joint_visibility, occupancy_of
from semvol_cli.synth.lighting import Lighting, floor_shadow
from semvol_cli.synth.raster import rasterize
from semvol_cli.synth.rigs import focal_from_fov, h36m_rig, look_at_rotation, random_distortion, totalcapture_rig
from semvol_cli.synth.scene import TakeLighting, build_scene, floor_map, shadow_factor
from semvol_cli.synth.voxelize import voxelize_mesh
from semvol_cli.volume.grid import GridConfig

TINY = {"rig": "ring4", "size": (320, 180), "max_frames": 3}


@pytest.fixture(scope="module")
def scene():
    return build_scene(SynthConfig(seed=3, **TINY))


@pytest.fixture(scope="module")
def frames(scene):
    return [scene.frame(i) for i in range(scene.n_frames)]


# ------------------------------------------------------------------------------------ rigs
def test_totalcapture_rig_is_a_seeded_ring_looking_in():
    rig = totalcapture_rig(7)
    assert rig.names == tuple(f"cam_{i:02d}" for i in range(1, 9))
    c = rig.centers
    radius = np.hypot(c[:, 0], c[:, 1])
    assert (radius >= 3.0 - 0.01).all() and (radius <= 5.0 + 0.01).all()
    assert (c[:, 2] >= 1.5).all() and (c[:, 2] <= 2.5).all()
    az = np.sort(np.degrees(np.arctan2(c[:, 1], c[:, 0])) % 360)
    gaps = np.diff(np.concatenate([az, az[:1] + 360]))
    assert (gaps > 45 - 16.1).all() and (gaps < 45 + 16.1).all()  # 8 cameras all around
    for cam in rig:
        fov = 2 * np.degrees(np.arctan(cam.width / 2 / cam.matrix[0, 0]))
        assert 60 <= fov <= 70
        assert cam.size == (640, 360) and cam.has_distortion
        r = cam.rotation
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        uv, depth = cam.project(np.array([0.0, 0.0, 1.0]))
        assert depth > 2.5 and abs(uv[0] - 320) < 40 and abs(uv[1] - 180) < 40  # looks at the centre
    again = totalcapture_rig(7)
    assert all(np.array_equal(a.projection_matrix(), b.projection_matrix()) for a, b in zip(rig, again, strict=True))
    other = totalcapture_rig(8)
    assert not np.allclose(rig.centers, other.centers)
    flat = totalcapture_rig(7, (320, 180), n=4, distortion=False)
    assert len(flat) == 4 and not any(cam.has_distortion for cam in flat)
    assert focal_from_fov(640, 65.0) == pytest.approx(502.3, abs=0.1)


def test_h36m_rig_has_four_corner_cameras_looking_at_the_centre():
    rig = h36m_rig(1)
    c = rig.centers
    assert len(rig) == 4
    assert (np.abs(c[:, :2]) >= 2.6).all() and (np.abs(c[:, :2]) <= 2.8).all()
    assert len({(np.sign(x), np.sign(y)) for x, y in c[:, :2]}) == 4
    assert (c[:, 2] >= 1.5).all() and (c[:, 2] <= 1.8).all()
    for cam in rig:
        towards = -cam.center + [0, 0, 1.0]
        assert cam.optical_axis @ towards / np.linalg.norm(towards) > 0.998


def test_random_distortion_never_folds_points_back_into_the_image():
    rng = np.random.default_rng(0)
    r = np.linspace(0.0, 4.0, 400)
    for _ in range(200):
        k1, k2, *_ = random_distortion(rng)
        radial = r * (1 + k1 * r**2 + k2 * r**4)
        assert (np.diff(radial) > 0).all()


# ------------------------------------------------------------------------------------ config
def test_config_round_trips_and_validates(tmp_path):
    cfg = SynthConfig(seed=4, rig="h36m4", size=(320, 180), max_frames=5, body_shape={"height_m": 1.7},
                      jpeg_quality=None)
    data = json.loads(json.dumps(cfg.to_dict()))
    assert data["jpeg_quality"] == 0 and SynthConfig.from_dict(data) == cfg and cfg.jpeg_quality is None
    assert SynthConfig.from_dict(SynthConfig().to_dict()) == SynthConfig()
    for bad in ({"rig": "ring-eight"}, {"rig": "ring0"}, {"size": (10, 10)}, {"size": "640x360"},
                {"jpeg_quality": 101}, {"fps": 0}, {"seed": -1}, {"max_frames": 0}, {"noise_sigma": -1},
                {"grid_resolution": 1}, {"supersample": 9}):
        with pytest.raises(ConfigError):
            SynthConfig(**bad)
    with pytest.raises(ConfigError, match="unknown key"):
        SynthConfig.from_dict({"sede": 1})
    with pytest.raises(CalibrationError, match="no such calibration file"):
        build_scene(SynthConfig(rig=str(tmp_path / "none.toml"), max_frames=1))
    with pytest.raises(ConfigError, match="beyond the clip"):
        build_scene(SynthConfig(start=10_000, **{k: v for k, v in TINY.items() if k != "max_frames"}))


def test_streams_are_independent_and_reproducible():
    a = stream(5, "frame_noise", 3, 1).random(4)
    assert np.array_equal(a, stream(5, "frame_noise", 3, 1).random(4))
    assert not np.array_equal(a, stream(5, "frame_noise", 1, 3).random(4))
    assert not np.array_equal(a, stream(6, "frame_noise", 3, 1).random(4))


# ------------------------------------------------------------------------------------ ground truth
def _box_camera():
    center = np.array([3.0, 0.0, 1.0])
    r = look_at_rotation(center, np.array([0.0, 0.0, 1.0]))
    k = np.array([[200.0, 0, 79.5], [0, 200.0, 59.5], [0, 0, 1]])
    return Camera(name="c", size=(160, 120), matrix=k, rotation=r, translation=-r @ center)


def test_joint_visibility_depth_test():
    box = trimesh.creation.box(extents=(0.4, 0.4, 0.4))
    box.apply_translation([1.0, 0.0, 1.0])  # between the camera (x = 3) and the points below
    cam = _box_camera()
    fr = rasterize(cam, np.asarray(box.vertices), np.asarray(box.faces))
    pts = np.array([[0.0, 0.0, 1.0],     # hidden far behind the box
                    [0.75, 0.0, 1.0],    # 5 cm behind its back face, 45 cm behind its front: hidden
                    [1.15, 0.0, 1.0],    # inside the box, 5 cm behind its front face: seen
                    [0.0, 0.0, 1.6],     # above the box: nothing in front
                    [0.0, 5.0, 1.0],     # outside the image
                    [4.0, 0.0, 1.0]])    # behind the camera
    uv, depth, vis = joint_visibility(cam, fr, pts)
    assert vis.tolist() == [False, False, True, True, False, False]
    assert depth[-1] < 0
    # the own-body-part rule: the surface at the pixel belongs to the joint's bone
    bones = np.zeros(len(box.vertices), dtype=np.int64)
    own = np.zeros((len(pts), 1), dtype=bool)
    own[1] = True
    _, _, vis2 = joint_visibility(cam, fr, pts, vertex_bones=bones, adjacency=own)
    assert vis2.tolist() == [False, True, True, True, False, False]


def test_occupancy_of_matches_the_full_grid_voxelization():
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=0.3)
    mesh.apply_translation([0.33, -0.2, 0.9])
    grid = GridConfig(size_m=2.2, resolution=40).grid_at([0.0, 0.0, 1.0])
    v, f = np.asarray(mesh.vertices), np.asarray(mesh.faces)
    for ss in (1, 2):
        np.testing.assert_array_equal(occupancy_of(v, f, grid, supersample=ss),
                                      voxelize_mesh(v, f, grid, supersample=ss))


def test_shadow_factor_matches_floor_shadow(scene):
    v = scene.posed.vertices(0)
    shadow = floor_shadow(v, scene.posed.faces, scene.lighting.at(0.0))
    for cam in scene.rig:
        ours = shadow_factor(shadow, floor_map(cam))
        ref = shadow.factor(cam)
        assert ours.shape == ref.shape and ours.min() < 0.9  # the shadow is in view
        assert np.abs(ours - ref).max() < 0.03


def test_take_lighting_drifts_slowly_and_round_trips():
    rng = np.random.default_rng(2)
    still = TakeLighting.draw(rng, 0.0)
    assert still.at(3.7) == still.base
    take = TakeLighting.draw(np.random.default_rng(2), 0.1)
    ex = np.array([take.at(t).exposure for t in np.arange(0, 10, 1 / 30)])
    assert 0.02 < (ex.max() - ex.min()) / ex.mean() <= 0.21
    assert np.abs(np.diff(ex)).max() < 0.02 * ex.mean()  # smooth from frame to frame
    assert TakeLighting.from_dict(json.loads(json.dumps(take.to_dict()))) == take
    assert isinstance(take.at(1.0), Lighting)


# ------------------------------------------------------------------------------------ the take
def test_silhouettes_contain_the_visible_joints(scene, frames):
    inside, total = 0, 0
    for f in frames:
        assert f.joints2d.shape == (len(scene.rig), 26, 2) and f.visible.shape == (len(scene.rig), 26)
        for c, mask in enumerate(f.masks):
            uv = np.rint(f.joints2d[c][f.visible[c]]).astype(int)
            inside += int(mask[uv[:, 1], uv[:, 0]].sum())
            total += len(uv)
    assert total > 0.6 * len(frames) * len(scene.rig) * 26  # most joints are seen
    assert inside >= 0.95 * total


def test_frames_show_the_body_over_the_plate(scene, frames):
    import cv2

    f = frames[0]
    gain = f.lighting.exposure
    for c, (img, mask, plate) in enumerate(zip(f.images, f.masks, scene.plates, strict=True)):
        assert img.dtype == np.uint8 and img.shape == plate.shape
        assert 100 < mask.sum() < 0.5 * mask.size
        near = cv2.dilate(mask.astype(np.uint8), np.ones((41, 41), np.uint8)) > 0  # body, edge and shadow
        bg = ~near & (plate.max(axis=2) < 200)
        resid = img[bg].astype(float) - gain * plate[bg].astype(float)
        assert abs(np.median(resid)) < 1.5  # the plate, at the frame's exposure
        assert 0.3 * scene.noise_sigma[c] < resid.std() < 3 * scene.noise_sigma[c] + 1  # plus sensor noise
        assert np.abs(img[mask].astype(float) - plate[mask]).mean() > 10  # the body is not the plate


def test_true_occupancy_contains_every_joint(scene, frames):
    from semvol_cli.joints import JOINT_NAMES
    from semvol_cli.volume.grid import VoxelGrid

    ends = [JOINT_NAMES.index(n) for n in ("HeadEnd", "LeftToeEnd", "RightToeEnd", "LeftHandEnd", "RightHandEnd")]
    inner = np.setdiff1d(np.arange(26), ends)
    for f in frames:
        assert f.occupancy is not None and f.occupancy.shape == (64, 64, 64) and not f.clipped
        origin = f.grid.origin
        assert np.allclose(origin / f.grid.voxel_size, np.rint(origin / f.grid.voxel_size))  # lattice-snapped
        np.testing.assert_allclose(f.grid.centre, f.joints3d[0], atol=f.grid.voxel_size)  # centred on the hips
        idx = np.rint(f.grid.world_to_index(f.joints3d)).astype(int)  # (i, j, k) of the voxel holding the joint
        assert (idx >= 1).all() and (idx < 63).all()
        occ = f.occupancy
        # every joint lies in a voxel that the body fills in part (the five end joints sit on the surface,
        # HeadEnd a few mm above the scalp, so for them a neighbouring voxel may hold the body instead)
        assert (occ[idx[inner, 2], idx[inner, 1], idx[inner, 0]] > 0).all()
        near = [occ[k - 1:k + 2, j - 1:j + 2, i - 1:i + 2].max() for i, j, k in idx]
        assert min(near) > 0
        v = scene.posed.vertices(f.index)
        for jt in f.joints3d[inner]:  # and the 21 others lie inside the mesh itself
            point = VoxelGrid(origin=jt, voxel_size=1e-3, shape=(1, 1, 1))
            assert voxelize_mesh(v, scene.posed.faces, point)[0, 0, 0] == 1.0
        volume = occ.sum() * f.grid.voxel_size**3
        assert 0.04 < volume < 0.15  # an adult is about 0.07 m^3


def test_seed_reproduces_bit_identical_frames_in_any_order(scene, frames):
    again = build_scene(SynthConfig(seed=3, **TINY))
    late_first = [again.frame(i) for i in reversed(range(again.n_frames))][::-1]
    for a, b in zip(frames, late_first, strict=True):
        assert all(np.array_equal(x, y) for x, y in zip(a.images, b.images, strict=True))
        assert all(np.array_equal(x, y) for x, y in zip(a.masks, b.masks, strict=True))
        assert np.array_equal(a.occupancy, b.occupancy) and np.array_equal(a.joints2d, b.joints2d)
    other = build_scene(SynthConfig(seed=4, **TINY)).frame(0)
    assert not np.array_equal(other.images[0], frames[0].images[0])
    assert other.joints3d[0] != pytest.approx(frames[0].joints3d[0])


def test_subject_seed_keeps_the_subject_and_changes_the_take():
    a = build_scene(SynthConfig(seed=1, subject_seed=9, **TINY))
    b = build_scene(SynthConfig(seed=2, subject_seed=9, **TINY))
    assert a.record["body"] == b.record["body"] and a.appearance == b.appearance
    assert a.record["lighting"] != b.record["lighting"]
    shape = {"height_m": 1.6, "proportions": {"legs": 1.0, "torso": 1.0, "arms": 1.0}, "girth": 1.2}
    c = build_scene(SynthConfig(body_shape=shape, **TINY))
    assert c.posed.body.height == pytest.approx(1.6)
