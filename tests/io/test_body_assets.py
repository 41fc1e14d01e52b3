"""The body asset reader: packaged copy, source folder, units, axes, faces, regions, weights."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from semvol_cli.io.body import (
    BONE_NAMES,
    PACKAGED_BODY_DIR,
    REGION_NAMES,
    BodyAssetsError,
    load_body_assets,
    save_body_assets,
)

SHARED_BODY = Path(__file__).resolve().parents[2].parent / "shared" / "body"
needs_shared = pytest.mark.skipif(not (SHARED_BODY / "base.obj").is_file(), reason="shared/body is absent")


@pytest.fixture(scope="module")
def assets():
    return load_body_assets()


def test_packaged_counts_and_size(assets):
    assert assets.source == PACKAGED_BODY_DIR
    assert assets.n_body == 13380
    assert assets.vertices.shape == (13380 + 1000, 3)
    assert assets.faces.shape == (2 * 13378, 3)
    assert len(assets.cubes) == 125 and all(len(v) == 8 for v in assets.cubes.values())
    assert assets.bone_names == BONE_NAMES
    total = sum(p.stat().st_size for p in PACKAGED_BODY_DIR.iterdir() if p.is_file())
    assert total < 1.5e6
    assert (PACKAGED_BODY_DIR / "README.md").read_text().count("CC0") >= 2


def test_metres_z_up_facing_minus_y(assets):
    body = assets.vertices[: assets.n_body]
    # first OBJ vertex "v -0.3492 7.3299 1.4076" (decimetres, Y up) -> (x, -z, y) / 10
    np.testing.assert_allclose(body[0], [-0.03492, -0.14076, 0.73299], atol=1e-12)
    height = np.ptp(body[:, 2])
    assert 1.6 < height < 1.7  # 1.666 m
    cube = {k: assets.vertices[v].mean(axis=0) for k, v in assets.cubes.items()}
    assert cube["joint-head-2"][2] > cube["joint-neck"][2] > cube["joint-pelvis"][2] > cube["joint-l-knee"][2]
    assert cube["joint-l-upper-leg"][0] > 0 > cube["joint-r-upper-leg"][0]  # x = figure's left
    assert cube["joint-l-toe-3-2"][1] < cube["joint-l-ankle"][1] - 0.1  # toes point to -Y


def test_faces_body_only_and_outward(assets):
    f = assets.faces
    assert f.min() == 0 and f.max() == assets.n_body - 1
    assert np.array_equal(np.unique(f), np.arange(assets.n_body))
    v = assets.vertices
    signed = np.einsum("ij,ij->i", v[f[:, 0]], np.cross(v[f[:, 1]], v[f[:, 2]])).sum() / 6
    assert 0.04 < signed < 0.09  # an adult body is ~60 litres; negative would mean inward faces


def test_regions_are_anatomical(assets):
    reg = assets.regions
    assert reg.shape == (assets.n_body,)
    assert set(np.unique(reg)) == set(range(len(REGION_NAMES)))
    z = assets.vertices[: assets.n_body, 2]
    mean_z = {name: z[reg == i].mean() for i, name in enumerate(REGION_NAMES)}
    order = ["head", "neck", "torso", "pelvis", "thigh", "shin", "foot"]
    assert all(mean_z[a] > mean_z[b] for a, b in zip(order, order[1:], strict=False))
    assert mean_z["upper_arm"] > mean_z["forearm"] > mean_z["hand"]


def test_weights(assets):
    w = assets.dense_weights()
    assert w.shape == (len(assets.vertices), 31)
    np.testing.assert_allclose(w.sum(axis=1), 1.0, atol=1e-3)
    cubes = np.concatenate(list(assets.cubes.values()))
    assert np.all((w[cubes] > 0).sum(axis=1) == 1)
    assert (w[: assets.n_body] > 0).sum(axis=1).max() == 7


def test_bone_specs(assets):
    knee = assets.bones[BONE_NAMES.index("LeftLeg")].head
    assert knee.cube == "joint-l-knee"
    np.testing.assert_array_equal(knee.vertex_indices, assets.cubes["joint-l-knee"])
    neck_tail = assets.bones[BONE_NAMES.index("Neck")].tail
    assert neck_tail.cube is None and list(assets.base_index[neck_tail.vertex_indices]) == [246, 8263]
    assert assets.bones[0].parent is None and assets.bones[1].parent == "Hips"
    parents = [BONE_NAMES.index(b.parent) if b.parent else -1 for b in assets.bones]
    assert all(p < i for i, p in enumerate(parents))


@needs_shared
def test_packaged_equals_source(assets):
    src = load_body_assets(SHARED_BODY)
    for field in ("vertices", "base_index", "faces", "regions", "weight_vertex", "weight_bone", "weight_value"):
        np.testing.assert_array_equal(getattr(src, field), getattr(assets, field), err_msg=field)
    assert src.cubes.keys() == assets.cubes.keys()
    rig = json.loads((SHARED_BODY / "rig.cmu_mb.json").read_text())
    for b in src.bones:
        assert b.roll == rig[b.name]["roll"]


def test_save_round_trip(assets, tmp_path):
    save_body_assets(assets, tmp_path, rig_source=PACKAGED_BODY_DIR / "rig.cmu_mb.json")
    again = load_body_assets(tmp_path)
    np.testing.assert_array_equal(again.vertices, assets.vertices)
    np.testing.assert_array_equal(again.faces, assets.faces)
    np.testing.assert_array_equal(again.weight_value, assets.weight_value)


def test_errors(tmp_path):
    with pytest.raises(BodyAssetsError, match="no body.npz or base.obj"):
        load_body_assets(tmp_path)
    shutil.copy(PACKAGED_BODY_DIR / "body.npz", tmp_path / "body.npz")
    (tmp_path / "rig.cmu_mb.json").write_text('{"Hips": {}}')
    with pytest.raises(BodyAssetsError, match="31 cmu_mb bones"):
        load_body_assets(tmp_path)
    (tmp_path / "body.npz").write_bytes(b"not a zip")
    with pytest.raises(BodyAssetsError, match="unreadable"):
        load_body_assets(tmp_path)
