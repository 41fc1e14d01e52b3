"""Mesh file formats (CONTRACT §5): OBJ (written here) and PLY (through trimesh) in world metres."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from semvol_cli.errors import ParameterError, check_shape
from semvol_cli.io.atomic import atomic_file, write_text

__all__ = ["MESH_FORMATS", "OBJ_HEADER", "obj_text", "write_mesh"]


def _export(file_type: str) -> Callable[[object, Path], None]:
    def write(mesh, path: Path) -> None:
        with atomic_file(path) as tmp:
            mesh.export(str(tmp), file_type=file_type)

    return write


#: the first line of the OBJ files semvol writes
OBJ_HEADER = "# semvol mesh: world metres (CONTRACT 5)"


def obj_text(vertices: np.ndarray, faces: np.ndarray) -> str:
    """A Wavefront OBJ of a triangle mesh: ``v x y z`` lines of 8 decimals, then ``f i j k`` lines
    counted from 1, as trimesh writes a mesh without normals, colours or texture (one ``%``
    formatting of all the numbers instead of trimesh's ``str.format``: 5 x faster).

    Parameters
    ----------
    vertices : (V, 3) float ndarray
        Metres.
    faces : (F, 3) int ndarray
        Vertex indices counted from 0.

    Returns
    -------
    str
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    check_shape("vertices", vertices, (None, 3))
    check_shape("faces", faces, (None, 3))
    v = ("v %.8f %.8f %.8f\n" * len(vertices)) % tuple(vertices.ravel().tolist())
    f = ("f %d %d %d\n" * len(faces)) % tuple((faces + 1).ravel().tolist())
    return f"{OBJ_HEADER}\n{v}{f}\n"


def _write_obj(mesh, path: Path) -> None:
    write_text(path, obj_text(mesh.vertices, mesh.faces))


#: mesh writers by format name; each writes atomically (temporary name, then rename)
MESH_FORMATS: dict[str, Callable[[object, Path], None]] = {
    "obj": _write_obj,
    "ply": _export("ply"),
}


def write_mesh(mesh, path: Path, *, format: str) -> None:
    """Write a trimesh mesh to ``path`` in ``format`` (``obj`` or ``ply``)."""
    try:
        writer = MESH_FORMATS[format.lower()]
    except KeyError:
        raise ParameterError(f"unknown mesh format {format!r}; supported: {', '.join(MESH_FORMATS)}") from None
    writer(mesh, Path(path))
