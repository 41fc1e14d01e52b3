"""Semantic PVH channels against analytic ground truth: capsules labelled as body parts in exact
z-buffered label images of a camera ring, and the fast path against a dense reference."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.geometry.camera import Camera
from semvol_cli.imaging.semantic import gate_labels, part_planes
from semvol_cli.joints import JOINT_GROUPS, JOINT_NAMES, N_JOINTS
from semvol_cli.testing import camera_ring as ring
from semvol_cli.volume.grid import GridConfig
from semvol_cli.volume.pvh import Combine, Outside, PVHBuilder, PVHConfig
from semvol_cli.volume.semantic import (
    SemanticCombine,
    SemanticConfig,
    SemanticForm,
    SemanticPVHBuilder,
    combine_codes,
    combine_parts,
    reference_semantic_pvh,
    voxel_footprint_px,
)

GROUP = {name: i for i, (name, _) in enumerate(JOINT_GROUPS)}


def label(joint: str) -> int:
    return JOINT_NAMES.index(joint) + 1




def ray_segment(o, d, p0, p1):
    """Smallest distance between rays (origin o, unit directions d (N, 3)) and the segment
    p0-p1, and the distance along each ray to its closest approach (closed form: the squared
    distance is a convex quadratic in the segment parameter)."""
    w, e = p0 - o, p1 - p0
    wd, ed = d @ w, d @ e
    a = e @ e - ed**2
    b = w @ e - wd * ed
    c = w @ w - wd**2
    t = np.clip(np.divide(-b, a, out=np.zeros_like(b), where=a > 1e-12), 0.0, 1.0)
    return np.sqrt(np.maximum(a * t**2 + 2 * b * t + c, 0.0)), wd + t * ed


def render(cam: Camera, capsules):
    """Exact mask (uint8 x 255) and labels of capsules ``(p0, p1, radius, label)``: the pixel
    centre's ray meets a capsule; the nearest capsule labels the pixel."""
    h, w = cam.height, cam.width
    yy, xx = np.mgrid[0:h, 0:w]
    rays = cam.pixel_rays(np.stack([xx, yy], -1).reshape(-1, 2).astype(float))
    best = np.full(h * w, np.inf)
    lab = np.zeros(h * w, np.uint8)
    for p0, p1, r, code in capsules:
        dist, along = ray_segment(cam.center, rays, np.asarray(p0, float), np.asarray(p1, float))
        hit = (dist <= r) & (along < best)
        best[hit] = along[hit]
        lab[hit] = code
    lab = lab.reshape(h, w)
    return ((lab > 0) * 255).astype(np.uint8), lab


def capsule_occupancy(points, p0, p1, radius):
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    seg = p1 - p0
    t = np.clip(((points - p0) @ seg) / max(seg @ seg, 1e-12), 0, 1)
    return np.linalg.norm(points - (p0 + t[..., None] * seg), axis=-1) <= radius


#: a shin low and a head high on the same axis: no view sees one in front of the other
STACK = (((0.0, 0.0, 0.15), (0.0, 0.0, 0.55), 0.10, label("LeftFoot")),
         ((0.05, 0.0, 1.45), (0.05, 0.0, 1.65), 0.12, label("HeadEnd")))
STACK_GROUPS = ("left_shin_foot", "head")
#: two legs side by side: the cameras on the y axis see one leg hidden behind the other
LEGS = (((0.0, 0.15, 0.1), (0.0, 0.15, 0.9), 0.08, label("LeftLeg")),
        ((0.0, -0.15, 0.1), (0.0, -0.15, 0.9), 0.08, label("RightLeg")))
LEGS_GROUPS = ("left_thigh", "right_thigh")


@pytest.fixture(scope="module")
def cams8():
    return ring(8)


@pytest.fixture(scope="module")
def grid():
    return GridConfig(size_m=2.2, resolution=64).grid_at(np.array([0.0, 0.0, 1.0]))


@pytest.fixture(scope="module")
def renders(cams8):
    return {name: [render(c, caps) for c in cams8] for name, caps in (("stack", STACK), ("legs", LEGS))}


def _iou(a, b):
    return (a & b).sum() / (a | b).sum()


def _parts(cams, grid, views, combine):
    builder = SemanticPVHBuilder(cams, semantic=SemanticConfig(form="parts", combine=combine))
    assert builder.channel_names == ["occupancy"] + [f"part:{n}" for n, _ in JOINT_GROUPS]
    return builder.build(grid, [m for m, _ in views], [lab for _, lab in views])


@pytest.mark.parametrize("combine", list(SemanticCombine))
def test_part_channels_lie_on_their_capsules(cams8, grid, renders, combine):
    out = _parts(cams8, grid, renders["stack"], combine)
    assert out.shape == (1 + len(JOINT_GROUPS), 64, 64, 64) and out.dtype == np.float32
    pts = grid.points()
    for (p0, p1, r, _), name in zip(STACK, STACK_GROUPS, strict=True):
        truth = capsule_occupancy(pts, p0, p1, r)
        iou = _iou(out[1 + GROUP[name]] >= 0.5, truth)
        # measured: shin 0.82 (product) / 0.85 (mean), head 0.91 / 0.93; occupancy 0.89
        assert iou >= 0.8, (name, iou)
    others = [1 + g for n, g in GROUP.items() if n not in STACK_GROUPS]
    assert not out[others].any()
    # every channel, and with the mean their sum, is at most the occupancy
    assert (out[1:] <= out[0] + 1e-6).all()
    if combine is SemanticCombine.MEAN:
        assert (out[1:].sum(axis=0) <= out[0] + 1e-5).all()


