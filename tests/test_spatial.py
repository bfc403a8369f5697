"""csa_cli.accel.spatial: the compiled nearest sample and surface probe of the baselines."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import ROOT, compiled
from scipy.spatial import cKDTree

from csa_cli.accel import spatial as SP
from csa_cli.core.surface import closest_point, point_frame
from csa_cli.learn import learn_task, model_surface


def _d2(pts, i, p):
    d = pts[i] - p
    return float(d @ d)


def _path_with_pauses(rng):
    """A reference-like path (a sine over a strip) that stands still twice (the same
    point repeated: ties), with scattered points beside it."""
    t = np.linspace(0.0, 1.0, 40_000)
    pts = np.c_[0.3 * np.sin(20 * t), 0.8 * t, 0.05 * np.cos(7 * t)]
    pts[1000:1400] = pts[1000]
    pts[30_000:30_050] = pts[30_000]
    return np.r_[pts, rng.normal(size=(2000, 3)) * 0.2]


@compiled
def test_nearest_sample_is_the_nearest_and_the_lowest_index_on_ties():
    """Against scipy's tree: the same distance for every query (near the path, off it,
    on its very points, far outside the grid: the tree's answer there); on a point
    repeated along the path (the pauses), the grid's answer is its first index."""
    rng = np.random.default_rng(1)
    pts = _path_with_pauses(rng)
    near = SP.NearestSample(pts)
    tree = cKDTree(pts)
    queries = np.r_[
        rng.normal(size=(4000, 3)) * 0.3,
        pts[rng.integers(0, len(pts), 1000)] + rng.normal(size=(1000, 3)) * 1e-4,
        rng.normal(size=(100, 3)) * 5.0,  # far: more than MAX_RINGS cells from any point
    ]
    for p in queries:
        i, j = near(p), int(tree.query(p)[1])
        assert _d2(pts, i, p) == _d2(pts, j, p), (p, i, j)
    # exactly on a repeated point (and near it): the first of its copies
    assert near(pts[1200]) == 1000
    assert near(pts[30_020] + 1e-9) == 30_000
    for i in rng.integers(1400, 29_000, 200):  # distinct points: their own index
        if not np.any(np.all(pts[:i] == pts[i], axis=1)):
            assert near(pts[i]) == i


@compiled
@pytest.mark.parametrize(
    "kind", ["one point", "same point", "a line", "a plane", "few points", "far cloud"]
)
def test_nearest_sample_on_degenerate_sets(kind):
    rng = np.random.default_rng(2)
    pts = {
        "one point": np.array([[0.1, -0.2, 0.3]]),
        "same point": np.tile([0.5, 0.5, 0.5], (20, 1)),
        "a line": np.c_[np.linspace(0, 1, 500), np.zeros(500), np.zeros(500)],
        "a plane": np.c_[rng.uniform(0, 1, (3000, 2)), np.zeros(3000)],
        "few points": rng.normal(size=(5, 3)),
        "far cloud": rng.normal(size=(300, 3)) + 100.0,
    }[kind]
    near = SP.NearestSample(pts)
    tree = cKDTree(pts)
    for p in np.r_[rng.normal(size=(500, 3)), pts[:50]]:
        i, j = near(p), int(tree.query(p)[1])
        assert _d2(pts, i, p) == _d2(pts, j, p), (kind, p)
    if kind == "same point":
        assert near([0.0, 0.0, 0.0]) == 0


@compiled
def test_nearest_sample_ties_across_cells_go_to_the_lowest_index():
    """Two points equally near the query, in different cells (the grid scans the one
    with the higher index first): the lower index wins."""
    filler = np.c_[np.zeros(200), np.linspace(1.0, 5.0, 200), np.zeros(200)]
    pts = np.r_[[[0.01, 0.0, 0.0], [-0.01, 0.0, 0.0]], filler]
    near = SP.NearestSample(pts)
    lo, h, dims = near._args[:3]
    cells = np.floor((pts[:2] - lo) / h).astype(int)
    assert cells[1, 0] < cells[0, 0]  # (the higher index in the cell scanned first)
    assert near([0.0, 0.0, 0.0]) == 0
    assert near(np.zeros(3)) == 0  # (floats or an array)


def test_nearest_sample_refuses_an_empty_set():
    with pytest.raises(ValueError, match="no points"):
        SP.NearestSample(np.zeros((0, 3)))


