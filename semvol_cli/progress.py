"""How the library reports progress without depending on a terminal (no I/O, no Rich).

A stage takes ``progress(description, total)``: a callable returning a context manager that
gives ``advance(n=1)``. The CLI passes Rich bars (``cli._common``); scripts and workers pass
:func:`no_progress`, the default of :mod:`semvol_cli.api`.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager

__all__ = ["Progress", "no_progress"]

#: ``progress(description, total)`` -> a context manager giving ``advance(n=1)``
Progress = Callable[[str, int], AbstractContextManager[Callable[[int], None]]]


@contextmanager
def no_progress(description: str, total: int) -> Iterator[Callable[[int], None]]:
    """A progress that shows nothing: its ``advance(n=1)`` does nothing."""
    yield lambda n=1: None