def test_mean_keeps_a_limb_that_one_view_hides(cams8, grid, renders):
    pts = grid.points()
    truths = [capsule_occupancy(pts, p0, p1, r) for p0, p1, r, _ in LEGS]
    ious = {}
    for combine in SemanticCombine:
        out = _parts(cams8, grid, renders["legs"], combine)
        ious[combine] = [_iou(out[1 + GROUP[n]] >= 0.5, t) for n, t in zip(LEGS_GROUPS, truths, strict=True)]
    # each leg is hidden behind the other in one of the 8 views, which labels it with the other
    # leg: the product loses both legs, the mean (7 or 6 of 8 views agree) keeps them
    # (measured: product 0.01, mean 0.95 for each leg)
    assert min(ious[SemanticCombine.MEAN]) >= 0.9, ious
    assert max(ious[SemanticCombine.PRODUCT]) < 0.1, ious


@pytest.mark.parametrize("combine", list(SemanticCombine))
def test_dual_label_channel(cams8, grid, renders, combine):
    builder = SemanticPVHBuilder(cams8, semantic=SemanticConfig(form="dual", combine=combine))
    assert builder.channel_names == ["occupancy", "label"]
    pts = grid.points()
    for scene, caps in (("stack", STACK), ("legs", LEGS)):
        views = renders[scene]
        out = builder.build(grid, [m for m, _ in views], [lab for _, lab in views])
        assert out.shape == (2, 64, 64, 64)
        codes = np.round(out[1] * N_JOINTS)
        np.testing.assert_allclose(out[1], codes / N_JOINTS, atol=1e-6)  # exact codes, no blends
        assert set(np.unique(codes)) <= {0} | {c[3] for c in caps}
        assert not out[1][out[0] == 0].any()
        for p0, p1, r, code in caps:
            # the code is a vote over the hull's support (occupancy > 0), read with the occupancy
            iou = _iou((codes == code) & (out[0] >= 0.5), capsule_occupancy(pts, p0, p1, r))
            # measured: stack 0.85 / 0.93 (both rules), legs 0.04 (unanimous) / 0.93 (majority)
            if scene == "legs" and combine is SemanticCombine.PRODUCT:
                assert iou < 0.1  # unanimity fails where a view sees the other leg
            else:
                assert iou >= 0.8, (scene, code, iou)


