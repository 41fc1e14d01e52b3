"""A reader thread: the items of an iterator (decoded video frames) made ahead of their use.

:func:`prefetched` runs the iterator in a background thread that stays at most ``depth`` items
ahead (a bounded queue: memory is ``depth`` items, whatever the take's length), so that decoding
the next frames (OpenCV and the image codecs release the GIL) overlaps the work on the current
one. An exception of the iterator is raised again in the consumer at the item where it happened;
when the consumer stops early (an error of its own, ``break``, Ctrl-C) the thread is told to stop,
the iterators are closed in it (their video files released) and it is joined before the consumer's
exception goes on.
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator, Sequence
from typing import Any, TypeVar

__all__ = ["READ_AHEAD", "prefetched"]

T = TypeVar("T")

#: items a reader thread decodes ahead of their use (frames of every camera at a time)
READ_AHEAD = 2
#: seconds the reader waits on a full queue before it looks again whether the consumer stopped
_POLL_S = 0.05

_ITEM, _END, _ERROR = "item", "end", "error"


def _close(iterators: Sequence[Any]) -> None:
    for it in iterators:
        close = getattr(it, "close", None)
        if close is not None:
            close()


def prefetched(items: Iterable[T], *, depth: int = READ_AHEAD, close: Sequence[Any] = ()) -> Iterator[T]:
    """The items of ``items``, made in a reader thread at most ``depth`` ahead of the consumer.

    Parameters
    ----------
    items : iterable
        Consumed in the reader thread only.
    depth : int
        Items made ahead (>= 1); 0 iterates in the caller's thread, without a reader.
    close : sequence
        Iterators (generators) to close in the reader thread when it ends (``items`` itself is
        closed when it has ``close``): e.g. the per-camera frame iterators a ``zip`` reads.

    Yields
    ------
    The items, in order.

    Raises
    ------
    Exception
        What ``items`` raised, at the item where it did.
    """
    if depth < 1:
        try:
            yield from items
        finally:
            _close([items, *close])
        return
    q: queue.Queue[tuple[str, Any]] = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(entry: tuple[str, Any]) -> bool:
        while not stop.is_set():
            try:
                q.put(entry, timeout=_POLL_S)
                return True
            except queue.Full:
                continue
        return False

    def read() -> None:
        try:
            for item in items:
                if not put((_ITEM, item)):
                    return
            put((_END, None))
        except BaseException as exc:  # noqa: BLE001 -- handed to the consumer, which raises it
            put((_ERROR, exc))
        finally:
            _close([items, *close])

    worker = threading.Thread(target=read, name="semvol-reader", daemon=True)
    worker.start()
    try:
        while True:
            kind, value = q.get()
            if kind == _END:
                return
            if kind == _ERROR:
                raise value
            yield value
    finally:
        stop.set()
        worker.join()
