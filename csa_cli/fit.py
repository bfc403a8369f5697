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


def fit_surface_file(
    mesh_path: str | Path,
    out_path: str | Path,
    degree: int | tuple[int, int] = 3,
    control_points: int | tuple[int, int] = 16,
    smoothing: float = 1e-6,
    corrections: int = 2,
    units: str = "m",
) -> dict:
    """``csa fit-surface`` from Python: fit a B-spline surface to an open mesh patch and
    write the ``csa.surface/1`` file atomically (the defaults are the command's).

    Parameters
    ----------
    mesh_path, out_path : path
    degree : int or (int, int)
        B-spline degree (both directions, or (u, v)), 1 to 5.
    control_points : int or (int, int)
        Control net size, degree + 1 to 200 in each direction.
    smoothing : float
        Bending-penalty weight lambda, 0 to 1e9 (dimensionless).
    corrections : int
        Parameter-correction refits, 0 to 10.
    units : {"m", "mm"}
        Length unit of the mesh file.

    Returns
    -------
    dict
        As :func:`fit_mesh_file`.

    Raises
    ------
    CsaError
        A value out of range (named by its parameter), or a mesh that cannot be fitted.
    """
    deg = _two(degree, "degree", 1, 5)
    net = _two(control_points, "control_points", 2, 200)
    if not 0.0 <= smoothing <= 1e9:
        raise GeometryError("smoothing", f"expected a value from 0 to 1e9, got {smoothing}")
    if not (isinstance(corrections, int) and 0 <= corrections <= 10):
        raise GeometryError("corrections", f"expected a whole number 0 to 10, got {corrections}")
    if units not in ("m", "mm"):
        raise GeometryError("units", f"expected 'm' or 'mm', got {units!r}")
    return fit_mesh_file(str(mesh_path), str(out_path), deg, net, smoothing, corrections, units)


def _two(value, name: str, lo: int, hi: int) -> tuple[int, int]:
    pair = (value, value) if isinstance(value, int) else tuple(value)
    if len(pair) != 2 or not all(isinstance(v, int) and lo <= v <= hi for v in pair):
        raise GeometryError(name, f"expected a whole number or a pair of them, {lo} to {hi}, "
                                  f"got {value!r}")  # fmt: skip
    return pair
