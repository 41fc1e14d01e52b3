"""Joints CSV round trips and bad files."""

from __future__ import annotations

import numpy as np
import pytest

from semvol_cli.errors import CaptureError
from semvol_cli.io.joints_csv import joints_header, read_joints_csv, write_joints_csv


def test_header_is_the_contract():
    h = joints_header()
    assert h[:4] == ["frame", "Hips_x", "Hips_y", "Hips_z"]
    assert h[-3:] == ["RightHandEnd_x", "RightHandEnd_y", "RightHandEnd_z"]
    assert len(h) == 1 + 78


def test_round_trip_with_missing_joints(tmp_path):
    rng = np.random.default_rng(0)
    j = rng.normal(size=(5, 26, 3))
    j[2, 7] = np.nan
    p = tmp_path / "joints.csv"
    write_joints_csv(p, np.arange(10, 15), j)
    frames, back = read_joints_csv(p)
    assert list(frames) == list(range(10, 15))
    np.testing.assert_allclose(back, j, atol=1e-6)
    assert np.isnan(back[2, 7]).all()
    line = p.read_text().splitlines()[3]
    assert ",,," in line  # empty fields for the missing joint


def test_bad_files(tmp_path):
    p = tmp_path / "j.csv"
    p.write_text("frame,a,b\n0,1,2\n")
    with pytest.raises(CaptureError, match="header"):
        read_joints_csv(p)
    p.write_text(",".join(joints_header()) + "\n0,1,2\n")
    with pytest.raises(CaptureError, match=":2:"):
        read_joints_csv(p)
    with pytest.raises(CaptureError, match="cannot read"):
        read_joints_csv(tmp_path / "missing.csv")
