"""A mesh's parsed arrays kept on disk, so that a process that needs a mesh it has read
before need not parse it (nor import its reader) again.

:func:`cached_mesh` returns ``read(path)``'s ``(vertices, faces)``, kept at
``$XDG_CACHE_HOME/csa/meshes/KEY.npz`` (default ``~/.cache``). KEY is a hash of the
mesh's path, modification time and size and of what reads it: the reader's source file
(its bytes' sha256) and the caller's ``version`` (a library's release), so an edit of
the mesh or of its reader reads it again. An entry is written to a temporary file and
renamed into place, and loaded without pickle; a damaged entry is read again and replaced; where
there is no home to cache in, the reader's source cannot be read, or the entry cannot
be written, the mesh is read every time.
The arrays come back exactly as ``read`` returned them (float64 vertices, int64 faces).

Used by the logs' robot meshes (:mod:`csa_cli.logs.robot`) and the cell's work-piece
meshes (:func:`csa_cli.sim.world.check_mesh`). Standard library and numpy only.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable
from functools import cache
from pathlib import Path
from zipfile import BadZipFile

import numpy as np


def _cache_file(path: str | Path, reader: str) -> Path | None:
    """Where the arrays of the mesh at ``path``, read by ``reader`` (the digest of its
    source and its version, as :func:`cached_mesh` makes it), are kept; None where the
    file cannot be looked at or there is no home to cache in."""
    try:
        st = os.stat(path)
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    except (OSError, RuntimeError):
        return None
    key = f"{os.fspath(path)}\0{st.st_mtime_ns}\0{st.st_size}\0{reader}"
    return base / "csa" / "meshes" / f"{hashlib.sha256(key.encode()).hexdigest()[:32]}.npz"


@cache
def _source_digest(source: str) -> str:
    """sha256 of a reader's source file, read once per process (OSError passes)."""
    return hashlib.sha256(Path(source).read_bytes()).hexdigest()


def cached_mesh(
    path: str | Path,
    read: Callable[[str], tuple[np.ndarray, np.ndarray]],
    source: str,
    version: str = "",
) -> tuple[np.ndarray, np.ndarray]:
    """``read(path)``: (vertices (n, 3) float64, faces (m, 3) int64), from the disk cache
    where an entry for this file is there, else read and kept there. ``source`` is the
    file ``read`` is defined in (``__file__``), ``version`` anything else it depends on;
    both are part of the key. Errors of ``read`` pass through; nothing is cached for a
    file it refuses."""
    try:
        reader = f"{_source_digest(source)} {version}"
    except OSError:
        return read(os.fspath(path))
    cached = _cache_file(path, reader)
    if cached is not None and cached.is_file():
        try:
            with np.load(cached, allow_pickle=False) as z:
                vertices, faces = z["vertices"], z["faces"]
            if vertices.dtype == np.float64 and faces.dtype == np.int64:
                return vertices, faces
        except (OSError, ValueError, KeyError, EOFError, BadZipFile):
            pass  # (a damaged entry: read the mesh again and replace it)
    vertices, faces = read(os.fspath(path))
    if cached is not None:
        try:
            cached.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=cached.parent, suffix=".npz.tmp")
            try:
                with os.fdopen(fd, "wb") as f:
                    np.savez(f, vertices=vertices, faces=faces)
                os.replace(tmp, cached)
            except BaseException:
                Path(tmp).unlink(missing_ok=True)
                raise
        except OSError:
            pass  # (no cache: the mesh is read again next time)
    return vertices, faces


__all__ = ["cached_mesh"]
