"""``benchmarks/people_identity.py``: its measures on cases with a known answer (identity switches
counted from the whole pose, the detections of a person the same in the two-person files and alone, the
image-order flips of two people crossing)."""

from __future__ import annotations

import numpy as np

from semvol_cli.joints import N_JOINTS


def _walkers(frames: int = 10) -> np.ndarray:
    """(2, T, 26, 3): person 0 on y = 0 and person 1 on y = 1, every joint at its person's line."""
    x = np.linspace(0.0, 1.0, frames)
    line = np.stack([x, 0 * x, 0 * x + 1.0], -1)[:, None].repeat(N_JOINTS, axis=1)
    return np.stack([line, line + [0.0, 1.0, 0.0]])


def test_switches_are_frames_nearer_the_other_person(identity_script):
    truth = _walkers()
    joints = np.concatenate([truth[1, :7], truth[0, 7:]]) + 0.01  # person 2, then person 1 from frame 7
    joints[2] = np.nan  # a frame without the person
    joints[4, identity_script.HIPS] = np.nan  # the hips hidden: the other joints still say who it is
    row = identity_script.identity(joints, truth)
    assert row == {"person": 2, "frames_kept": 6, "frames": 10, "switched_frames": 3, "changes": 1}
    assert identity_script.identity(truth[0], truth)["switched_frames"] == 0


def test_a_persons_detections_are_the_same_with_the_other_person_and_alone(identity_script):
    rng = np.random.default_rng(0)
    uv = rng.uniform(0, 300, (2, 2, 3, N_JOINTS, 2))  # (person, C, T, 26, 2)
    vis = np.ones((2, 2, 3, N_JOINTS), dtype=bool)
    vis[1, 0, 1, 3:] = False  # person 2 has 3 joints in view 0 of frame 1: not detected there
    vis[0, 1, 2, :5] = False  # person 1's first 5 joints hidden in view 1 of frame 2
    noise = rng.normal(0, 1, (2, 2, 3, N_JOINTS, 2))
    people = [(uv[0], vis[0]), (uv[1], vis[1])]
    both = identity_script.detections(people, noise, seed=1)
    alone = identity_script.detections(people[:1], noise[:1], seed=1)
    assert [[v.shape[0] for v in f] for f in both] == [[2, 2], [1, 2], [2, 2]]
    for t in range(3):
        for c in range(2):
            (mine,) = alone[t][c]
            match = [d for d in both[t][c] if np.array_equal(d, mine, equal_nan=True)]
            assert len(match) == 1  # the same pixels, noise and hidden joints
            shown = np.isfinite(mine[:, 0])
            np.testing.assert_array_equal(shown, vis[0, c, t])
            np.testing.assert_allclose(mine[shown, :2], (uv[0, c, t] + noise[0, c, t])[shown])
            assert (mine[~shown, 2] == 0).all() and (mine[shown, 2] == 1).all()


def test_crossing_counts_the_image_order_flips(identity_script):
    truth = _walkers(10)
    x = np.linspace(0.0, 9.0, 10)
    uv_a = np.stack([x, 0 * x], -1)[None, :, None].repeat(N_JOINTS, axis=2)  # (1 camera, T, 26, 2)
    uv_b = uv_a[:, ::-1] + [0.5, 0.0]  # the other way: they cross between frames 4 and 5
    vis = np.ones((1, 10, N_JOINTS), dtype=bool)
    vis[0, :5, :13] = False  # half of person 1's joints hidden in frames 0-4
    out = identity_script.crossing(truth, [(uv_a, vis), (uv_b, np.ones_like(vis))], ["cam_01"])
    assert out["cameras"]["cam_01"] == {"order_flips": 1, "min_dx_px": 0.5, "hidden": [0.25, 0.0]}
    assert out["hips_m"] == {"ends": [1.0, 1.0], "closest": 1.0, "at_frame": 0}
