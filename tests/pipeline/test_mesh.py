"""``export-mesh`` on a result store: the capsule body around its joints (the default) and the volume."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from semvol_cli.errors import StoreError
from semvol_cli.io.capture import load_capture
from semvol_cli.pipeline.infer import DEFAULT_MODEL
from semvol_cli.pipeline.mesh import export_meshes
from semvol_cli.synth.body import BodyModel
from semvol_cli.testing import edited_store, one_line_error
from semvol_cli.testing import run_cli as run

EXAMPLE = Path(__file__).resolve().parents[2] / "semvol_cli" / "data" / "example_capture"


@pytest.fixture(scope="module")
def stores(tmp_path_factory) -> dict[str, Path]:
    """A 2-frame PVH store of the bundled example and its result, whose joints are replaced by the
    body model's rest skeleton moved to (1, 2, 0): a body of known shape."""
    from semvol_cli.pipeline.infer import build_capture_pvh, load_trained

    if not DEFAULT_MODEL.is_file():
        pytest.skip("no packaged default model")
    root = tmp_path_factory.mktemp("mesh")
    with load_capture(EXAMPLE, frames=slice(0, 2)) as cap:
        pvh = build_capture_pvh(cap, ["cam_01", "cam_02"], root, loaded=load_trained(None))
    r = run("infer", pvh, "-o", root / "result.zarr")
    assert r.exit_code == 0, r.output
    shutil.copytree(root / "result.zarr", root / "known.zarr")
    rest = BodyModel.default().rest_joints26
    with edited_store(root / "known.zarr") as g:
        g["joints"][:] = np.stack([rest + np.array([1.0, 2.0, 0.0])] * g["joints"].shape[0])
    return {"pvh": pvh, "result": root / "result.zarr", "known": root / "known.zarr"}


def test_a_result_is_meshed_as_one_watertight_body_of_its_skeletons_size(stores, tmp_path):
    body = BodyModel.default()
    r = run("export-mesh", stores["known"], "-o", tmp_path / "m", "--format", "ply")
    assert r.exit_code == 0, r.output
    meta = json.loads((tmp_path / "m" / "export-mesh.json").read_text())
    assert meta["shape"] == "body" and meta["body"]["size_scale"] == pytest.approx(1.0)
    files = sorted((tmp_path / "m").glob("*.ply"))
    assert len(files) == 2
    mesh = trimesh.load(files[0], force="mesh")
    assert mesh.is_watertight and len(mesh.split(only_watertight=False)) == 1
    # the count of the export before its fast path (docs/performance.md, "Fast path, fifth step")
    assert (len(mesh.vertices), len(mesh.faces)) == (6370, 12736)
    true = body.vertices + np.array([1.0, 2.0, 0.0])
    np.testing.assert_allclose(mesh.bounds[:, 2], [true[:, 2].min(), true[:, 2].max()], atol=0.03)
    gap = cKDTree(mesh.sample(4000, seed=1)).query(true[::10])[0]
    assert np.median(gap) < 0.04  # the true body's surface lies on the mesh's, to a few cm


def test_the_volume_is_still_meshed_on_request_and_body_needs_a_result(stores, tmp_path):
    r = run("export-mesh", stores["result"], "-o", tmp_path / "v", "--shape", "volume", "--level", "0.05")
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "v" / "export-mesh.json").read_text())["shape"] == "volume"
    msg = one_line_error(run("export-mesh", stores["pvh"], "-o", tmp_path / "b", "--shape", "body"))
    assert "needs a result store" in msg and not (tmp_path / "b").exists()
    with pytest.raises(StoreError, match="needs a result store"):  # the library's kind: the store is the wrong one
        export_meshes(stores["pvh"], tmp_path / "b", shape="body")
    with pytest.raises(StoreError, match="has no channel 'nose'; its channels are occupancy"):
        export_meshes(stores["pvh"], tmp_path / "c", shape="volume", channel="nose")
    msg = one_line_error(run("export-mesh", stores["result"], "-o", tmp_path / "c", "--shape", "capsules"))
    assert "--shape 'capsules'" in msg
    msg = one_line_error(run("export-mesh", stores["result"], "-o", tmp_path / "d", "--body-voxel", "0.5"))
    assert "voxel" in msg


