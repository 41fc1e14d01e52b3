"""Fusing network joints with detection rays, against closed-form answers."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import ParameterError, ShapeError, word_options
from semvol_cli.geometry.fusion import (
    AUTO,
    FALLBACK_WEIGHT,
    FusionConfig,
    consistent_rays,
    correct_prior,
    estimate_prior_weight,
    fill_gaps,
    fuse_joints,
    gaussian_nearest,
    lone_ray_weights,
    ray_distances,
    segments,
    smooth_joints,
    trusted_joints,
)


def _rays(point: np.ndarray, centres: np.ndarray) -> np.ndarray:
    d = point[None] - centres
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def _one(prior, centres, dirs, conf, **kw):
    """fuse_joints on a single joint of a single frame."""
    v = len(centres)
    return fuse_joints(np.asarray(prior, float).reshape(1, 1, 3), centres, np.asarray(dirs, float).reshape(1, v, 1, 3),
                       np.asarray(conf, float).reshape(1, v, 1), **kw)[0, 0]


CENTRES = np.array([[4.0, 0.0, 1.5], [0.0, 4.0, 1.5]])
TRUE = np.array([0.1, -0.2, 1.0])


def test_two_rays_through_a_point_pull_the_prior_onto_it_as_the_closed_form_says():
    prior = TRUE + np.array([0.08, -0.05, 0.06])
    dirs = _rays(TRUE, CENTRES)
    lam = 0.1
    got = _one(prior, CENTRES, dirs, [1.0, 1.0], prior_weight=lam)
    # M_v (X - c_v) = 0 for the true point, so X* = X + lam (sum M_v + lam I)^-1 (P - X)
    a = sum(np.eye(3) - np.outer(d, d) for d in dirs) + lam * np.eye(3)
    np.testing.assert_allclose(got, TRUE + lam * np.linalg.solve(a, prior - TRUE), atol=1e-12)
    assert np.linalg.norm(got - TRUE) < 0.2 * np.linalg.norm(prior - TRUE)
    tiny = _one(prior, CENTRES, dirs, [1.0, 1.0], prior_weight=1e-8)
    np.testing.assert_allclose(tiny, TRUE, atol=1e-6)  # the triangulation


def test_one_ray_moves_the_prior_onto_it_at_the_priors_depth():
    prior = TRUE + np.array([0.0, 0.1, 0.05])
    d = _rays(TRUE, CENTRES[:1])[0]
    got = _one(prior, CENTRES[:1], d, [1.0], prior_weight=1e-9)
    foot = CENTRES[0] + d * np.dot(prior - CENTRES[0], d)  # closest point of the ray to the prior
    np.testing.assert_allclose(got, foot, atol=1e-6)
    lam = 0.5  # along the ray the prior's; across it the weighted mean of ray (weight 1) and prior (lam)
    got = _one(prior, CENTRES[:1], d, [1.0], prior_weight=lam)
    np.testing.assert_allclose(got, foot + lam / (1 + lam) * (prior - foot), atol=1e-12)


def test_missing_or_weak_detections_leave_the_prior_and_absent_joints_stay_nan():
    prior = TRUE + 0.1
    dirs = _rays(TRUE, CENTRES)
    np.testing.assert_allclose(_one(prior, CENTRES, np.full((2, 3), np.nan), [1.0, 1.0]), prior, atol=1e-12)
    np.testing.assert_allclose(_one(prior, CENTRES, dirs, [0.2, 0.25], min_confidence=0.3), prior, atol=1e-12)
    np.testing.assert_allclose(_one(prior, CENTRES, dirs, [np.nan, 0.0]), prior, atol=1e-12)
    assert np.isnan(_one(np.full(3, np.nan), CENTRES, dirs, [1.0, 1.0])).all()


def test_confidence_weights_the_rays():
    # two rays that disagree: the fused point leans towards the confident one
    other = TRUE + np.array([0.0, 0.0, 0.2])
    dirs = np.stack([_rays(TRUE, CENTRES[:1])[0], _rays(other, CENTRES[1:])[0]])
    prior = (TRUE + other) / 2
    got = _one(prior, CENTRES, dirs, [0.9, 0.3], prior_weight=1e-3)
    assert np.linalg.norm(got - TRUE) < np.linalg.norm(got - other)
    got = _one(prior, CENTRES, dirs, [0.3, 0.9], prior_weight=1e-3)
    assert np.linalg.norm(got - other) < np.linalg.norm(got - TRUE)


def test_fusion_of_noisy_rays_beats_both_inputs_on_average():
    rng = np.random.default_rng(3)
    t, j = 200, 26
    truth = rng.normal(scale=0.4, size=(t, j, 3)) + np.array([0, 0, 1.0])
    prior = truth + rng.normal(scale=0.06, size=truth.shape)  # a network ~10 cm off
    dirs = np.stack([_rays_many(truth, c, rng, 0.004) for c in CENTRES], axis=1)  # rays ~1.5 cm off at 4 m
    fused = fuse_joints(prior, CENTRES, dirs, np.ones((t, 2, j)), prior_weight=0.1)
    tri = fuse_joints(prior, CENTRES, dirs, np.ones((t, 2, j)), prior_weight=1e-9)
    err = {k: np.linalg.norm(v - truth, axis=-1).mean() for k, v in (("net", prior), ("fused", fused), ("tri", tri))}
    assert err["fused"] < err["tri"] < err["net"]


def _rays_many(points: np.ndarray, centre: np.ndarray, rng, angle_sd: float) -> np.ndarray:
    d = points - centre
    d = d / np.linalg.norm(d, axis=-1, keepdims=True) + rng.normal(scale=angle_sd, size=points.shape)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def test_fuse_joints_checks_shapes_and_weight():
    with pytest.raises(ValueError, match="directions"):
        fuse_joints(np.zeros((2, 26, 3)), CENTRES, np.zeros((2, 3, 26, 3)), np.ones((2, 2, 26)))
    with pytest.raises(ValueError, match="confidence"):
        fuse_joints(np.zeros((2, 26, 3)), CENTRES, np.zeros((2, 2, 26, 3)), np.ones((2, 26)))
    with pytest.raises(ParameterError, match="prior_weight"):
        fuse_joints(np.zeros((2, 26, 3)), CENTRES, np.zeros((2, 2, 26, 3)), np.ones((2, 2, 26)), prior_weight=0)


def test_segments_are_the_runs_of_true():
    assert segments(np.array([0, 1, 1, 0, 1, 0, 0, 1, 1, 1], bool)) == [(1, 3), (4, 5), (7, 10)]
    assert segments(np.zeros(3, bool)) == [] and segments(np.ones(2, bool)) == [(0, 2)]


def test_smoothing_keeps_constant_and_linear_tracks_and_lowers_noise():
    t = np.arange(40, dtype=float)
    line = np.stack([0.01 * t, -0.02 * t, np.ones_like(t)], axis=-1)[:, None].repeat(3, axis=1)
    sm = smooth_joints(line, 2.0)
    np.testing.assert_allclose(sm[6:-6], line[6:-6], atol=1e-12)  # symmetric kernel: linear in, linear out
    const = np.ones((10, 2, 3))
    np.testing.assert_allclose(smooth_joints(const, 3.0), const)  # edges padded with their values
    noisy = line + np.random.default_rng(0).normal(scale=0.02, size=line.shape)
    assert np.abs(smooth_joints(noisy, 2.0) - line).mean() < 0.6 * np.abs(noisy - line).mean()
    np.testing.assert_array_equal(smooth_joints(noisy, 0.0), noisy)


def test_gaussian_nearest_is_scipys_gaussian_filter1d():
    from scipy.ndimage import gaussian_filter1d

    rng = np.random.default_rng(3)
    for t in (1, 2, 5, 30):
        for sigma in (0.4, 2.01, 6.0):  # 6.0: a kernel wider than the short tracks
            radius = max(1, int(np.ceil(3.0 * sigma)))
            x = rng.normal(size=(t, 4, 3))
            want = gaussian_filter1d(x, sigma, axis=0, mode="nearest", radius=radius)
            np.testing.assert_allclose(gaussian_nearest(x, sigma, radius), want, rtol=0, atol=1e-12)
    # known answer: an impulse gives the normalised kernel back
    w = np.exp(-0.5 * np.arange(-2, 3) ** 2.0)
    impulse = np.zeros((9, 1, 1))
    impulse[4] = 1.0
    np.testing.assert_allclose(gaussian_nearest(impulse, 1.0, 2)[2:7, 0, 0], w / w.sum(), atol=1e-15)


def test_smoothing_does_not_cross_absent_frames():
    x = np.zeros((12, 1, 3))
    x[7:] = 1.0
    x[6] = np.nan  # absent frame between two runs
    sm = smooth_joints(x, 2.0)
    assert np.isnan(sm[6]).all()
    np.testing.assert_allclose(sm[:6], 0.0)
    np.testing.assert_allclose(sm[7:], 1.0)


@pytest.mark.parametrize("kw", [{"prior_weight": 0.0}, {"prior_weight": float("nan")}, {"min_confidence": 1.5},
                                {"agree_m": -1.0}, {"smooth_s": -0.1}, {"sides": "mirror"}, {"gap_fill_s": -1.0},
                                {"lone_ray_m": float("nan")}, {"side_chains": ("tails",)}, {"side_chains": ()}])
def test_fusion_config_refuses_bad_values(kw):
    with pytest.raises(ParameterError):
        FusionConfig(**kw)


def test_fill_gaps_interpolates_each_coordinate_and_holds_the_edges():
    x = np.full((6, 2, 3), np.nan)
    x[1, 0] = 1.0
    x[4, 0] = 4.0
    got = fill_gaps(x)
    np.testing.assert_allclose(got[:, 0, 0], [1.0, 1.0, 2.0, 3.0, 4.0, 4.0])
    assert np.isnan(got[:, 1]).all()  # never seen: stays missing
    np.testing.assert_array_equal(got[[1, 4], 0], x[[1, 4], 0])  # the known frames are kept


def test_rays_agree_when_their_lines_pass_within_the_gate():
    dirs = _rays(TRUE, CENTRES)
    off = _rays(TRUE + np.array([0.0, 0.0, 0.3]), CENTRES[1:])[0]  # view 2 sees a point 30 cm higher
    d = np.stack([np.stack([dirs[0], dirs[1]]), np.stack([dirs[0], off])])[:, :, None]  # (2 frames, 2 views, 1, 3)
    use = np.ones((2, 2, 1), bool)
    got = consistent_rays(CENTRES, d, use, 0.1)
    np.testing.assert_array_equal(got[:, :, 0], [[True, True], [False, False]])
    # the lines of frame 1 pass at most 0.3 m apart: a 0.35 m gate accepts them
    assert consistent_rays(CENTRES, d, use, 0.35)[1].all()
    # a ray with no usable partner does not agree
    assert not consistent_rays(CENTRES, d, np.array([[[True], [False]]] * 2), 10.0).any()
    # parallel lines: their distance
    par = np.array([[[[0.0, 0.0, 1.0]], [[0.0, 0.0, 1.0]]]])
    c2 = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0]])
    assert consistent_rays(c2, par, np.ones((1, 2, 1), bool), 0.06).all()
    assert not consistent_rays(c2, par, np.ones((1, 2, 1), bool), 0.04).any()


def test_disagreeing_detections_leave_the_prior_with_the_gate():
    prior = TRUE + 0.05
    dirs = np.stack([_rays(TRUE, CENTRES[:1])[0], _rays(TRUE + np.array([0.0, 0.0, 0.5]), CENTRES[1:])[0]])
    gated = _one(prior, CENTRES, dirs, [1.0, 1.0], agree_m=0.1)
    np.testing.assert_allclose(gated, prior, atol=1e-12)
    assert np.linalg.norm(_one(prior, CENTRES, dirs, [1.0, 1.0]) - prior) > 0.05  # without it: dragged away
    good = _rays(TRUE, CENTRES)
    np.testing.assert_allclose(_one(prior, CENTRES, good, [1.0, 1.0], agree_m=0.1),
                               _one(prior, CENTRES, good, [1.0, 1.0]), atol=1e-12)


def test_a_ray_needs_half_of_the_other_rays_to_agree():
    ring = np.array([[4.0, 0.0, 1.5], [0.0, 4.0, 1.5], [-4.0, 0.0, 1.5], [0.0, -4.0, 1.5]])
    other = TRUE + np.array([0.0, 0.0, 0.6])
    # 3 views: two see the joint, the third sees something 60 cm higher
    d3 = np.concatenate([_rays(TRUE, ring[:2]), _rays(other, ring[2:3])])[None, :, None]
    got = consistent_rays(ring[:3], d3, np.ones((1, 3, 1), bool), 0.1)[0, :, 0]
    np.testing.assert_array_equal(got, [True, True, False])  # 1 of 2 others is enough
    # 4 views in two agreeing pairs that disagree with each other: each has 1 of 3, not 2
    d4 = np.concatenate([_rays(TRUE, ring[:2]), _rays(other, ring[2:])])[None, :, None]
    assert not consistent_rays(ring, d4, np.ones((1, 4, 1), bool), 0.1).any()
    # 3 of 4 agree: those three count; a missing fourth view leaves 3 usable, 1 of 2 others is enough
    d4[0, 3, 0] = _rays(TRUE, ring[3:])[0]
    d4[0, 2, 0] = _rays(other, ring[2:3])[0]
    np.testing.assert_array_equal(consistent_rays(ring, d4, np.ones((1, 4, 1), bool), 0.1)[0, :, 0],
                                  [True, True, False, True])


def _noisy_take(sigma_ray: float, sigma_net: float, *, views: int = 2, t: int = 200, j: int = 26, seed: int = 0):
    """Joints near the origin seen by ``views`` ring cameras; rays off by ``sigma_ray`` per perpendicular axis,
    the network's joints off by ``sigma_net`` per axis."""
    rng = np.random.default_rng(seed)
    ang = np.deg2rad(np.arange(views) * 45.0)
    centres = np.column_stack([4 * np.cos(ang), 4 * np.sin(ang), np.full(views, 1.5)])
    truth = rng.normal(0, 0.3, (t, j, 3)) + [0, 0, 1.0]
    dirs = np.empty((t, views, j, 3))
    for v, c in enumerate(centres):
        # aim each ray at a point displaced perpendicular to the line of sight
        d0 = truth - c
        d0 /= np.linalg.norm(d0, axis=-1, keepdims=True)
        off = rng.normal(0, sigma_ray, (t, j, 3))
        off -= np.sum(off * d0, axis=-1, keepdims=True) * d0
        d = truth + off - c
        dirs[:, v] = d / np.linalg.norm(d, axis=-1, keepdims=True)
    prior = truth + rng.normal(0, sigma_net, truth.shape)
    return truth, prior, centres, dirs


