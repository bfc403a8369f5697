"""Tensor-product B-spline surfaces (METHOD.md Eq. 5): evaluation, normals, projection.

    r(u, v) = sum_i sum_j N_{i,ku}(u) N_{j,kv}(v) p_ij,      (u, v) in [0, 1]^2

A :class:`Surface` holds the B-spline (degrees, clamped knot vectors, control net) and
the static correction frame of Eq. 6. At construction it also converts each knot span
to a power-basis polynomial patch, so that evaluating a point and all its partial
derivatives up to second order is two small matrix products, for one point as for a
million. Everything here is numpy/scipy; reading and writing files lives in
:mod:`csa_cli.files.surface_file`.

Conventions
-----------
- Parameters are clamped to the domain [0, 1] x [0, 1] before evaluation.
- ``derivatives`` returns an array ``D`` of shape (n, 3, 3, 3) where
  ``D[:, a, b]`` is d^(a+b) r / du^a dv^b (metres per parameter unit^(a+b));
  entries with a + b > 2 are left zero.
- The unit normal is ``r_u x r_v`` normalised: for the bundled work pieces and for
  fitted meshes, it points to the side the mesh's faces point to (the outside).
- One-point queries (:func:`point_at`, :func:`frame_at`, :func:`derivatives_at`,
  :func:`closest_point`) return tuples of floats. They call the ``patch_*`` functions,
  which work on the patch net (:attr:`Surface.patches`) in plain Python that numba
  compiles as it is: the executor's tick runs them compiled (:mod:`csa_cli.accel`).
  :func:`point_frame` is :func:`frame_at` as arrays.

The module is about 700 lines: the batch (vectorised) and one-point evaluations and
projections share the patch-net representation built in :class:`Surface`, and are
tested against each other.

Why this module is long: the surface model and every query the method makes of it
(points, derivatives, normals, the Eq. 6 frame, closest points, edges), written once on
the patch functions that the compiled tick also uses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.interpolate import BSpline, NdBSpline
from scipy.spatial import cKDTree

from .constants import (
    CLOSEST_POINT_MAX_ITER,
    CLOSEST_POINT_SEED_GRID,
    CLOSEST_POINT_TOL,
)
from .constants import CLOSEST_POINT_SEED_TABLE as SEED_TABLE
from .scalar import bisect_right

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(8)


@dataclass(frozen=True, eq=False)
class Surface:
    """A clamped tensor-product B-spline patch over [0, 1]^2.

    Parameters
    ----------
    degree : tuple of int
        (ku, kv), polynomial degree in u and v.
    knots_u, knots_v : array, shape (n_u + ku + 1,), (n_v + kv + 1,)
        Clamped, non-decreasing knot vectors with domain [0, 1].
    control_points : array, shape (n_u, n_v, 3), metres
    frame : array, shape (3, 3)
        Static correction frame (Eq. 6): columns are the world directions that input
        maps to u, v and the surface normal.
    """

    degree: tuple[int, int]
    knots_u: np.ndarray
    knots_v: np.ndarray
    control_points: np.ndarray
    frame: np.ndarray = field(default_factory=lambda: np.eye(3))
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        for name in ("knots_u", "knots_v", "control_points", "frame"):
            arr = np.array(getattr(self, name), dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "degree", (int(self.degree[0]), int(self.degree[1])))
        bu, su, mu = _power_basis_maps(self.knots_u, self.degree[0])
        bv, sv, mv = _power_basis_maps(self.knots_v, self.degree[1])
        p = self.control_points
        ku, kv = self.degree
        coeffs = np.empty((len(su), len(sv), ku + 1, kv + 1, 3))
        for i, (a, ma) in enumerate(zip(su, mu, strict=True)):
            for j, (b, mb) in enumerate(zip(sv, mv, strict=True)):
                block = p[a : a + ku + 1, b : b + kv + 1]
                coeffs[i, j] = np.einsum("ia,abk,jb->ijk", ma, block, mb)
        for arr in (bu, bv, coeffs):
            arr.setflags(write=False)
        net = np.ascontiguousarray(coeffs.transpose(0, 1, 4, 2, 3))
        net.setflags(write=False)
        self._cache.update(
            spline=NdBSpline((self.knots_u, self.knots_v), p, self.degree),
            breaks_u=bu,
            breaks_v=bv,
            coeffs=coeffs,
            patches=(bu, bv, net),
            # the same values as lists: indexing them is several times faster than
            # indexing arrays in interpreted Python (the one-point functions below)
            patch_lists=(bu.tolist(), bv.tolist(), net.tolist()),
        )

    @property
    def patches(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The surface as a net of power-basis polynomial patches, one per knot span.

        Returns
        -------
        breaks_u : array, shape (n_su + 1,)
            Span boundaries in u (0 ... 1); likewise ``breaks_v``, shape (n_sv + 1,).
        breaks_v : array, shape (n_sv + 1,)
        coeffs : array, shape (n_su, n_sv, 3, ku + 1, kv + 1)
            ``coeffs[i, j, k, a, b]``: the coefficient (metres) of ``s_u^a s_v^b`` in
            coordinate k of patch (i, j), ``s_u``, ``s_v`` the local parameters in
            [0, 1] of the span.

        The ``patch_*`` functions of this module take these three arrays (float64,
        C-contiguous, read-only), or the same values as nested lists.
        """
        return self._cache["patches"]

    @property
    def shape(self) -> tuple[int, int]:
        """(n_u, n_v): size of the control net."""
        return self.control_points.shape[0], self.control_points.shape[1]

    # -- lazily built helpers ----------------------------------------------------------
    def _seed_tree(self):
        if "tree" not in self._cache:
            g = np.linspace(0.0, 1.0, CLOSEST_POINT_SEED_GRID)
            uu, vv = np.meshgrid(g, g, indexing="ij")
            uv = np.column_stack([uu.ravel(), vv.ravel()])
            pts = evaluate(self, uv[:, 0], uv[:, 1])
            self._cache["tree"] = cKDTree(pts)
            self._cache["tree_uv"] = uv
        return self._cache["tree"], self._cache["tree_uv"]

    def _plane_seed(self):
        """Look-up seed for cold closest-point queries, or None.

        Where the surface is a height field over its correction frame's plane (every
        sample's normal within 78 degrees of the frame's n), the foot of a point is
        found by projecting it onto that plane: a table over the plane's bounding box
        (SEED_TABLE x SEED_TABLE cells) holds the (u, v) of the sample nearest each
        cell centre. Costs two dot products instead of a KD-tree query.
        """
        if "lut" not in self._cache:
            tree, uv = self._seed_tree()
            pts = tree.data
            f = np.asarray(self.frame, dtype=float)
            eu, ev, n = f[:, 0], f[:, 1], f[:, 2]
            d = derivatives(self, uv[:, 0], uv[:, 1], order=1)
            nrm = np.cross(d[:, 1, 0], d[:, 0, 1])
            nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
            if np.min(nrm @ n) < 0.2:
                self._cache["lut"] = None
                return None
            o = pts.mean(axis=0)
            st = np.column_stack([(pts - o) @ eu, (pts - o) @ ev])
            lo, hi = st.min(axis=0), st.max(axis=0)
            k = SEED_TABLE
            cs = lo[0] + (np.arange(k) + 0.5) * (hi[0] - lo[0]) / k
            ct = lo[1] + (np.arange(k) + 0.5) * (hi[1] - lo[1]) / k
            gs, gt = np.meshgrid(cs, ct, indexing="ij")
            _, near = cKDTree(st).query(np.column_stack([gs.ravel(), gt.ravel()]))
            table = uv[near].reshape(k, k, 2).tolist()
            scale = (k / (hi[0] - lo[0]), k / (hi[1] - lo[1]))
            self._cache["lut"] = (o.tolist(), eu.tolist(), ev.tolist(), lo.tolist(), scale,
                                  table)  # fmt: skip
        return self._cache["lut"]


