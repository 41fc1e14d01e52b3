"""Tracking several people over frames (semvol_cli.geometry.people_tracking): two known skeletons that
walk towards each other and pass, seen by a known rig with people shuffled per view, dropped in a view,
hidden behind each other and false detections; IDs must never switch and never mix two people."""

import numpy as np
import pytest

from semvol_cli.errors import NoSubjectError, ParameterError
from semvol_cli.geometry.people import Hypothesis, PersonCandidate, associate_frame, frame_hypotheses
from semvol_cli.geometry.people_tracking import (
    PeopleTracks,
    TrackingConfig,
    choose_hypotheses,
    choose_subject,
    track_people,
)
from semvol_cli.joints import N_JOINTS
from semvol_cli.synth.body import BodyModel
from semvol_cli.synth.people import crossing_walk, detect_people
from semvol_cli.synth.rigs import ring_rig

T = 40


def _track(rig, truth, config=None, **detect):
    take = detect_people(rig, truth, **detect)
    frames = [associate_frame(list(rig), views) for views in take.detections]
    return take, track_people(frames, views=len(rig.names), config=config)


def identity_of(take, tracks: PeopleTracks) -> np.ndarray:
    """(T, N) the true person behind each track in each frame (-1: unseen); fails on a frame mixing two."""
    out = np.full(tracks.present.shape, -1)
    for t in range(tracks.members.shape[0]):
        for i in range(len(tracks.ids)):
            who = {int(take.identity[t][v][d]) for v, d in enumerate(tracks.members[t, i]) if d >= 0}
            assert len(who) <= 1, f"frame {t}: track {tracks.ids[i]} mixes detections of people {who}"
            out[t, i] = who.pop() if who else -1
    return out


def switches(identity: np.ndarray) -> int:
    """Identity switches: changes of the true person along each track (unseen frames skipped)."""
    count = 0
    for col in identity.T:
        seen = col[col >= 0]
        count += int(np.count_nonzero(seen[1:] != seen[:-1]))
    return count


@pytest.mark.parametrize("cams, seed", [(4, 0), (4, 1), (3, 2), (2, 3), (8, 4)])
def test_crossing_people_keep_their_ids(cams, seed):
    rig = ring_rig(cams, radius=4.0, size=(640, 480))
    truth = crossing_walk(T, separation_m=0.4)
    drop = [(t, 1, 0) for t in range(8, 14)] + [(20, 0, 1)]
    take, tracks = _track(rig, truth, seed=seed, drop=drop, extra=[(5, 0), (30, cams - 1)])
    ident = identity_of(take, tracks)
    assert tracks.ids == (1, 2) and switches(ident) == 0 and not tracks.ambiguous.any()
    assert sorted(set(ident[:, 0]) - {-1}) != sorted(set(ident[:, 1]) - {-1})
    seen = tracks.present.sum(axis=0)
    assert seen.min() >= T - (6 if cams == 2 else 0)  # with 2 views a person dropped in one is not seen
    for i in range(2):
        person = ident[ident[:, i] >= 0, i][0]
        err = np.linalg.norm(tracks.joints[:, i] - truth[:, person], axis=-1)
        assert np.nanmean(err) < (0.03 if cams == 2 else 0.015)  # 1 px noise


def test_detections_with_left_and_right_exchanged_keep_their_person():
    rig = ring_rig(4, radius=4.0, size=(640, 480))
    truth = crossing_walk(T, separation_m=0.4)
    rng = np.random.default_rng(9)
    swap = [(t, v, n) for t in range(T) for v in range(4) for n in range(2) if rng.random() < 0.3]
    take, tracks = _track(rig, truth, seed=9, swap=swap)
    ident = identity_of(take, tracks)
    assert len(swap) > 60 and tracks.ids == (1, 2) and switches(ident) == 0
    assert tracks.present.sum() == 2 * T and not tracks.ambiguous.any()


