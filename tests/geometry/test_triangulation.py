"""Triangulation on synthetic rigs with known points."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.geometry.camera import Camera
from semvol_cli.geometry.triangulation import (
    reprojection_errors,
    triangulate_dlt,
    triangulate_ransac,
)


def ring(count: int, *, radius: float = 4.0, distort: bool = True) -> list[Camera]:
    """``count`` cameras on a ring at 1.5 m height looking at (0, 0, 1), Z up."""
    cams = []
    rng = np.random.default_rng(count)
    for i in range(count):
        a = 2 * np.pi * i / count
        centre = np.array([radius * np.cos(a), radius * np.sin(a), 1.5])
        z = np.array([0.0, 0.0, 1.0]) - centre
        z /= np.linalg.norm(z)
        x = np.cross(z, [0.0, 0.0, 1.0])
        x /= np.linalg.norm(x)
        rot = np.stack([x, np.cross(z, x), z])
        dist = [rng.uniform(-0.2, 0), rng.uniform(0, 0.1), 1e-4, -2e-4, 0.0] if distort else [0.0]
        cams.append(Camera(name=f"c{i}", size=(1280, 720), distortions=dist, rotation=rot,
                           matrix=[[900, 0, 640], [0, 905, 360], [0, 0, 1]],
                           translation=-rot @ centre))
    return cams


def project_all(cams, pts):
    return np.stack([c.project(pts)[0] for c in cams])


def test_dlt_recovers_points_exactly():
    cams = ring(5)
    pts = np.random.default_rng(0).uniform([-0.8, -0.8, 0], [0.8, 0.8, 2], size=(300, 3))
    est = triangulate_dlt(cams, project_all(cams, pts))
    assert np.abs(est - pts).max() < 1e-6


def test_dlt_two_views_and_weights():
    cams = ring(4)
    pts = np.random.default_rng(1).uniform(-0.5, 0.5, size=(40, 3)) + [0, 0, 1]
    pix = project_all(cams, pts)
    w = np.zeros((4, 40))
    w[[0, 1]] = np.random.default_rng(2).uniform(0.3, 1.0, size=(2, 40))
    pix[2:] += 50.0  # ignored views carry garbage
    np.testing.assert_allclose(triangulate_dlt(cams, pix, w), pts, atol=1e-6)


def test_dlt_nan_where_fewer_than_two_views():
    cams = ring(3)
    pts = np.array([[0.0, 0.0, 1.0], [0.1, 0.2, 1.2], [0.3, 0.0, 0.5]])
    pix = project_all(cams, pts)
    pix[1:, 0] = np.nan  # point 0 seen once
    w = np.ones((3, 3))
    w[:2, 1] = 0.0  # point 1 weighted in one view
    est = triangulate_dlt(cams, pix, w)
    assert np.all(np.isnan(est[:2]))
    np.testing.assert_allclose(est[2], pts[2], atol=1e-6)


def test_weights_down_weight_a_noisy_view():
    cams = ring(4, distort=False)
    pts = np.random.default_rng(3).uniform(-0.5, 0.5, size=(100, 3)) + [0, 0, 1]
    pix = project_all(cams, pts)
    pix[3] += np.random.default_rng(4).normal(scale=8.0, size=pix[3].shape)
    w = np.ones((4, 100))
    plain = np.linalg.norm(triangulate_dlt(cams, pix) - pts, axis=1).mean()
    w[3] = 0.05
    weighted = np.linalg.norm(triangulate_dlt(cams, pix, w) - pts, axis=1).mean()
    assert weighted < 0.3 * plain


def test_reprojection_errors():
    cams = ring(3)
    pts = np.array([[0.0, 0.0, 1.0], [0.2, 0.1, 1.1], [np.nan, 0, 0]])
    pix = project_all(cams, np.nan_to_num(pts))
    pix[1, 1] += [3.0, 4.0]
    pix[2, 0] = np.nan
    err = reprojection_errors(cams, pts, pix)
    assert err.shape == (3, 3)
    np.testing.assert_allclose(err[:, 0][:2], 0.0, atol=1e-9)
    assert np.isnan(err[2, 0]) and np.all(np.isnan(err[:, 2]))
    np.testing.assert_allclose(err[1, 1], 5.0, atol=1e-6)
    behind = reprojection_errors(cams[:1], cams[0].center[None] * 2.0, pix[:1, :1])
    assert np.isinf(behind[0, 0])


def test_ransac_rejects_an_outlier_view():
    cams = ring(5)
    pts = np.random.default_rng(5).uniform(-0.5, 0.5, size=(60, 3)) + [0, 0, 1]
    pix = project_all(cams, pts)
    pix += np.random.default_rng(6).normal(scale=0.5, size=pix.shape)
    pix[2, :30] += [80.0, -60.0]  # a wrong detection (another person) in one view
    est, inliers = triangulate_ransac(cams, pix, threshold_px=10.0)
    assert not inliers[2, :30].any()
    assert inliers[:, 30:].all() and inliers[[0, 1, 3, 4], :30].all()
    assert np.linalg.norm(est - pts, axis=1).max() < 0.01
    dlt = triangulate_dlt(cams, pix)
    assert np.linalg.norm(dlt[:30] - pts[:30], axis=1).min() > 0.02


def test_ransac_two_views_and_missing():
    cams = ring(4)
    pts = np.array([[0.0, 0.0, 1.0], [0.2, 0.0, 1.0]])
    pix = project_all(cams, pts)
    pix[2:, 0] = np.nan
    pix[1:, 1] = np.nan
    est, inliers = triangulate_ransac(cams, pix)
    np.testing.assert_allclose(est[0], pts[0], atol=1e-6)
    assert inliers[:, 0].tolist() == [True, True, False, False]
    assert np.all(np.isnan(est[1])) and not inliers[:, 1].any()


def test_shape_checks():
    cams = ring(3)
    with pytest.raises(ShapeError, match="pixels"):
        triangulate_dlt(cams, np.zeros((2, 5, 2)))
    with pytest.raises(ShapeError, match="weights"):
        triangulate_dlt(cams, np.zeros((3, 5, 2)), np.ones((3, 4)))
    with pytest.raises(ShapeError, match="points3d"):
        reprojection_errors(cams, np.zeros((5, 2)), np.zeros((3, 5, 2)))
    with pytest.raises(ParameterError, match="threshold"):
        triangulate_ransac(cams, np.zeros((3, 5, 2)), threshold_px=0.0)