# ------------------------------------------------------------------------------------
# construction helpers


def clamped_uniform_knots(n_ctrl: int, degree: int) -> np.ndarray:
    """Clamped knot vector with uniform interior knots on [0, 1].

    Parameters
    ----------
    n_ctrl : int
        Number of control points (>= degree + 1).
    degree : int

    Returns
    -------
    array, shape (n_ctrl + degree + 1,)
    """
    n_inner = n_ctrl - degree - 1
    inner = np.arange(1, n_inner + 1) / (n_inner + 1)
    return np.concatenate([np.zeros(degree + 1), inner, np.ones(degree + 1)])


def _power_basis_maps(knots: np.ndarray, k: int):
    """Per knot span: the first active control point and the matrix taking the k + 1
    active control values to power-basis coefficients in the local span parameter.

    Returns
    -------
    breaks : array, shape (n_spans + 1,)
    starts : list of int, length n_spans
    maps : array, shape (n_spans, k + 1, k + 1)
    """
    breaks = np.unique(knots[k : len(knots) - k])
    n_ctrl = len(knots) - k - 1
    nodes = (np.arange(k + 1) + 0.5) / (k + 1)
    vander_inv = np.linalg.inv(np.vander(nodes, k + 1, increasing=True))
    basis = BSpline(knots, np.eye(n_ctrl), k, extrapolate=False)
    starts, maps = [], []
    for lo, hi in zip(breaks[:-1], breaks[1:], strict=True):
        mu = int(np.searchsorted(knots, lo, side="right")) - 1
        start = mu - k
        vals = basis(lo + nodes * (hi - lo))[:, start : start + k + 1]
        starts.append(start)
        maps.append(vander_inv @ vals)
    return breaks, starts, np.array(maps)


