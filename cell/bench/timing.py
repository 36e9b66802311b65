"""Timing helper shared by the benchmarks (not a benchmark itself: `cell bench` lists its own)."""

from __future__ import annotations

import time
from collections.abc import Callable


def best_time(fn: Callable[[], object], repeats: int) -> float:
    """Seconds of the fastest of ``repeats`` calls, after one untimed warm-up call (allocations,
    thread pools, caches)."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def best_times(fns: dict[str, Callable[[], object]], repeats: int) -> dict[str, float]:
    """``best_time`` of several calls taken in turn (one warm-up each, then ``repeats`` rounds of
    one call each): on a loaded machine all of them see the same load, so their ratios hold."""
    for fn in fns.values():
        fn()
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(repeats):
        for key, fn in fns.items():
            t = time.perf_counter()
            fn()
            best[key] = min(best[key], time.perf_counter() - t)
    return best
