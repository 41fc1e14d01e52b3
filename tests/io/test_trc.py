"""TRC marker files (semvol_cli.io.trc): written and read back, and Pose2Sim's own files read."""

from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import KeypointError
from semvol_cli.io.trc import read_trc, write_trc

SHARED = Path(__file__).resolve().parents[2].parent / "shared"
TAKE = (SHARED / "pose2sim-demo" / "S00_Demo_Session" / "S00_P01_MultiParticipants"
        / "S00_P01_T02_Participants1-2" / "pose-3d")


def test_written_markers_read_back(tmp_path):
    rng = np.random.default_rng(0)
    points = rng.normal(0, 1, (5, 3, 3))
    points[2, 1] = np.nan
    write_trc(tmp_path / "m.trc", np.arange(10, 15), points, ["A", "B", "C"], fps=60.0)
    names, frames, back = read_trc(tmp_path / "m.trc")
    assert names == ["A", "B", "C"]
    np.testing.assert_array_equal(frames, np.arange(10, 15))
    np.testing.assert_allclose(back, points, atol=1e-6)  # Z up again (the file is Y up)
    assert np.isnan(back[2, 1]).all()


def test_a_file_that_is_not_a_trc_is_refused(tmp_path):
    (tmp_path / "x.trc").write_text("frame,Hips_x\n0,1\n")
    with pytest.raises(KeypointError, match="not a TRC"):
        read_trc(tmp_path / "x.trc")


@pytest.mark.skipif(not TAKE.is_dir(), reason="shared Pose2Sim demo not available")
def test_pose2sim_files_read():
    names, frames, points = read_trc(next(TAKE.glob("*_P1_0-100.trc")))
    assert len(names) == 21 and names[:2] == ["RHip", "RKnee"] and points.shape == (100, 21, 3)
    np.testing.assert_array_equal(frames, np.arange(100))
    assert np.isfinite(points).all() and 0.0 < np.median(points[..., 2]) < 1.5  # Z up: heights in metres