# ------------------------------------------------------------------------------------
# evaluation


def _local(breaks: np.ndarray, x: np.ndarray):
    """Span index and local parameter in [0, 1] for parameters x (clamped to [0, 1])."""
    x = np.clip(x, 0.0, 1.0)
    idx = np.searchsorted(breaks, x, side="right") - 1
    idx = np.clip(idx, 0, len(breaks) - 2)
    lo = breaks[idx]
    h = breaks[idx + 1] - lo
    return idx, (x - lo) / h, h


def _power_rows(s: np.ndarray, h: np.ndarray, k: int, order: int) -> np.ndarray:
    """Rows [d^a/dx^a of (1, s, s^2, ..., s^k)] for a = 0..order, in global units.

    Returns
    -------
    array, shape (n, order + 1, k + 1)
    """
    n = s.shape[0]
    out = np.zeros((n, order + 1, k + 1))
    powers = s[:, None] ** np.arange(k + 1)
    out[:, 0] = powers
    for a in range(1, order + 1):
        for e in range(a, k + 1):
            fall = float(np.prod(np.arange(e - a + 1, e + 1)))
            out[:, a, e] = fall * powers[:, e - a]
        out[:, a] /= h[:, None] ** a
    return out


def derivatives(surf: Surface, u, v, order: int = 2) -> np.ndarray:
    """Point and partial derivatives of the surface.

    Parameters
    ----------
    surf : Surface
    u, v : array_like, shape (n,)
        Parameters; clamped to [0, 1].
    order : int
        Highest derivative order in each parameter (0, 1 or 2).

    Returns
    -------
    array, shape (n, order + 1, order + 1, 3)
        ``D[:, a, b]`` = d^(a+b) r / du^a dv^b, metres per parameter unit^(a+b).
    """
    u = np.atleast_1d(np.asarray(u, dtype=float))
    v = np.atleast_1d(np.asarray(v, dtype=float))
    c = surf._cache
    ku, kv = surf.degree
    iu, su, hu = _local(c["breaks_u"], u)
    iv, sv, hv = _local(c["breaks_v"], v)
    ru = _power_rows(su, hu, ku, order)
    rv = _power_rows(sv, hv, kv, order)
    out = np.empty((u.shape[0], order + 1, order + 1, 3))
    # process in chunks to bound the gathered-coefficient memory
    step = 65536
    for lo in range(0, u.shape[0], step):
        sl = slice(lo, lo + step)
        cf = c["coeffs"][iu[sl], iv[sl]]  # (m, ku+1, kv+1, 3)
        tmp = np.matmul(ru[sl], cf.reshape(cf.shape[0], ku + 1, -1))  # (m, o, (kv+1)*3)
        tmp = tmp.reshape(cf.shape[0], order + 1, kv + 1, 3)
        out[sl] = np.matmul(rv[sl][:, None], tmp)  # (m, o, o, 3)
    return out


