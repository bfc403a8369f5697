"""The B-spline surface library against analytic truth, finite differences and itself."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import POSES, Analytic, assert_allclose, rotation
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import NdBSpline

from csa_cli.core import surface as S
from csa_cli.core.surface_fit import correction_frame, fit_surface


def random_surface(seed: int, nu: int = 9, nv: int = 7, deg=(3, 3)) -> S.Surface:
    rng = np.random.default_rng(seed)
    g_u = np.linspace(0.0, 0.4, nu)
    g_v = np.linspace(0.0, 0.3, nv)
    x, y = np.meshgrid(g_u, g_v, indexing="ij")
    z = 0.03 * rng.standard_normal((nu, nv))
    ctrl = np.stack([x, y, z], -1)
    return S.Surface(
        deg, S.clamped_uniform_knots(nu, deg[0]), S.clamped_uniform_knots(nv, deg[1]), ctrl
    )


@pytest.mark.parametrize("deg", [(3, 3), (2, 4), (1, 1), (5, 3)])
def test_evaluation_matches_scipy_reference(deg):
    surf = random_surface(1, 11, 9, deg)
    ref = NdBSpline((surf.knots_u, surf.knots_v), surf.control_points, deg)
    rng = np.random.default_rng(2)
    uv = np.vstack([rng.random((500, 2)), [[0, 0], [1, 1], [0, 1], [1, 0]]])
    assert_allclose(S.evaluate(surf, uv[:, 0], uv[:, 1]), ref(uv), 1e-12)
    d = S.derivatives(surf, uv[:, 0], uv[:, 1])
    for a in range(3):
        for b in range(3 - a):
            want = ref(uv, nu=(a, b))
            scale = max(1.0, np.abs(want).max())
            assert_allclose(d[:, a, b] / scale, want / scale, 1e-11, f"derivative {a},{b}")


def test_derivatives_match_finite_differences():
    surf = random_surface(3)
    rng = np.random.default_rng(4)
    uv = rng.uniform(0.05, 0.95, (50, 2))
    h = 1e-6
    d = S.derivatives(surf, uv[:, 0], uv[:, 1])
    fu = S.evaluate(surf, uv[:, 0] + h, uv[:, 1]) - S.evaluate(surf, uv[:, 0] - h, uv[:, 1])
    fv = S.evaluate(surf, uv[:, 0], uv[:, 1] + h) - S.evaluate(surf, uv[:, 0], uv[:, 1] - h)
    assert_allclose(d[:, 1, 0], fu / (2 * h), 1e-6)
    assert_allclose(d[:, 0, 1], fv / (2 * h), 1e-6)
    dp = S.derivatives(surf, uv[:, 0] + h, uv[:, 1])
    dm = S.derivatives(surf, uv[:, 0] - h, uv[:, 1])
    assert_allclose(d[:, 2, 0], (dp[:, 1, 0] - dm[:, 1, 0]) / (2 * h), 1e-4)
    assert_allclose(d[:, 1, 1], (dp[:, 0, 1] - dm[:, 0, 1]) / (2 * h), 1e-4)
    dp = S.derivatives(surf, uv[:, 0], uv[:, 1] + h)
    dm = S.derivatives(surf, uv[:, 0], uv[:, 1] - h)
    assert_allclose(d[:, 0, 2], (dp[:, 0, 1] - dm[:, 0, 1]) / (2 * h), 1e-4)


def test_normals_are_unit_and_orthogonal_to_tangents():
    surf = random_surface(5)
    rng = np.random.default_rng(6)
    uv = rng.random((200, 2))
    n = S.normals(surf, uv[:, 0], uv[:, 1])
    d = S.derivatives(surf, uv[:, 0], uv[:, 1], order=1)
    assert_allclose(np.linalg.norm(n, axis=1), 1.0, 1e-12)
    assert_allclose(np.einsum("ij,ij->i", n, d[:, 1, 0]), 0.0, 1e-12)
    assert_allclose(np.einsum("ij,ij->i", n, d[:, 0, 1]), 0.0, 1e-12)


def test_scalar_path_equals_vectorised_path():
    surf = random_surface(7)
    for u, v in [(0.0, 0.0), (0.31, 0.77), (1.0, 0.5), (0.999999, 1e-9)]:
        r, ru, rv, n = S.point_frame(surf, u, v)
        d = S.derivatives(surf, [u], [v], order=1)[0]
        assert_allclose(r, d[0, 0], 1e-13)
        assert_allclose(ru, d[1, 0], 1e-11)
        assert_allclose(rv, d[0, 1], 1e-11)
        assert_allclose(n, S.normals(surf, [u], [v])[0], 1e-12)


@pytest.mark.parametrize("deg", [(3, 3), (2, 4), (1, 1)])
def test_float_paths_equal_the_derivative_tensor(deg):
    """point_at / frame_at / derivatives_at (the patch_* Horner scheme, for every
    degree) against the vectorised derivatives, clamping included."""
    surf = random_surface(11, 9, 8, deg)
    rng = np.random.default_rng(12)
    uv = rng.random((300, 2)).tolist() + [[0.0, 0.0], [1.0, 1.0], [-0.2, 0.5], [0.4, 1.3]]
    for u, v in uv:
        d = S.derivatives(surf, [min(max(u, 0), 1)], [min(max(v, 0), 1)])[0]
        n = S.normals(surf, [min(max(u, 0), 1)], [min(max(v, 0), 1)])[0]
        r, ru, rv, ruu, ruv, rvv = S.derivatives_at(surf, u, v)
        for got, want in [(r, d[0, 0]), (ru, d[1, 0]), (rv, d[0, 1]), (ruu, d[2, 0]),
                          (ruv, d[1, 1]), (rvv, d[0, 2])]:  # fmt: skip
            assert type(got) is tuple and all(type(c) is float for c in got)
            assert_allclose(np.array(got) / max(1.0, np.abs(want).max()),
                            want / max(1.0, np.abs(want).max()), 1e-12)  # fmt: skip
        fr = S.frame_at(surf, u, v)
        assert fr[:3] == (r, ru, rv)
        assert_allclose(np.array(fr[3]), n, 1e-12)
        assert S.point_at(surf, u, v) == r
        pf = S.point_frame(surf, u, v)
        assert all(np.array_equal(a, b) for a, b in zip(pf, fr, strict=True))


@settings(max_examples=200, deadline=None)
@given(
    u=st.floats(0.0, 1.0),
    v=st.floats(0.0, 1.0),
    offset=st.floats(-0.02, 0.02),
    seed=st.integers(0, 3),
)
def test_closest_point_round_trip(u, v, offset, seed):
    """r(u, v) + offset * n  ->  closest point  ->  (u, v), |offset| (interior points)."""
    surf = random_surface(seed, 7, 6)
    r, _, _, n = S.point_frame(surf, u, v)
    inside = 0.02 < u < 0.98 and 0.02 < v < 0.98
    p = r + (offset * n if inside else 0.0)
    cu, cv, dist = S.closest_point(surf, p)
    # on-surface points map back to themselves anywhere, offset ones in the interior
    # (as long as the offset is inside the local radius of curvature)
    if inside or offset == 0.0:
        if abs(offset) < 0.2 * _min_radius(surf, u, v):
            assert abs(cu - u) < 1e-9 and abs(cv - v) < 1e-9
            assert abs(dist - (abs(offset) if inside else 0.0)) < 1e-9
    # whatever the point, the answer is no farther than the seed grid's best sample
    tree, _ = surf._seed_tree()
    assert dist <= tree.query(p)[0] + 1e-12


def _min_radius(surf, u, v) -> float:
    d = S.derivatives(surf, [u], [v])[0]
    n = np.cross(d[1, 0], d[0, 1])
    n /= np.linalg.norm(n)
    first = np.array(
        [[d[1, 0] @ d[1, 0], d[1, 0] @ d[0, 1]], [d[1, 0] @ d[0, 1], d[0, 1] @ d[0, 1]]]
    )
    second = np.array([[d[2, 0] @ n, d[1, 1] @ n], [d[1, 1] @ n, d[0, 2] @ n]])
    k = np.linalg.eigvals(np.linalg.solve(first, second))
    return 1.0 / max(np.abs(k).max(), 1e-9)


def test_closest_points_batched_equals_single():
    surf = random_surface(8)
    rng = np.random.default_rng(9)
    uv = rng.uniform(0.05, 0.95, (300, 2))
    p = S.evaluate(surf, uv[:, 0], uv[:, 1]) + 0.003 * S.normals(surf, uv[:, 0], uv[:, 1])
    buv, bd = S.closest_points(surf, p)
    assert_allclose(buv, uv, 1e-9)
    assert_allclose(bd, 0.003, 1e-10)
    for k in range(0, 300, 37):
        cu, cv, dist = S.closest_point(surf, p[k])
        assert abs(cu - buv[k, 0]) < 1e-9 and abs(cv - buv[k, 1]) < 1e-9
        assert abs(dist - bd[k]) < 1e-10


def test_closest_point_clamps_to_domain():
    surf = random_surface(10)
    r, ru, _, _ = S.point_frame(surf, 1.0, 0.5)
    far = r + 0.2 * ru / np.linalg.norm(ru)  # beyond the u = 1 edge
    u, v, dist = S.closest_point(surf, far)
    assert u == 1.0 and 0.0 <= v <= 1.0
    assert dist == pytest.approx(np.linalg.norm(S.evaluate(surf, [u], [v])[0] - far), abs=1e-12)
    uv, d = S.closest_points(surf, far[None])
    assert uv[0, 0] == 1.0


def greville(knots, k):
    return np.array([knots[i + 1 : i + k + 1].mean() for i in range(len(knots) - k - 1)])


def test_edge_distance_on_a_plane_is_exact():
    # control points at the Greville abscissae: the parameterisation is linear
    tu, tv = S.clamped_uniform_knots(5, 3), S.clamped_uniform_knots(4, 3)
    x, y = np.meshgrid(0.4 * greville(tu, 3), 0.2 * greville(tv, 3), indexing="ij")
    ctrl = np.stack([x, y, np.zeros_like(x)], -1)
    surf = S.Surface((3, 3), tu, tv, ctrl)
    u = np.array([0.1, 0.5, 0.97, 0.5])
    v = np.array([0.5, 0.05, 0.5, 0.5])
    param, metric = S.edge_distance(surf, u, v)
    assert_allclose(param, [0.1, 0.05, 0.03, 0.5], 1e-15)
    assert_allclose(metric, [0.04, 0.01, 0.012, 0.1], 1e-12)


def test_edge_distance_on_a_cylinder_is_arc_length():
    patch = Analytic("cylinder", np.eye(3), np.zeros(3))
    res = fit_surface(patch.vertices, patch.faces)
    # parameter correction makes the fit's parameters (nearly) arc length
    radius, half = patch.radius, 0.6
    want = 0.25 * radius * 2 * half
    param, metric = S.edge_distance(res.surface, [0.25], [0.5])
    assert param[0] == 0.25
    assert metric[0] == pytest.approx(want, abs=1e-5)


def test_to_mesh_is_consistent_with_normals():
    surf = random_surface(11)
    verts, faces = S.to_mesh(surf, 20, 15)
    assert verts.shape == (300, 3) and faces.shape == (2 * 19 * 14, 3)
    tri = verts[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    # faces wind counter-clockwise seen from the normal side
    centre = S.normals(surf, [0.5], [0.5])[0]
    assert np.mean(fn @ centre > 0) > 0.99


@pytest.mark.parametrize("pose", range(len(POSES)))
def test_fit_recovers_analytic_patches(analytic, pose):
    rv, off = POSES[pose]
    patch = Analytic(analytic.kind, rotation(rv), off)
    res = fit_surface(patch.vertices, patch.faces)
    assert res.rms <= 1e-5 and res.max <= 5e-5
    g = np.linspace(0.0, 1.0, 21 if patch.kind == "saddle" else 101)
    uu, vv = np.meshgrid(g, g, indexing="ij")
    pts = S.evaluate(res.surface, uu.ravel(), vv.ravel())
    err = patch.distance(pts)
    assert np.sqrt(np.mean(err**2)) <= 1e-5, "RMS against the analytic surface <= 0.01 mm"
    # the normal points to the side the faces point to
    tri = patch.vertices[patch.faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]).sum(0)
    assert S.normals(res.surface, [0.5], [0.5])[0] @ fn > 0


def test_correction_frame_is_a_rotation_aligned_with_the_plane():
    patch = Analytic("plane", rotation([0.3, -0.5, 0.7]), np.array([0.4, -0.2, 0.3]))
    res = fit_surface(patch.vertices, patch.faces)
    frame = res.surface.frame
    assert_allclose(frame.T @ frame, np.eye(3), 1e-12)
    assert np.linalg.det(frame) == pytest.approx(1.0, abs=1e-12)
    normal = S.normals(res.surface, [0.5], [0.5])[0]
    assert_allclose(frame[:, 2], normal, 1e-6)
    # e_u follows the control net's u direction
    ctrl = res.surface.control_points
    du = (ctrl[-1] - ctrl[0]).mean(0)
    assert frame[:, 0] @ du / np.linalg.norm(du) == pytest.approx(1.0, abs=1e-6)


def test_correction_frame_nelder_mead_matches_svd_plane_on_a_tilted_plane():
    rng = np.random.default_rng(12)
    rot = rotation([0.2, 0.1, 0.0])
    x, y = np.meshgrid(np.linspace(0, 1, 6), np.linspace(0, 1, 5), indexing="ij")
    ctrl = np.stack([x, y, 0.001 * rng.standard_normal(x.shape)], -1) @ rot.T
    frame = correction_frame(ctrl)
    assert abs(frame[:, 2] @ rot[:, 2]) == pytest.approx(1.0, abs=1e-5)


def test_fit_is_deterministic():
    patch = Analytic("saddle", rotation([0.1, 0.2, 0.3]), np.array([0.1, 0.0, 0.2]))
    a = fit_surface(patch.vertices, patch.faces)
    b = fit_surface(patch.vertices, patch.faces)
    assert np.array_equal(a.surface.control_points, b.surface.control_points)
    assert np.array_equal(a.surface.frame, b.surface.frame)


def test_cold_queries_seed_from_the_plane_table_or_the_kd_tree():
    """Height fields over the frame's plane seed cold queries from a plane look-up;
    a surface that curls past 90 degrees uses the KD-tree. Both find the foot point."""
    flat = random_surface(13)
    assert flat._plane_seed() is not None
    th, y = np.meshgrid(np.linspace(-1.9, 1.9, 9), np.linspace(0, 0.3, 6), indexing="ij")
    ctrl = np.stack([0.2 * np.sin(th), y, 0.2 * np.cos(th)], -1)  # a 218-degree arc
    curl = S.Surface((3, 3), S.clamped_uniform_knots(9, 3), S.clamped_uniform_knots(6, 3), ctrl)
    assert curl._plane_seed() is None
    rng = np.random.default_rng(14)
    for surf in (flat, curl):
        uv = rng.uniform(0.05, 0.95, (40, 2))
        p = S.evaluate(surf, uv[:, 0], uv[:, 1]) + 0.002 * S.normals(surf, uv[:, 0], uv[:, 1])
        for k in range(len(p)):
            u, v, dist = S.closest_point(surf, p[k])
            assert abs(u - uv[k, 0]) < 1e-9 and abs(v - uv[k, 1]) < 1e-9
            assert dist == pytest.approx(0.002, abs=1e-9)
