"""A mesh's parsed arrays kept on disk, so that a process that needs a mesh it has read
before need not parse it (nor import its reader) again.

:func:`cached_mesh` returns ``read(path)``'s ``(vertices, faces)``, kept at
``$XDG_CACHE_HOME/csa/meshes/KEY.npz`` (default ``~/.cache``). KEY is a hash of the
mesh's path, modification time and size and of the caller's ``reader`` string (what
reads the file: a digest of its source, a library's version), so an edit of the mesh or
of its reader reads it again. An entry is written to a temporary file and renamed into
place, and loaded without pickle; a damaged entry is read again and replaced; where
there is no home to cache in, or it cannot be written, the mesh is read every time.
The arrays come back exactly as ``read`` returned them (float64 vertices, int64 faces).

Used by the logs' robot meshes (:mod:`csa_cli.logs.robot`) and the cell's work-piece
meshes (:func:`csa_cli.sim.world.check_mesh`). Standard library and numpy only.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from zipfile import BadZipFile

import numpy as np


def cache_file(path: str | Path, reader: str) -> Path | None:
    """Where the arrays of the mesh at ``path``, read by ``reader``, are kept; None where
    the file cannot be looked at or there is no home to cache in."""
    try:
        st = os.stat(path)
        base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    except (OSError, RuntimeError):
        return None
    key = f"{os.fspath(path)}\0{st.st_mtime_ns}\0{st.st_size}\0{reader}"
    return base / "csa" / "meshes" / f"{hashlib.sha256(key.encode()).hexdigest()[:32]}.npz"


def cached_mesh(
    path: str | Path, read: Callable[[str], tuple[np.ndarray, np.ndarray]], reader: str
) -> tuple[np.ndarray, np.ndarray]:
    """``read(path)``: (vertices (n, 3) float64, faces (m, 3) int64), from the disk cache
    where an entry for this file and ``reader`` is there, else read and kept there.
    Errors of ``read`` pass through; nothing is cached for a file it refuses."""
    cached = cache_file(path, reader)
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


__all__ = ["cache_file", "cached_mesh"]