def evaluate(surf: Surface, u, v) -> np.ndarray:
    """Surface points r(u, v).

    Parameters
    ----------
    u, v : array_like, shape (n,)

    Returns
    -------
    array, shape (n, 3), metres
    """
    u = np.clip(np.atleast_1d(np.asarray(u, dtype=float)), 0.0, 1.0)
    v = np.clip(np.atleast_1d(np.asarray(v, dtype=float)), 0.0, 1.0)
    return surf._cache["spline"](np.column_stack([u, v]))


def normals(surf: Surface, u, v) -> np.ndarray:
    """Unit normals r_u x r_v / |r_u x r_v|, shape (n, 3)."""
    d = derivatives(surf, u, v, order=1)
    n = np.cross(d[:, 1, 0], d[:, 0, 1])
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def point_frame(surf: Surface, u: float, v: float):
    """Point, first derivatives and unit normal at one (u, v), as arrays.

    Returns
    -------
    r, r_u, r_v, n : arrays, shape (3,)
        As :func:`frame_at`.
    """
    r, ru, rv, n = frame_at(surf, float(u), float(v))
    return np.array(r), np.array(ru), np.array(rv), np.array(n)


# ------------------------------------------------------------------------------------
# one point on the patch net: plain Python on floats and float64 arrays
#
# These functions take the surface as its patch net, ``(breaks_u, breaks_v, coeffs)``
# (:attr:`Surface.patches`), and are written so that numba compiles them as they are
# (:mod:`csa_cli.accel` does, for the executor's tick): loops, float arithmetic and
# ``math``, tuples of floats out.


def _row(row, sv: float):
    """One row of a patch coordinate's coefficients (of ``s_v^b``, b = 0..kv) at local
    s_v, by Horner's scheme: (value, d/ds_v, d^2/ds_v^2)."""
    kv = len(row) - 1
    c = row[kv]
    t = c
    w = float(kv) * c
    x = float(kv * (kv - 1)) * c
    for b in range(kv - 1, -1, -1):
        c = row[b]
        t = t * sv + c
        if b >= 1:
            w = w * sv + float(b) * c
        if b >= 2:
            x = x * sv + float(b * (b - 1)) * c
    return t, w, x


def patch_value(coef, su: float, sv: float) -> float:
    """One coordinate of a patch at local (s_u, s_v), by Horner's scheme; ``coef``:
    its coefficients, ``coef[a][b]`` of ``s_u^a s_v^b`` (``coeffs[i][j][k]`` of
    :attr:`Surface.patches`)."""
    ku = len(coef) - 1
    r = 0.0
    for a in range(ku, -1, -1):
        t = _row(coef[a], sv)[0]
        r = t if a == ku else r * su + t
    return r


