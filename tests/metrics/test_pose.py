"""Pose metrics against analytic answers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.metrics import (
    PoseSummary,
    joint_errors_mm,
    mpjpe,
    pa_mpjpe,
    pck,
    procrustes_align,
    summarize_pose,
)


def _poses(t: int = 5, j: int = 26, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.normal(scale=0.4, size=(t, j, 3)) + np.array([1.0, -2.0, 1.0])


def _rotation(axis, angle: float) -> np.ndarray:
    a = np.asarray(axis, dtype=float)
    a /= np.linalg.norm(a)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def test_constant_offset_gives_its_length():
    truth = _poses()
    pred = truth + np.array([0.006, 0.0, 0.008])  # 10 mm
    assert mpjpe(pred, truth) == pytest.approx(10.0)
    np.testing.assert_allclose(mpjpe(pred, truth, axis="frame"), 10.0)
    np.testing.assert_allclose(mpjpe(pred, truth, axis="joint"), 10.0)
    assert mpjpe(pred * 1000, truth * 1000, unit_m=0.001) == pytest.approx(10.0)
    # a pure translation is removed by the alignment
    assert pa_mpjpe(pred, truth) == pytest.approx(0.0, abs=1e-9)


def test_similarity_transform_gives_zero_pa_mpjpe():
    truth = _poses(t=4)
    rot = _rotation([0.3, -1.0, 0.5], 1.1)
    pred = 1.7 * truth @ rot.T + np.array([0.5, 2.0, -0.3])
    assert mpjpe(pred, truth) > 100
    assert pa_mpjpe(pred, truth) == pytest.approx(0.0, abs=1e-7)
    np.testing.assert_allclose(procrustes_align(pred, truth), truth, atol=1e-10)


def test_reflection_is_not_allowed():
    truth = _poses(t=1, j=8)
    mirrored = truth * np.array([-1.0, 1.0, 1.0])
    # the best proper rotation cannot undo a mirror image of a non-planar point set
    assert pa_mpjpe(mirrored, truth) > 10.0
    aligned = procrustes_align(mirrored, truth)
    c = aligned[0] - aligned[0].mean(axis=0)
    m = mirrored[0] - mirrored[0].mean(axis=0)
    rot, *_ = np.linalg.lstsq(m, c, rcond=None)
    assert np.linalg.det(rot) > 0


def test_alignment_is_the_least_squares_similarity():
    # a noisy prediction: the aligned pose must beat every nearby similarity transform of itself
    truth = _poses(t=1, j=12, seed=4)
    rng = np.random.default_rng(5)
    pred = 0.9 * truth @ _rotation([1, 2, 3], 0.4).T + 0.2 + rng.normal(scale=0.03, size=truth.shape)
    aligned = procrustes_align(pred, truth)[0]
    best = ((aligned - truth[0]) ** 2).sum()
    assert best > 0
    centre = aligned.mean(axis=0)
    for k in range(50):
        r = _rotation(rng.normal(size=3), rng.normal(scale=0.02))
        moved = (1 + rng.normal(scale=0.01)) * (aligned - centre) @ r.T + centre + rng.normal(scale=0.003, size=3)
        assert ((moved - truth[0]) ** 2).sum() >= best - 1e-12, k
    # without scale the fit is a rigid motion: distances between joints are kept
    rigid = procrustes_align(pred, truth, scale=False)[0]
    np.testing.assert_allclose(np.linalg.norm(rigid - rigid[0], axis=1), np.linalg.norm(pred[0] - pred[0, 0], axis=1))


def test_missing_joints_are_left_out_and_nan_when_none():
    truth = _poses(t=3)
    pred = truth + np.array([0.0, 0.02, 0.0])
    pred[0, :5] = np.nan
    truth[1, 3] = np.nan
    err = joint_errors_mm(pred, truth)
    assert np.isnan(err[0, :5]).all() and np.isnan(err[1, 3])
    assert mpjpe(pred, truth) == pytest.approx(20.0)
    pred[2] = np.nan
    per_frame = mpjpe(pred, truth, axis="frame")
    assert np.isnan(per_frame[2]) and per_frame[0] == pytest.approx(20.0)
    assert np.isnan(pa_mpjpe(pred, truth, axis="frame")[2])
    # two joints cannot be aligned
    few = np.full_like(truth, np.nan)
    few[:, :2] = truth[:, :2]
    assert np.isnan(pa_mpjpe(few, truth))


def test_pck_steps_at_the_thresholds():
    truth = np.zeros((1, 6, 3))
    pred = truth.copy()
    pred[0, :, 0] = np.array([0.0, 49.0, 50.0, 51.0, 120.0, 200.0]) / 1000.0
    np.testing.assert_allclose(pck(pred, truth), [3 / 6, 4 / 6, 5 / 6])
    np.testing.assert_allclose(pck(pred, truth, thresholds_mm=[49.9, 50.0, 1000.0]), [2 / 6, 3 / 6, 1.0])
    # a missing prediction counts as wrong, a missing truth is not counted
    pred[0, 0] = np.nan
    truth[0, 5] = np.nan
    np.testing.assert_allclose(pck(pred, truth, thresholds_mm=[60.0]), [3 / 5])
    per_joint = pck(pred, truth, thresholds_mm=[60.0], axis="joint")
    assert per_joint.shape == (1, 6)
    np.testing.assert_array_equal(per_joint[0, :5], [0, 1, 1, 1, 0])
    assert np.isnan(per_joint[0, 5])


def test_summary_matches_the_functions_and_pools():
    truth = _poses(t=6)
    rng = np.random.default_rng(3)
    pred = truth + rng.normal(scale=0.05, size=truth.shape)
    s = summarize_pose(pred, truth)
    assert s.mpjpe() == pytest.approx(mpjpe(pred, truth))
    assert s.pa_mpjpe() == pytest.approx(pa_mpjpe(pred, truth))
    np.testing.assert_allclose(s.pck(), pck(pred, truth))
    np.testing.assert_allclose(s.pck("frame"), pck(pred, truth, axis="frame"))
    d = s.to_dict([f"j{i}" for i in range(26)])
    assert d["mpjpe_mm"] == pytest.approx(s.mpjpe())
    assert set(d["pck"]) == {"50", "100", "150"}
    assert len(d["per_frame"]["mpjpe_mm"]) == 6 and d["per_joint"]["j3"]["mpjpe_mm"] == pytest.approx(
        mpjpe(pred, truth, axis="joint")[3])
    pooled = PoseSummary.concatenate([summarize_pose(pred[:2], truth[:2]), summarize_pose(pred[2:], truth[2:])])
    assert pooled.mpjpe() == pytest.approx(s.mpjpe())
    np.testing.assert_allclose(pooled.pck(), s.pck())


def test_bad_input():
    with pytest.raises(ShapeError, match="expected shape"):
        mpjpe(np.zeros((3, 26, 3)), np.zeros((3, 25, 3)))
    with pytest.raises(ShapeError):
        mpjpe(np.zeros((26, 3)), np.zeros((26, 3)))
    with pytest.raises(ParameterError, match="thresholds"):
        pck(np.zeros((1, 2, 3)), np.zeros((1, 2, 3)), thresholds_mm=[-5])
    with pytest.raises(ParameterError, match="axis"):
        mpjpe(np.zeros((1, 2, 3)), np.zeros((1, 2, 3)), axis="time")


@settings(max_examples=30, deadline=None)
@given(angle=st.floats(-3.0, 3.0), scale=st.floats(0.2, 5.0), seed=st.integers(0, 1000))
def test_alignment_inverts_any_similarity(angle, scale, seed):
    truth = _poses(t=1, j=10, seed=seed)
    rot = _rotation(np.random.default_rng(seed).normal(size=3) + 1e-3, angle)
    pred = scale * truth @ rot.T + 0.3
    assert pa_mpjpe(pred, truth) < 1e-6
