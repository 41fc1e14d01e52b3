"""The reader thread (:func:`semvol_cli.io.prefetch.prefetched`): the same items in order, at most
``depth`` ahead, the source's exception raised at its item, and the thread stopped and the sources
closed when the consumer stops early (``break``, an error, Ctrl-C)."""

from __future__ import annotations

import threading
import time

import pytest

from semvol_cli.io.prefetch import prefetched


class Source:
    """A generator of ``n`` items that records how many it made, in which thread, and whether it was closed."""

    def __init__(self, n: int, fail_at: int | None = None) -> None:
        self.n, self.fail_at, self.made, self.closed, self.threads = n, fail_at, 0, False, set()
        self.gen = self._items()

    def _items(self):
        try:
            for i in range(self.n):
                self.threads.add(threading.get_ident())
                if i == self.fail_at:
                    raise ValueError(f"frame {i} could not be decoded")
                self.made += 1
                yield i
        finally:
            self.closed = True


def _readers() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "semvol-reader"]


def test_the_items_in_order_from_another_thread():
    src = Source(50)
    assert list(prefetched(src.gen, depth=3)) == list(range(50))
    assert src.closed and threading.get_ident() not in src.threads and not _readers()


def test_depth_zero_reads_in_the_callers_thread():
    src = Source(5)
    assert list(prefetched(src.gen, depth=0)) == list(range(5))
    assert src.threads == {threading.get_ident()}


def test_the_reader_stays_at_most_depth_ahead():
    src = Source(100)
    it = prefetched(src.gen, depth=2)
    assert next(it) == 0
    time.sleep(0.3)
    # one taken, two in the queue, one made and waiting for room
    assert src.made <= 1 + 2 + 1
    it.close()
    assert src.closed and not _readers()


def test_the_sources_error_is_raised_at_its_item():
    src = Source(10, fail_at=3)
    got = []
    with pytest.raises(ValueError, match="frame 3 could not be decoded"):
        for i in prefetched(src.gen, depth=2):
            got.append(i)
    assert got == [0, 1, 2] and src.closed and not _readers()


@pytest.mark.parametrize("stop", [KeyboardInterrupt, RuntimeError])
def test_a_consumer_that_stops_stops_the_reader_and_closes_the_sources(stop):
    src, other = Source(1000), Source(1000)
    with pytest.raises(stop):
        for i in prefetched(zip(src.gen, other.gen, strict=False), depth=2, close=[src.gen, other.gen]):
            if i == (1, 1):
                raise stop()
    assert src.closed and other.closed and not _readers()
    assert src.made < 10
