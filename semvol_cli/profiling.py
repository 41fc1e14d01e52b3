"""Light per-stage timers for the pipeline (``benchmarks/bench_infer.py --capture`` reads them).

The stages call :func:`stage` (a context manager) or :func:`timed` (an iterator wrapper) around
their parts; both cost one global lookup when no :func:`profiling` block is open, so they stay in
the code. Inside a :func:`profiling` block every stage adds its wall and CPU seconds to the open
:class:`Profile`. Times are *exclusive*: a stage nested in another (decoding inside the clean
plate's estimate, say) is counted in its own row only, so the rows add up to the time covered.

CPU seconds are the process's (:func:`time.process_time`, all threads): unlike wall seconds they
hardly change when other programs share the cores, so their ratios compare runs on a loaded and
an idle machine.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TypeVar

__all__ = ["Profile", "STAGES", "profiling", "stage", "timed"]

T = TypeVar("T")

#: the stage names the pipeline uses, in pipeline order (the table's rows)
STAGES = ("load model", "read+decode", "clean plates", "mattes", "detector/labels", "read stores", "pvh",
          "network", "lstm", "refine", "fusion", "mesh", "write", "cleanup")


@dataclass
class Profile:
    """Wall and CPU seconds and call counts per stage (exclusive of nested stages)."""

    wall: dict[str, float] = field(default_factory=dict)
    cpu: dict[str, float] = field(default_factory=dict)
    calls: dict[str, int] = field(default_factory=dict)
    _stack: list[list[float]] = field(default_factory=list, repr=False)

    def add(self, name: str, wall: float, cpu: float) -> None:
        """Count ``wall`` and ``cpu`` seconds to ``name`` (and none of them to the enclosing stage)."""
        child = self._stack.pop()
        self.wall[name] = self.wall.get(name, 0.0) + wall - child[0]
        self.cpu[name] = self.cpu.get(name, 0.0) + cpu - child[1]
        self.calls[name] = self.calls.get(name, 0) + 1
        if self._stack:
            self._stack[-1][0] += wall
            self._stack[-1][1] += cpu


_ACTIVE: list[Profile] = []


@contextmanager
def profiling() -> Iterator[Profile]:
    """Collect the stages' times inside the block into the :class:`Profile` it yields."""
    prof = Profile()
    _ACTIVE.append(prof)
    try:
        yield prof
    finally:
        _ACTIVE.remove(prof)


@contextmanager
def stage(name: str) -> Iterator[None]:
    """Count the block's time to stage ``name`` of the open :func:`profiling` block (if any)."""
    if not _ACTIVE:
        yield
        return
    prof = _ACTIVE[-1]
    prof._stack.append([0.0, 0.0])
    w0, c0 = time.perf_counter(), time.process_time()
    try:
        yield
    finally:
        prof.add(name, time.perf_counter() - w0, time.process_time() - c0)


def timed(name: str, items: Iterable[T]) -> Iterator[T]:
    """``items``, with the time each one takes to produce (a decoded frame, say) counted to ``name``."""
    it = iter(items)
    while True:
        with stage(name):
            try:
                item = next(it)
            except StopIteration:
                return
        yield item
