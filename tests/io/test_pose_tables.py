"""DeepLabCut CSV and SLEAP analysis HDF5 import on small synthetic files (semvol_cli.io.pose_tables)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from semvol_cli.errors import KeypointError
from semvol_cli.imaging.joint_sets import JOINT_SETS
from semvol_cli.io.joints2d_csv import write_joints2d_csv
from semvol_cli.io.pose_tables import read_dlc_csv, read_pose_table, read_sleap_analysis
from semvol_cli.testing import write_dlc_csv

PARTS = ["nose", "left_shoulder", "right_shoulder", "left_hip", "right_hip", "tail"]
HALPE = JOINT_SETS["halpe26"].keypoints


def _data(t=4, p=1, seed=0):
    rng = np.random.default_rng(seed)
    xy = rng.uniform(0, 600, (t, p, len(PARTS), 2))
    conf = rng.uniform(0.5, 1.0, (t, p, len(PARTS)))
    xy[2, 0, 1] = np.nan
    return xy, conf


def _check(table, xy, conf, person=0):
    for f in range(xy.shape[0]):
        for j, part in enumerate(PARTS[:-1]):
            k = HALPE.index({"nose": "Nose", "left_shoulder": "LShoulder", "right_shoulder": "RShoulder",
                             "left_hip": "LHip", "right_hip": "RHip"}[part])
            got = table[f][person, k]
            if np.isfinite(xy[f, person, j]).all():
                np.testing.assert_allclose(got, [*xy[f, person, j], conf[f, person, j]])
            else:
                assert np.isnan(got[:2]).all() and got[2] == 0


def test_dlc_single_animal_csv(tmp_path):
    xy, conf = _data()
    path = tmp_path / "cam01DLC_resnet50_shuffle1_1000.csv"
    write_dlc_csv(path, xy, conf, PARTS)
    table, jset = read_dlc_csv(path)
    assert jset == "halpe26" and sorted(table) == [0, 1, 2, 3] and table[0].shape == (1, 26, 3)
    _check(table, xy, conf)


def test_dlc_multi_animal_csv(tmp_path):
    xy, conf = _data(p=2)
    path = tmp_path / "cam01.csv"
    write_dlc_csv(path, xy, conf, PARTS, individuals=["a", "b"])
    table, _ = read_pose_table(path)
    assert table[1].shape == (2, 26, 3)
    _check(table, xy, conf, person=1)


def test_sleap_analysis_h5_both_layouts(tmp_path):
    xy, conf = _data(p=2)
    for transposed in (True, False):
        path = tmp_path / f"cam01_{transposed}.analysis.h5"
        with h5py.File(path, "w") as f:
            tracks = xy.transpose(1, 3, 2, 0) if transposed else xy.transpose(0, 2, 3, 1)  # (P,2,N,T) | (T,N,2,P)
            f["tracks"] = tracks
            f["point_scores"] = conf.transpose(1, 2, 0) if transposed else conf.transpose(0, 2, 1)
            f["node_names"] = [p.encode() for p in PARTS]
        table, jset = read_sleap_analysis(path)
        assert jset == "halpe26" and len(table) == 4
        _check(table, xy, conf, person=1)


def test_not_a_pose_file_is_one_clear_error(tmp_path):
    bad = tmp_path / "x.csv"
    bad.write_text("a,b\n1,2\n")
    with pytest.raises(KeypointError, match="DeepLabCut"):
        read_dlc_csv(bad)
    slp = tmp_path / "x.slp"
    slp.write_bytes(b"")
    with pytest.raises(KeypointError, match="analysis HDF5"):
        read_pose_table(slp)
    empty = tmp_path / "y.h5"
    with h5py.File(empty, "w") as f:
        f["other"] = [1]
    with pytest.raises(KeypointError, match="not a SLEAP analysis file"):
        read_sleap_analysis(empty)


def test_semvol_2d_joints_csv_is_read_as_semvol26(tmp_path):
    uv = np.random.default_rng(1).uniform(0, 600, (3, 26, 2))
    visible = np.ones((3, 26), bool)
    visible[1, 4] = False
    path = tmp_path / "cam_01.csv"
    write_joints2d_csv(path, np.arange(5, 8), uv, visible)
    table, jset = read_pose_table(path)
    assert jset == "semvol26" and sorted(table) == [5, 6, 7]
    np.testing.assert_allclose(table[6][0, :4, :2], uv[1, :4], atol=1e-4)
    assert np.isnan(table[6][0, 4, :2]).all() and table[6][0, 4, 2] == 0 and table[6][0, 3, 2] == 1.0
