"""Compiled twins of :mod:`csa_cli.core`'s per-tick code (numba), tested bit for bit.

``core`` imports nothing but numpy and scipy, so that a real-robot backend or a study
script can use the method's math anywhere; this package holds what the run loop swaps
in for speed, each twin the same arithmetic in the same order as the core code it
stands for, and falling back to that code wherever it does not apply.
"""

from __future__ import annotations

try:  # numba is a dependency; without it each twin's core code runs instead
    from numba import njit
    from numba.extending import register_jitable
except ImportError:  # pragma: no cover - exercised only where numba is missing
    njit = None

    def register_jitable(fn):
        return fn


def entry(fn, args: tuple):
    """``fn`` (a compiled function) called with ``args`` once, and the compiled
    function for those arguments' types, called without numba's dispatch.

    A dispatcher works out the numba type of every argument on every call (~0.7 us of a
    ~2.5 us call); callers whose arguments keep their types from call to call (float64
    C arrays, Python floats, bools and ints, tuples of floats: tests check it) look the
    compiled version up once, with the dispatcher's own typing, and call it. Returns
    ``(result of the call, the callable)``: ``fn`` itself when it is not compiled (numba
    missing) or has no version for those types.
    """
    out = fn(*args)
    overloads = getattr(fn, "overloads", None)
    if overloads is None:
        return out, fn
    sig = tuple(fn.typeof_pyval(a) for a in args)
    cres = overloads.get(sig)
    return out, (fn if cres is None else cres.entry_point)


__all__ = ["entry", "njit", "register_jitable"]
