"""Semantic feature planes from constructed label images: exact indicators, smoothing that keeps
the mass and the partition of unity, matte gating, and the cropped computation."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.imaging.semantic import blur_radius_px, gate_labels, group_lookup, part_planes
from semvol_cli.joints import JOINT_GROUPS, JOINT_NAMES, N_JOINTS

H, W = 90, 120
GROUP = {name: i for i, (name, _) in enumerate(JOINT_GROUPS)}


def label(joint: str) -> int:
    return JOINT_NAMES.index(joint) + 1


def scene():
    """Labels: a head block (two head joints), a torso block touching it, a shin block; a matte
    that covers all but a notch of the torso and spills beyond the labels."""
    lab = np.zeros((H, W), np.uint8)
    lab[10:30, 40:60] = label("Head")
    lab[10:20, 50:60] = label("HeadEnd")
    lab[30:60, 35:65] = label("Spine1")
    lab[60:80, 40:50] = label("LeftFoot")
    matte = np.zeros((H, W), np.uint8)
    matte[5:85, 30:70] = 255
    matte[40:50, 35:45] = 0  # a notch of the torso is background
    return lab, matte


def test_default_groups_partition_the_joints():
    lut = group_lookup()
    assert lut.shape == (N_JOINTS + 1,) and lut[0] == -1
    assert (lut[1:] >= 0).all()
    assert lut[label("HeadEnd")] == lut[label("Head")] == GROUP["head"]
    assert lut[label("LeftFoot")] == lut[label("LeftToeEnd")] == GROUP["left_shin_foot"]
    assert lut[label("RightForeArm")] == GROUP["right_upper_arm"]
    assert len({name for name, _ in JOINT_GROUPS}) == len(JOINT_GROUPS) == 10


def test_bad_groups_are_refused():
    with pytest.raises(ParameterError, match="unknown joint 'Tail'"):
        group_lookup([("a", ("Head", "Tail"))])
    with pytest.raises(ParameterError, match="'Head' is in groups 'a' and 'b'"):
        group_lookup([("a", ("Head",)), ("b", ("Head", "Neck"))])
    with pytest.raises(ParameterError, match="distinct names"):
        group_lookup([("a", ("Head",)), ("a", ("Neck",))])


def test_unsmoothed_planes_are_the_indicators_times_the_matte():
    lab, matte = scene()
    planes = part_planes(lab, matte, sigma_px=0.0)
    assert len(planes) == len(JOINT_GROUPS)
    lut = group_lookup()
    for g, plane in enumerate(planes):
        assert plane.dtype == np.uint8 and plane.shape == (H, W)
        np.testing.assert_array_equal(plane, np.where(lut[lab] == g, matte, 0))
    assert planes[GROUP["head"]][15, 55] == 255  # HeadEnd belongs to the head group
    assert planes[GROUP["torso"]][45, 40] == 0  # the notch
    assert not planes[GROUP["left_thigh"]].any()


def test_smoothing_keeps_mass_and_partition_of_unity():
    lab, _ = scene()
    ones = np.ones((H, W), np.float32)
    sigma = 2.0
    planes = part_planes(lab, ones, sigma_px=sigma)
    assert all(p.dtype == np.float32 for p in planes)
    lut = group_lookup()
    for g, plane in enumerate(planes):
        # a normalised Gaussian away from the image border keeps each group's pixel count
        assert plane.sum() == pytest.approx((lut[lab] == g).sum(), rel=1e-4)
        assert plane.max() <= 1.0 + 1e-6
    total = np.sum(planes, axis=0)
    # the groups are disjoint: their planes sum to the smoothed labelled-pixel indicator
    k = 2 * blur_radius_px(sigma) + 1
    ref = cv2.GaussianBlur((lab > 0).astype(np.float32), (k, k), sigma, borderType=cv2.BORDER_REPLICATE)
    np.testing.assert_allclose(total, ref, atol=1e-5)
    # deep inside a block the indicator is untouched, and across the head/torso edge (between
    # rows 29 and 30) the two planes share the pixels
    assert planes[GROUP["head"]][20, 50] == pytest.approx(1.0, abs=1e-5)
    a, b = planes[GROUP["head"]][29, 50], planes[GROUP["torso"]][29, 50]
    assert 0.5 < a < 0.7 and a + b == pytest.approx(1.0, abs=1e-5)


def test_smoothed_planes_stay_under_the_matte():
    lab, matte = scene()
    planes = part_planes(lab, matte, sigma_px=1.5)
    total = np.sum([p.astype(np.int64) for p in planes], axis=0)
    for p in planes:
        assert (p <= matte).all()
        assert not p[matte == 0].any()
    assert (total <= matte.astype(np.int64) + len(planes) // 2).all()  # up to rounding
    f = part_planes(lab, matte.astype(np.float32) / 255, sigma_px=1.5)
    assert (np.sum(f, axis=0) <= matte / 255 + 1e-6).all()


def test_cropped_computation_equals_the_whole_image():
    lab, matte = scene()
    lab[0:6, 0:8] = label("Hips")  # labels at the image's corner: its border handling counts
    matte[0:6, 0:8] = 200
    sigma = 1.7
    planes = part_planes(lab, matte, sigma_px=sigma)
    k = 2 * blur_radius_px(sigma) + 1
    lut = group_lookup()
    for g, plane in enumerate(planes):
        ind = cv2.GaussianBlur((lut[lab] == g).astype(np.float32), (k, k), sigma,
                               borderType=cv2.BORDER_REPLICATE)
        np.testing.assert_array_equal(plane, np.rint(ind * matte).astype(np.uint8))


def test_empty_labels_give_empty_planes():
    planes = part_planes(np.zeros((H, W), np.uint8), np.full((H, W), 255, np.uint8), sigma_px=2.0)
    assert len(planes) == len(JOINT_GROUPS) and not any(p.any() for p in planes)


def test_custom_groups():
    lab, matte = scene()
    planes = part_planes(lab, matte, groups=[("skull", ("HeadEnd",)), ("rest", ("Head", "Spine1"))])
    assert len(planes) == 2
    assert planes[0][15, 55] == 255 and planes[0][25, 45] == 0 and planes[1][25, 45] == 255
    assert not planes[0][65, 45] and not planes[1][65, 45]  # LeftFoot is in no group


def test_gate_labels():
    lab, _ = scene()
    m = np.zeros((H, W), np.uint8)
    m[:, :50] = 128
    m[:, 50:55] = 127
    out = gate_labels(lab, m)
    assert out.dtype == np.uint8 and out.flags.c_contiguous
    np.testing.assert_array_equal(out[:, :50], lab[:, :50])
    assert not out[:, 50:].any()
    f = gate_labels(lab, np.full((H, W), 0.5, np.float32))
    np.testing.assert_array_equal(f, lab)


def test_bad_inputs():
    lab, matte = scene()
    with pytest.raises(ShapeError, match="matte"):
        part_planes(lab, matte[:10])
    with pytest.raises(ShapeError, match="uint8"):
        part_planes(lab.astype(np.int32), matte)
    with pytest.raises(ParameterError, match="sigma_px"):
        part_planes(lab, matte, sigma_px=-1.0)
