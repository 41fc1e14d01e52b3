"""``benchmarks/sides_headroom.py``: the oracle of the chains' sides puts a view's exchanged legs back,
and the 3D handedness count sees a triangulation whose legs are exchanged in both views."""

from __future__ import annotations

import numpy as np

from semvol_cli.joints import SIDE_CHAINS
from semvol_cli.pipeline.fuse import DetectionRays
from semvol_cli.testing import articulated_joints, camera_ring
from tests.benchmarks.conftest import import_script

headroom = import_script("sides_headroom.py")


def _rays(cams, truth, swap_views):
    kp = np.ones((len(truth), len(cams), 26, 3))
    for v, cam in enumerate(cams):
        kp[:, v, :, :2] = cam.project(truth)[0]
    left, right = (list(c) for c in SIDE_CHAINS["legs"])
    for v in swap_views:
        kp[:, v, left], kp[:, v, right] = kp[:, v, right].copy(), kp[:, v, left].copy()
    directions = np.stack([cam.keypoint_rays(kp[:, i, :, :2]) for i, cam in enumerate(cams)], axis=1)
    return DetectionRays(views=[c.name for c in cams], keypoints=kp, centres=np.stack([c.center for c in cams]),
                         directions=directions, meta=None)


def test_the_oracle_undoes_a_views_exchanged_legs_and_leaves_the_arms():
    cams = camera_ring(2)
    truth = articulated_joints(frames=6)
    fixed = headroom.oracle_sides(_rays(cams, truth, swap_views=[1]), cams, truth, ("legs",))
    np.testing.assert_allclose(fixed.keypoints, _rays(cams, truth, swap_views=[]).keypoints, atol=1e-9)
    untouched = headroom.oracle_sides(_rays(cams, truth, swap_views=[1]), cams, truth, ("arms",))
    np.testing.assert_allclose(untouched.keypoints, _rays(cams, truth, swap_views=[1]).keypoints)


def test_exchanged_counts_left_and_right_the_other_way_round():
    truth = articulated_joints(frames=4)
    left, right = SIDE_CHAINS["legs"][0][2], SIDE_CHAINS["legs"][1][2]  # the feet
    swapped = truth.copy()
    swapped[:2, [left, right]] = truth[:2, [right, left]]
    assert headroom._exchanged(swapped, truth, left, right).tolist() == [True, True, False, False]