@compiled
@pytest.mark.parametrize("task", ["layup", "polishing"])
def test_surface_probe_is_the_cores_closest_point_bit_for_bit(task, tmp_path):
    """From a seed, the compiled probe's (u, v), point and normal are the core's
    closest_point and point_frame, bit for bit, and its distance the signed distance
    along the normal; over points near and off the task's surface, seeds anywhere."""
    model = tmp_path / f"{task}.model"
    learn_task(ROOT / "tasks" / f"{task}.yaml", model)
    from csa_cli.files.model_file import load_model

    surf = model_surface(load_model(model))
    probe = SP.SurfaceProbe(surf)
    assert probe.args is not None  # the bundled surfaces are bicubic nets
    rng = np.random.default_rng(3)
    pts = surf.control_points.reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    for _ in range(500):
        p = rng.uniform(lo - 0.05, hi + 0.05)
        seed = tuple(rng.uniform(-0.1, 1.1, 2).tolist())
        u, v, r, n, dist = probe(*p.tolist(), *seed)
        cu, cv, _ = closest_point(surf, p, seed)
        assert (u, v) == (cu, cv)
        cr, _, _, cn = point_frame(surf, cu, cv)
        assert r == tuple(cr.tolist()) and n == tuple(cn.tolist())
        want = (p[0] - cr[0]) * cn[0] + (p[1] - cr[1]) * cn[1] + (p[2] - cr[2]) * cn[2]
        assert dist == want


@compiled
@pytest.mark.parametrize("task", ["layup", "polishing"])
def test_closest_points_batch_is_the_cores_newton_from_the_tree_seed(task, tmp_path):
    """The scorers' compiled batch (ClosestPoints): each (u, v) is the core's scalar
    closest_point from the KD-tree seed the core's batch function starts from, bit for
    bit, and within a few ulp of that batch function (the same steps on arrays); a
    ScoreBatch fed through it scores as through the core's."""
    from csa_cli.core.quality import Context, Quality
    from csa_cli.core.scoring import General, ScoreBatch
    from csa_cli.core.surface import closest_points
    from csa_cli.core.variability import world_of
    from csa_cli.files.model_file import load_model

    model = tmp_path / f"{task}.model"
    learn_task(ROOT / "tasks" / f"{task}.yaml", model)
    m = load_model(model)
    surf = model_surface(m)
    batch = SP.ClosestPoints(surf)
    rng = np.random.default_rng(5)
    pts = surf.control_points.reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    p = rng.uniform(lo - 0.02, hi + 0.02, size=(400, 3))
    uv = batch(p)
    tree, tuv = surf._seed_tree()
    _, k = tree.query(p)
    for i in range(len(p)):
        assert tuple(uv[i].tolist()) == closest_point(surf, p[i], tuv[k[i]])[:2]
    np.testing.assert_allclose(uv, closest_points(surf, p)[0], rtol=0, atol=1e-14)
    # a scorer fed through either: the same summary
    nominal_uv = np.column_stack([np.linspace(0.1, 0.9, 50), np.full(50, 0.5)])

    def quality():
        ctx = Context(world_of(m.task.variability), surf, nominal_uv)
        return Quality(m.task.quality, ctx, General(["limit_active"]))

    on = surf.control_points.reshape(-1, 3)[rng.integers(0, len(pts), 300)]
    samples = on + rng.normal(0, 1e-3, on.shape)
    summaries = []
    for closest in (None, batch):
        q = quality()
        sb = ScoreBatch(q.sinks, surf, size=64, closest=closest)
        for x in samples:
            sb.add(tuple(x.tolist()), 20.0, True, True)
        sb.flush()
        summaries.append(q.summary(True))
    assert summaries[0] == summaries[1]
    assert summaries[0] != quality().summary(True)  # (the samples count)


@compiled
def test_surface_probe_covers_every_degree():
    """The compiled surface functions are the core's generic Horner scheme: on a
    biquadratic patch net the probe is the core's closest_point and point_frame, bit for
    bit."""
    from csa_cli.core.surface import Surface, clamped_uniform_knots

    k = clamped_uniform_knots(5, 2)
    g = np.linspace(0.0, 0.2, 5)
    pts = np.zeros((5, 5, 3))
    pts[..., 0] = g[:, None]
    pts[..., 1] = g[None, :]
    pts[..., 2] = 0.01 * np.sin(10 * g[:, None]) * np.cos(7 * g[None, :])
    surf = Surface((2, 2), k, k, pts)
    probe = SP.SurfaceProbe(surf)
    rng = np.random.default_rng(4)
    for _ in range(200):
        p = rng.uniform([-0.01, -0.01, -0.02], [0.21, 0.21, 0.02])
        seed = tuple(rng.uniform(0.0, 1.0, 2).tolist())
        u, v, r, n, _ = probe(*p.tolist(), *seed)
        cu, cv, _ = closest_point(surf, p, seed)
        assert (u, v) == (cu, cv)
        cr, _, _, cn = point_frame(surf, cu, cv)
        assert r == tuple(cr.tolist()) and n == tuple(cn.tolist())


