"""Run independent jobs in a few spawned processes, each on one thread (pure orchestration, no I/O).

The data stages (labels, PVHs, pair stores) are independent per capture and gain little from
threads, so ``--workers N`` runs ``N`` of them at once instead.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

__all__ = ["run_jobs", "single_thread"]


def _worker_init() -> None:
    """One thread per worker process: torch and OpenCV oversubscribe a shared machine otherwise."""
    import cv2
    import torch

    torch.set_num_threads(1)
    cv2.setNumThreads(1)


def _call(job: tuple[Any, tuple, dict]) -> Any:
    func, args, kwargs = job
    return func(*args, **kwargs)


@contextmanager
def single_thread() -> Iterator[None]:
    """torch and OpenCV on one thread inside the block (the previous counts restored after).

    The data stages (labels, PVHs) gain little from threads, and on a machine that other jobs keep
    busy two torch threads ran the cpm labeller 13 times slower than one (1.6 s against 21 s for
    90 images of 320 x 180, measured while a training and a pair builder shared the 2 cores).
    """
    import cv2
    import torch

    before = torch.get_num_threads(), cv2.getNumThreads()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before[0])
        cv2.setNumThreads(before[1])


def run_jobs(func: Any, jobs: Sequence[tuple[tuple, dict]], *, workers: int = 1,
             advance: Any = None) -> list[Any]:
    """``[func(*args, **kwargs) for args, kwargs in jobs]``, in ``workers`` spawned processes when above 1,
    each on one thread (:func:`single_thread`).

    ``func`` must be importable (a module-level function). ``advance(1)`` after each job.
    """
    if workers <= 1 or len(jobs) <= 1:
        out = []
        with single_thread():
            for args, kwargs in jobs:
                out.append(func(*args, **kwargs))
                if advance:
                    advance(1)
        return out
    import multiprocessing as mp

    results: list[Any] = [None] * len(jobs)
    with mp.get_context("spawn").Pool(min(workers, len(jobs)), initializer=_worker_init) as pool:
        it = pool.imap(_call, [(func, a, k) for a, k in jobs])
        for i, r in enumerate(it):
            results[i] = r
            if advance:
                advance(1)
    return results
