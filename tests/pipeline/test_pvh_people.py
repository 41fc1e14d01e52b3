"""The PVH of the subject alone (semvol_cli.pipeline.pvh_people, imaging.people_mask): on a rendered
take of two people passing each other, the other person's capsules cleared from the mattes empty
its voxels and keep the subject's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from semvol_cli.errors import ConfigError
from semvol_cli.imaging.mattes import MatteConfig
from semvol_cli.imaging.people_mask import capsule_footprint, others_footprint
from semvol_cli.io.capture import load_capture
from semvol_cli.io.joints_csv import read_joints_csv
from semvol_cli.io.stores import open_store, semvol_attrs
from semvol_cli.joints import JOINT_NAMES
from semvol_cli.pipeline.mattes import write_mattes_store
from semvol_cli.pipeline.pvh import PVHStoreConfig, build_pvh_store
from semvol_cli.pipeline.pvh_people import PeopleExclusion
from semvol_cli.pipeline.synth import write_synth_capture
from semvol_cli.synth.body import BodyModel
from semvol_cli.synth.config import SynthConfig
from semvol_cli.synth.rigs import ring_rig
from semvol_cli.testing import one_line_error, run_cli
from semvol_cli.volume.grid import GridConfig

pytest.importorskip("cv2")

HIPS = JOINT_NAMES.index("Hips")


def test_capsules_cover_the_bones_at_their_width():
    cam = ring_rig(4, radius=4.0, size=(320, 240)).cameras[0]
    rest = BodyModel.default().rest_joints26
    rest = rest - [rest[0, 0], rest[0, 1], 0.0]
    fp = capsule_footprint(cam, rest, radius_m=0.1)
    uv, depth = cam.project(rest)
    x, y = np.rint(uv).astype(int).T
    assert fp[y, x].all()  # every joint
    f = np.mean(np.diag(cam.matrix)[:2])
    row = fp[y[HIPS]]  # across the hips: about the hip bones' span plus two radii
    assert row.sum() > 2 * 0.1 * f / depth[HIPS]
    assert fp.mean() < 0.2
    assert not others_footprint(cam, None, [rest]).any()  # the subject unknown: nothing is cleared
    assert not others_footprint(cam, rest, [rest]).any()  # where the subject may be, nothing is cleared


@pytest.fixture(scope="module")
def take(tmp_path_factory):
    root = tmp_path_factory.mktemp("pvh_people")
    cap = write_synth_capture(SynthConfig(seed=5, rig="ring4", size=(160, 90), start=40, max_frames=6, people=2,
                                          grid_resolution=16), root / "cap").path
    with load_capture(cap) as c:
        write_mattes_store(c, root / "mattes.zarr", config=MatteConfig())
        rig = c.rig
    return root, cap, rig


def _pvh(root: Path, rig, name: str, exclude=None):
    out = root / f"{name}.zarr"
    build_pvh_store(rig, root / "mattes.zarr", out, PVHStoreConfig(
        views=rig.names, grid_config=GridConfig(size_m=2.2, resolution=24), frames=[2, 3], exclude=exclude))
    return open_store(out, stage="pvh")


def _at(g, t: int, point: np.ndarray) -> float:
    voxel = semvol_attrs(g)["voxel_size_m"]
    i, j, k = np.rint((point - g["origin"][t]) / voxel).astype(int)
    return float(g["pvh"][t, 0, k, j, i]) if all(0 <= v < 24 for v in (i, j, k)) else float("nan")


def test_the_other_person_is_carved_out_and_the_subject_kept(take):
    root, cap, rig = take
    subject = read_joints_csv(cap / "joints3d.csv")[1]
    other = read_joints_csv(cap / "joints3d_P2.csv")[1]
    both = _pvh(root, rig, "both")
    alone = _pvh(root, rig, "alone", PeopleExclusion.from_files(cap / "joints3d.csv", [cap / "joints3d_P2.csv"]))
    assert semvol_attrs(alone)["people_mask"]["others"] == [str(cap / "joints3d_P2.csv")]
    for t, f in enumerate((2, 3)):
        spine = np.nanmean(other[f, :5], axis=0)  # the other person's trunk
        assert _at(both, t, spine) > 0.5 and _at(alone, t, spine) < 0.1
        kept = [_at(alone, t, subject[f, j]) for j in range(5)]  # the subject's trunk, as without the mask
        assert max(kept) > 0.9 and np.allclose(kept, [_at(both, t, subject[f, j]) for j in range(5)], atol=0.05)
    assert float(np.asarray(alone["pvh"][:, 0]).sum()) < 0.8 * float(np.asarray(both["pvh"][:, 0]).sum())


def test_an_exclusion_needs_other_people(take):
    _, cap, _ = take
    with pytest.raises(ConfigError, match="--other-joints"):
        PeopleExclusion.from_files(cap / "joints3d.csv", [])
    with pytest.raises(ConfigError, match="subject's own file"):
        PeopleExclusion.from_files(cap / "joints3d.csv", [cap / "joints3d.csv"])


def test_build_pvh_options(take, tmp_path):
    root, cap, _ = take
    r = run_cli("build-pvh", cap, "-m", root / "mattes.zarr", "-o", tmp_path / "p.zarr", "--resolution", "16",
                "--frames", "2:4", "--subject-joints", cap / "joints3d.csv", "--other-joints", cap / "joints3d_P2.csv")
    assert r.exit_code == 0, r.output
    assert semvol_attrs(open_store(tmp_path / "p.zarr", stage="pvh"))["people_mask"]["subject"] == str(
        cap / "joints3d.csv")
    r = run_cli("build-pvh", cap, "-m", root / "mattes.zarr", "-o", tmp_path / "q.zarr",
                "--other-joints", cap / "joints3d_P2.csv")
    assert "--subject-joints FILE" in one_line_error(r) and not (tmp_path / "q.zarr").exists()


def test_mattes_of_the_subject_alone(take, tmp_path):
    root, cap, rig = take
    exclude = PeopleExclusion.from_options(cap / "joints3d.csv", [cap / "joints3d_P2.csv"])
    with load_capture(cap, frames=lambda n: range(2, 4)) as c:
        write_mattes_store(c, tmp_path / "m.zarr", config=MatteConfig(), exclude=exclude)
    g = open_store(tmp_path / "m.zarr", stage="mattes")
    both = open_store(root / "mattes.zarr", stage="mattes")["matte"][2:4]
    alone = np.asarray(g["matte"][:])
    subject = read_joints_csv(cap / "joints3d.csv")[1]
    other = read_joints_csv(cap / "joints3d_P2.csv")[1]
    for t, f in enumerate((2, 3)):
        for v, cam in enumerate(rig):
            clear = others_footprint(cam, subject[f], [other[f]], radius_m=exclude.radius_m)
            assert not alone[t, v][clear].any()
            np.testing.assert_array_equal(alone[t, v][~clear], both[t, v][~clear])
    assert semvol_attrs(g)["people_mask"]["radius_m"] == exclude.radius_m
    assert PeopleExclusion.from_options(None, []) is None
    r = run_cli("infer", cap, "-o", tmp_path / "r.zarr", "--other-joints", cap / "joints3d_P2.csv")
    assert "--subject-joints FILE" in one_line_error(r)
