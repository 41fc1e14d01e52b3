"""Synthetic two-person takes (semvol_cli.synth.people): the walk's geometry and the detections'
bookkeeping (which detection is whom), occlusion, drops and false detections."""

import numpy as np
import pytest

from semvol_cli.errors import ParameterError
from semvol_cli.joints import JOINT_NAMES
from semvol_cli.synth.people import crossing_walk, detect_people
from semvol_cli.synth.rigs import ring_rig

HIPS = JOINT_NAMES.index("Hips")


def test_the_two_walk_towards_each_other_and_pass_side_by_side():
    walk = crossing_walk(21, length_m=2.0, separation_m=0.6, scale=0.9)
    assert walk.shape == (21, 2, 26, 3)
    hips = walk[:, :, HIPS]
    np.testing.assert_allclose(hips[10, 0, :2] - hips[10, 1, :2], [0.0, 0.6], atol=0.02)  # half-way: side by side
    assert hips[0, 0, 0] < -0.9 and hips[-1, 0, 0] > 0.9 and hips[0, 1, 0] > 0.9  # opposite directions
    height = walk[..., 2].max(axis=-1) - walk[..., 2].min(axis=-1)
    np.testing.assert_allclose(height[:, 1] / height[:, 0], 0.9, rtol=1e-6)
    with pytest.raises(ParameterError):
        crossing_walk(1)


def test_each_detection_is_the_projection_of_the_person_it_says():
    rig = ring_rig(3, radius=4.0, size=(640, 480))
    truth = crossing_walk(10)
    take = detect_people(rig, truth, noise_px=0.0, seed=0, occlude=False, drop=[(2, 1, 0)], extra=[(4, 2)])
    for t in range(10):
        for v, cam in enumerate(rig):
            for det, who in zip(take.detections[t][v], take.identity[t][v], strict=True):
                if who >= 0:
                    uv, _ = cam.project(truth[t, who])
                    ok = det[:, 2] > 0
                    np.testing.assert_allclose(det[ok, :2], uv[ok], atol=1e-9)
    assert sorted(take.identity[2][1].tolist()) == [1] and sorted(take.identity[4][2].tolist()) == [-1, 0, 1]
    orders = {tuple(take.identity[t][0]) for t in range(10)}
    assert orders == {(0, 1), (1, 0)}  # shuffled per frame


def test_a_person_behind_another_loses_the_joints_it_hides():
    rig = ring_rig(1, radius=4.0, size=(640, 480), azimuth_offset_deg=90.0)  # on +y: sees them pass in line
    truth = crossing_walk(21, separation_m=0.5)
    take = detect_people(rig, truth, noise_px=0.0, shuffle=False)
    hidden = [int((d[:, :, 2] == 0).sum()) if d.shape[0] == 2 else 26 for d in (f[0] for f in take.detections)]
    assert hidden[10] > 10 and hidden[0] == 0  # half-way the one behind is mostly hidden; apart, nobody is
