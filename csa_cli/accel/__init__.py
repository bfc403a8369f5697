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

The compiled code is cached (numba's ``cache=True``). Numba keys a cached function on
its own source file only, so a compiled tick would outlive an edit of a helper in
another file: unless the user set ``NUMBA_CACHE_DIR``, the cache goes to a folder
named by a hash of every source file that compiled code is built from
(:data:`COMPILED_SOURCES`), in the user's cache directory
(``$XDG_CACHE_HOME/csa/numba-HASH``, default ``~/.cache``): any edit, or another
version of csa, compiles afresh.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parents[1]
#: The folders whose sources compiled code is built from (the cache's key).
COMPILED_SOURCES = ("core", "accel", "sim")


def _cache_dir() -> Path:
    h = hashlib.sha256()
    for sub in COMPILED_SOURCES:
        for path in sorted((_PACKAGE / sub).glob("*.py")):
            h.update(path.name.encode() + b"\0" + path.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "csa" / f"numba-{h.hexdigest()[:16]}"


def _use_keyed_cache() -> None:
    """Point numba's cache at :func:`_cache_dir` (before numba is imported), unless the
    user chose one or the folder cannot be made (numba then caches beside the sources)."""
    if "NUMBA_CACHE_DIR" in os.environ:
        return
    try:
        d = _cache_dir()
        d.mkdir(parents=True, exist_ok=True)
    except OSError:
        return
    os.environ["NUMBA_CACHE_DIR"] = str(d)


_use_keyed_cache()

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
    CPython's does; cached, see the module docstring), or ``fn`` itself without numba.

    The helpers ``fn`` calls must be registered with ``register_jitable`` first. The
    cache is keyed on every compiled source (see the module docstring).
    """
    if not JIT:
        return fn
    return njit(cache=True, nogil=True, error_model="numpy")(fn)


__all__ = ["JIT", "compile_reference", "njit", "register_jitable"]
