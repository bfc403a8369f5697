"""Fit a B-spline surface to the vertices of an open mesh patch; the Eq. 6 frame.

The fit (``fit_surface``):

1. Best-fit plane of the points (SVD); the normal is oriented to the side the mesh's
   face normals point to, so the fitted surface normal points outward.
2. In-plane axes from the minimum-area bounding rectangle of the projected points
   (rotating calipers on the convex hull), u along the rectangle side nearest the
   global x axis; (u, v) = position in that rectangle, scaled to [0, 1]^2.
3. Clamped, uniform knot vectors; B-spline basis rows from ``BSpline.design_matrix``;
   sparse normal equations built one dense block per knot-span pair; regularised
   linear least squares with a second-difference (bending) penalty on the control net:

       min_P  (1/N) sum_k |r(u_k, v_k) - x_k|^2  +  lambda * |D P|^2 / n_ctrl

   solved with a sparse direct solve (``scipy.sparse.linalg.spsolve``).
4. Parameter correction, each followed by a refit: first towards arc-length
   parameters (``arc_length_parameters``), then foot points: a few vectorised Newton
   steps move each (u_k, v_k) to the closest point of x_k on the current surface.

The reported error is the distance from each vertex to its closest surface point.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.interpolate import BSpline
from scipy.optimize import minimize
from scipy.sparse.linalg import spsolve
from scipy.spatial import ConvexHull, QhullError

from .frames import matrix_from_rotvec
from .surface import Surface, clamped_uniform_knots, closest_points, derivatives


class FitError(ValueError):
    """The points cannot be fitted as asked (the message says why)."""


@dataclass(frozen=True)
class FitResult:
    """A fitted surface and how well it fits.

    Attributes
    ----------
    surface : Surface
    uv : array, shape (n, 2)
        Final parameters of each input point.
    rms, max : float
        RMS and maximum point-to-surface distance, metres.
    """

    surface: Surface
    uv: np.ndarray
    rms: float
    max: float


def plane_axes(points: np.ndarray, normal_hint: np.ndarray | None = None):
    """Best-fit plane (centroid, orthonormal in-plane axes e_u, e_v, normal n).

    Parameters
    ----------
    points : array, shape (n, 3)
    normal_hint : array, shape (3,), optional
        The returned normal is flipped to have a non-negative dot with this.

    Returns
    -------
    centroid : array, shape (3,)
    axes : array, shape (3, 3)
        Rows e_u, e_v, n with e_u x e_v = n.
    """
    c = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - c, full_matrices=False)
    n = vt[2]
    if normal_hint is not None and float(n @ normal_hint) < 0.0:
        n = -n
    elif normal_hint is None and n[2] < 0.0:
        n = -n
    # in-plane rectangle of minimum area, from the convex hull of the projection
    a = vt[0] - (vt[0] @ n) * n
    a /= np.linalg.norm(a)
    b = np.cross(n, a)
    q = (points - c) @ np.column_stack([a, b])
    try:
        hull = q[ConvexHull(q).vertices]
    except QhullError as exc:
        raise FitError("points are degenerate (collinear or coincident)") from exc
    edges = np.diff(np.vstack([hull, hull[:1]]), axis=0)
    angles = np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2)
    best = None
    for ang in np.unique(np.round(angles, 12)):
        rot = np.array([[np.cos(ang), np.sin(ang)], [-np.sin(ang), np.cos(ang)]])
        r = hull @ rot.T
        area = np.ptp(r[:, 0]) * np.ptp(r[:, 1])
        if best is None or area < best[0] - 1e-15:
            best = (area, ang)
    ang = best[1]
    cand = [
        np.cos(ang) * a + np.sin(ang) * b,
        -np.sin(ang) * a + np.cos(ang) * b,
    ]
    cand += [-cand[0], -cand[1]]
    # u axis: the rectangle direction closest to global x (ties: global y)
    scores = [(float(e @ [1.0, 0.0, 0.0]), float(e @ [0.0, 1.0, 0.0])) for e in cand]
    eu = cand[max(range(4), key=lambda k: (round(scores[k][0], 9), scores[k][1]))]
    ev = np.cross(n, eu)
    return c, np.stack([eu, ev, n])


def _basis_rows(knots: np.ndarray, k: int, x: np.ndarray):
    """Non-zero B-spline basis values per parameter.

    Returns
    -------
    first : array, shape (n,), int
        Index of the first non-zero basis function (the span's first control point).
    values : array, shape (n, k + 1)
    """
    x = np.clip(x, 0.0, 1.0)
    m = BSpline.design_matrix(x, knots, k).tocsr()
    m.sort_indices()
    counts = np.diff(m.indptr)
    if not np.all(counts == k + 1):  # scipy stores k + 1 entries per row; be safe
        dense = m.toarray()
        first = np.clip(np.argmax(dense > 0, axis=1), 0, dense.shape[1] - k - 1)
        values = dense[np.arange(len(x))[:, None], first[:, None] + np.arange(k + 1)]
        return first, values
    cols = m.indices.reshape(-1, k + 1)
    return cols[:, 0].copy(), m.data.reshape(-1, k + 1)


def _normal_equations(tu, ku, tv, kv, uv: np.ndarray, x: np.ndarray):
    """(A^T A) / N as a sparse matrix and (A^T X) / N, for the tensor-product design A.

    Every row of A is kron(b_u, b_v) with (ku+1)(kv+1) non-zeros at columns fixed by
    the knot spans of (u, v). Points are grouped by span pair; each group adds one dense
    block W^T W, so the cost is one small matrix product per span pair instead of a
    sparse product over N rows.
    """
    n = len(x)
    nu, nv = len(tu) - ku - 1, len(tv) - kv - 1
    fu, bu = _basis_rows(tu, ku, uv[:, 0])
    fv, bv = _basis_rows(tv, kv, uv[:, 1])
    w = (bu[:, :, None] * bv[:, None, :]).reshape(n, -1)  # (n, (ku+1)(kv+1))
    key = fu * nv + fv
    order = np.argsort(key, kind="stable")
    keys, starts = np.unique(key[order], return_index=True)
    ends = np.append(starts[1:], n)
    local = (np.arange(ku + 1)[:, None] * nv + np.arange(kv + 1)[None, :]).ravel()
    rows, cols, vals = [], [], []
    rhs = np.zeros((nu * nv, 3))
    for k0, lo, hi in zip(keys, starts, ends, strict=True):
        idx = order[lo:hi]
        wg = w[idx]
        c = k0 + local
        rows.append(np.repeat(c, len(c)))
        cols.append(np.tile(c, len(c)))
        vals.append((wg.T @ wg).ravel())
        rhs[c] += wg.T @ x[idx]
    lhs = sp.coo_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
        shape=(nu * nv, nu * nv),
    ).tocsr()
    return lhs / n, rhs / n


def arc_length_parameters(surf: Surface, uv: np.ndarray, n_lines: int = 9, n_samples: int = 129):
    """Map parameters through the surface's mean normalised arc length along u and v.

    u' = F(u), F(u) = mean over iso-lines v = const of s(u) / s(1), s the arc length
    from u = 0 (likewise v' = G(v)). Monotone, F(0) = 0, F(1) = 1; the identity for
    surfaces already parameterised by arc length.

    Parameters
    ----------
    uv : array, shape (n, 2)

    Returns
    -------
    array, shape (n, 2)
    """
    g = np.linspace(0.0, 1.0, n_samples)
    lines = (np.arange(n_lines) + 0.5) / n_lines
    out = np.empty_like(uv)
    for axis in (0, 1):
        a, b = np.meshgrid(g, lines, indexing="ij")
        u, v = (a, b) if axis == 0 else (b, a)
        d = derivatives(surf, u.ravel(), v.ravel(), order=1)
        speed = np.linalg.norm(d[:, 1, 0] if axis == 0 else d[:, 0, 1], axis=1)
        speed = speed.reshape(n_samples, n_lines)
        seg = 0.5 * (speed[1:] + speed[:-1]) * np.diff(g)[:, None]
        cum = np.vstack([np.zeros((1, n_lines)), np.cumsum(seg, axis=0)])
        mean = (cum / cum[-1]).mean(axis=1)
        out[:, axis] = np.interp(uv[:, axis], g, mean)
    return out


def _second_difference(n: int) -> sp.csr_matrix:
    return sp.diags([1.0, -2.0, 1.0], [0, 1, 2], shape=(max(n - 2, 1), n)).tocsr()


def fit_surface(
    points,
    faces=None,
    degree: tuple[int, int] = (3, 3),
    n_ctrl: tuple[int, int] = (16, 16),
    smoothing: float = 1e-6,
    corrections: int = 2,
) -> FitResult:
    """Fit a clamped tensor-product B-spline to the points of an open patch.

    Parameters
    ----------
    points : array, shape (n, 3), metres
    faces : array, shape (m, 3), int, optional
        Triangles of the source mesh: they orient the surface (its normal points to
        the side the faces' normals point to) and are checked for folds.
    degree : (int, int)
        Degrees (ku, kv), 1..5.
    n_ctrl : (int, int)
        Control net size (n_u, n_v), each >= degree + 1.
    smoothing : float
        lambda >= 0: weight of the bending penalty (see module docstring).
    corrections : int
        Parameter-correction iterations after the first fit.

    Returns
    -------
    FitResult

    Raises
    ------
    FitError
        Too few points for the net, degenerate points, or a patch that folds over its
        best-fit plane (not a height field over it).
    """
    x = np.asarray(points, dtype=float)
    (ku, kv), (nu, nv) = degree, n_ctrl
    if x.shape[0] < nu * nv:
        raise FitError(
            f"{x.shape[0]} vertices are too few for a {nu}x{nv} control net "
            f"(need at least {nu * nv})"
        )
    hint = None
    if faces is not None and len(faces):
        faces = np.asarray(faces, dtype=np.int64)
        tri = x[faces]
        hint = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]).sum(axis=0)
        if np.linalg.norm(hint) < 1e-12 * max(1.0, float(np.ptp(x, axis=0).max()) ** 2):
            hint = None
    c, axes = plane_axes(x, hint)
    q = (x - c) @ axes.T
    lo = q[:, :2].min(axis=0)
    span = np.ptp(q[:, :2], axis=0)
    if np.any(span <= 0.0):
        raise FitError("points are degenerate (no extent in the best-fit plane)")
    uv = (q[:, :2] - lo) / span
    if faces is not None and len(faces):
        folded = check_no_fold(uv, faces)
        if folded > 0.0:
            raise FitError(
                f"the patch folds over its best-fit plane ({100 * folded:.1f} % of faces "
                "are flipped in projection): it must be a height field over that plane"
            )
    tu = clamped_uniform_knots(nu, ku)
    tv = clamped_uniform_knots(nv, kv)
    du2 = _second_difference(nu)
    dv2 = _second_difference(nv)
    penalty = sp.kron(du2.T @ du2, sp.eye(nv)) + sp.kron(sp.eye(nu), dv2.T @ dv2)
    penalty = penalty.tocsr()  # |D P|^2 is in m^2, like the data term: lambda has no unit
    surf = None
    dist = None
    for it in range(corrections + 1):
        ata, atx = _normal_equations(tu, ku, tv, kv, uv, x)
        lhs = sp.csc_matrix(ata + (smoothing / (nu * nv)) * penalty)
        ctrl = np.asarray(spsolve(lhs, atx)).reshape(nu, nv, 3)
        surf = Surface((ku, kv), tu, tv, ctrl)
        if it == 0 and corrections > 0:
            # first correction: towards arc-length parameters, so the knots are spread
            # evenly over the surface (projection crowds them where it is steep)
            uv = arc_length_parameters(surf, uv)
            continue
        uv, dist = closest_points(surf, x, uv0=uv, iterations=2 if it < corrections else 8)
    frame = correction_frame(surf.control_points, hint if hint is not None else axes[2])
    surf = Surface((ku, kv), tu, tv, surf.control_points, frame)
    return FitResult(surf, uv, float(np.sqrt(np.mean(dist**2))), float(dist.max()))


def correction_frame(control_points, normal_hint=None) -> np.ndarray:
    """The static rotation of Eq. 6 that maps input axes to (u, v, force).

    The plane closest to the control points is found by Nelder-Mead over the
    exponential coordinates w = [w_x, w_y, 0] and offset d,

        argmin_{w, d}  sum_ij ((e^[w] [0, 0, d] - p_ij) . (e^[w] [0, 0, 1]))^2 ,

    started from the SVD plane. The mean u and v directions of the control net
    (p[-1, j] - p[0, j] and p[i, -1] - p[i, 0]) are projected into that plane and
    orthonormalised (u kept, v made orthogonal).

    Parameters
    ----------
    control_points : array, shape (n_u, n_v, 3)
    normal_hint : array, shape (3,), optional
        Side the normal should point to (default: the net's r_u x r_v side).

    Returns
    -------
    array, shape (3, 3)
        Columns: e_u, e_v, n (world), a proper rotation.
    """
    p = np.asarray(control_points, dtype=float)
    pts = p.reshape(-1, 3)
    du = (p[-1, :] - p[0, :]).mean(axis=0)
    dv = (p[:, -1] - p[:, 0]).mean(axis=0)
    side = np.cross(du, dv) if normal_hint is None else np.asarray(normal_hint, float)
    c = pts.mean(axis=0)
    n0 = np.linalg.svd(pts - c, full_matrices=False)[2][2]
    if n0 @ side < 0.0:
        n0 = -n0
    # exponential coordinates [wx, wy, 0] of the rotation taking z to n0
    axis = np.cross([0.0, 0.0, 1.0], n0)
    s = np.linalg.norm(axis)
    ang = np.arctan2(s, n0[2])
    w0 = axis / s * ang if s > 1e-12 else np.zeros(3)
    x0 = np.array([w0[0], w0[1], float(n0 @ c)])

    def cost(z):
        r = matrix_from_rotvec([z[0], z[1], 0.0])
        n = r[:, 2]
        return float(np.sum((z[2] - pts @ n) ** 2))

    res = minimize(
        cost,
        x0,
        method="Nelder-Mead",
        options={"xatol": 1e-12, "fatol": 1e-18, "maxiter": 4000},
    )
    n = matrix_from_rotvec([res.x[0], res.x[1], 0.0])[:, 2]
    if n @ side < 0.0:
        n = -n
    eu = du - (du @ n) * n
    if np.linalg.norm(eu) < 1e-12:
        eu = np.cross(n, [0.0, 1.0, 0.0] if abs(n[1]) < 0.9 else [1.0, 0.0, 0.0])
    eu /= np.linalg.norm(eu)
    ev = np.cross(n, eu)
    return np.column_stack([eu, ev, n])


def check_no_fold(uv: np.ndarray, faces: np.ndarray) -> float:
    """Fraction of faces whose projection onto the parameter plane is flipped.

    A patch that is a height field over its best-fit plane projects every face with
    the same orientation; folded patches (or closed ones) do not.
    """
    a, b, c = uv[faces[:, 0]], uv[faces[:, 1]], uv[faces[:, 2]]
    cross = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    scale = np.abs(cross).max() if cross.size else 0.0
    significant = np.abs(cross) > 1e-9 * (scale if scale > 0 else 1.0)
    if not np.any(significant):
        return 1.0
    pos = np.sum(cross[significant] > 0)
    neg = np.sum(cross[significant] < 0)
    return float(min(pos, neg) / (pos + neg))