def patch_derivatives(coef, su: float, sv: float):
    """One coordinate of a patch (as :func:`patch_value`) and its partial derivatives
    in the *local* parameters at (s_u, s_v): (r, r_u, r_v, r_uu, r_uv, r_vv), Horner's
    scheme in s_u over the rows' values and derivatives in s_v."""
    ku = len(coef) - 1
    r = ru = rv = ruu = ruv = rvv = 0.0
    for a in range(ku, -1, -1):
        t, w, x = _row(coef[a], sv)
        fa, fa2 = float(a), float(a * (a - 1))
        if a == ku:
            r, rv, rvv = t, w, x
            ru, ruv, ruu = fa * t, fa * w, fa2 * t
        else:
            r = r * su + t
            rv = rv * su + w
            rvv = rvv * su + x
            if a >= 1:
                ru = ru * su + fa * t
                ruv = ruv * su + fa * w
            if a >= 2:
                ruu = ruu * su + fa2 * t
    return r, ru, rv, ruu, ruv, rvv


def patch_span(breaks_u, breaks_v, u: float, v: float):
    """Patch of one (u, v), clamped to the domain: (i, j, s_u, s_v, 1/h_u, 1/h_v), the
    local parameters in [0, 1] and the reciprocal span lengths."""
    u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
    v = 0.0 if v < 0.0 else (1.0 if v > 1.0 else v)
    last_u = len(breaks_u) - 2
    last_v = len(breaks_v) - 2
    i = bisect_right(breaks_u, u) - 1
    i = 0 if i < 0 else (last_u if i > last_u else i)
    j = bisect_right(breaks_v, v) - 1
    j = 0 if j < 0 else (last_v if j > last_v else j)
    lo_u, lo_v = breaks_u[i], breaks_v[j]
    hu, hv = breaks_u[i + 1] - lo_u, breaks_v[j + 1] - lo_v
    return i, j, (u - lo_u) / hu, (v - lo_v) / hv, 1.0 / hu, 1.0 / hv


def patch_point(breaks_u, breaks_v, coeffs, u: float, v: float):
    """Surface point r(u, v), (u, v) clamped to [0, 1]: a tuple of 3 floats, metres."""
    i, j, su, sv, _iu, _iv = patch_span(breaks_u, breaks_v, u, v)
    p = coeffs[i][j]
    return (
        patch_value(p[0], su, sv),
        patch_value(p[1], su, sv),
        patch_value(p[2], su, sv),
    )


def patch_second(breaks_u, breaks_v, coeffs, u: float, v: float):
    """(r, r_u, r_v, r_uu, r_uv, r_vv) of the x, y and z coordinates at (u, v): three
    tuples of 6 floats, metres per parameter unit^(order)."""
    i, j, su, sv, iu, iv = patch_span(breaks_u, breaks_v, u, v)
    p = coeffs[i][j]
    rx, ux, vx, uux, uvx, vvx = patch_derivatives(p[0], su, sv)
    ry, uy, vy, uuy, uvy, vvy = patch_derivatives(p[1], su, sv)
    rz, uz, vz, uuz, uvz, vvz = patch_derivatives(p[2], su, sv)
    iuu, iuv, ivv = iu * iu, iu * iv, iv * iv
    return (
        (rx, ux * iu, vx * iv, uux * iuu, uvx * iuv, vvx * ivv),
        (ry, uy * iu, vy * iv, uuy * iuu, uvy * iuv, vvy * ivv),
        (rz, uz * iu, vz * iv, uuz * iuu, uvz * iuv, vvz * ivv),
    )


def patch_frame(breaks_u, breaks_v, coeffs, u: float, v: float):
    """Point, first derivatives and unit normal ``r_u x r_v / |r_u x r_v|`` at (u, v):
    four tuples of 3 floats."""
    (rx, ax, bx, _, _, _), (ry, ay, by, _, _, _), (rz, az, bz, _, _, _) = patch_second(
        breaks_u, breaks_v, coeffs, u, v
    )
    nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    k = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
    return (rx, ry, rz), (ax, ay, az), (bx, by, bz), (nx * k, ny * k, nz * k)


