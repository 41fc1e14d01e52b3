"""Atomic outputs: files and folders written under a temporary name, then renamed into place.

The stages write an output (a store, a capture, an evaluation report, a CSV) under a hidden
temporary name beside its target (``.<name>.partial``) and move it into place only once it is
complete, so that an interrupted run never leaves a finished-looking output. This module holds
those steps: :func:`atomic_file` and :func:`write_text` for files, :func:`atomic_dir` (made of
:func:`partial_dir` and :func:`replace_dir`) for folders.

One writer per output: :func:`output_lock` holds ``.<name>.lock`` beside the target (created with
``O_EXCL``, holding the writer's pid) while a folder is written, so that a second run on the same
output stops at once instead of deleting the first one's temporary folder; a lock left by a process
that no longer runs is taken over with a warning.
"""

from __future__ import annotations

import logging
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from semvol_cli.errors import OutputLockedError

__all__ = ["atomic_dir", "atomic_file", "output_lock", "partial_dir", "replace_dir", "write_text"]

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


def _running(pid: int) -> bool:
    """Whether a process of this id exists (one of another user counts)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _take(lock: Path) -> bool:
    """Create ``lock`` holding this process's pid; False if it exists."""
    try:
        fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
    except FileExistsError:
        return False
    with os.fdopen(fd, "w") as f:
        f.write(f"{os.getpid()}\n")
    return True


@contextmanager
def output_lock(dest: Path) -> Iterator[Path]:
    """Hold the lock file ``.<name>.lock`` beside ``dest`` while the block writes ``dest``.

    Raises
    ------
    OutputLockedError
        If a running process holds it ("OUTPUT is being written by pid N").
    """
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    lock = dest.with_name(f".{dest.name}.lock")
    for _ in range(3):
        if _take(lock):
            break
        try:
            text = lock.read_text(encoding="utf-8").strip()
        except FileNotFoundError:  # released meanwhile
            continue
        pid = int(text) if text.isdigit() else None
        if pid is not None and _running(pid) and pid != os.getpid():
            raise OutputLockedError(f"{dest} is being written by pid {pid}; wait for it to finish or choose another "
                                    f"output (if no semvol runs, delete {lock})")
        log.warning("%s: taking over the lock of pid %s, which no longer runs (an interrupted run)", lock,
                    text or "unknown")
        lock.unlink(missing_ok=True)
    else:
        raise OutputLockedError(f"{dest}: cannot take its lock {lock}; delete it if no semvol runs")
    try:
        yield lock
    finally:
        lock.unlink(missing_ok=True)


@contextmanager
def atomic_dir(dest: Path) -> Iterator[Path]:
    """Yield a fresh temporary folder beside ``dest`` (:func:`partial_dir`) to write an output folder
    into; when the block ends it replaces ``dest`` (:func:`replace_dir`), and if the block raises it is
    removed and ``dest`` is left as it was. The output's lock (:func:`output_lock`) is held throughout."""
    with output_lock(dest):
        tmp = partial_dir(dest)
        try:
            yield tmp
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        replace_dir(tmp, dest)
