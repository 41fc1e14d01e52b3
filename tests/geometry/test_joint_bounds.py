"""Reprojection, capture-volume and bone-length bounds (semvol_cli.geometry.joint_bounds)."""

import numpy as np
import pytest

from semvol_cli.errors import ParameterError
from semvol_cli.geometry.joint_bounds import (
    CaptureVolume,
    capture_volume,
    parse_volume,
    reject_bones,
    reject_outside,
    reject_reprojection,
)
from semvol_cli.synth.rigs import ring_rig

CHAIN = ((0, 1), (1, 2), (2, 3))  # a straight chain of 4 joints, 0.3 m bones


def _chain(frames: int = 50) -> np.ndarray:
    z = 1.0 + 0.3 * np.arange(4)
    out = np.zeros((frames, 4, 3))
    out[..., 2] = z
    out[..., 0] = np.linspace(0, 1, frames)[:, None]
    return out


def test_capture_volume_of_a_ring_holds_the_middle_and_not_far_away():
    rig = ring_rig(6, radius=3.0, height=1.5)
    vol = capture_volume(list(rig))
    assert vol.contains(np.array([[0.0, 0.0, 1.0], [2.5, 0.0, 0.0]])).all()
    assert not vol.contains(np.array([[-990.75, -218.21, 36.29]])).any()
    assert not vol.contains(np.array([[np.nan, 0, 0]])).any()


def test_parse_volume_and_bad_boxes():
    v = parse_volume("-1,1,-2,2,0,3")
    assert v.low == (-1, -2, 0) and v.high == (1, 2, 3)
    for bad in ("1,2,3", "a,b,c,d,e,f", "1,0,0,1,0,1"):
        with pytest.raises(ParameterError):
            parse_volume(bad)


def test_reject_outside_counts_what_it_drops():
    j = _chain()
    j[10, 2] = [50.0, 0, 1]
    got, bad = reject_outside(j, CaptureVolume(low=(-5, -5, -1), high=(5, 5, 3)))
    assert bad.sum() == 1 and bad[10, 2] and np.isnan(got[10, 2]).all()


def test_reject_reprojection_drops_points_behind_a_camera_and_beyond_the_bound():
    j = _chain(3)
    err = np.full((3, 2, 4), 2.0)
    err[0, 1, 0] = np.inf
    err[1, 0, 3] = 30.0
    err[2, 1, :] = np.nan  # view not used
    got, bad = reject_reprojection(j, err)
    assert bad.sum() == 1 and bad[0, 0]
    got, bad = reject_reprojection(j, err, 10.0)
    assert bad.sum() == 2 and bad[1, 3] and np.isnan(got[1, 3]).all()


def test_reject_bones_removes_the_joint_that_breaks_two_bones_and_the_lone_end():
    j = _chain()
    j[5, 1] += [0.4, 0, 0]   # a middle joint off: bones 0-1 and 1-2 too long -> joint 1
    j[9, 3] += [0, 0, 0.5]   # the end joint off: only bone 2-3 -> joint 3
    got, bad = reject_bones(j, CHAIN, 1.5)
    assert set(zip(*np.nonzero(bad), strict=True)) == {(5, 1), (9, 3)}
    assert np.isfinite(got[5, [0, 2, 3]]).all()
    with pytest.raises(ParameterError):
        reject_bones(j, CHAIN, 1.0)


def test_a_stereo_pair_looking_the_same_way_has_no_auto_volume():
    rig = ring_rig(2, radius=3.0)
    cams = list(rig)
    parallel = [cams[0], cams[0].__class__(name="b", size=cams[0].size, matrix=cams[0].matrix,
                                          distortions=cams[0].distortions, rotation=cams[0].rotation,
                                          translation=cams[0].translation + [0.3, 0.0, 0.0])]
    assert capture_volume(parallel) is None
    assert capture_volume(cams) is not None
