"""The real part, from the drawn variability (:class:`csa_cli.core.variability.World`):
its mesh vertices deformed by the world's part shape, and its surface moved by the
world's part pose and scale.

The simulated cell loads the real part (:func:`shaped_vertices`, placed at the work
piece pose composed with the part pose); the scores find contacts on the real
surface (:func:`real_surface`). The model, and the executor, keep the nominal part.
A bump is not applied to the real surface: for a bump small against the part, the
model's (u, v) of a point stand for the bumped part's.

Pure: numpy only.
"""

from __future__ import annotations

import numpy as np

from .frames import matrix_from_rotvec
from .variability import PartShape, World

#: The bump is cut off beyond this many radii (exactly zero there).
BUMP_CUTOFF = 3.0


def bump_height(bump: dict, uv) -> np.ndarray:
    """The bump's displacement along the normal at surface coordinates ``uv``.

    A Gaussian of (u, v): ``height * exp(-d^2 / (2 radius_uv^2))`` with d the distance
    from ``center_uv`` in (u, v) units, zero beyond :data:`BUMP_CUTOFF` radii.

    Parameters
    ----------
    bump : dict
        ``center_uv`` (2,), ``radius_uv``, ``height`` (m).
    uv : array, shape (n, 2)

    Returns
    -------
    array, shape (n,), metres
    """
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    d2 = np.sum((uv - np.asarray(bump["center_uv"], float)) ** 2, axis=1)
    s2 = float(bump["radius_uv"]) ** 2
    h = float(bump["height"]) * np.exp(-0.5 * d2 / s2)
    return np.where(d2 <= (BUMP_CUTOFF**2) * s2, h, 0.0)


def shaped_vertices(shape: PartShape, vertices, surface=None) -> np.ndarray:
    """The real part's mesh vertices: the model's, in the part's own coordinates,
    scaled (about the part's origin, its own axes) or bumped.

    A bump moves each vertex along the model surface's normal at the vertex's closest
    surface point, by :func:`bump_height` at that point's (u, v): the part is deformed
    as a whole (a sheet keeps its thickness), and a positive height raises the
    surface on its normal side (where the tool works).

    Parameters
    ----------
    shape : PartShape
    vertices : array, shape (n, 3), metres, part coordinates
    surface : Surface, optional
        The model surface in part coordinates (needed for a bump).

    Returns
    -------
    array, shape (n, 3), metres
    """
    v = np.asarray(vertices, dtype=float)
    if shape.scale is not None:
        return v * np.asarray(shape.scale, float)
    if shape.bump is None:
        return v.copy()
    from .surface import closest_points, normals

    uv, _ = closest_points(surface, v)
    h = bump_height(shape.bump, uv)
    moved = h != 0.0
    out = v.copy()
    if moved.any():
        out[moved] += h[moved, None] * normals(surface, uv[moved, 0], uv[moved, 1])
    return out


def bump_radius_m(bump: dict, surface) -> float:
    """The bump's radius in metres at its centre (``radius_uv`` times the mean of
    |r_u| and |r_v| there), for meshing it finely enough."""
    from .surface import point_frame

    _, ru, rv, _ = point_frame(surface, *bump["center_uv"])
    return float(bump["radius_uv"]) * 0.5 * float(np.linalg.norm(ru) + np.linalg.norm(rv))


def real_surface(world: World, surface, position, orientation_matrix):
    """The real part's surface in the world: ``surface`` (the model's, in the world)
    scaled by ``world.part_shape.scale`` about the work piece's origin in its own
    axes, then moved by ``world.part_pose``. A bump is not applied (the model's (u, v)
    stand for the bumped part's). ``surface`` itself when the part is as modelled.

    Parameters
    ----------
    world : World
    surface : Surface
        The model's surface, world coordinates.
    position : array, shape (3,), metres
        The work piece's position (its origin) in the world.
    orientation_matrix : array, shape (3, 3)
        The work piece's orientation.
    """
    from .surface import Surface

    shape = world.part_shape
    scaled = shape is not None and shape.scale is not None
    if world.part_pose is None and not scaled:
        return surface
    o = np.asarray(position, dtype=float)
    m = np.eye(3)
    if scaled:
        r = np.asarray(orientation_matrix, dtype=float)
        m = r @ np.diag(shape.scale) @ r.T
    t = o - m @ o
    if world.part_pose is not None:
        rp, tp = world.part_pose.transform(o)
        m, t = rp @ m, rp @ t + tp
    frame = surface.frame if world.part_pose is None else (
        matrix_from_rotvec(world.part_pose.rotation) @ surface.frame)  # fmt: skip
    return Surface(surface.degree, surface.knots_u, surface.knots_v,
                   surface.control_points @ m.T + t, frame)  # fmt: skip


__all__ = ["BUMP_CUTOFF", "bump_height", "bump_radius_m", "real_surface", "shaped_vertices"]
