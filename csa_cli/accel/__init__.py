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

Compiled or interpreted is chosen once per process (:func:`choose`), before the first
module that compiles is imported: ``csa run`` runs a short run interpreted, without
importing numba at all, since compiling would not pay for it (decision 0036). A module
that reads :data:`JIT`, :data:`njit` or :data:`register_jitable` (or calls
:func:`compiled` or :func:`compile_reference`) before anything chose makes the choice
"compiled". Either way the same functions run: interpreted, the compiled code's own
sources, the same floats.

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


#: None until the process chose (:func:`choose`); then (njit, register_jitable, JIT):
#: numba's (JIT False with ``NUMBA_DISABLE_JIT=1``), or (None, the identity, False).
_ENGINE: tuple | None = None


def _identity(fn):
    return fn


def choose(compiled: bool = True) -> bool:
    """Choose whether this process's per-tick code runs compiled (numba, from its
    cache) or interpreted (numba not imported), once: a later call, or one after a
    module read :data:`JIT`, :data:`njit` or :data:`register_jitable`, keeps the first
    choice. Returns whether the code runs compiled (False without numba, or with
    ``NUMBA_DISABLE_JIT=1``, whatever was asked)."""
    global _ENGINE
    if _ENGINE is None:
        _ENGINE = (None, _identity, False)
        if compiled:
            _use_keyed_cache()
            try:  # numba is a dependency; without it the core functions run interpreted
                from numba import config
                from numba import njit as _njit
                from numba.extending import register_jitable as _register
            except ImportError:  # pragma: no cover - exercised only where numba is missing
                pass
            else:
                _ENGINE = (_njit, _register, not config.DISABLE_JIT)
    return _ENGINE[2]


def chosen() -> bool:
    """Whether the process has chosen (:func:`choose`)."""
    return _ENGINE is not None


def __getattr__(name: str):
    """``JIT`` (whether compile_reference compiles: numba is there, not disabled and
    chosen), ``njit`` (numba's, or None) and ``register_jitable`` (numba's, or the
    identity): the process's choice, made "compiled" here if nothing chose before."""
    at = {"njit": 0, "register_jitable": 1, "JIT": 2}.get(name)
    if at is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    choose()
    return _ENGINE[at]


def compiled(fn, **options):
    """``fn`` compiled by numba (``njit(cache=True, nogil=True, **options)``: the same
    function object, see the module docstring), or ``fn`` itself where the process runs
    interpreted (:func:`choose`; without numba, ``NUMBA_DISABLE_JIT=1``). For compiled
    code that calls registered helpers; a core function compiled as it is:
    :func:`compile_reference`."""
    if not choose():
        return fn
    return _ENGINE[0](cache=True, nogil=True, **options)(fn)


def compile_reference(fn):
    """``fn`` compiled by numba as it is (no ``fastmath``: every operation rounds as
    CPython's does; the numpy error model), or ``fn`` itself where the process runs
    interpreted: :func:`compiled` with ``error_model="numpy"``.

    The helpers ``fn`` calls must be registered with ``register_jitable`` first. The
    cache is keyed on every compiled source (see the module docstring).
    """
    return compiled(fn, error_model="numpy")


# (JIT, njit and register_jitable are left out: ``import *`` would choose "compiled")
__all__ = ["choose", "chosen", "compile_reference", "compiled"]
