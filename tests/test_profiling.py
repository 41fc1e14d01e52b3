"""The per-stage timers: exclusive times of nested stages, timed iterators, no cost outside a block."""

from __future__ import annotations

import time

from semvol_cli.profiling import profiling, stage, timed


def _busy(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def test_nested_stages_are_exclusive():
    with profiling() as prof:
        with stage("outer"):
            _busy(0.02)
            with stage("inner"):
                _busy(0.2)
    assert prof.calls == {"outer": 1, "inner": 1}
    assert prof.wall["inner"] >= 0.2
    assert 0.02 <= prof.wall["outer"] < 0.15  # the inner 200 ms are not counted to it as well
    assert 0 < prof.cpu["outer"] < prof.cpu["inner"]


def test_timed_counts_producing_each_item():
    def slow():
        for i in range(3):
            _busy(0.01)
            yield i

    with profiling() as prof:
        got = []
        for i in timed("decode", slow()):
            with stage("work"):
                _busy(0.1)
            got.append(i)
    assert got == [0, 1, 2]
    assert prof.calls["decode"] == 4  # three items and the final StopIteration
    assert prof.wall["work"] >= 0.3
    assert 0.03 <= prof.wall["decode"] < 0.2  # the loop body's 300 ms are not counted to the items


def test_nothing_collected_outside_a_block():
    with profiling() as prof:
        pass
    with stage("late"):
        _busy(0.001)
    assert list(timed("x", [1, 2])) == [1, 2]
    assert prof.wall == {}
