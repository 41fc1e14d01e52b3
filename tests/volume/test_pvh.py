"""PVH against analytic ground truth: exact masks of spheres and capsules seen by a camera ring."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import ShapeError
from semvol_cli.geometry.camera import Camera
from semvol_cli.testing import camera_ring as ring
from semvol_cli.volume.grid import GridConfig, VoxelGrid
from semvol_cli.volume.locate import SearchBox, SubjectLocator, label_26
from semvol_cli.volume.pvh import (
    Combine,
    Outside,
    PVHBuilder,
    PVHConfig,
    combine_views,
    reference_pvh,
)


def segment_distance(rays_o, rays_d, p0, p1):
    """Smallest distance between rays (origin o, unit dir d) and the segment p0-p1."""
    # sample the segment densely: exact enough at test resolutions
    # a sample at offset r from the origin is at |r|^2 - a^2 squared from its closest ray point,
    # a = max(d . r, 0) along the ray: one (N,) pass per sample, no (N, S, 3) temporaries
    ts = np.linspace(0.0, 1.0, 64)
    best = np.full(len(rays_d), np.inf)
    for r in p0[None] + ts[:, None] * (p1 - p0)[None] - rays_o[None]:  # (3,) each
        along = np.maximum(rays_d @ r, 0.0)
        np.minimum(best, r @ r - along * along, out=best)
    return np.sqrt(np.maximum(best, 0.0))


def capsule_mask(cam: Camera, p0, p1, radius):
    h, w = cam.height, cam.width
    yy, xx = np.mgrid[0:h, 0:w]
    rays = cam.pixel_rays(np.stack([xx, yy], -1).reshape(-1, 2).astype(float))
    d = segment_distance(cam.center, rays, np.asarray(p0, float), np.asarray(p1, float))
    return (d <= radius).reshape(h, w)


def capsule_occupancy(points, p0, p1, radius):
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    seg = p1 - p0
    t = np.clip(((points - p0) @ seg) / max(seg @ seg, 1e-12), 0, 1)
    return np.linalg.norm(points - (p0 + t[..., None] * seg), axis=-1) <= radius


SPHERE = dict(p0=(0.1, -0.1, 1.0), p1=(0.1, -0.1, 1.0), radius=0.5)
CAPSULE = dict(p0=(0.0, 0.0, 0.5), p1=(0.1, 0.05, 1.5), radius=0.25)


@pytest.fixture(scope="module")
def cams8():
    return ring(8)


@pytest.fixture(scope="module")
def grid():
    return GridConfig(size_m=2.2, resolution=64).grid_at(np.array([0.0, 0.0, 1.0]))


def _iou(a, b):
    return (a & b).sum() / (a | b).sum()


@pytest.mark.parametrize("shape", [SPHERE, CAPSULE], ids=["sphere", "capsule"])
def test_eight_view_pvh_matches_true_occupancy(cams8, grid, shape):
    masks = [capsule_mask(c, **shape).astype(np.uint8) * 255 for c in cams8]
    pvh = PVHBuilder(cams8).build(grid, masks)
    assert pvh.shape == (1, 64, 64, 64)
    truth = capsule_occupancy(grid.points(), **shape)
    iou = _iou(pvh[0] >= 0.5, truth)
    assert iou >= 0.9, iou
    # the hull contains the object (no false carving) up to voxel discretisation at the surface
    assert (pvh[0][truth] >= 0.5).mean() > 0.97


def test_phantom_volume_grows_as_views_are_removed(cams8, grid):
    shape = CAPSULE
    masks = [capsule_mask(c, **shape).astype(np.uint8) * 255 for c in cams8]
    truth = capsule_occupancy(grid.points(), **shape)
    volumes = {}
    for n in (8, 4, 2):
        views = list(range(n))  # neighbouring views of the ring
        pvh = PVHBuilder([cams8[i] for i in views]).build(grid, [masks[i] for i in views])[0] >= 0.5
        volumes[n] = pvh.sum()
        assert (pvh & truth).sum() >= 0.97 * truth.sum()  # a visual hull never carves the object
    assert volumes[8] < volumes[4] < volumes[2]
    # two neighbouring views leave a large phantom: more than 1.5x the true volume
    assert volumes[2] > 1.5 * truth.sum()


@pytest.mark.parametrize("combine", list(Combine))
@pytest.mark.parametrize("outside", list(Outside))
@pytest.mark.parametrize("aligned", [True, False], ids=["lattice", "free"])
def test_fast_pvh_equals_dense_reference(cams8, combine, outside, aligned):
    rng = np.random.default_rng(3)
    import cv2

    cams = cams8[:3]
    imgs = [cv2.GaussianBlur(rng.random((c.height, c.width)).astype(np.float32), (0, 0), 4) * 4
            for c in cams]
    imgs = [np.clip(i - i.min(), 0, 1).astype(np.float32) for i in imgs]
    cfg = PVHConfig(combine=combine, outside=outside)
    builder = PVHBuilder(cams, cfg)
    # a moving subject: successive grids reuse (lattice) or bypass (free) the cached blocks
    for k, centre in enumerate(([0.2, -0.3, 1.1], [0.25, -0.3, 1.1], [0.9, 0.4, 1.0])):
        g = GridConfig(size_m=3.0, resolution=24).grid_at(np.array(centre), snap=aligned)
        lattice = g.origin / g.voxel_size
        assert np.allclose(lattice, np.round(lattice)) == aligned or k > 0
        fast = builder.build(g, imgs)
        ref = reference_pvh(cams, imgs, g, cfg)
        diff = np.abs(fast - ref)
        assert np.percentile(diff, 99) < 2e-3
        assert diff.mean() < 2e-4


def test_multichannel_and_uint8(cams8, grid):
    masks = [capsule_mask(c, **SPHERE) for c in cams8[:4]]
    two = [np.stack([m * 255, m * 128], -1).astype(np.uint8) for m in masks]
    out = PVHBuilder(cams8[:4]).build(grid, two)
    assert out.shape == (2, 64, 64, 64)
    inside = out[0] > 0.99
    # channel 2 is 128/255 per view, so the product of 4 views is (128/255)^4
    np.testing.assert_allclose(out[1][inside], (128 / 255) ** 4, atol=0.01)


def test_paper_combination_range():
    v = np.array([[0.0, 1.0, 0.5], [0.0, 1.0, 0.5]])
    out = combine_views(v, None, Combine.PAPER)
    np.testing.assert_allclose(out, [0.25, (1 / (1 + np.exp(-1))) ** 2, (1 / (1 + np.exp(-0.5))) ** 2],
                               rtol=1e-6)
    np.testing.assert_allclose(combine_views(v, None, Combine.PRODUCT), [0, 1, 0.25])


def test_outside_policy(cams8):
    # a grid partly outside the first camera's view: 'ignore' keeps what the others see
    cams = cams8[:2]
    imgs = [np.full((c.height, c.width), 255, np.uint8) for c in cams]
    g = VoxelGrid(origin=np.array([-6.0, -6.0, 0.0]), voxel_size=0.4, shape=(8, 30, 30))
    empty = PVHBuilder(cams, PVHConfig(outside=Outside.EMPTY)).build(g, imgs)[0]
    ignore = PVHBuilder(cams, PVHConfig(outside=Outside.IGNORE)).build(g, imgs)[0]
    # 0 or 1 but for the one-pixel band at the image borders
    assert np.isin(np.round(empty, 3), [0.0, 1.0]).mean() > 0.95
    # 'ignore' never carves what a view cannot see (but for the border band)
    assert (np.abs(ignore - 1.0) < 1e-5).mean() > 0.95
    assert (ignore >= empty - 1e-6).all()
    assert 0 < (empty == 1.0).mean() < 1


def test_wrong_image_size_is_refused(cams8, grid):
    with pytest.raises(ShapeError, match="cam_01"):
        PVHBuilder(cams8[:1]).build(grid, [np.zeros((10, 10), np.uint8)])


def test_locator_finds_the_subject_and_flags_empty_frames(cams8):
    p0, p1 = np.array([1.0, -0.5, 0.2]), np.array([1.0, -0.5, 1.6])
    masks = [capsule_mask(c, p0, p1, 0.25).astype(np.uint8) * 255 for c in cams8]
    loc = SubjectLocator(cams8, SearchBox(lo=np.array([-3.0, -3, 0]), hi=np.array([3.0, 3, 2.5])))
    centre = loc.locate(masks)
    assert centre is not None
    np.testing.assert_allclose(centre, (p0 + p1) / 2, atol=0.12)
    assert loc.locate([np.zeros_like(m) for m in masks]) is None


@pytest.mark.parametrize("scale", [1, 3])
def test_locator_ignores_a_soft_background_at_any_image_size(cams8, scale):
    """A matte whose background is p = 0.2 (a noisy plate) locates the subject as a clean one.

    At 3x the image size the mattes are shrunk before the coarse hull; shrinking the soft
    values themselves made the whole background foreground and put the centre metres away.
    """
    cams = [c.scaled(scale, scale) for c in cams8[:2]] if scale != 1 else cams8[:2]
    p0, p1 = np.array([0.3, -0.2, 0.2]), np.array([0.3, -0.2, 1.6])
    masks = [np.where(capsule_mask(c, p0, p1, 0.25), 255, 51).astype(np.uint8) for c in cams]
    loc = SubjectLocator(cams, SearchBox(lo=np.array([-3.0, -3, 0]), hi=np.array([3.0, 3, 2.5])))
    assert (loc._sizes[0] is None) == (scale == 1)  # the shrinking path is the one under test at 3x
    centre = loc.locate(masks)
    assert centre is not None
    np.testing.assert_allclose(centre, (p0 + p1) / 2, atol=0.15)


def test_remap_of_a_map_taller_than_opencv_takes_is_the_same_as_in_pieces():
    import cv2

    from semvol_cli.volume.pvh import _REMAP_SIDE, _remap

    rng = np.random.default_rng(0)
    table = rng.random((40, 50, 2)).astype(np.float32)
    pix = (rng.random((_REMAP_SIDE + 3001, 5, 2)) * [52, 42] - 1).astype(np.float32)  # some outside the table
    with pytest.raises(cv2.error):
        cv2.remap(table, pix, None, interpolation=cv2.INTER_LINEAR)
    got = _remap(table, pix, None, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    half = pix.shape[0] // 2
    want = np.concatenate([cv2.remap(table, p, None, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                                     borderValue=0) for p in (pix[:half], pix[half:])])
    assert got.shape == want.shape == (_REMAP_SIDE + 3001, 5, 2)
    np.testing.assert_array_equal(got, want)
    x, y = pix[..., 0].copy(), pix[..., 1].copy()
    np.testing.assert_array_equal(_remap(table, x, y, interpolation=cv2.INTER_LINEAR,
                                         borderMode=cv2.BORDER_CONSTANT, borderValue=0), want)


def test_label_26_joins_diagonal_neighbours_across_slices_and_numbers_in_raster_order():
    mask = np.zeros((4, 5, 5), bool)
    mask[3, 0, 4] = True  # first in raster order of nothing: a later component
    mask[1, 1, 1] = mask[2, 2, 2] = True  # corner neighbours across slices: one component
    mask[0, 4, 0] = True  # first voxel in raster order: label 1
    mask[1, 4, 4] = mask[3, 4, 4] = True  # a slice apart: two components
    labels, n = label_26(mask)
    assert n == 5
    assert labels[0, 4, 0] == 1 and labels[1, 1, 1] == labels[2, 2, 2] == 2
    assert labels[1, 4, 4] == 3 and labels[3, 0, 4] == 4 and labels[3, 4, 4] == 5
    assert label_26(np.zeros((2, 3, 4), bool))[1] == 0


def test_label_26_is_skimages_connectivity_3_labelling():
    from skimage.measure import label

    rng = np.random.default_rng(5)
    for shape in ((1, 6, 7), (5, 1, 9), (9, 8, 7), (16, 20, 18)):
        for share in (0.03, 0.2, 0.4, 1.0):
            mask = rng.random(shape) < share
            want, n = label(mask, connectivity=3, return_num=True)
            got, m = label_26(mask)
            assert m == n
            np.testing.assert_array_equal(got, want)