def patch_closest_point(breaks_u, breaks_v, coeffs, px, py, pz, u, v):
    """Closest surface point to (px, py, pz) from the seed (u, v) (clamped to [0, 1]).

    Newton's method on the squared distance (Gauss-Newton where the Hessian is not
    positive definite), each step clamped to the domain, until a step is shorter than
    ``CLOSEST_POINT_TOL`` or after ``CLOSEST_POINT_MAX_ITER`` steps.

    Returns
    -------
    u, v, distance : float
        distance in metres.
    """
    u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
    v = 0.0 if v < 0.0 else (1.0 if v > 1.0 else v)
    for _ in range(CLOSEST_POINT_MAX_ITER):
        (rx, ux, vx, uux, uvx, vvx), (ry, uy, vy, uuy, uvy, vvy), (rz, uz, vz, uuz, uvz, vvz) = (
            patch_second(breaks_u, breaks_v, coeffs, u, v)
        )
        ex, ey, ez = rx - px, ry - py, rz - pz
        g0 = ex * ux + ey * uy + ez * uz
        g1 = ex * vx + ey * vy + ez * vz
        a00 = ux * ux + uy * uy + uz * uz
        a01 = ux * vx + uy * vy + uz * vz
        a11 = vx * vx + vy * vy + vz * vz
        h00 = a00 + ex * uux + ey * uuy + ez * uuz
        h01 = a01 + ex * uvx + ey * uvy + ez * uvz
        h11 = a11 + ex * vvx + ey * vvy + ez * vvz
        det = h00 * h11 - h01 * h01
        if h00 <= 0.0 or det <= 1e-12 * (a00 * a11):  # not convex here: Gauss-Newton
            h00, h01, h11 = a00, a01, a11
            det = h00 * h11 - h01 * h01
        un = u - (h11 * g0 - h01 * g1) / det
        vn = v - (h00 * g1 - h01 * g0) / det
        un = 0.0 if un < 0.0 else (1.0 if un > 1.0 else un)
        vn = 0.0 if vn < 0.0 else (1.0 if vn > 1.0 else vn)
        du, dv = un - u, vn - v
        u, v = un, vn
        if abs(du) + abs(dv) < CLOSEST_POINT_TOL:
            # quadratic convergence: the parameter error left is of order step^2; the
            # residual is updated to first order instead of evaluated again
            ex += ux * du + vx * dv
            ey += uy * du + vy * dv
            ez += uz * du + vz * dv
            return u, v, math.sqrt(ex * ex + ey * ey + ez * ez)
    x, y, z = patch_point(breaks_u, breaks_v, coeffs, u, v)
    return u, v, math.sqrt((x - px) ** 2 + (y - py) ** 2 + (z - pz) ** 2)


# ------------------------------------------------------------------------------------
# one point on a Surface


def point_at(surf: Surface, u: float, v: float) -> tuple[float, float, float]:
    """Surface point r(u, v) at one parameter pair (clamped to [0, 1]).

    Returns
    -------
    tuple of 3 floats
        Metres.
    """
    return patch_point(*surf._cache["patch_lists"], float(u), float(v))


def frame_at(surf: Surface, u: float, v: float):
    """Point, first derivatives and unit normal at one (u, v) (clamped to [0, 1]).

    Returns
    -------
    r, r_u, r_v, n : tuples of 3 floats
        Metres, metres per parameter unit (twice), and the unit normal
        ``r_u x r_v / |r_u x r_v|``.
    """
    return patch_frame(*surf._cache["patch_lists"], float(u), float(v))


def derivatives_at(surf: Surface, u: float, v: float):
    """Point and partial derivatives up to second order at one (u, v) (clamped).

    Returns
    -------
    r, r_u, r_v, r_uu, r_uv, r_vv : tuples of 3 floats
        Metres per parameter unit^(order).
    """
    return tuple(zip(*patch_second(*surf._cache["patch_lists"], float(u), float(v)), strict=True))


