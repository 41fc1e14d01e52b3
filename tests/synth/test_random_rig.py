"""Random rigs: the ranges of RigRanges are covered, every camera frames the stage."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import ParameterError
from semvol_cli.synth.random_rig import LAYOUTS, RigRanges, random_rig


def test_draws_cover_the_ranges_and_every_camera_sees_the_stage():
    rng = np.random.default_rng(0)
    counts, layouts, portrait, radii, heights, fovs = set(), set(), 0, [], [], []
    for _ in range(300):
        rig, layout = random_rig(rng)
        counts.add(len(rig))
        layouts.add(layout)
        for cam in rig:
            w, h = cam.size
            portrait += h > w
            radii.append(float(np.hypot(*cam.center[:2])))
            heights.append(float(cam.center[2]))
            fovs.append(float(np.degrees(2 * np.arctan(max(w, h) / 2 / cam.matrix[0, 0]))))
            # the performer's chest and feet at the stage centre are in front of the camera and in the image
            pix, depth = cam.project(np.array([[0.0, 0.0, 1.2], [0.0, 0.0, 0.1]]))
            assert (depth > 0).all() and cam.in_image(pix).all()
    assert counts == set(range(2, 13))
    assert layouts == set(LAYOUTS)
    assert portrait > 0
    assert 2.5 - 1e-9 <= min(radii) < 3.0 and 6.5 < max(radii) <= 7.0 + 1e-9
    assert 0.5 - 1e-9 <= min(heights) < 0.8 and 2.7 < max(heights) <= 3.0 + 1e-9
    assert min(fovs) < 50 and max(fovs) > 88


def test_cameras_are_named_in_ring_order_and_neighbours_are_adjacent():
    rig, _ = random_rig(np.random.default_rng(3), RigRanges(layouts=("ring",)), n_cameras=8)
    az = [np.arctan2(c.center[1], c.center[0]) for c in rig]
    order = rig.ring_order()
    assert sorted(order) == list(range(8))
    steps = np.diff(np.unwrap([az[i] for i in order]))
    assert (np.abs(steps) < np.deg2rad(70)).all()


def test_bad_ranges_are_refused():
    with pytest.raises(ParameterError, match="cameras"):
        RigRanges(cameras=(1, 4))
    with pytest.raises(ParameterError, match="layout"):
        RigRanges(layouts=("dome",))
