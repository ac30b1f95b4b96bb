"""The one timing rule of the benchmarks: the best of a few runs (after a warm-up)."""

from __future__ import annotations

import time
from collections.abc import Callable


def best_of(fn: Callable[[], object], repeat: int = 5, warmup: bool = False) -> float:
    """Seconds of the fastest of ``repeat`` calls of ``fn`` (after an untimed one if
    ``warmup``)."""
    if warmup:
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)