def test_skinned_is_the_body_models_own_surface_where_the_joints_are_its_rest_skeleton(stores, tmp_path):
    """The known store's joints are the body model's rest skeleton moved by (1, 2, 0): the skinned mesh is
    the body model's mesh moved there, vertex for vertex, in both formats; options of the other shapes refused."""
    body = BodyModel.default()
    true = body.vertices + np.array([1.0, 2.0, 0.0])
    for fmt in ("obj", "ply"):
        r = run("export-mesh", stores["known"], "-o", tmp_path / fmt, "--shape", "skinned", "--format", fmt)
        assert r.exit_code == 0, r.output
        meta = json.loads((tmp_path / fmt / "export-mesh.json").read_text())
        assert meta["shape"] == "skinned" and meta["body"]["size_scale"] == pytest.approx(1.0)
        files = sorted((tmp_path / fmt).glob(f"*.{fmt}"))
        assert len(files) == 2
        mesh = trimesh.load(files[1], force="mesh", process=False)
        assert mesh.is_watertight and len(mesh.faces) == len(body.faces)
        np.testing.assert_allclose(mesh.vertices, true, atol=1e-6)
    msg = one_line_error(run("export-mesh", stores["known"], "-o", tmp_path / "s", "--shape", "skinned",
                             "--smooth", "3"))
    assert "--shape skinned" in msg and "--smooth" in msg and not (tmp_path / "s").exists()
    msg = one_line_error(run("export-mesh", stores["pvh"], "-o", tmp_path / "p", "--shape", "skinned"))
    assert "needs a result store" in msg


def test_the_point_cache_holds_every_frames_skinned_vertices_in_the_meshes_order(stores, tmp_path):
    from semvol_cli.io.meshes import read_point_cache

    r = run("export-mesh", stores["result"], "-o", tmp_path / "pc", "--shape", "skinned", "--point-cache")
    assert r.exit_code == 0, r.output
    cache, start, step = read_point_cache(tmp_path / "pc" / "meshes.pc2")
    meta = json.loads((tmp_path / "pc" / "export-mesh.json").read_text())
    assert meta["body"]["point_cache"] == "meshes.pc2" and (start, step) == (0.0, 1.0)
    files = sorted((tmp_path / "pc").glob("*.obj"))
    assert cache.shape == (len(files), BodyModel.default().n_body, 3) == (2, 13380, 3)
    for t, f in enumerate(files):
        np.testing.assert_allclose(trimesh.load(f, force="mesh", process=False).vertices, cache[t], atol=1e-6)
    msg = one_line_error(run("export-mesh", stores["result"], "-o", tmp_path / "x", "--point-cache"))
    assert "--point-cache needs --shape skinned" in msg and not (tmp_path / "x").exists()


def test_the_body_shapes_take_the_joints_asked_for(stores, tmp_path):
    """``--joints refined``: the known store's refined joints are its rest skeleton moved by (-1, 0, 0.5)
    (its final joints by (1, 2, 0)): the skinned mesh follows the refined ones; refused for the volume."""
    body = BodyModel.default()
    shutil.copytree(stores["known"], tmp_path / "two.zarr")
    with edited_store(tmp_path / "two.zarr") as g:
        g["joints_refined"][:] = np.stack([body.rest_joints26 + np.array([-1.0, 0.0, 0.5])] * g["joints"].shape[0])
    r = run("export-mesh", tmp_path / "two.zarr", "-o", tmp_path / "r", "--shape", "skinned", "--joints", "refined")
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "r" / "export-mesh.json").read_text())["body"]["joints"] == "refined"
    mesh = trimesh.load(sorted((tmp_path / "r").glob("*.obj"))[0], force="mesh", process=False)
    np.testing.assert_allclose(mesh.vertices, body.vertices + np.array([-1.0, 0.0, 0.5]), atol=1e-6)
    r = run("export-mesh", tmp_path / "two.zarr", "-o", tmp_path / "b", "--joints", "refined")  # capsules
    assert r.exit_code == 0, r.output
    capsules = trimesh.load(sorted((tmp_path / "b").glob("*.obj"))[0], force="mesh")
    assert abs(capsules.bounds[:, 0].mean() - (body.vertices[:, 0].mean() - 1.0)) < 0.1
    msg = one_line_error(run("export-mesh", tmp_path / "two.zarr", "-o", tmp_path / "v", "--shape", "volume",
                             "--joints", "refined"))
    assert "--joints refined" in msg and "--shape body or skinned" in msg
    msg = one_line_error(run("export-mesh", tmp_path / "two.zarr", "-o", tmp_path / "w", "--joints", "best"))
    assert "--joints 'best'" in msg