def _flat(x) -> list:
    """A query's answer as a flat list of Python numbers (tuples and arrays unrolled)."""
    if isinstance(x, tuple | list | np.ndarray):
        return [y for e in x for y in _flat(e)]
    return [float(x)]


@compiled
@pytest.mark.parametrize("degree", [2, 3])
def test_the_queries_interpreted_are_the_compiled_bit_for_bit(degree):
    """What a run without numba calls (``csa run --jit off``): each query's own source
    interpreted (``.py_func``) gives the compiled query's answers to the last bit: the
    nearest sample's grid search (near the path, on its repeated points, far from it:
    -1, the tree's to answer), the seeded probe and the batch of closest points."""
    from csa_cli.core.surface import Surface, clamped_uniform_knots

    rng = np.random.default_rng(7)
    pts = _path_with_pauses(rng)
    args = SP.NearestSample(pts)._args
    queries = np.r_[
        rng.normal(size=(300, 3)) * 0.3,
        pts[rng.integers(0, len(pts), 100)] + rng.normal(size=(100, 3)) * 1e-4,
        pts[[1000, 1200, 30_020]],
        rng.normal(size=(20, 3)) * 5.0,
    ]
    found = [SP._nearest(*args, *q.tolist()) for q in queries]
    assert found == [SP._nearest.py_func(*args, *q.tolist()) for q in queries]
    assert -1 in found and found[-23:-20] == [1000, 1000, 30_000]

    k = clamped_uniform_knots(6, degree)
    g = np.linspace(0.0, 0.2, 6)
    net = np.zeros((6, 6, 3))
    net[..., 0], net[..., 1] = g[:, None], g[None, :]
    net[..., 2] = 0.01 * np.sin(10 * g[:, None]) * np.cos(7 * g[None, :])
    patches = Surface((degree, degree), k, k, net).patches
    p = rng.uniform([-0.01, -0.01, -0.02], [0.21, 0.21, 0.02], size=(200, 3))
    seeds = rng.uniform(0.0, 1.0, size=(200, 2))
    for q, seed in zip(p, seeds, strict=True):
        a = SP._probe(*patches, *q.tolist(), *seed.tolist())
        assert _flat(a) == _flat(SP._probe.py_func(*patches, *q.tolist(), *seed.tolist()))
    a = SP._closest_many(*patches, p, seeds)
    assert a.tobytes() == SP._closest_many.py_func(*patches, p, seeds).tobytes()


@compiled
def test_compiled_one_point_functions_are_the_cores(tmp_path):
    """accel.spatial.closest_point / point_frame: the core's, bit for bit, seeded or cold."""
    from csa_cli.files.model_file import load_model

    model = tmp_path / "polishing.model"
    learn_task(ROOT / "tasks" / "polishing.yaml", model)
    surf = model_surface(load_model(model))
    rng = np.random.default_rng(8)
    pts = surf.control_points.reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    for _ in range(200):
        p = rng.uniform(lo - 0.02, hi + 0.02)
        seed = None if rng.random() < 0.3 else tuple(rng.uniform(0.0, 1.0, 2).tolist())
        got = SP.closest_point(surf, p, seed)
        assert got == closest_point(surf, p, seed)
        a, b = SP.point_frame(surf, *got[:2]), point_frame(surf, *got[:2])
        assert all(x.tobytes() == y.tobytes() for x, y in zip(a, b, strict=True))


def test_nearest_in_window_is_numpys_argmin_of_the_windows_squared_distances():
    """core.divisible.nearest_in_window, interpreted and compiled, picks the index
    numpy's ``argmin(((points[lo:hi] - p) ** 2).sum(axis=1))`` picks: on points rounded
    to centimetres (many ties), and with NaN rows (the first NaN wins, as in argmin)."""
    from csa_cli.core.divisible import nearest_in_window

    rng = np.random.default_rng(4)
    pts = np.round(rng.normal(size=(2000, 3)), 2)
    pts[[300, 310], [1, 0]] = np.nan
    for fn in (nearest_in_window, SP.nearest_in_window):
        for _ in range(400):
            p = np.round(rng.normal(size=3), 2)
            lo = int(rng.integers(0, 1900))
            hi = int(min(lo + rng.integers(1, 500), len(pts)))
            d = pts[lo:hi] - p
            want = lo + int(np.argmin((d * d).sum(axis=1)))
            assert fn(pts, *p.tolist(), lo, hi) == want, (lo, hi)
