"""Read triangle meshes (STL, OBJ, PLY, OFF, GLB, ... whatever trimesh reads).

trimesh is imported here and only here (it is not needed for ``csa --help``).
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError, GeometryError
from .fields import WORKSPACE_M
from .reading import read_bytes

UNITS = {"m": 1.0, "mm": 1e-3}
#: The largest mesh file read, bytes.
MAX_MESH_BYTES = 1_000_000_000


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh in metres.

    Attributes
    ----------
    vertices : array, shape (n, 3), metres
    faces : array, shape (m, 3), int
    watertight : bool
    """

    vertices: np.ndarray
    faces: np.ndarray
    watertight: bool


def load_mesh(path: str | Path, units: str = "m") -> Mesh:
    """Load a mesh file, validate it and return it in metres.

    Raises
    ------
    FormatError
        The file is missing, empty, truncated or not a mesh; vertices are not finite.
    """
    import trimesh

    path = Path(path)
    src = str(path)
    if units not in UNITS:
        raise FormatError("--units", f"expected one of m, mm; got '{units}'")
    ext = path.suffix.lower().lstrip(".")
    data = read_bytes(path, MAX_MESH_BYTES)
    if not data:
        raise FormatError(src, "file is empty")
    if ext not in trimesh.available_formats():
        raise FormatError(
            src, f"unsupported mesh format '.{ext}' (expected .stl, .obj, .ply, .off, .glb)"
        )
    if ext in ("obj", "off") and data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]  # a UTF-8 byte-order mark: trimesh would read it as text
    try:
        loaded = trimesh.load(io.BytesIO(data), file_type=ext, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds on bad bytes
        raise FormatError(src, f"not a readable {ext.upper()} mesh ({_short(exc)})") from None
    vertices = np.asarray(getattr(loaded, "vertices", np.empty((0, 3))), dtype=float)
    faces = np.asarray(getattr(loaded, "faces", np.empty((0, 3))), dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[0] == 0 or faces.size == 0:
        raise FormatError(src, f"no triangles in the file (not a mesh, or a truncated {ext})")
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        raise FormatError(
            src,
            f"{int(bad.sum())} vertices have NaN or infinite coordinates "
            f"(first: vertex {int(np.argmax(bad))})",
        )
    vertices = vertices * UNITS[units]
    big = np.abs(vertices).max()
    if big > WORKSPACE_M:
        raise FormatError(
            src, f"a vertex lies {big:.3g} m from the mesh's origin: expected coordinates "
            f"within {WORKSPACE_M:g} m (the workspace; give --units mm for a mesh in mm)",
        )  # fmt: skip
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    mesh.merge_vertices()
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    if len(mesh.faces) == 0:
        raise GeometryError(src, "every triangle is degenerate (zero area)")
    return Mesh(
        np.asarray(mesh.vertices, dtype=float),
        np.asarray(mesh.faces, dtype=np.int64),
        bool(mesh.is_watertight),
    )


def save_mesh(path: str | Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Write a mesh (format by extension) atomically."""
    import trimesh

    from .atomic import atomic_path

    path = Path(path)
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    with atomic_path(path) as tmp:
        data = mesh.export(file_type=path.suffix.lstrip(".").lower())
        tmp.write_bytes(data if isinstance(data, bytes) else data.encode())


def _short(exc: Exception) -> str:
    text = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return text[:120]
