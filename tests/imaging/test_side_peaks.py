"""``separate_merged_sides`` (imaging/side_peaks.py) on belief maps rendered from a known figure:
maps whose left and right members were blended ("hedged") into one another are pulled apart onto
the two true limbs, each chain staying on one limb; maps already apart are left alone."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import ParameterError, ShapeError
from semvol_cli.imaging.joint_maps import belief_maps
from semvol_cli.imaging.side_peaks import separate_merged_sides
from semvol_cli.joints import JOINT_NAMES, N_JOINTS, SIDE_CHAINS, SIDE_PAIRS

J = {n: i for i, n in enumerate(JOINT_NAMES)}
#: a 96 x 96 frame rendered at scale 1/4: 24 x 24 map cells
FRAME, SCALE, GRID = (96, 96), 0.25, 24
SIGMA_PX = 4.0  # one cell
#: a figure facing the camera, in map cells (x, y): left and right members 4 or more cells apart
CELLS = {
    "Hips": (12, 10), "LowerBack": (12, 8), "Spine1": (12, 6), "Neck": (12, 4), "Head": (12, 3),
    "HeadEnd": (12, 1),
    "LeftUpLeg": (15, 11), "LeftLeg": (16, 15), "LeftFoot": (16, 19), "LeftToeBase": (17, 21),
    "LeftToeEnd": (18, 22),
    "RightUpLeg": (9, 11), "RightLeg": (8, 15), "RightFoot": (8, 19), "RightToeBase": (7, 21),
    "RightToeEnd": (6, 22),
    "LeftShoulder": (14, 5), "LeftArm": (17, 5), "LeftForeArm": (20, 8), "LeftHand": (21, 11),
    "LeftHandEnd": (22, 13),
    "RightShoulder": (10, 5), "RightArm": (7, 5), "RightForeArm": (4, 8), "RightHand": (3, 11),
    "RightHandEnd": (2, 13),
}  # fmt: skip


def figure_cells(**moved: tuple[int, int]) -> np.ndarray:
    """(26, 2) cell positions of :data:`CELLS`, with ``moved`` joints put elsewhere."""
    return np.array([moved.get(n, CELLS[n]) for n in JOINT_NAMES], dtype=np.float64)


def true_maps(cells: np.ndarray) -> np.ndarray:
    """(26, 24, 24) belief maps (with limbs) peaking exactly at ``cells``."""
    kp = np.ones((N_JOINTS, 3))
    kp[:, :2] = (cells + 0.5) / SCALE - 0.5  # the frame pixel at the centre of each cell
    maps = belief_maps(kp, FRAME, sigma_px=SIGMA_PX, limbs=True, scale=SCALE)
    assert maps.shape == (N_JOINTS, GRID, GRID)
    return maps


def peak(m: np.ndarray) -> np.ndarray:
    y, x = divmod(int(np.argmax(m)), m.shape[1])
    return np.array([x, y], dtype=np.float64)


def hedge(maps: np.ndarray, how: str, chains=tuple(SIDE_CHAINS)) -> np.ndarray:
    """Both maps of every pair of ``chains`` replaced by the max (or mean) of the two true maps."""
    out = maps.copy()
    for name in chains:
        for left, right in zip(*SIDE_CHAINS[name], strict=True):
            both = np.maximum(maps[left], maps[right]) if how == "max" else 0.5 * (maps[left] + maps[right])
            out[left] = out[right] = both
    return out


def test_the_hedged_maps_are_merged_to_begin_with():
    cells = figure_cells()
    h = hedge(true_maps(cells), "max")
    for left, right in SIDE_PAIRS:
        assert np.array_equal(peak(h[left]), peak(h[right]))  # one of each pair's two limbs is lost


@pytest.mark.parametrize("how", ["max", "mean"])
def test_hedged_pairs_get_the_two_true_peaks_and_each_chain_stays_on_one_limb(how):
    cells = figure_cells()
    maps = true_maps(cells)
    hedged = hedge(maps, how)
    res = separate_merged_sides(hedged)
    assert res.maps.shape == (N_JOINTS, GRID, GRID) and res.maps.dtype == np.float32
    limb_joints = [j for pair in SIDE_PAIRS for j in pair]
    assert res.separated[limb_joints].all() and not res.merged.any()
    midline = [j for j in range(N_JOINTS) if j not in limb_joints]
    assert not res.separated[midline].any()
    np.testing.assert_array_equal(res.maps[midline], hedged[midline])
    for name, (lefts, rights) in SIDE_CHAINS.items():
        on_true_left = []
        for left, right in zip(lefts, rights, strict=True):
            got_l, got_r = peak(res.maps[left]), peak(res.maps[right])
            # set-wise: the two maps peak at the two true positions (which one is which is open)
            straight = max(np.abs(got_l - cells[left]).max(), np.abs(got_r - cells[right]).max())
            crossed = max(np.abs(got_l - cells[right]).max(), np.abs(got_r - cells[left]).max())
            assert min(straight, crossed) <= 1.0, (JOINT_NAMES[left], got_l, got_r)
            on_true_left.append(straight <= 1.0)
        # continuity: the Left map of every joint of the chain is on the same true limb
        assert len(set(on_true_left)) == 1, (name, on_true_left)
        # and the Left map keeps its own limb's belief while the other limb's is suppressed
        for left, right in zip(lefts, rights, strict=True):
            (ox, oy), (tx, ty) = (cells[left], cells[right]) if on_true_left[0] else (cells[right], cells[left])
            assert res.maps[left][int(oy), int(ox)] > 0.9 * hedged[left][int(oy), int(ox)]
            assert res.maps[left][int(ty), int(tx)] < 0.1 * hedged[left][int(ty), int(tx)]


def test_the_root_goes_to_the_map_that_rises_more_and_the_rest_of_the_chain_follows_it():
    """At the legs' root the Left map leans towards the true left hip (both still peak at the right
    one), so LeftUpLeg takes the left hip; further down the lean is the other way round, and the
    chain's continuity overrides it.  The arms are not hedged and stay exactly as they were."""
    cells = figure_cells()
    maps = true_maps(cells)
    hedged = maps.copy()
    for k, (left, right) in enumerate(zip(*SIDE_CHAINS["legs"], strict=True)):
        lean_l, lean_r = (0.9, 0.5) if k == 0 else (0.5, 0.9)  # weight of the true left limb in each map
        hedged[left] = np.maximum(lean_l * maps[left], maps[right])
        hedged[right] = np.maximum(lean_r * maps[left], maps[right])
        assert np.array_equal(peak(hedged[left]), cells[right]) and np.array_equal(peak(hedged[right]), cells[right])
    res = separate_merged_sides(hedged)
    for left, right in zip(*SIDE_CHAINS["legs"], strict=True):
        assert np.abs(peak(res.maps[left]) - cells[left]).max() <= 1.0, JOINT_NAMES[left]
        assert np.abs(peak(res.maps[right]) - cells[right]).max() <= 1.0, JOINT_NAMES[right]
    arms = [j for pair in zip(*SIDE_CHAINS["arms"], strict=True) for j in pair]
    assert not res.separated[arms].any() and not res.merged[arms].any()
    np.testing.assert_array_equal(res.maps[arms], hedged[arms])