def closest_point_seed(surf: Surface, point) -> tuple[float, float]:
    """Starting (u, v) for a cold closest-point query of one 3-D point.

    Where the surface is a height field over its frame's plane, the look-up table of
    :meth:`Surface._plane_seed`; otherwise the nearest of a grid of surface samples
    (KD-tree).
    """
    px, py, pz = float(point[0]), float(point[1]), float(point[2])
    lut = surf._plane_seed()
    if lut is not None:
        (ox, oy, oz), eu, ev, lo, scale, table = lut
        qx, qy, qz = px - ox, py - oy, pz - oz
        i = int(((qx * eu[0] + qy * eu[1] + qz * eu[2]) - lo[0]) * scale[0])
        j = int(((qx * ev[0] + qy * ev[1] + qz * ev[2]) - lo[1]) * scale[1])
        last = SEED_TABLE - 1
        u, v = table[min(max(i, 0), last)][min(max(j, 0), last)]
        return u, v
    tree, tuv = surf._seed_tree()
    _, k = tree.query([px, py, pz])
    return float(tuv[k, 0]), float(tuv[k, 1])


def closest_point(surf: Surface, point, uv0=None) -> tuple[float, float, float]:
    """Closest surface point to one 3-D point (:func:`patch_closest_point`).

    Parameters
    ----------
    point : array_like, shape (3,), metres
    uv0 : array_like, shape (2,), optional
        Starting parameters (e.g. the previous tick's answer), clamped to [0, 1];
        default :func:`closest_point_seed`.

    Returns
    -------
    u, v, distance : float
        distance in metres.
    """
    px, py, pz = float(point[0]), float(point[1]), float(point[2])
    u, v = closest_point_seed(surf, (px, py, pz)) if uv0 is None else uv0
    return patch_closest_point(*surf._cache["patch_lists"], px, py, pz, float(u), float(v))


