"""Cross-view association of several people (semvol_cli.geometry.people) on known 3D skeletons seen by
a known rig: people in a random order per view, missing in a view, detected twice, false detections."""

import numpy as np
import pytest

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.geometry.people import AssociationConfig, associate_frame, group_detections, pair_distances
from semvol_cli.joints import MIRROR, N_JOINTS
from semvol_cli.synth.people import crossing_walk, detect_people
from semvol_cli.synth.rigs import ring_rig

RIG = ring_rig(4, radius=4.0, size=(640, 480))
TRUTH = crossing_walk(20)  # (20, 2, 26, 3)


def _kp(cam, joints, noise=0.0, seed=0):
    uv, _ = cam.project(joints)
    uv = uv + np.random.default_rng(seed).normal(0, noise, uv.shape)
    return np.concatenate([uv, np.full((N_JOINTS, 1), 0.9)], -1)


def test_pair_distance_is_zero_for_one_person_even_with_sides_swapped_and_large_for_two():
    a, b = RIG["cam_01"], RIG["cam_03"]  # facing each other (for two views at right angles a ray of one person
    one, other = TRUTH[3, 0], TRUTH[3, 1]  # can pass 4 cm from another's: the other views settle it)
    people_a = np.stack([_kp(a, one), _kp(a, other)])
    people_b = np.stack([_kp(b, one), _kp(b, one)[list(MIRROR)], _kp(b, other)])
    d = pair_distances(a, people_a, b, people_b)
    assert d.shape == (2, 3)
    assert d[0, 0] < 1e-6 and d[0, 1] < 1e-6 and d[1, 2] < 1e-6  # the same person, sides swapped or not
    assert d[0, 2] > 0.3 and d[1, 0] > 0.3 and d[1, 1] > 0.3  # the two people pass 0.5 m apart


def test_pair_distance_needs_enough_shared_joints_and_checks_shapes():
    a, b = RIG["cam_01"], RIG["cam_02"]
    kp_b = _kp(b, TRUTH[0, 0])
    kp_b[3:, 2] = 0.0  # 3 confident joints left
    assert np.isnan(pair_distances(a, _kp(a, TRUTH[0, 0])[None], b, kp_b[None], min_joints=4)).all()
    with pytest.raises(ShapeError):
        pair_distances(a, np.zeros((1, 25, 3)), b, kp_b[None])
    with pytest.raises(ParameterError):
        AssociationConfig(max_ray_m=0)


def _identities(take, t, cand):
    return {int(take.identity[t][v][d]) for v, d in cand.members.items()}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_two_people_in_a_random_order_with_a_false_detection_and_one_missing(seed):
    take = detect_people(RIG, TRUTH, seed=seed, drop=[(t, 2, 0) for t in range(20)],
                         extra=[(t, 1) for t in range(20)])
    for t in range(TRUTH.shape[0]):
        found = associate_frame(list(RIG), take.detections[t])
        assert len(found) == 2
        who = [_identities(take, t, c) for c in found]
        assert all(len(w) == 1 for w in who) and {w.pop() for w in who} == {0, 1}  # never two people in one
        for cand in found:
            person = int(take.identity[t][next(iter(cand.members))][cand.members[next(iter(cand.members))]])
            err = np.linalg.norm(cand.joints - TRUTH[t, person], axis=-1)
            assert np.nanmean(err) < 0.01  # 1 px noise
            assert 2 not in cand.members or person != 0  # person 0 was dropped in view 2


def test_a_person_detected_twice_in_a_view_is_one_person():
    t = 5
    take = detect_people(RIG, TRUTH, seed=4, occlude=False, shuffle=False)
    views = [d.copy() for d in take.detections[t]]
    views[0] = np.concatenate([views[0], views[0][:1] + [2.0, -1.5, 0.0]])  # a second box on person 0
    found = associate_frame(list(RIG), views)
    assert len(found) == 2 and sorted(len(c.members) for c in found) == [4, 4]


def test_a_person_seen_in_one_view_only_is_no_person():
    lone = np.stack([TRUTH[0, 0]])
    views = [np.zeros((0, N_JOINTS, 3))] * 3 + [np.stack([_kp(RIG["cam_04"], lone[0])])]
    assert associate_frame(list(RIG), views) == []
    groups = group_detections(list(RIG), views)
    assert groups == [{3: 0}]