def _random_inputs(cams, seed=3):
    """Smooth mattes with large empty areas, and blocky random labels (blocks of 12 px, three
    joints and background, so that the views agree often enough)."""
    import cv2

    rng = np.random.default_rng(seed)
    mattes, labels = [], []
    for c in cams:
        m = cv2.GaussianBlur(rng.random((c.height, c.width)).astype(np.float32), (0, 0), 6)
        mattes.append(np.clip(0.3 + 0.5 * (m - m.mean()) / m.std(), 0, 1).astype(np.float32))
        blocks = rng.choice([0, 1, 5, 9], size=(c.height // 12 + 1, c.width // 12 + 1))
        labels.append(np.kron(blocks, np.ones((12, 12), int))[:c.height, :c.width].astype(np.uint8))
    return mattes, labels


@pytest.mark.parametrize("form", [SemanticForm.PARTS, SemanticForm.DUAL])
@pytest.mark.parametrize("semantic_combine", list(SemanticCombine))
@pytest.mark.parametrize("combine", list(Combine))
@pytest.mark.parametrize("outside", list(Outside))
def test_fast_semantic_pvh_equals_dense_reference(cams8, form, semantic_combine, combine, outside):
    cams = cams8[:3]
    mattes, labels = _random_inputs(cams)
    assert 0.2 < np.mean([(m == 0).mean() for m in mattes]) < 0.8
    cfg = PVHConfig(combine=combine, outside=outside)
    sem = SemanticConfig(form=form, combine=semantic_combine)
    builder = SemanticPVHBuilder(cams, cfg, sem)
    for centre in ([0.2, -0.3, 1.1], [0.9, 0.4, 1.0]):
        g = GridConfig(size_m=3.0, resolution=24).grid_at(np.array(centre), snap=centre[0] < 0.5)
        planes = builder.planes(g, mattes, labels)
        fast = builder.build(g, mattes, labels)
        ref = reference_semantic_pvh(cams, mattes, planes, g, cfg, sem)
        assert fast.shape == ref.shape == (1 + len(sem.channel_names()), 24, 24, 24)
        # the occupancy is PVHBuilder's (measured on these sharp mattes: 99th percentile of the
        # difference 3e-3, from cv2.remap's 1/32 px coordinates)
        diff = np.abs(fast[0] - ref[0])
        assert np.percentile(diff, 99) < 5e-3 and diff.mean() < 5e-4
        if form is SemanticForm.PARTS:
            diff = np.abs(fast[1:] - ref[1:])  # measured: 99th percentile at most 8e-4
            assert np.percentile(diff, 99) < 2e-3 and diff.mean() < 2e-4
            assert fast[1:].max() > 0.2
            assert (fast[1:] <= fast[0] + 1e-6).all()
        else:
            # nearest-neighbour codes: a few voxels within 0.04 px (the distortion table) of a
            # pixel boundary between two labels may flip
            assert fast[1].any()
            assert np.mean(np.abs(fast[1] - ref[1]) > 1e-6) < 0.01  # measured: at most 0.1 %


def test_none_form_is_the_occupancy_pvh(cams8, grid, renders):
    views = renders["stack"]
    mattes = [m for m, _ in views]
    out = SemanticPVHBuilder(cams8[:4]).build(grid, mattes[:4])
    np.testing.assert_array_equal(out, PVHBuilder(cams8[:4]).build(grid, mattes[:4]))


def test_combine_codes():
    codes = np.array([[3, 3, 3, 0, 5, 3],
                      [3, 3, 4, 0, 5, 3],
                      [3, 4, 4, 0, 6, 0]], np.uint8)
    np.testing.assert_array_equal(combine_codes(codes, SemanticCombine.PRODUCT), [3, 0, 0, 0, 0, 0])
    np.testing.assert_array_equal(combine_codes(codes, SemanticCombine.MEAN), [3, 3, 4, 0, 5, 3])
    valid = np.ones_like(codes, bool)
    valid[2] = False  # the third view does not vote
    np.testing.assert_array_equal(combine_codes(codes, SemanticCombine.PRODUCT, valid=valid),
                                  [3, 3, 0, 0, 5, 3])
    # a tie is no majority
    np.testing.assert_array_equal(combine_codes(codes[:2], SemanticCombine.MEAN), [3, 3, 0, 0, 5, 3])
    np.testing.assert_array_equal(combine_codes(codes, SemanticCombine.MEAN, valid=np.zeros_like(valid)), 0)


def test_combine_parts():
    values = np.array([[[1.0, 0.5, 0.0]], [[0.5, 0.5, 0.0]]])  # (C=2, G=1, M=3)
    mattes = np.array([[1.0, 0.5, 0.0], [1.0, 1.0, 0.0]])
    occ = np.array([1.0, 0.5, 0.0])
    np.testing.assert_allclose(combine_parts(values, mattes, occ, SemanticCombine.PRODUCT), [[0.5, 0.25, 0]])
    np.testing.assert_allclose(combine_parts(values, mattes, occ, SemanticCombine.MEAN),
                               [[0.75, 0.5 * 1.0 / 1.5, 0]])


def test_config_and_errors(cams8, grid, renders):
    sem = SemanticConfig(form="parts", combine="product")
    assert SemanticConfig.from_dict(sem.to_dict()) == sem
    d = SemanticConfig(form="dual").to_dict()
    assert d["sampling"] == "nearest" and d["combine"] == "mean" and "majority" in d["rule"]
    assert SemanticConfig.from_dict(d) == SemanticConfig(form="dual")
    assert SemanticConfig().channel_names() == []
    with pytest.raises(ValueError):
        SemanticConfig(form="bogus")
    with pytest.raises(ParameterError, match="blur"):
        SemanticConfig(blur=-1)
    with pytest.raises(ParameterError, match="unknown joint"):
        SemanticConfig(groups=(("a", ("Nose",)),))
    views = renders["stack"]
    builder = SemanticPVHBuilder(cams8[:2], semantic=sem)
    with pytest.raises(ShapeError, match="label image"):
        builder.build(grid, [m for m, _ in views[:2]])
    with pytest.raises(ShapeError, match="cam_01"):
        builder.build_from_planes(grid, [m for m, _ in views[:2]], [[views[0][0]], [views[1][0]]])
    # the footprint of a 34 mm voxel 4 m from a 260 px focal length: 2.2 px
    assert voxel_footprint_px(cams8[0], grid) == pytest.approx(260 * grid.voxel_size / 4.0, rel=0.05)


def test_planes_follow_the_voxel_footprint(cams8, grid, renders):
    views = renders["stack"]
    sem = SemanticConfig(form="parts")
    builder = SemanticPVHBuilder(cams8[:1], semantic=sem)
    sigma = builder.sigmas_px(grid)[0]
    assert sigma == pytest.approx(voxel_footprint_px(cams8[0], grid) / np.sqrt(12))
    (planes,) = builder.planes(grid, [views[0][0]], [views[0][1]])
    np.testing.assert_array_equal(planes[GROUP["head"]],
                                  part_planes(views[0][1], views[0][0], sigma_px=sigma)[GROUP["head"]])
    dual = SemanticPVHBuilder(cams8[:1], semantic=SemanticConfig(form="dual"))
    (planes,) = dual.planes(grid, [views[0][0]], [views[0][1]])
    np.testing.assert_array_equal(planes[0], gate_labels(views[0][1], views[0][0]))