@pytest.mark.parametrize(("sigma_ray", "sigma_net", "views"), [(0.02, 0.1, 2), (0.005, 0.3, 2), (0.03, 0.03, 4)])
def test_the_estimated_weight_recovers_the_simulated_spreads(sigma_ray, sigma_net, views):
    truth, prior, centres, dirs = _noisy_take(sigma_ray, sigma_net, views=views)
    est = estimate_prior_weight(prior, centres, dirs, np.ones(dirs.shape[:3]), trim=0.9)
    assert not est.fallback and est.samples == truth.shape[0] * truth.shape[1]
    assert est.sigma_ray_m == pytest.approx(sigma_ray, rel=0.05)
    assert est.sigma_net_m == pytest.approx(sigma_net, rel=0.1)
    assert est.weight == pytest.approx((sigma_ray / sigma_net) ** 2, rel=0.25)


def test_the_estimated_weight_is_near_the_best_fixed_one():
    truth, prior, centres, dirs = _noisy_take(0.01, 0.2, seed=1)
    conf = np.ones(dirs.shape[:3])
    est = estimate_prior_weight(prior, centres, dirs, conf)

    def err(w):
        return float(np.mean(np.linalg.norm(fuse_joints(prior, centres, dirs, conf, prior_weight=w) - truth, axis=-1)))

    grid = {w: err(w) for w in (1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2, 0.1, 0.3, 1.0)}
    best = min(grid.values())
    assert err(est.weight) <= 1.02 * best, (est, grid)
    assert err(est.weight) < 0.8 * grid[FALLBACK_WEIGHT]  # a better detector than the default assumes: used