def test_ids_do_not_depend_on_the_order_of_the_detections():
    rig = ring_rig(4, radius=4.0, size=(640, 480))
    truth = crossing_walk(T)
    who = set()
    for seed in range(3):
        take, tracks = _track(rig, truth, seed=seed)
        ident = identity_of(take, tracks)
        who.add(tuple(ident[0]))
    assert who == {(0, 1)}  # ID 1 is the larger person (0) for every shuffle


def test_people_walking_through_each_other_are_never_mixed():
    rig = ring_rig(4, radius=4.0, size=(640, 480))
    truth = crossing_walk(T + 1, separation_m=0.0)  # they walk through each other (at frame 20)
    take, tracks = _track(rig, truth, seed=5, occlude=False)
    ident = identity_of(take, tracks)  # fails on a frame whose detections are of both people
    assert tracks.ids == (1, 2) and switches(ident) == 0
    missing = np.flatnonzero(~tracks.present.all(axis=1))
    assert missing.size <= 3 and np.abs(missing - 20).max() <= 2  # closer than max_ray_m: taken as one person


def _candidate(where, size=1000.0) -> PersonCandidate:
    rest = BodyModel.default().rest_joints26
    return PersonCandidate(members={0: 0, 1: 0}, joints=rest + np.asarray(where), error_px={0: 1.0, 1: 1.0},
                           size=size)


def test_a_person_equally_near_two_tracks_is_given_to_neither():
    frames = []
    for t in range(12):
        a, b = [0.05 * t, 0.2, 0.0], [0.05 * t, -0.2, 0.0]
        frames.append([_candidate([0.05 * t, 0.0, 0.0])] if t == 6 else [_candidate(a, 1100.0), _candidate(b)])
    tracks = track_people(frames, views=2)
    assert tracks.ids == (1, 2)
    np.testing.assert_array_equal(np.flatnonzero(tracks.ambiguous.any(axis=1)), [6])
    assert tracks.ambiguous[6].all() and not tracks.present[6].any()
    np.testing.assert_allclose(tracks.joints[7:, 0, 0, 1], 0.2 + BodyModel.default().rest_joints26[0, 1])
    assert tracks.present.sum() == 22  # the others are followed on, no new track


def test_a_newcomer_gets_a_new_id_and_a_short_ghost_is_dropped():
    rig = ring_rig(4, radius=4.0, size=(640, 480))
    truth = crossing_walk(T, separation_m=0.6)
    drop = [(t, v, 1) for t in range(12) for v in range(4)]  # person 1 enters at frame 12
    drop += [(t, v, 0) for t in range(3, T) for v in range(4)]  # person 0 is seen in frames 0-2 only
    take, tracks = _track(rig, truth, TrackingConfig(min_frames=5), seed=6, drop=drop)
    assert tracks.ids == (1,) and tracks.present[:12, 0].sum() == 0 and tracks.present[12:, 0].all()
    assert set(identity_of(take, tracks)[12:, 0]) == {1}


def _tracks(sizes: np.ndarray, where: np.ndarray) -> PeopleTracks:
    t, n = sizes.shape
    joints = np.broadcast_to(where[:, :, None, :], (t, n, N_JOINTS, 3)).copy()
    return PeopleTracks(ids=tuple(range(1, n + 1)), members=np.zeros((t, n, 2), dtype=np.int64), joints=joints,
                        ambiguous=np.zeros((t, n), dtype=bool), sizes=sizes)


def test_choose_subject_by_size_centre_or_id_and_refuse_a_tie():
    where = np.zeros((10, 2, 3))
    where[:, 0] = [2.0, 0.0, 1.0]
    where[:, 1] = [0.1, 0.0, 1.0]
    tracks = _tracks(np.stack([np.full(10, 900.0), np.full(10, 1000.0)], 1), where)
    assert choose_subject(tracks, "largest") == 2
    assert choose_subject(tracks, "centre", target=np.array([0.0, 0.0, 1.0])) == 2
    assert choose_subject(tracks, "1") == 1
    with pytest.raises(ParameterError, match="people 1, 2"):
        choose_subject(tracks, "3")
    with pytest.raises(ParameterError, match="largest, centre"):
        choose_subject(tracks, "tallest")
    tie = _tracks(np.stack([np.full(10, 990.0), np.full(10, 1000.0)], 1), where)
    with pytest.raises(NoSubjectError, match=r"people 2 and 1 .*subject=2 or 1"):
        choose_subject(tie, "largest")
    with pytest.raises(NoSubjectError, match="no person"):
        choose_subject(_tracks(np.zeros((10, 0)), np.zeros((10, 0, 3))), "largest")


