"""Atomic replacement of output folders.

The stages write an output (a store, a capture, an evaluation report) under a hidden temporary
name beside its target and move it into place only once it is complete, so that an interrupted
run never leaves a finished-looking output. This module holds that last step.
"""

from __future__ import annotations

import logging
import os
import shutil
from pathlib import Path

__all__ = ["partial_dir", "replace_dir"]

log = logging.getLogger(__name__)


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