def test_maps_whose_pairs_are_apart_are_returned_unchanged():
    maps = true_maps(figure_cells())
    res = separate_merged_sides(maps)
    np.testing.assert_array_equal(res.maps, maps)
    assert not res.separated.any() and not res.merged.any()
    assert res.maps is not maps  # a copy: the caller's maps are not the result's


def test_a_knee_exactly_behind_the_other_stays_merged_while_the_other_pairs_separate():
    knee = (12, 15)
    cells = figure_cells(LeftLeg=knee, RightLeg=knee)
    hedged = hedge(true_maps(cells), "max")
    res = separate_merged_sides(hedged)
    knees = [J["LeftLeg"], J["RightLeg"]]
    assert res.merged[knees].all() and not res.separated[knees].any()
    assert res.merged.sum() == 2
    np.testing.assert_array_equal(res.maps[knees], hedged[knees])
    for j in knees:
        np.testing.assert_array_equal(peak(res.maps[j]), knee)
    hips = [J["LeftUpLeg"], J["RightUpLeg"]]
    assert res.separated[hips].all()
    assert {tuple(peak(res.maps[j])) for j in hips} == {tuple(cells[j]) for j in hips}


def test_a_missing_member_leaves_its_pair_alone():
    maps = true_maps(figure_cells())
    hedged = hedge(maps, "max", chains=("arms",))
    hedged[J["RightHand"]] = 0.0  # no right hand at all: nothing to separate it from
    res = separate_merged_sides(hedged)
    pair = [J["LeftHand"], J["RightHand"]]
    assert not res.separated[pair].any() and not res.merged[pair].any()
    np.testing.assert_array_equal(res.maps[pair], hedged[pair])
    assert res.separated[[J["LeftArm"], J["RightArm"]]].all()


def test_bad_shapes_and_options_are_errors():
    with pytest.raises(ShapeError):
        separate_merged_sides(np.zeros((N_JOINTS - 1, GRID, GRID)))
    with pytest.raises(ShapeError):
        separate_merged_sides(np.zeros((N_JOINTS, GRID)))
    maps = true_maps(figure_cells())
    for bad in ({"min_ratio": 0.0}, {"min_ratio": 1.5}, {"softness": 0.0}, {"suppress_cells": 0.0},
                {"merge_cells": -1.0}):
        with pytest.raises(ParameterError):
            separate_merged_sides(maps, **bad)
