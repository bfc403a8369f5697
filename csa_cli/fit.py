"""``csa fit-surface``: mesh file in, surface file out."""

from __future__ import annotations

from pathlib import Path

from .core.surface_fit import FitError, fit_surface
from .errors import GeometryError
from .files.fields import sha256_file
from .files.mesh import load_mesh
from .files.surface_file import save_surface


def fit_mesh_file(
    mesh_path: str,
    out_path: str,
    degree: tuple[int, int],
    n_ctrl: tuple[int, int],
    smoothing: float,
    corrections: int,
    units: str,
) -> dict:
    """Load, validate and fit a mesh; write the surface file atomically.

    Returns
    -------
    dict
        Summary: source, output, n_vertices, rms_mm, max_mm, control net.
    """
    src = str(mesh_path)
    for name, k, n in (("u", degree[0], n_ctrl[0]), ("v", degree[1], n_ctrl[1])):
        if n < k + 1:
            raise GeometryError(
                "--control-points",
                f"{n} control points in {name} are too few for degree {k} (need >= {k + 1})",
            )
    mesh = load_mesh(mesh_path, units)
    if mesh.watertight:
        raise GeometryError(src, "the mesh is closed (watertight); expected an open patch")
    try:
        res = fit_surface(mesh.vertices, mesh.faces, degree, n_ctrl, smoothing, corrections)
    except FitError as exc:
        raise GeometryError(src, str(exc)) from None
    fit = {
        "rms_m": res.rms,
        "max_m": res.max,
        "n_vertices": int(mesh.vertices.shape[0]),
        "source": Path(src).name,
        "source_sha256": sha256_file(src),
        "smoothing": float(smoothing),
        "corrections": int(corrections),
    }
    save_surface(out_path, res.surface, fit, name=Path(src).stem)
    return {
        "source": src,
        "output": str(out_path),
        "n_vertices": fit["n_vertices"],
        "control_points": list(n_ctrl),
        "degree": list(degree),
        "rms_mm": res.rms * 1e3,
        "max_mm": res.max * 1e3,
    }
