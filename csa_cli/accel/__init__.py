"""The per-tick functions of :mod:`csa_cli.core`, compiled (numba): the very function
objects, not rewritten.

``core`` imports nothing but numpy and scipy, so that a real-robot backend or a study
script can use the method's maths anywhere; its per-tick functions are plain Python on
floats and float64 arrays, written so that numba compiles them as they are. This
package does that: :func:`compile_reference` compiles a core function, and the core
helpers it calls are registered with ``register_jitable`` (the function objects
themselves: called from Python they stay interpreted, called from compiled code they
are compiled into it). :class:`csa_cli.accel.tick.CompiledExecutor` is the core
executor calling its tick compiled; :mod:`csa_cli.accel.spatial` holds the compiled
geometry queries. The tests compare interpreted and compiled runs of the same code bit
for bit.

Without numba (not installed, or ``NUMBA_DISABLE_JIT=1``) the same functions run
interpreted.
"""

from __future__ import annotations

try:  # numba is a dependency; without it the core functions run interpreted
    from numba import config as _numba_config
    from numba import njit
    from numba.extending import register_jitable
except ImportError:  # pragma: no cover - exercised only where numba is missing
    njit = None
    _numba_config = None

    def register_jitable(fn):
        return fn


#: Whether compile_reference compiles: numba is there and not disabled
#: (``NUMBA_DISABLE_JIT=1``).
JIT = njit is not None and not _numba_config.DISABLE_JIT


def compile_reference(fn):
    """``fn`` compiled by numba as it is (no ``fastmath``: every operation rounds as
    CPython's does; cached beside its source), or ``fn`` itself without numba.

    The helpers ``fn`` calls must be registered with ``register_jitable`` first.
    Numba's cache is keyed on ``fn``'s own source file: after editing a helper in
    another file, remove that cache (``__pycache__/*.nbi``, ``*.nbc``) to recompile.
    """
    if not JIT:
        return fn
    return njit(cache=True, nogil=True, error_model="numpy")(fn)


def entry(fn, args: tuple):
    """Deprecated (kept for csa_cli.sim until it stops using it): ``fn`` called once
    with ``args``, and the compiled version for those argument types."""
    out = fn(*args)
    overloads = getattr(fn, "overloads", None)
    if overloads is None:
        return out, fn
    sig = tuple(fn.typeof_pyval(a) for a in args)
    cres = overloads.get(sig)
    return out, (fn if cres is None else cres.entry_point)


__all__ = ["JIT", "compile_reference", "entry", "njit", "register_jitable"]
