"""``benchmarks/fit_matte_model.py``: a matte's errors against the capsules of a known body."""

from __future__ import annotations

import numpy as np

from semvol_cli.imaging.people_mask import capsule_footprint
from semvol_cli.testing import articulated_joints, camera_ring
from tests.benchmarks.conftest import import_script

fit = import_script("fit_matte_model.py")


def test_matte_stats_know_a_perfect_an_empty_and_a_ghosted_matte():
    cam = camera_ring(1, size=(320, 240))[0]
    joints = articulated_joints(frames=1)[0]
    body = capsule_footprint(cam, joints, radius_m=fit.BODY_M).astype(np.float32)
    perfect = fit.matte_stats(body, cam, joints)
    assert perfect["body_lost"] == 0 and perfect["false_fg"] == 0 and perfect["background"] == 0
    assert fit.matte_stats(np.zeros_like(body), cam, joints)["body_lost"] == 1.0
    ghost = body.copy()
    ghost[:, :40] = 1.0  # a band far from the body (it stands at the image centre)
    s = fit.matte_stats(ghost, cam, joints)
    assert np.isclose(s["false_fg"], (40 * 240) / body.sum(), rtol=0.05)
    assert s["false_fg_near"] < s["false_fg"]


def test_the_model_side_measures_the_streamed_mattes():
    rows = fit.model_stats(2, matte={"holes": 0.0, "camouflage": 0.0, "no_plate": 0.0, "lost_limb": 0.0})
    hard = fit.model_stats(2, matte={"camouflage": 1.0, "camouflage_share": [0.5, 0.5]})
    assert rows and hard
    assert np.median([r["body_lost"] for r in hard]) > np.median([r["body_lost"] for r in rows]) + 0.2