def test_too_few_agreeing_rays_fall_back_to_the_fixed_weight():
    truth, prior, centres, dirs = _noisy_take(0.01, 0.1, t=2, j=5)
    conf = np.ones(dirs.shape[:3])
    conf[:, 1] = 0.0  # one view counts: no triangulation to measure against
    est = estimate_prior_weight(prior, centres, dirs, conf)
    assert est.fallback and est.weight == FALLBACK_WEIGHT and est.samples == 0 and est.sigma_ray_m is None


def test_fusion_config_takes_auto_or_a_positive_number():
    assert FusionConfig().prior_weight == AUTO and FusionConfig().to_dict()["prior_weight"] == AUTO
    assert FusionConfig(prior_weight=0.3).prior_weight == 0.3
    for bad in ("fixed", 0.0, -1.0, float("nan"), True):
        with pytest.raises(ParameterError, match="prior_weight="):
            FusionConfig(prior_weight=bad)


def test_fusion_distances_and_times_are_finite_and_bounded_by_parameter_name():
    for field, option in (("agree_m", "--fuse-agree"), ("smooth_s", "--smooth-s"), ("gap_fill_s", "--gap-fill-s"),
                          ("lone_ray_m", "--lone-ray-m")):
        assert FusionConfig(**{field: 0.0}).to_dict()[field] == 0.0
        for bad in (-1.0, float("nan"), float("inf"), 1e9):
            with pytest.raises(ParameterError, match=f"^{field}=") as info:
                FusionConfig(**{field: bad})
            assert info.value.parameter == field and word_options(str(info.value)).startswith(f"{option} ")
    with pytest.raises(ParameterError, match="sides="):
        FusionConfig(sides="both")


