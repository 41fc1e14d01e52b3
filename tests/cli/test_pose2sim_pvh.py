"""Real data: the Pose2Sim demo (4 portrait cameras, Qualisys calibration, mp4) through
``inspect`` -> ``mattes`` -> ``build-pvh`` -> ``export-mesh``, checked against Pose2Sim's own
triangulated markers of the same take."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from semvol_cli.cli import app
from semvol_cli.io.stores import open_store

SHARED = Path(__file__).resolve().parents[2].parent / "shared" / "pose2sim-demo"
DEMO = SHARED / "Demo_SinglePerson"
TRC = (SHARED / "S00_Demo_Session" / "S00_P00_SingleParticipant" / "S00_P00_T01_BalancingTrial" / "pose-3d"
       / "S00_P00_T01_BalancingTrial_0-100.trc")

pytestmark = pytest.mark.skipif(not DEMO.is_dir() or not TRC.exists(), reason="shared Pose2Sim demo not available")

runner = CliRunner()


def read_trc(path: Path) -> np.ndarray:
    """(frames, markers, 3) in the calibration's Z-up world (the TRC is OpenSim Y-up)."""
    rows = [ln.split("\t") for ln in path.read_text().splitlines()[5:] if ln.strip()]
    data = np.array([[float(v) for v in r[2:]] for r in rows]).reshape(len(rows), -1, 3)
    # Pose2Sim writes (X, Y, Z)_world as TRC (Y, Z, X)
    return data[:, :, [2, 0, 1]]


@pytest.fixture(scope="module")
def pvh(pose2sim_mattes, tmp_path_factory):
    out = tmp_path_factory.mktemp("p2s")  # the mattes of frames 0:100:33, shared with test_pose2sim_semantic.py
    r = runner.invoke(app, ["build-pvh", str(DEMO), "--mattes", str(pose2sim_mattes), "--cams", "4",
                            "-o", str(out / "pvh.zarr")])
    assert r.exit_code == 0, r.output
    return out


def test_inspect_finds_the_qualisys_calibration():
    r = runner.invoke(app, ["inspect", str(DEMO)])
    assert r.exit_code == 0, r.output
    assert "Calib.qca.txt" in " ".join(r.output.split())
    for cam in ("cam01", "cam02", "cam03", "cam04"):
        assert cam in r.output


def test_four_view_pvh_is_centred_on_the_performer(pvh):

    g = open_store(pvh / "pvh.zarr", stage="pvh", arrays=("pvh",))
    block = g.attrs["semvol"]
    assert sorted(block["cameras"]) == ["cam01", "cam02", "cam03", "cam04"]
    assert g["present"][:].all()
    markers = read_trc(TRC)
    size = block["grid_size_m"]
    inside = []
    for t, f in enumerate(g["frame_index"][:]):
        o = g["origin"][t]
        centre = o + (size - block["voxel_size_m"]) / 2
        m = markers[f]
        # every marker of Pose2Sim's triangulation lies inside this frame's cube ...
        assert ((m > o) & (m < o + size)).all()
        # ... and the cube is centred on the performer (hips' midpoint), horizontally within 25 cm
        hips = m[[0, 6]].mean(axis=0)
        assert np.linalg.norm(centre[:2] - hips[:2]) < 0.25
        # the hull holds Pose2Sim's markers (within one voxel): the head always; the rest where
        # the mattes are good (no clean plate exists for this take: the estimated one keeps
        # parts of the nearly static performer, which then go missing from the hull)
        vol = g["pvh"][t, 0]
        for p in m:
            i, j, k = np.round((p - o) / block["voxel_size_m"]).astype(int)
            inside.append(vol[max(k - 1, 0):k + 2, max(j - 1, 0):j + 2, max(i - 1, 0):i + 2].max() > 0.5)
        assert inside[-21 + 13]  # Head
    assert np.mean(inside) > 0.6


def test_mesh_of_the_real_capture(pvh):
    import trimesh

    r = runner.invoke(app, ["export-mesh", str(pvh / "pvh.zarr"), "-o", str(pvh / "meshes"), "--format", "ply"])
    assert r.exit_code == 0, r.output
    files = sorted((pvh / "meshes").glob("*.ply"))
    assert len(files) == 4
    mesh = trimesh.load(files[0], force="mesh")
    height = mesh.bounds[1][2] - mesh.bounds[0][2]
    assert 1.2 < height < 2.2  # a standing adult, in metres, Z up