def closest_points(surf: Surface, points, uv0=None, iterations: int = CLOSEST_POINT_MAX_ITER):
    """Closest surface points to many 3-D points (vectorised Newton, clamped).

    Parameters
    ----------
    points : array, shape (n, 3), metres
    uv0 : array, shape (n, 2), optional
        Starting parameters; by default seeded from a KD-tree of surface samples.
    iterations : int
        Newton iterations at most.

    Returns
    -------
    uv : array, shape (n, 2)
    distance : array, shape (n,), metres
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if uv0 is None:
        tree, tuv = surf._seed_tree()
        _, k = tree.query(p)
        uv = tuv[k].copy()
    else:
        uv = np.array(uv0, dtype=float).reshape(-1, 2)
    active = np.arange(len(p))
    for _ in range(iterations):
        if active.size == 0:
            break
        d = derivatives(surf, uv[active, 0], uv[active, 1], order=2)
        e = d[:, 0, 0] - p[active]
        su, sv = d[:, 1, 0], d[:, 0, 1]
        g0 = np.einsum("ij,ij->i", e, su)
        g1 = np.einsum("ij,ij->i", e, sv)
        a00 = np.einsum("ij,ij->i", su, su)
        a01 = np.einsum("ij,ij->i", su, sv)
        a11 = np.einsum("ij,ij->i", sv, sv)
        h00 = a00 + np.einsum("ij,ij->i", e, d[:, 2, 0])
        h01 = a01 + np.einsum("ij,ij->i", e, d[:, 1, 1])
        h11 = a11 + np.einsum("ij,ij->i", e, d[:, 0, 2])
        det = h00 * h11 - h01 * h01
        bad = (det <= 1e-30 * (np.abs(h00 * h11) + 1e-300)) | (h00 <= 0.0)
        h00 = np.where(bad, a00, h00)
        h01 = np.where(bad, a01, h01)
        h11 = np.where(bad, a11, h11)
        det = h00 * h11 - h01 * h01
        du = -(h11 * g0 - h01 * g1) / det
        dv = -(h00 * g1 - h01 * g0) / det
        new = np.clip(uv[active] + np.column_stack([du, dv]), 0.0, 1.0)
        step = np.abs(new - uv[active]).sum(axis=1)
        uv[active] = new
        active = active[step >= CLOSEST_POINT_TOL]
    dist = np.linalg.norm(evaluate(surf, uv[:, 0], uv[:, 1]) - p, axis=1)
    return uv, dist


# ------------------------------------------------------------------------------------
# edges, meshes


def edge_distance(surf: Surface, u, v):
    """Distance from (u, v) to the nearest edge of the domain.

    Parameters
    ----------
    u, v : array_like, shape (n,)

    Returns
    -------
    param : array, shape (n,)
        min(u, 1 - u, v, 1 - v): distance in parameter units.
    metric : array, shape (n,), metres
        Arc length along the iso-parameter line to the nearest of the four edges
        (Gauss-Legendre quadrature of |r_u| or |r_v|).
    """
    u = np.clip(np.atleast_1d(np.asarray(u, dtype=float)), 0.0, 1.0)
    v = np.clip(np.atleast_1d(np.asarray(v, dtype=float)), 0.0, 1.0)
    param = np.minimum.reduce([u, 1.0 - u, v, 1.0 - v])
    n = u.shape[0]
    w = 0.5 * (_GAUSS_X + 1.0)  # quadrature nodes in [0, 1]
    lengths = []
    for a, b, along_u in ((0.0, u, True), (u, 1.0, True), (0.0, v, False), (v, 1.0, False)):
        a_ = np.broadcast_to(a, (n,))
        b_ = np.broadcast_to(b, (n,))
        t = a_[:, None] + (b_ - a_)[:, None] * w[None, :]  # (n, 8)
        if along_u:
            uu, vv = t.ravel(), np.repeat(v, len(w))
        else:
            uu, vv = np.repeat(u, len(w)), t.ravel()
        d = derivatives(surf, uu, vv, order=1)
        speed = np.linalg.norm(d[:, 1, 0] if along_u else d[:, 0, 1], axis=1).reshape(n, -1)
        lengths.append(0.5 * (b_ - a_) * (speed @ _GAUSS_W))
    return param, np.minimum.reduce(lengths)


def to_mesh(surf: Surface, n_u: int = 64, n_v: int = 64):
    """Triangulate the surface on a regular parameter grid.

    Returns
    -------
    vertices : array, shape (n_u * n_v, 3), metres
    faces : array, shape (2 (n_u - 1)(n_v - 1), 3), int
        Counter-clockwise seen from the normal side.
    """
    gu = np.linspace(0.0, 1.0, n_u)
    gv = np.linspace(0.0, 1.0, n_v)
    uu, vv = np.meshgrid(gu, gv, indexing="ij")
    verts = evaluate(surf, uu.ravel(), vv.ravel())
    idx = np.arange(n_u * n_v).reshape(n_u, n_v)
    a = idx[:-1, :-1].ravel()
    b = idx[1:, :-1].ravel()
    c = idx[1:, 1:].ravel()
    d = idx[:-1, 1:].ravel()
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return verts, faces


def transformed(surf: Surface, rotation, translation) -> Surface:
    """The surface moved rigidly: p -> R p + t (control points and frame).

    B-splines are affine invariant, so moving the control net moves the surface
    exactly. Use it to place a part's surface (part coordinates) in the world.

    Parameters
    ----------
    rotation : array, shape (3, 3)
    translation : array, shape (3,), metres
    """
    r = np.asarray(rotation, dtype=float)
    t = np.asarray(translation, dtype=float)
    return Surface(
        surf.degree, surf.knots_u, surf.knots_v, surf.control_points @ r.T + t, r @ surf.frame
    )
