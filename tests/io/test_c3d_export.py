"""C3D export read back with the c3d library (semvol_cli.io.c3d_export)."""

import warnings

import c3d
import numpy as np

from semvol_cli.io.c3d_export import write_c3d


def test_c3d_round_trip_with_the_library(tmp_path):
    pts = np.random.default_rng(0).uniform(-2, 2, (5, 3, 3))
    pts[2, 1] = np.nan
    path = tmp_path / "m.c3d"
    write_c3d(path, pts, ["RHip", "RKnee", "RAnkle"], fps=60.0, first_frame=10)
    with open(path, "rb") as handle, warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "No analog data found in file."
        reader = c3d.Reader(handle)
        labels = [s.strip() for s in reader.point_labels]
        assert labels == ["RHip", "RKnee", "RAnkle"] and reader.point_rate == 60.0
        assert reader.first_frame == 11
        frames = list(reader.read_frames())
    got = np.stack([p[:, :3] for _, p, _ in frames]) / 1000.0
    residual = np.stack([p[:, 3] for _, p, _ in frames])
    known = np.isfinite(pts).all(-1)
    np.testing.assert_allclose(got[known], pts[known], atol=1e-6)
    assert residual[2, 1] < 0 and (residual[known] >= 0).all()
