"""Timing shared by the benchmarks: the median rate of a piece of work over several repeats."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def median_rate(work: Callable[[], object], repeats: int = 5,
                amount: float | None = None) -> float:
    """Median of (amount of work / wall time) over ``repeats`` calls of ``work()``.

    The amount is ``amount`` when given, else what ``work()`` returns (a number).
    """
    rates = []
    for _ in range(repeats):
        started = time.perf_counter()
        done = work()
        elapsed = time.perf_counter() - started
        rates.append((done if amount is None else amount) / elapsed)
    return statistics.median(rates)
