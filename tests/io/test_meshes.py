"""Mesh files: semvol's OBJ writer against trimesh's, and both formats read back."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from semvol_cli.errors import ConfigError, ShapeError
from semvol_cli.io.meshes import OBJ_HEADER, obj_text, write_mesh


@pytest.fixture()
def ball() -> trimesh.Trimesh:
    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.3)
    mesh.apply_translation([1.25, -2.5, 0.875])
    return mesh


def test_the_obj_text_is_trimeshs_but_for_the_header(ball):
    ours = obj_text(ball.vertices, ball.faces).split("\n")
    theirs = trimesh.exchange.obj.export_obj(ball, include_normals=False).split("\n")
    assert ours[0] == OBJ_HEADER and theirs[0].startswith("#")
    assert ours[1:] == theirs[1:]
    assert ours[1].startswith("v ") and ours[-3].startswith("f ") and ours[-2:] == ["", ""]


@pytest.mark.parametrize("fmt", ["obj", "ply"])
def test_a_written_mesh_reads_back(ball, tmp_path, fmt):
    path = tmp_path / f"m.{fmt}"
    write_mesh(ball, path, format=fmt.upper())
    back = trimesh.load(path, force="mesh", process=False)
    np.testing.assert_allclose(back.vertices, ball.vertices, atol=1e-8)
    assert np.array_equal(back.faces, ball.faces)
    assert list(tmp_path.iterdir()) == [path]  # no partial file left


def test_bad_meshes_and_formats(ball, tmp_path):
    with pytest.raises(ShapeError):
        obj_text(ball.vertices[:, :2], ball.faces)
    with pytest.raises(ConfigError):
        write_mesh(ball, tmp_path / "m.stl", format="stl")