def test_correct_prior_interpolates_the_fusions_offset_over_the_gaps():
    t = 10
    prior = np.zeros((t, 2, 3))
    prior[:, :, 0] = np.arange(t)[:, None]  # the network moves along x
    offset = np.zeros((t, 2, 3))
    offset[:, 0, 1] = np.linspace(0.0, 0.9, t)  # its error on y grows linearly
    fused = prior + offset
    good = np.zeros((t, 2), bool)
    good[[2, 7], 0] = True  # joint 0: trusted in frames 2 and 7 only; joint 1: never
    got = correct_prior(prior, fused, good, max_gap_frames=100)
    np.testing.assert_allclose(got[2:8, 0], fused[2:8, 0], atol=1e-12)  # linear between the good frames
    np.testing.assert_allclose(got[:2, 0, 1], offset[2, 0, 1])  # held before the first
    np.testing.assert_allclose(got[8:, 0, 1], offset[7, 0, 1])  # and after the last
    np.testing.assert_allclose(got[:, 0, 0], prior[:, 0, 0])
    np.testing.assert_array_equal(got[:, 1], prior[:, 1])  # no good frame: the prior
    near = correct_prior(prior, fused, good, max_gap_frames=1)  # frames 0, 4, 5, 9 are 2+ frames away
    np.testing.assert_array_equal(near[[0, 4, 5, 9], 0], prior[[0, 4, 5, 9], 0])
    np.testing.assert_allclose(near[[1, 3, 6, 8], 0], got[[1, 3, 6, 8], 0], atol=1e-12)
    prior[3, 0] = np.nan
    assert np.isnan(correct_prior(prior, fused, good, max_gap_frames=100)[3, 0]).all()
    with pytest.raises(ShapeError):
        correct_prior(prior, fused[:, :1], good, max_gap_frames=1)


