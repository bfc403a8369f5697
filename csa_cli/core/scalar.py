"""Small helpers of the per-tick code on plain floats: clamping and sorted search.

Plain Python that numba compiles as it is (see :mod:`csa_cli.accel`); standard library
only.
"""

from __future__ import annotations


def clip(x: float, lo: float, hi: float) -> float:
    """``x`` clamped to [lo, hi] (NaN stays NaN)."""
    return lo if x < lo else (hi if x > hi else x)


def bisect_right(a, x: float) -> int:
    """Index where ``x`` would be inserted in the sorted sequence or array ``a``, after
    any equal entries (as :func:`bisect.bisect_right`)."""
    lo = 0
    hi = len(a)
    while lo < hi:
        mid = (lo + hi) // 2
        if x < a[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo
