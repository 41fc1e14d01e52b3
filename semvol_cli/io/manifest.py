"""The chunk manifest a store records when it is complete, and the checks against it.

A completed store records in its ``semvol`` block, per array, what is on disk::

    "manifest": {"pvh": {"chunks": 12, "bytes": 80412,
                         "files": {"c/0/0/0/0/0": [6701, "9a1b2c3d"], ...}}, ...}

``files`` maps each chunk file (relative to its array's folder) to its size in bytes and the
CRC-32 of its bytes (8 hex digits). Opening a store checks it cheaply (:func:`check_files`: every
file there, at its size); ``semvol check`` reads every chunk and compares the checksums
(:func:`verify_checksums`). A manifest without ``files`` (semvol before checksums) holds only the
counts: only they can be checked.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["Damage", "array_folders", "check_files", "chunk_files", "has_checksums", "manifest_of",
           "verify_checksums"]

#: bytes read at a time while a chunk file's checksum is computed
_READ = 1 << 22


def array_folders(path: Path) -> Iterator[tuple[str, Path]]:
    """``(name, folder)`` of every array of a store on disk: each folder below it whose ``zarr.json``
    says ``"node_type": "array"`` (a damaged ``zarr.json`` counts as an array's, so that its reader names it)."""
    for meta in sorted(Path(path).rglob("zarr.json")):
        folder = meta.parent
        if folder == Path(path):
            continue
        text = meta.read_text(encoding="utf-8", errors="replace")
        if '"group"' in text and '"array"' not in text:
            continue
        yield folder.relative_to(path).as_posix(), folder


def chunk_files(folder: Path) -> list[Path]:
    """The chunk files of an array folder: every file below it but its metadata, sorted."""
    return sorted(f for f in Path(folder).rglob("*") if f.is_file() and f != Path(folder) / "zarr.json")


def _crc32(path: Path) -> str:
    crc = 0
    with open(path, "rb") as fh:
        while block := fh.read(_READ):
            crc = zlib.crc32(block, crc)
    return f"{crc:08x}"


def manifest_of(path: Path, *, checksums: bool = True) -> dict[str, dict[str, Any]]:
    """Per array of the store at ``path``: its chunk files' count and total size, and with ``checksums`` each
    file's size and CRC-32 (module notes)."""
    out: dict[str, dict[str, Any]] = {}
    for name, folder in array_folders(path):
        files = chunk_files(folder)
        sizes = [f.stat().st_size for f in files]
        entry: dict[str, Any] = {"chunks": len(files), "bytes": int(sum(sizes))}
        if checksums:
            entry["files"] = {f.relative_to(folder).as_posix(): [int(s), _crc32(f)]
                              for f, s in zip(files, sizes, strict=True)}
        out[name] = entry
    return out


def has_checksums(manifest: Any) -> bool:
    """Whether a recorded manifest holds per-chunk checksums (not one of a semvol before them)."""
    return isinstance(manifest, dict) and bool(manifest) and all(
        isinstance(e, dict) and isinstance(e.get("files"), dict) for e in manifest.values())


@dataclass(frozen=True, kw_only=True)
class Damage:
    """The first chunk file of a store that is not as its manifest recorded."""

    array: str
    chunk: str  # relative to the array's folder; "" where only a count is known
    what: str  # "missing", "of N bytes where M were written ...", "changed (CRC-32 ...)"
    missing: int = 0  # chunk files of the array that are gone

    def describe(self) -> str:
        where = f"chunk {self.chunk} of array {self.array!r}" if self.chunk else f"array {self.array!r}"
        return f"{where} is {self.what}"


def check_files(path: Path, manifest: dict[str, Any]) -> Damage | None:
    """The first chunk file missing or of another size than ``manifest`` records (cheap: no file is read);
    for a manifest without ``files``, the first array with fewer chunk files than recorded."""
    for name, want in manifest.items():
        folder = Path(path) / name
        files = want.get("files") if isinstance(want, dict) else None
        if isinstance(files, dict):
            gone = [rel for rel in files if not (folder / rel).is_file()]
            if gone:
                return Damage(array=name, chunk=gone[0], what="missing", missing=len(gone))
            for rel, (size, _) in files.items():
                have = (folder / rel).stat().st_size
                if have != int(size):
                    return Damage(array=name, chunk=rel, what=f"of {have} bytes where {int(size)} were written "
                                                              "(truncated or replaced)")
            continue
        have = len(chunk_files(folder)) if folder.is_dir() else 0
        lost = int(want.get("chunks", 0)) - have
        if lost > 0:
            return Damage(array=name, chunk="", what=f"missing {lost} chunk file(s)", missing=lost)
    return None


def verify_checksums(path: Path, manifest: dict[str, Any]) -> tuple[Damage | None, int]:
    """:func:`check_files`, then the CRC-32 of every chunk file against ``manifest``.

    Returns
    -------
    damage : Damage or None
        The first chunk that is missing, of another size or whose bytes changed.
    verified : int
        Chunk files whose checksum was compared (0 for a manifest without checksums).
    """
    damage = check_files(path, manifest)
    if damage is not None or not has_checksums(manifest):
        return damage, 0
    verified = 0
    for name, want in manifest.items():
        for rel, (_, crc) in want["files"].items():
            found = _crc32(Path(path) / name / rel)
            if found != crc:
                return Damage(array=name, chunk=rel, what=f"changed (CRC-32 {found}, {crc} when written)"), verified
            verified += 1
    return None, verified
