"""Mesh files: semvol's OBJ writer against trimesh's, and both formats read back."""

from __future__ import annotations

import struct

import numpy as np
import pytest
import trimesh

from semvol_cli.errors import ConfigError, ParameterError, ShapeError
from semvol_cli.io.meshes import OBJ_HEADER, PointCacheWriter, obj_text, read_point_cache, write_mesh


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


def test_a_point_cache_reads_back_with_its_header_as_the_pc2_format_lays_it_out(tmp_path):
    rng = np.random.default_rng(0)
    frames = rng.normal(size=(3, 5, 3)).astype(np.float32)
    w = PointCacheWriter(tmp_path / "a.pc2", points=5, samples=3, start_frame=10.0, frame_step=2.0)
    for f in frames:
        w.write(f)
    w.close()
    data = (tmp_path / "a.pc2").read_bytes()
    # the format's layout: 12-byte magic, version 1, 5 points, start 10.0, step 2.0, 3 samples, then x y z
    assert data[:12] == b"POINTCACHE2\0" and len(data) == 32 + 3 * 5 * 12
    assert struct.unpack("<iiffi", data[12:32]) == (1, 5, 10.0, 2.0, 3)
    assert struct.unpack("<3f", data[32:44]) == tuple(float(x) for x in frames[0, 0])
    back, start, step = read_point_cache(tmp_path / "a.pc2")
    np.testing.assert_array_equal(back, frames)
    assert (start, step) == (10.0, 2.0)


def test_a_point_cache_is_refused_short_wrong_or_overfull(tmp_path):
    w = PointCacheWriter(tmp_path / "b.pc2", points=2, samples=2, start_frame=0.0, frame_step=1.0)
    w.write(np.zeros((2, 3)))
    with pytest.raises(ShapeError):
        w.write(np.zeros((3, 3)))
    with pytest.raises(ParameterError, match="1 of the 2 announced samples"):
        w.close()
    with pytest.raises(ParameterError, match="2 samples of 2 points announced, 2 points held"):
        read_point_cache(tmp_path / "b.pc2")
    (tmp_path / "c.pc2").write_bytes(b"not a cache at all, longer than a header")
    with pytest.raises(ParameterError, match="not a PC2 point cache"):
        read_point_cache(tmp_path / "c.pc2")
    w = PointCacheWriter(tmp_path / "d.pc2", points=1, samples=1, start_frame=0.0, frame_step=1.0)
    w.write(np.zeros((1, 3)))
    with pytest.raises(ParameterError, match="one more"):
        w.write(np.zeros((1, 3)))
    w.close()
    with pytest.raises(ParameterError, match="at least one"):
        PointCacheWriter(tmp_path / "e.pc2", points=0, samples=1, start_frame=0.0, frame_step=1.0)
