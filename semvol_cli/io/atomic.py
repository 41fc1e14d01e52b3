"""Atomic outputs: files and folders written under a temporary name, then renamed into place.

The stages write an output (a store, a capture, an evaluation report, a CSV) under a hidden
temporary name beside its target (``.<name>.partial``) and move it into place only once it is
complete, so that an interrupted run never leaves a finished-looking output. This module holds
those steps: :func:`atomic_file` and :func:`write_text` for files, :func:`atomic_dir` (made of
:func:`partial_dir` and :func:`replace_dir`) for folders.

One writer per output: :func:`output_lock` holds ``.<name>.lock`` beside the target (an exclusive
``flock``, the file holding the writer's pid) while a folder is written, so that a second run on the
same output stops at once instead of deleting the first one's temporary folder; the lock of a process
that died (the kernel drops its ``flock``) is taken over with a warning. The lock is re-entrant within
a process (a stage that holds it for a whole run may call a writer that takes it again).

Work folders: :func:`work_dir` makes ``.<name>.work-<pid>-<random>`` beside an output for a run's
intermediate files (``infer`` from a capture: its mattes, labels and PVH), removed when the run ends;
one left by a run that was killed (kill -9, a power cut) is removed by the next run on that output
once its pid no longer runs (:func:`remove_stale_work`), never one of a live run.
"""

from __future__ import annotations

import fcntl
import logging
import os
import re
import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from semvol_cli.errors import OutputLockedError

__all__ = ["STOP_CLEANUP_S", "atomic_dir", "atomic_file", "output_lock", "partial_dir", "pid_alive",
           "remove_stale_work", "remove_tree", "replace_dir", "work_dir", "write_text"]

log = logging.getLogger(__name__)

#: lock files this process holds (resolved path -> how many blocks hold it), for re-entry
_HELD: dict[Path, int] = {}
#: seconds a run stopped by SIGINT/SIGTERM spends removing its temporary folder before it exits; what is left
#: (its metadata removed first, so never a store; under its temporary name) the next run on the output removes
STOP_CLEANUP_S = 0.2


def remove_tree(path: Path, *, stopped: bool = False) -> bool:
    """Remove a temporary folder; returns whether all of it went.

    ``stopped`` (the run was interrupted): the ``zarr.json`` of the store it is, or of the stores it holds, first
    (what is left is no store), then as many files as :data:`STOP_CLEANUP_S` allows, so that a stop signal ends
    the process within a second even for a folder of many chunk files.
    """
    path = Path(path)
    if not stopped:
        shutil.rmtree(path, ignore_errors=True)
        return not path.exists()
    deadline = time.monotonic() + STOP_CLEANUP_S
    for meta in (path / "zarr.json", *path.glob("*/zarr.json")):
        meta.unlink(missing_ok=True)
    for root, dirs, files in os.walk(path, topdown=False):
        for name in files:
            Path(root, name).unlink(missing_ok=True)
            if time.monotonic() > deadline:
                log.debug("left the rest of %s for the next run on its output to remove", path)
                return False
        for name in dirs:
            try:
                os.rmdir(Path(root, name))
            except OSError:
                pass
    shutil.rmtree(path, ignore_errors=True)
    return not path.exists()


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