def test_tracking_settings_are_checked():
    with pytest.raises(ParameterError):
        TrackingConfig(max_jump_m=0)
    with pytest.raises(ParameterError):
        TrackingConfig(min_frames=0)


#: two cameras 90 degrees apart at the people's mid-height, and two people of one height: in many frames a
#: crossed pair (one person's detection in one view, the other's in the other) meets as well as a true pair
GHOST_RIG = ring_rig(4, radius=4.0, size=(320, 180), height=1.0).subset(["cam_01", "cam_02"])


@pytest.mark.parametrize("seed", [0, 1])
def test_two_views_are_paired_as_the_frames_around_them(seed):
    truth = crossing_walk(T, separation_m=0.7, length_m=2.4, scale=1.0)
    take = detect_people(GHOST_RIG, truth, seed=seed, noise_px=3.0)
    options = [frame_hypotheses(list(GHOST_RIG), views) for views in take.detections]
    assert sum(len(o) > 1 for o in options) >= 5  # frames the two views alone cannot pair
    frames, changed = choose_hypotheses(options)
    tracks = track_people(frames, views=2)
    ident = identity_of(take, tracks)  # fails on a ghost: one track holding detections of both people
    assert changed > 0 and len(tracks.ids) == 2 and switches(ident) == 0
    assert (ident >= 0).sum(axis=0).min() >= T - 2  # each person in (nearly) every frame
    # before (each frame's first pairing alone): seed 0 split person 1 in two tracks, seed 1 made two ghosts


def _person(x: float) -> PersonCandidate:
    joints = np.zeros((N_JOINTS, 3)) + [x, 0.0, 1.0]
    return PersonCandidate(members={0: 0, 1: 0}, joints=joints, error_px={0: 0.0, 1: 0.0}, size=1.0)


def _one(*people: PersonCandidate, ray_m: float = 0.1) -> Hypothesis:
    return Hypothesis(people=list(people), ray_m=ray_m)


def test_choose_hypotheses_takes_the_sequence_of_least_cost():
    steady = [[_one(_person(0.0), _person(1.0))], [_one(_person(0.05), _person(1.05))],
              [_one(_person(0.1), _person(1.1))]]
    frames, changed = choose_hypotheses(steady)
    assert changed == 0 and [len(f) for f in frames] == [2, 2, 2]
    ghost = _one(_person(3.0), _person(-2.0), ray_m=0.05)  # frame 1's first pairing: far from both, meets better
    options = [steady[0], [ghost, steady[1][0]], [], steady[2]]  # frame 2 has nobody
    frames, changed = choose_hypotheses(options)
    assert changed == 1 and frames[1][0].joints[0, 0] == 0.05 and frames[2] == []
    # where the take cannot tell (one frame), the pairing that meets best
    frames, changed = choose_hypotheses([[ghost, steady[1][0]]])
    assert changed == 0 and frames[0][0].joints[0, 0] == 3.0
    # a steady alternative that meets worse in every frame loses to the first (a bystander's crossed pair)
    other = [[h[0], _one(*h[0].people[:1], _person(2.0), ray_m=0.2)] for h in steady]
    assert choose_hypotheses(other)[1] == 0


def test_frame_hypotheses_are_one_beyond_two_views():
    rig = ring_rig(3, radius=4.0, size=(320, 180), height=1.0)
    truth = crossing_walk(T, separation_m=0.7, length_m=2.4, scale=1.0)
    take = detect_people(rig, truth, seed=0, noise_px=3.0)
    assert all(len(frame_hypotheses(list(rig), views)) == 1 for views in take.detections[:5])
