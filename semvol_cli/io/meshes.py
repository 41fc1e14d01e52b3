"""Mesh file formats (CONTRACT §5): OBJ and PLY in world metres, through trimesh."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from semvol_cli.errors import ParameterError
from semvol_cli.io.atomic import atomic_file

__all__ = ["MESH_FORMATS", "write_mesh"]


def _export(file_type: str) -> Callable[[object, Path], None]:
    def write(mesh, path: Path) -> None:
        with atomic_file(path) as tmp:
            mesh.export(str(tmp), file_type=file_type)

    return write


#: mesh writers by format name; each writes atomically (temporary name, then rename)
MESH_FORMATS: dict[str, Callable[[object, Path], None]] = {
    "obj": _export("obj"),
    "ply": _export("ply"),
}


def write_mesh(mesh, path: Path, *, format: str) -> None:
    """Write a trimesh mesh to ``path`` in ``format`` (``obj`` or ``ply``)."""
    try:
        writer = MESH_FORMATS[format.lower()]
    except KeyError:
        raise ParameterError(f"unknown mesh format {format!r}; supported: {', '.join(MESH_FORMATS)}") from None
    writer(mesh, Path(path))