def test_ray_distances_are_the_perpendicular_distances():
    d = _rays(TRUE, CENTRES)[None, :, None]  # (1, 2, 1, 3)
    p = (TRUE + np.array([0.0, 0.0, 0.2]))[None, None]
    got = ray_distances(p, CENTRES, d)[0, :, 0]
    # both rays are nearly horizontal through TRUE; a point 0.2 m above is that far from each, less the tilt
    for v in range(2):
        w = p[0, 0] - CENTRES[v]
        np.testing.assert_allclose(got[v], np.linalg.norm(np.cross(w, d[0, v, 0])), atol=1e-12)
    np.testing.assert_allclose(ray_distances(TRUE[None, None], CENTRES, d), 0.0, atol=1e-12)


def test_a_lone_ray_counts_only_near_the_corrected_joint_and_where_none_counts():
    other = TRUE + np.array([0.0, 0.0, 0.5])
    near = np.stack([_rays(TRUE, CENTRES[:1])[0], _rays(other, CENTRES[1:])[0]])  # view 0 right, view 1 wrong
    dirs = np.stack([near, _rays(TRUE, CENTRES)])[:, :, None]  # frame 0: disagreeing; frame 1: agreeing
    conf = np.full((2, 2, 1), 0.8)
    usable = np.ones((2, 2, 1), bool)
    counted = consistent_rays(CENTRES, dirs, usable, 0.1)
    np.testing.assert_array_equal(counted[:, :, 0], [[False, False], [True, True]])
    ref = np.stack([TRUE + np.array([0.0, 0.05, 0.03]), TRUE])[:, None]  # about 6 cm from the right ray
    w = lone_ray_weights(ref, CENTRES, dirs, conf, usable, counted, within_m=0.3)
    np.testing.assert_allclose(w[:, :, 0], [[0.8, 0.0], [0.8, 0.8]])  # frame 0: the ray through TRUE alone
    far = lone_ray_weights(ref, CENTRES, dirs, conf, usable, counted, within_m=0.01)
    np.testing.assert_allclose(far[:, :, 0], [[0.0, 0.0], [0.8, 0.8]])  # both rays further than 1 cm
    # a ray without a usable detection never counts
    only = lone_ray_weights(ref, CENTRES, dirs, conf, usable & np.array([False, True])[None, :, None], counted,
                            within_m=0.3)
    np.testing.assert_allclose(only[0, :, 0], [0.0, 0.0])  # view 1's ray is 0.5 m off: too far
    fused = fuse_joints(ref, CENTRES, dirs, w, prior_weight=0.1)
    assert np.linalg.norm(fused[0, 0] - TRUE) < np.linalg.norm(ref[0, 0] - TRUE)  # pulled onto the right ray


def test_a_joint_is_trusted_when_half_of_its_known_frames_are_good():
    good = np.zeros((10, 4), bool)
    known = np.ones((10, 4), bool)
    good[:5, 0] = True  # 5 of 10: trusted
    good[:4, 1] = True  # 4 of 10: not
    good[:2, 2] = True
    known[4:, 2] = False  # 2 of its 4 known frames: trusted
    # joint 3: never good
    np.testing.assert_array_equal(trusted_joints(good, known), [True, False, True, False])
    np.testing.assert_array_equal(trusted_joints(good, known, min_share=0.0), [True, True, True, False])
    with pytest.raises(ParameterError):
        trusted_joints(good, known, min_share=1.5)
