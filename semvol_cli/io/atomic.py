"""Atomic outputs: files and folders written under a temporary name, then renamed into place.

The stages write an output (a store, a capture, an evaluation report, a CSV) under a hidden
temporary name beside its target (``.<name>.partial``) and move it into place only once it is
complete, so that an interrupted run never leaves a finished-looking output. This module holds
those steps: :func:`atomic_file` and :func:`write_text` for files, :func:`atomic_dir` (made of
:func:`partial_dir` and :func:`replace_dir`) for folders.
"""

from __future__ import annotations

import logging
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

__all__ = ["atomic_dir", "atomic_file", "partial_dir", "replace_dir", "write_text"]

log = logging.getLogger(__name__)


@contextmanager
def atomic_file(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` to write the file to; rename it to ``path`` when the
    block ends, or remove it if the block raises. Missing parent folders are created.

    Examples
    --------
    >>> with atomic_file(out) as tmp:  # doctest: +SKIP
    ...     tmp.write_bytes(data)
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_text(path: Path, text: str) -> None:
    """Write a UTF-8 text file atomically (:func:`atomic_file`)."""
    with atomic_file(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def partial_dir(dest: Path) -> Path:
    """A fresh, empty ``.<name>.partial`` folder beside ``dest`` to write an output into.

    A stale one left by an interrupted run is removed first (and logged); finish with
    :func:`replace_dir`, or delete the folder on failure.
    """
    dest = Path(dest)
    tmp = dest.with_name(f".{dest.name}.partial")
    if tmp.exists():
        log.warning("removing %s left by an interrupted run", tmp)
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    return tmp


def replace_dir(tmp: Path, dest: Path) -> None:
    """Move the finished folder ``tmp`` to ``dest``, replacing whatever is at ``dest``.

    An existing ``dest`` is first renamed to ``.<name>.old`` beside it (a stale one from an
    interrupted run is removed), then ``tmp`` is renamed to ``dest`` and the old folder is
    deleted. Both renames are ``os.replace`` on the same file system, so ``dest`` never holds a
    half-written output; only between the two renames does it briefly not exist.

    Parameters
    ----------
    tmp : Path
        The complete output, on the same file system as ``dest`` (normally beside it).
    dest : Path
        Final location.
    """
    tmp, dest = Path(tmp), Path(dest)
    if dest.exists():
        old = dest.with_name(f".{dest.name}.old")
        shutil.rmtree(old, ignore_errors=True)
        os.replace(dest, old)
        os.replace(tmp, dest)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, dest)


@contextmanager
def atomic_dir(dest: Path) -> Iterator[Path]:
    """Yield a fresh temporary folder beside ``dest`` (:func:`partial_dir`) to write an output folder
    into; when the block ends it replaces ``dest`` (:func:`replace_dir`), and if the block raises it is
    removed and ``dest`` is left as it was."""
    tmp = partial_dir(dest)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    replace_dir(tmp, dest)
