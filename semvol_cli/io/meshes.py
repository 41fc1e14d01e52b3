"""Mesh file formats (CONTRACT §5): OBJ (written here) and PLY (through trimesh) in world metres; the
PC2 point cache of a mesh whose vertices move (every frame's positions of the same vertices in one file).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from semvol_cli.errors import ParameterError, check_shape
from semvol_cli.io.atomic import atomic_file, write_text

__all__ = ["MESH_FORMATS", "OBJ_HEADER", "PointCacheWriter", "obj_text", "read_point_cache", "write_mesh"]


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


#: the PC2 format's first bytes (then int32 version 1, int32 points, float32 start frame,
#: float32 frames between samples, int32 samples; then float32 x, y, z per point per sample, little-endian)
PC2_MAGIC = b"POINTCACHE2\0"
_PC2_HEADER = np.dtype([("magic", "S12"), ("version", "<i4"), ("points", "<i4"), ("start", "<f4"),
                        ("rate", "<f4"), ("samples", "<i4")])


class PointCacheWriter:
    """A PC2 point cache written sample by sample (Blender's Mesh Cache modifier and other DCC tools
    read it onto a mesh of the same vertices in the same order).

    Parameters
    ----------
    path : Path
        The file to write (inside a folder being assembled: it is not renamed on its own).
    points : int
        Vertices per sample.
    samples : int
        Samples :meth:`write` will be given.
    start_frame : float
        The first sample's frame.
    frame_step : float
        Frames between samples.
    """

    def __init__(self, path: Path, *, points: int, samples: int, start_frame: float, frame_step: float) -> None:
        if points < 1 or samples < 1 or not frame_step > 0:
            raise ParameterError(f"point cache of {points} points x {samples} samples every {frame_step} frames: "
                                 "give at least one of each and a step > 0")
        self.path, self.points, self.samples, self.written = Path(path), int(points), int(samples), 0
        header = np.array([(PC2_MAGIC, 1, points, start_frame, frame_step, samples)], dtype=_PC2_HEADER)
        self._file = open(self.path, "wb")  # noqa: SIM115 (closed by close())
        self._file.write(header.tobytes())

    def write(self, vertices: np.ndarray) -> None:
        """Append one sample: ``(points, 3)`` positions, metres."""
        vertices = np.asarray(vertices)
        check_shape("vertices", vertices, (self.points, 3))
        if self.written >= self.samples:
            raise ParameterError(f"{self.path}: {self.samples} samples were announced; this is one more")
        self._file.write(np.ascontiguousarray(vertices, dtype="<f4").tobytes())
        self.written += 1

    def close(self) -> None:
        """Close the file; a :class:`ParameterError` if fewer samples were written than announced."""
        self._file.close()
        if self.written != self.samples:
            raise ParameterError(f"{self.path}: {self.written} of the {self.samples} announced samples written")


def read_point_cache(path: Path) -> tuple[np.ndarray, float, float]:
    """A PC2 file's ``(samples, points, 3)`` float32 positions, its start frame and its frames between samples.

    Raises
    ------
    ParameterError
        If the file is not a PC2 cache or is cut short.
    """
    data = Path(path).read_bytes()
    if len(data) < _PC2_HEADER.itemsize or not data.startswith(PC2_MAGIC):
        raise ParameterError(f"{path} is not a PC2 point cache (it does not start with {PC2_MAGIC!r})")
    h = np.frombuffer(data[:_PC2_HEADER.itemsize], dtype=_PC2_HEADER)[0]
    n, t = int(h["points"]), int(h["samples"])
    body = np.frombuffer(data[_PC2_HEADER.itemsize:], dtype="<f4")
    if body.size != n * t * 3:
        raise ParameterError(f"{path}: {t} samples of {n} points announced, {body.size // 3} points held")
    return body.reshape(t, n, 3), float(h["start"]), float(h["rate"])