@contextmanager
def _signals_held() -> Iterator[None]:
    """SIGINT and SIGTERM held back while the block runs (in the main thread), delivered when it ends: a stop
    signal between the two renames of :func:`replace_dir` would leave neither the old output nor the new."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    stops = {signal.SIGINT, signal.SIGTERM}
    before = signal.pthread_sigmask(signal.SIG_BLOCK, stops)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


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
        with _signals_held():
            os.replace(dest, old)
            os.replace(tmp, dest)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, dest)


def _holder(lock: Path) -> str:
    """The pid a lock file records ("" while its writer has not recorded it, or when it is gone)."""
    try:
        return lock.read_text(encoding="utf-8").strip()
    except OSError:
        return ""


def _take(lock: Path) -> int | None:
    """An open descriptor of ``lock`` holding an exclusive ``flock`` on it, None if another process holds it.

    The kernel drops the ``flock`` of a process that dies (kill -9 included), so a lock of a dead
    run is free even though its file is left; a file unlinked by its releasing holder between our
    open and our ``flock`` is detected (another inode at the path) and opened again.
    """
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return None
        try:
            same = os.stat(lock).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)


@contextmanager
def output_lock(dest: Path) -> Iterator[Path]:
    """Hold the lock file ``.<name>.lock`` beside ``dest`` while the block writes ``dest``.

    The lock is an exclusive ``flock`` on that file, which records the writer's pid for messages; the
    lock of a run that died (its file left, holding a pid that no longer runs) is taken over with a
    warning.

    Raises
    ------
    OutputLockedError
        If a running process holds it ("OUTPUT is being written by pid N").
    """
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    lock = dest.with_name(f".{dest.name}.lock")
    key = lock.resolve()
    if _HELD.get(key):  # this process holds it already (an outer block of the same run)
        _HELD[key] += 1
        try:
            yield lock
        finally:
            _HELD[key] -= 1
        return
    fd = _take(lock)
    if fd is None:
        text = _holder(lock)
        who = f"pid {text}" if text.isdigit() else "another process (its pid not yet recorded)"
        raise OutputLockedError(f"{dest} is being written by {who}; wait for it to finish or choose another "
                                f"output (if no semvol runs, delete {lock})")
    try:
        text = os.pread(fd, 64, 0).decode("utf-8", "replace").strip()
        if text and text != str(os.getpid()):
            log.warning("%s: taking over the lock of pid %s, which no longer runs (an interrupted run)", lock, text)
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        _HELD[key] = 1
        remove_stale_work(dest)
        yield lock
    finally:
        _HELD.pop(key, None)
        lock.unlink(missing_ok=True)  # while still held: a waiting process then sees another inode
        os.close(fd)


def pid_alive(pid: int) -> bool:
    """Whether a process ``pid`` runs (one of another user counts as running)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _work_pattern(dest: Path) -> re.Pattern[str]:
    return re.compile(rf"^\.{re.escape(dest.name)}\.work-(\d+)-[A-Za-z0-9_]+$")


def remove_stale_work(dest: Path) -> list[Path]:
    """Remove the work folders (:func:`work_dir`) beside ``dest`` whose run no longer runs; returns them.

    A folder whose pid is alive (this run's, another live run's, or a reused pid) is left alone.
    """
    dest = Path(dest)
    pattern, removed = _work_pattern(dest), []
    if not dest.parent.is_dir():
        return removed
    for entry in dest.parent.iterdir():
        found = pattern.match(entry.name)
        if found and entry.is_dir() and not entry.is_symlink() and not pid_alive(int(found.group(1))):
            log.warning("removing %s left by pid %s, which no longer runs (an interrupted run)", entry,
                        found.group(1))
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
    return removed


@contextmanager
def work_dir(dest: Path) -> Iterator[Path]:
    """A fresh folder ``.<name>.work-<pid>-<random>`` beside ``dest`` for a run's intermediate files, removed
    when the block ends (also when it raises); stale ones of dead runs are removed first
    (:func:`remove_stale_work`)."""
    dest = Path(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_work(dest)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.work-{os.getpid()}-", dir=dest.parent))
    try:
        yield tmp
    except KeyboardInterrupt:  # SIGINT/SIGTERM: exit within a second; the next run removes what is left
        remove_tree(tmp, stopped=True)
        raise
    except BaseException:
        remove_tree(tmp)
        raise
    remove_tree(tmp)


@contextmanager
def atomic_dir(dest: Path) -> Iterator[Path]:
    """Yield a fresh temporary folder beside ``dest`` (:func:`partial_dir`) to write an output folder
    into; when the block ends it replaces ``dest`` (:func:`replace_dir`), and if the block raises it is
    removed and ``dest`` is left as it was. The output's lock (:func:`output_lock`) is held throughout."""
    with output_lock(dest):
        tmp = partial_dir(dest)
        try:
            yield tmp
        except BaseException as exc:
            remove_tree(tmp, stopped=isinstance(exc, KeyboardInterrupt))
            raise
        replace_dir(tmp, dest)
