"""Small timing helpers shared by the benchmarks (never used by tests)."""

from __future__ import annotations

import time

import numpy as np


def median_time(fn, repeat: int = 5, number: int = 1) -> float:
    """Median wall time of ``fn()`` in seconds over ``repeat`` runs of ``number`` calls."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return float(np.median(times))


def distribution_us(samples_s) -> dict:
    """Median, p90, p99 and max of per-call times (seconds in, microseconds out)."""
    a = np.asarray(samples_s) * 1e6
    return {
        "median_us": float(np.median(a)),
        "p90_us": float(np.percentile(a, 90)),
        "p99_us": float(np.percentile(a, 99)),
        "max_us": float(a.max()),
    }


def row(name: str, value: str, target: str = "", ok: bool | None = None) -> str:
    mark = "" if ok is None else ("  ok" if ok else "  MISSED")
    return f"  {name:<44s} {value:>18s}   {target}{mark}"
