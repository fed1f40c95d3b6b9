"""Timing helpers shared by the screwkin benchmark scripts (imported as ``_timing``).

The scripts run as ``python benchmarks/bench_x.py`` from the repository root, which puts this
folder first on ``sys.path``. The machine is shared, so the scripts report medians (and a high
percentile) over many samples rather than single timings.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import numpy as np

__all__ = ["fmt_seconds", "median_time", "per_batch", "per_call"]


def per_call(fn: Callable[[], object], n: int, warmup: int = 200) -> np.ndarray:
    """Wall time of each of ``n`` single calls of ``fn`` after ``warmup`` untimed ones, us."""
    for _ in range(warmup):
        fn()
    t = np.empty(n)
    clock = time.perf_counter_ns
    for k in range(n):
        t0 = clock()
        fn()
        t[k] = clock() - t0
    return t / 1e3


def per_batch(fn: Callable[[], object], repeats: int, warmup: int = 1) -> np.ndarray:
    """Wall time of each of ``repeats`` calls of ``fn`` after ``warmup`` untimed ones, seconds."""
    for _ in range(warmup):
        fn()
    t = np.empty(repeats)
    for k in range(repeats):
        t0 = time.perf_counter()
        fn()
        t[k] = time.perf_counter() - t0
    return t


def median_time(fn: Callable[[], object], number: int, repeats: int) -> float:
    """Median over ``repeats`` runs of the mean seconds per call of ``fn`` in a loop of
    ``number`` calls (one untimed call first)."""
    fn()
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        runs.append((time.perf_counter() - t0) / number)
    return statistics.median(runs)


def fmt_seconds(seconds: float) -> str:
    """``seconds`` right-aligned in microseconds below 1 ms, else in milliseconds."""
    if seconds < 1e-3:
        return f"{seconds * 1e6:10.2f} us"
    return f"{seconds * 1e3:10.2f} ms"
