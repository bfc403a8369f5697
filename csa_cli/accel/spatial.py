"""Compiled per-tick geometry of the baseline conditions: the nearest sample of a point
set, and the closest surface point from a seed.

The divisible loop (``csa_cli/baselines.py``) asks, every tick, for the nominal
reference's sample nearest to the tool and to the commanded point, and for the closest
surface point of each. Through scipy's ``cKDTree.query`` (whose per-call set-up
dominates) and the interpreted scalar Newton that is slow for a per-tick query;
compiled here, it is not.

- :class:`NearestSample`: the exact nearest point of a fixed set (Euclidean, the lowest
  index among equally near points), by a uniform grid searched in rings of cells until
  no farther cell can hold a nearer point.
- :class:`SurfaceProbe`: ``surface.closest_point`` from a seed and the frame there:
  the core's :func:`~csa_cli.core.surface.patch_closest_point` and
  :func:`~csa_cli.core.surface.patch_frame` compiled.
- :func:`closest_point`, :func:`point_frame`: the core's one-point functions of the
  same names with the same results, their arithmetic compiled (for per-tick callers).
- :class:`ClosestPoints`: the scorers' batch of closest points (the run loops' score
  batches): each point's seed from the surface's KD-tree, then the same compiled
  function.

Where the process runs interpreted (:func:`csa_cli.accel.choose`), each is the same
code interpreted, with the same answers.
"""

from __future__ import annotations

import math

import numpy as np

from ..core import divisible as core_divisible
from ..core import scalar, surface
from ..core.surface import closest_point_seed, patch_closest_point, patch_frame
from . import compile_reference, compiled, register_jitable

#: The core's one-point surface functions and the helpers they call, registered for
#: compiled callers (these queries and the executor's tick, csa_cli.accel.tick).
SURFACE_HELPERS = (
    scalar.bisect_right,
    surface._row,
    surface.patch_value,
    surface.patch_derivatives,
    surface.patch_span,
    surface.patch_point,
    surface.patch_second,
    surface.patch_frame,
    surface.patch_closest_point,
)
for _fn in SURFACE_HELPERS:
    register_jitable(_fn)

#: grid cells at most (a few per point of a reference path of ~100k samples)
MAX_CELLS = 1 << 18
#: rings of cells searched at most (33^3 cells) before a query is the tree's
MAX_RINGS = 16


def _grid(points: np.ndarray):
    """(lo (3,), cell size, dims (3,) int64, cell start (n_cells + 1,) int64, point
    order (n,) int64, sorted points (n, 3)) of a uniform grid over ``points``."""
    lo = points.min(axis=0)
    ext = np.maximum(points.max(axis=0) - lo, 1e-9)
    n = len(points)
    # about two points a cell, at most MAX_CELLS cells
    cells = min(MAX_CELLS, max(1, n // 2))
    h = float((np.prod(ext) / cells) ** (1.0 / 3.0))
    h = max(h, float(ext.max()) / 256.0)  # (flat or thin sets: not too many cells)
    dims = np.minimum(np.floor(ext / h).astype(np.int64) + 1, 1 << 20)
    while int(np.prod(dims)) > MAX_CELLS:
        h *= 1.25
        dims = np.floor(ext / h).astype(np.int64) + 1
    idx = np.minimum(np.floor((points - lo) / h).astype(np.int64), dims - 1)
    cell = (idx[:, 0] * dims[1] + idx[:, 1]) * dims[2] + idx[:, 2]
    order = np.argsort(cell, kind="stable")  # (within a cell: ascending point index)
    start = np.zeros(int(np.prod(dims)) + 1, dtype=np.int64)
    np.add.at(start, cell + 1, 1)
    np.cumsum(start, out=start)
    return lo.astype(np.float64), h, dims, start, order.astype(np.int64), points[order].copy()


@register_jitable
def _ring_bound(g, c, n, r):
    """Cells (of size 1) from p's grid coordinate ``g`` to the cells of one axis more
    than ``r`` from p's cell ``c`` (of ``n``): inf when there are none."""
    b = np.inf
    if c - r - 1 >= 0:
        b = r + (g - c)
    if c + r + 1 <= n - 1:
        b = min(b, r + 1 - (g - c))
    return b


@register_jitable
def _outside(g, n):
    """Cells p's grid coordinate ``g`` lies outside [0, n] (0 inside)."""
    return max(0.0, max(-g, g - n))


def _nearest(lo, h, dims, start, order, pts, px, py, pz):
    """Index of the point of ``pts`` (sorted by cell; ``order`` their indices) nearest
    to (px, py, pz), the lowest index among equally near ones; -1 when MAX_RINGS rings
    of cells did not settle it (a point far from the set: the caller asks its tree)."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    gx, gy, gz = (px - lo[0]) / h, (py - lo[1]) / h, (pz - lo[2]) / h
    cx = min(max(int(math.floor(gx)), 0), nx - 1)
    cy = min(max(int(math.floor(gy)), 0), ny - 1)
    cz = min(max(int(math.floor(gz)), 0), nz - 1)
    # (a point outside the grid along one axis is at least that far from every point)
    ox2, oy2, oz2 = _outside(gx, nx) ** 2, _outside(gy, ny) ** 2, _outside(gz, nz) ** 2
    best, best_i = np.inf, -1
    r = 0
    while True:
        for ix in range(max(cx - r, 0), min(cx + r, nx - 1) + 1):
            edge_x = ix == cx - r or ix == cx + r
            for iy in range(max(cy - r, 0), min(cy + r, ny - 1) + 1):
                base = (ix * ny + iy) * nz
                if edge_x or iy == cy - r or iy == cy + r:  # a face: the whole column
                    z0, step = max(cz - r, 0), 1
                    z1 = min(cz + r, nz - 1)
                else:  # inside the faces: the column's two ends
                    z0, z1, step = cz - r, cz + r, max(2 * r, 1)
                iz = z0
                while iz <= z1:
                    if 0 <= iz < nz:
                        c = base + iz
                        for k in range(start[c], start[c + 1]):
                            dx, dy, dz = pts[k, 0] - px, pts[k, 1] - py, pts[k, 2] - pz
                            d = dx * dx + dy * dy + dz * dz
                            i = order[k]
                            if d < best or (d == best and i < best_i):
                                best, best_i = d, i
                    iz += step
        # a point in a cell beyond this ring along an axis is at least that axis's
        # bound away along it, and outside the grid's span along the other two
        bx = _ring_bound(gx, cx, nx, r)
        by = _ring_bound(gy, cy, ny, r)
        bz = _ring_bound(gz, cz, nz, r)
        if bx == np.inf and by == np.inf and bz == np.inf:
            break  # every cell searched
        lb = min(bx * bx + oy2 + oz2, min(by * by + ox2 + oz2, bz * bz + ox2 + oy2))
        if best < lb * (h * h):
            break
        r += 1
        if r > MAX_RINGS:
            return -1
    return best_i


_nearest = compiled(_nearest)


class NearestSample:
    """The nearest of a fixed set of 3-D points, exactly: the grid's answer (the lowest
    index among equally near points), or ``cKDTree``'s for a point far from the set
    (more than MAX_RINGS cells from any), which may pick another of equally near
    points.

    points : array, shape (n, 3)
    """

    def __init__(self, points):
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        if len(pts) == 0:
            raise ValueError("NearestSample: no points")
        self._pts = pts
        self._tree = None  # built at the first query the grid leaves to it
        self._args = _grid(pts)

    def _tree_query(self, p) -> int:
        if self._tree is None:
            from scipy.spatial import cKDTree

            self._tree = cKDTree(self._pts)
        return int(self._tree.query(p)[1])

    def __call__(self, p) -> int:
        """Index of the point nearest to ``p`` (3 floats or an array (3,))."""
        x, y, z = float(p[0]), float(p[1]), float(p[2])
        i = _nearest(*self._args, x, y, z)
        return int(i) if i >= 0 else self._tree_query((x, y, z))


def _probe(bu, bv, coeffs, px, py, pz, u, v):
    """Closest point from the seed (u, v) and the frame there: (u, v, r, n, signed
    distance of p along n)."""
    u, v, _ = patch_closest_point(bu, bv, coeffs, px, py, pz, u, v)
    r, _ru, _rv, n = patch_frame(bu, bv, coeffs, u, v)
    dist = (px - r[0]) * n[0] + (py - r[1]) * n[1] + (pz - r[2]) * n[2]
    return u, v, r, n, dist


_probe = compiled(_probe)
#: ``probe(*SurfaceProbe(surface).args, px, py, pz, u, v)``: what a SurfaceProbe's call
#: returns, with its float arguments as they are (a per-tick caller's shorter path)
probe = _probe


def _closest_many(bu, bv, coeffs, points, seeds):
    """(u, v) of the closest surface point of each point (n, 3) from its seed (n, 2)."""
    out = np.empty((points.shape[0], 2))
    for k in range(points.shape[0]):
        u, v, _ = patch_closest_point(
            bu, bv, coeffs, points[k, 0], points[k, 1], points[k, 2], seeds[k, 0], seeds[k, 1]
        )
        out[k, 0] = u
        out[k, 1] = v
    return out


_closest_many = compiled(_closest_many)


class ClosestPoints:
    """``surface.closest_points(surface, points)[0]`` for a batch of points, compiled:
    each point's seed from the same KD-tree of surface samples, then the core's scalar
    Newton (``patch_closest_point`` from that seed), compiled, point by point.

    The core's batch function takes the same Newton steps on arrays; its (u, v) can
    differ from the scalar's in the last bits (tests bound it)."""

    def __init__(self, surface):
        self.surface = surface
        self.args = surface.patches

    def __call__(self, points) -> np.ndarray:
        """(u, v) (n, 2) of the closest surface points of ``points`` (n, 3)."""
        p = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        tree, tuv = self.surface._seed_tree()
        _, k = tree.query(p)
        return _closest_many(*self.args, p, np.ascontiguousarray(tuv[k]))


class SurfaceProbe:
    """``surface.closest_point`` from a seed, and the point and normal there, compiled."""

    def __init__(self, surface):
        self.args = surface.patches

    def __call__(self, px: float, py: float, pz: float, u: float, v: float):
        """(u, v, r, n, signed distance of p along n) of the closest point from the seed."""
        return _probe(*self.args, float(px), float(py), float(pz), float(u), float(v))


_patch_closest_point = compile_reference(patch_closest_point)
_patch_frame = compile_reference(patch_frame)
#: :func:`csa_cli.core.divisible.nearest_in_window` compiled (the same index)
nearest_in_window = compile_reference(core_divisible.nearest_in_window)


def closest_point(surface, point, uv0=None) -> tuple[float, float, float]:
    """:func:`csa_cli.core.surface.closest_point` (the same (u, v, distance), bit for
    bit) with the Newton iteration compiled."""
    px, py, pz = float(point[0]), float(point[1]), float(point[2])
    u, v = closest_point_seed(surface, (px, py, pz)) if uv0 is None else uv0
    return _patch_closest_point(*surface.patches, px, py, pz, float(u), float(v))


def point_frame(surface, u: float, v: float):
    """:func:`csa_cli.core.surface.point_frame` (the same arrays, bit for bit) with the
    evaluation compiled: r, r_u, r_v, n, arrays of shape (3,)."""
    r, ru, rv, n = _patch_frame(*surface.patches, float(u), float(v))
    return np.array(r), np.array(ru), np.array(rv), np.array(n)


__all__ = [
    "ClosestPoints", "NearestSample", "SurfaceProbe", "closest_point", "nearest_in_window",
    "point_frame", "probe",
]  # fmt: skip
