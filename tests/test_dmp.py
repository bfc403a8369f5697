"""DMP learning, rollout and stepping against min-jerk references (the issue's tolerances).

References are min-jerk paths through random-ish waypoints sampled at 1 kHz, of the kinds
the bundled tasks use: 1-4 s free-space moves (metres), 10 s polishing circles of 12
waypoints on (u, v) with a varying force (0-20 N), 10 s straight roller passes.
"""

from __future__ import annotations

import ast
import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from csa_cli.core import dmp as D
from csa_cli.core.minjerk import minjerk, sample_times

DT = 1e-3
POS_TOL = 5e-4  # m
FORCE_TOL = 0.1  # N
UV_TOL = 1e-3  # surface coordinates


def free_move(rng):
    duration = round(float(rng.uniform(1.0, 4.0)), 3)
    k = int(rng.integers(2, 5))
    t_way = np.linspace(0.0, duration, k)
    t_way[1:-1] += rng.uniform(-0.1, 0.1, k - 2) * duration / k
    y_way = np.array([0.45, 0.0, 0.35]) + rng.uniform(-0.3, 0.3, (k, 3))
    return t_way, y_way, np.full(3, POS_TOL)


def polishing_circle(rng, n=12):
    duration = 10.0
    ang = np.linspace(0.0, 2.0 * np.pi, n + 1) + rng.uniform(0.0, 2.0 * np.pi)
    r = rng.uniform(0.2, 0.35)
    uv = 0.5 + r * np.c_[np.cos(ang), np.sin(ang)] + rng.uniform(-0.03, 0.03, (n + 1, 2))
    force = rng.uniform(0.0, 20.0, n + 1)
    force[-1] = force[0]  # a closed pattern: start == goal in every variable
    uv[-1] = uv[0]
    return (
        np.linspace(0.0, duration, n + 1),
        np.c_[uv, force],
        np.array([UV_TOL, UV_TOL, FORCE_TOL]),
    )


def roller_pass(rng):
    v = rng.uniform(0.05, 0.95)
    f = rng.uniform(5.0, 20.0)
    y_way = np.array([[0.05, v, f], [0.95, v, f]])
    return np.array([0.0, 10.0]), y_way, np.array([UV_TOL, UV_TOL, FORCE_TOL])


KINDS = {"free": free_move, "polish": polishing_circle, "roller": roller_pass}
CASES = [(kind, seed) for kind in KINDS for seed in (0, 1, 2)]


def reference(kind, seed):
    t_way, y_way, tol = KINDS[kind](np.random.default_rng(seed))
    t = sample_times(t_way[0], t_way[-1], 1000.0)
    return t, minjerk(t_way, y_way, t), tol, (t_way, y_way)


_LEARNED = {}


def learned(kind, seed):
    """Reference and both DMPs, learned once per case (tests do not mutate them)."""
    key = (kind, seed)
    if key not in _LEARNED:
        t, y, tol, way = reference(kind, seed)
        _LEARNED[key] = (t, y, tol, way, D.imitate(t, y), D.backward(t, y))
    return _LEARNED[key]


def assert_within(x, y, tol):
    err = np.abs(x - y).max(axis=0)
    assert np.all(err <= tol), f"max abs error {err} exceeds tolerance {tol}"


# --- reproduction ---------------------------------------------------------------------


@pytest.mark.parametrize(("kind", "seed"), CASES)
def test_rollout_reproduces_reference(kind, seed):
    t, y, tol, _, fwd, _ = learned(kind, seed)
    assert fwd.n_basis == D.DEFAULT_N_BASIS and fwd.n_vars == 3
    t_r, x, _ = D.rollout(fwd, DT)
    assert t_r.shape == t.shape
    assert_within(x, y, tol)


@pytest.mark.parametrize(("kind", "seed"), CASES)
def test_backward_reproduces_reversed_path(kind, seed):
    t, y, tol, _, fwd, bwd = learned(kind, seed)
    assert bwd.duration == fwd.duration
    assert_array_equal(bwd.x0, fwd.goal)
    assert_array_equal(bwd.goal, fwd.x0)
    _, x, _ = D.rollout(bwd, DT)
    assert_within(x, y[::-1], tol)


@pytest.mark.parametrize("kind", list(KINDS))
def test_velocity_follows_reference(kind):
    t, y, _, (t_way, y_way), fwd, _ = learned(kind, 0)
    _, _, xd = D.rollout(fwd, DT)
    yd = minjerk(t_way, y_way, t, derivative=1)
    # velocities are not an acceptance target; measured <= 1.2 % of each peak speed
    bound = 0.02 * np.abs(yd).max(axis=0) + 1e-9
    assert np.all(np.abs(xd - yd).max(axis=0) <= bound)


@pytest.mark.parametrize("kind", list(KINDS))
def test_converges_to_goal_and_shifted_goal(kind):
    _, _, tol, _, fwd, _ = learned(kind, 1)
    n = int(round(3 * fwd.duration / DT))
    _, x, xd = D.rollout(fwd, DT, n_steps=n)
    assert np.all(np.abs(x[-1] - fwd.goal) <= 1e-3 * tol)
    assert np.all(np.abs(xd[-1]) <= 1e-3 * tol)
    goal = fwd.goal + 10 * tol
    _, x, _ = D.rollout(fwd, DT, goal=goal, n_steps=n)
    assert np.all(np.abs(x[-1] - goal) <= 1e-3 * tol)


def test_single_variable_and_one_dimensional_input():
    t = sample_times(0.0, 2.0, 1000.0)
    y = minjerk([0.0, 0.8, 2.0], [0.0, 0.3, -0.1], t)[:, 0]  # shape (n,)
    dmp = D.imitate(t, y, n_basis=30)
    assert dmp.weights.shape == (1, 30)
    _, x, _ = D.rollout(dmp, DT)
    assert x.shape == (len(t), 1)
    assert_within(x[:, 0:1], y[:, None], POS_TOL)


@pytest.mark.parametrize("m", [1, 3])
def test_constant_trajectory_stays_exactly_constant(m):
    t = sample_times(0.0, 3.0, 1000.0)
    value = np.array([0.25, -1.5, 12.0][:m])
    dmp = D.imitate(t, np.tile(value, (len(t), 1)))
    assert_array_equal(dmp.weights, 0.0)
    _, x, xd = D.rollout(dmp, DT, n_steps=5000)
    assert_array_equal(x, np.tile(value, (5000, 1)))
    assert_array_equal(xd, 0.0)


def test_start_equals_goal_with_a_bump_is_reproduced():
    """The (g - x0) scaling would be 0 here; ours reproduces a force bump 10 -> 18 -> 10 N."""
    t = sample_times(0.0, 4.0, 1000.0)
    y = minjerk([0.0, 2.0, 4.0], [[10.0], [18.0], [10.0]], t)
    _, x, _ = D.rollout(D.imitate(t, y), DT)
    assert_within(x, y, FORCE_TOL / 100)


def test_integrator_is_exact_for_the_unforced_spring_damper():
    """Zero weights: step() follows the closed-form critically damped solution."""
    t = sample_times(0.0, 2.0, 1000.0)
    dmp = D.imitate(t, np.zeros((len(t), 2)), n_basis=10)
    state = D.start_state(dmp, x0=[0.3, -0.2], xd0=[1.0, 0.5])
    omega = dmp.alpha / (2 * dmp.duration)
    e0, v0 = np.array([0.3, -0.2]), np.array([1.0, 0.5])
    for k in range(1, 1501):
        D.step(dmp, state, DT)
        if k % 250 == 0:
            tk = k * DT
            exact = (e0 + (omega * e0 + v0) * tk) * math.exp(-omega * tk)
            assert_allclose(state.x, exact, rtol=0, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(
    st.floats(5.0, 60.0),
    st.floats(0.05, 2.0),
    st.floats(1e-4, 0.05),
    st.floats(0.5, 10.0),
)
def test_step_matrix_matches_expm(alpha, beta_ratio, h, tau):
    """The closed-form 2x2 exponential, for under-, over- and critically damped gains."""
    beta = alpha * beta_ratio
    dmp = D.DMP(tau, [0.0], [0.0], [[0.0, 0.0]], [1.0, 0.5], [1.0, 1.0], alpha, beta)
    k = D._kernel(dmp)
    k.set_h(h)
    m00, m01, m10, m11, n0, n1, _, _ = k.coeffs
    a = np.array([[0.0, 1.0], [-alpha * beta, -alpha]]) / tau
    expm = scipy.linalg.expm(a * h)
    assert_allclose([[m00, m01], [m10, m11]], expm, rtol=1e-9, atol=1e-12)
    # forcing input column: A^-1 (e^{Ah} - I) [0, 1/tau]
    col = np.linalg.solve(a, expm - np.eye(2)) @ np.array([0.0, 1.0 / tau])
    assert_allclose([n0, n1], col, rtol=1e-6, atol=1e-13)


# --- determinism and serialisation ------------------------------------------------------


def test_learning_is_deterministic():
    t, y, _, _ = reference("polish", 0)
    a, b = D.imitate(t, y), D.imitate(t, y)
    assert json.dumps(a.to_dict()) == json.dumps(b.to_dict())
    assert_array_equal(a.weights, b.weights)


def test_dict_round_trip_is_bit_exact():
    t, y, _, _, fwd, _ = learned("free", 2)
    text = json.dumps(fwd.to_dict())
    back = D.DMP.from_dict(json.loads(text))
    assert json.dumps(back.to_dict()) == text
    for name in ("x0", "goal", "weights", "centers", "widths"):
        assert_array_equal(getattr(back, name), getattr(fwd, name))
    assert (back.duration, back.alpha, back.beta, back.a_s) == (
        fwd.duration,
        fwd.alpha,
        fwd.beta,
        fwd.a_s,
    )
    # a fresh object rebuilds its step table; the rollout is the same, bit for bit
    assert_array_equal(D.rollout(back, DT)[1], D.rollout(fwd, DT)[1])


def test_from_dict_names_missing_and_unknown_fields():
    d = learned("free", 0)[4].to_dict()
    with pytest.raises(ValueError, match="missing field.*weights"):
        D.DMP.from_dict({k: v for k, v in d.items() if k != "weights"})
    with pytest.raises(ValueError, match="unknown field.*colour"):
        D.DMP.from_dict({**d, "colour": 1})
    with pytest.raises(ValueError, match="DMP.x0"):
        D.DMP.from_dict({**d, "x0": [0.0]})


def test_dmp_is_frozen_and_read_only():
    fwd = learned("free", 0)[4]
    with pytest.raises(AttributeError):
        fwd.duration = 2.0
    with pytest.raises(ValueError):
        fwd.weights[0, 0] = 1.0


@pytest.mark.parametrize("rate", [1.0, 0.7])
def test_step_and_rollout_agree_bit_for_bit(rate):
    fwd = learned("polish", 1)[4]
    n = 3000
    _, x, xd = D.rollout(fwd, DT, n_steps=n, rate=rate)
    state = D.start_state(fwd)
    xs, vs = [state.x.copy()], [D.velocity(fwd, state, rate)]
    for _ in range(n - 1):
        D.step(fwd, state, DT, rate)
        xs.append(state.x.copy())
        vs.append(D.velocity(fwd, state, rate))
    assert_array_equal(np.array(xs), x)
    assert_array_equal(np.array(vs), xd)


def test_forcing_tables_equal_their_formula_when_bases_alternate():
    """Tables share the basis of DMPs built one after another with the same one; with
    bases alternating (a shared one missed each time) and repeating (kept), every table
    is the forcing formula's values at its nodes, bit for bit."""
    t, y, *_ = reference("polish", 2)
    bases = [(40, 4.0, 0.5), (60, 4.0, 0.5), (40, 4.0, 0.5), (40, 4.0, 0.5), (40, 3.0, 0.5),
             (40, 3.0, 0.3)]  # fmt: skip
    dmps = [D.imitate(t, y, n_basis=n, a_s=a_s, overlap=o) for n, a_s, o in bases]
    d = dmps[0]  # the same centres and widths with another a_s (a model file may hold it)
    dmps.insert(1, D.DMP(d.duration, d.x0, d.goal, d.weights, d.centers, d.widths, d.alpha,
                         d.beta, 1.5 * d.a_s))  # fmt: skip
    for dmp in dmps:
        D._kernel(dmp)  # in this order: the first use of each builds its table
    for dmp in dmps:
        k = D._kernel(dmp)
        n_nodes = (dmp.n_basis - 1) * D.TABLE_NODES_PER_BASIS
        s = np.exp(-dmp.a_s * (np.arange(n_nodes + 1) * (1.0 / n_nodes)))
        expo = -dmp.widths * (s[:, None] - dmp.centers) ** 2
        psi = np.exp(expo - expo.max(axis=1, keepdims=True))
        g = (psi / psi.sum(axis=1, keepdims=True)) @ dmp.weights.T
        assert_array_equal(np.frombuffer(k.g0).reshape(g.shape), g)
        assert_array_equal(np.frombuffer(k.dg).reshape(g.shape)[:-1], np.diff(g, axis=0))


def test_advance_on_floats_equals_step_bit_for_bit():
    fwd = learned("polish", 1)[4]
    state = D.start_state(fwd)
    s, x, z = state.s, state.x.tolist(), state.z.tolist()
    rates = 0.3 + 0.7 * np.abs(np.sin(np.arange(int(2 * fwd.duration / DT)) * 0.01))
    for r in rates.tolist():  # a new rate on every tick, and on past the end
        D.step(fwd, state, DT, r)
        s = D.advance(fwd, s, x, z, DT * r)
        assert s == state.s and x == state.x.tolist() and z == state.z.tolist()
    assert s < fwd.s_end


def test_mirror_phase_of_a_float_equals_the_array_path():
    fwd = learned("free", 0)[4]
    for s in [1.0, 0.5, 0.1, fwd.s_end, 0.5 * fwd.s_end, 1e-300]:
        got = D.mirror_phase(fwd, s)
        assert type(got) is float
        assert got == float(D.mirror_phase(fwd, np.array([s]))[0])


def test_stepping_is_deterministic_across_rate_changes():
    fwd = learned("free", 1)[4]
    rates = np.abs(np.sin(np.arange(2000) * 0.01))  # a new rate on almost every tick

    def run(dmp):
        state = D.start_state(dmp)
        out = []
        for r in rates:
            D.step(dmp, state, DT, float(r))
            out.append((state.s, *state.x, *state.z))
        return np.array(out)

    assert_array_equal(run(fwd), run(D.DMP.from_dict(fwd.to_dict())))


# --- execution rate and direction -------------------------------------------------------


def test_half_rate_traverses_the_same_path_in_twice_the_time():
    t, y, tol, _, fwd, _ = learned("free", 0)
    n = len(t)
    t1, x1, _ = D.rollout(fwd, DT)
    t2, x2, _ = D.rollout(fwd, DT, rate=0.5)
    assert len(t2) == 2 * n - 1
    assert_allclose(t2[-1], 2 * t1[-1])
    # same phase every second tick at half rate: same point of the path
    assert_allclose(x2[::2], x1, rtol=0, atol=1e-3 * POS_TOL)
    assert_within(x2[::2], y, tol)


def test_rate_zero_freezes_the_state_exactly():
    fwd = learned("polish", 0)[4]
    state = D.start_state(fwd)
    for _ in range(500):
        D.step(fwd, state, DT)
    before = (state.s, state.x.copy(), state.z.copy())
    for _ in range(100):
        D.step(fwd, state, DT, 0.0)
    assert state.s == before[0]
    assert_array_equal(state.x, before[1])
    assert_array_equal(state.z, before[2])
    assert_array_equal(D.velocity(fwd, state, 0.0), 0.0)


def test_negative_rate_is_rejected():
    fwd = learned("free", 0)[4]
    with pytest.raises(ValueError, match="backward DMP"):
        D.step(fwd, D.start_state(fwd), DT, -0.5)


@pytest.mark.parametrize("kind", ["free", "polish"])
def test_switching_to_backward_mid_path_retraces_it(kind):
    t, y, tol, _, fwd, bwd = learned(kind, 2)
    k = int(0.6 * (len(t) - 1))  # switch at 60 % of the path, while moving
    state = D.start_state(fwd)
    for _ in range(k):
        D.step(fwd, state, DT)
    assert np.abs(D.velocity(fwd, state)).max() > 0.0
    back = D.start_state(bwd, state.x, -D.velocity(fwd, state), D.mirror_phase(fwd, state.s))
    assert_allclose(D.time_of_phase(bwd, back.s), fwd.duration - k * DT, rtol=1e-9)
    xs = []
    for _ in range(k):
        D.step(bwd, back, DT)
        xs.append(back.x.copy())
    assert_within(np.array(xs), y[k - 1 :: -1], tol)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.5, 20.0), st.floats(1.0, 8.0))
def test_phase_maps_round_trip(frac, duration, a_s):
    dmp = D.DMP(duration, [0.0], [0.0], [[0.0, 0.0]], [1.0, 0.5], [1.0, 1.0], a_s=a_s)
    t = frac * duration
    s = D.phase_of_time(dmp, t)
    assert dmp.s_end * (1 - 1e-12) <= s <= 1.0
    assert_allclose(D.time_of_phase(dmp, s), t, rtol=1e-12, atol=1e-12 * duration)
    sb = D.mirror_phase(dmp, s)
    assert_allclose(D.time_of_phase(dmp, sb), duration - t, rtol=1e-9, atol=1e-9 * duration)
    assert_allclose(D.mirror_phase(dmp, sb), s, rtol=1e-12)


def test_mirror_phase_clamps_past_the_end_and_takes_arrays():
    dmp = learned("free", 0)[4]
    assert D.mirror_phase(dmp, 1.0) == pytest.approx(dmp.s_end)
    assert D.mirror_phase(dmp, dmp.s_end / 10) == 1.0
    out = D.mirror_phase(dmp, np.array([1.0, 0.1]))
    assert out.shape == (2,) and out[1] == pytest.approx(dmp.s_end / 0.1)


# --- several demonstrations -----------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1])
def test_imitate_many_recovers_path_and_spread(seed):
    """Five demos: time-scaled (+-10 %), smooth per-demo offsets (mm), 1 um sensor noise."""
    rng = np.random.default_rng(seed)
    t_way, y_way, _ = free_move(rng)
    duration = t_way[-1]
    amp = rng.normal(0.0, 0.003, (5, 3))
    amp -= amp.mean(axis=0)  # the demos scatter around the reference
    demos = []
    for a in amp:
        dk = round(duration * rng.uniform(0.9, 1.1), 3)
        tk = sample_times(0.0, dk, 1000.0)
        uk = tk / dk
        yk = minjerk(t_way, y_way, uk * duration) + a * np.sin(np.pi * uk)[:, None]
        demos.append((tk, yk + rng.normal(0.0, 1e-6, yk.shape)))
    dmp, std = D.imitate_many(demos, n_grid=51)
    assert dmp.duration == pytest.approx(np.mean([tk[-1] for tk, _ in demos]))
    t, x, _ = D.rollout(dmp, DT)
    truth = minjerk(t_way, y_way, t * duration / dmp.duration)
    assert_within(x, truth, POS_TOL)
    grid = np.linspace(0.0, 1.0, 51)
    expected = np.abs(np.sin(np.pi * grid))[:, None] * amp.std(axis=0, ddof=1)
    assert std.shape == (51, 3)
    assert_allclose(std, expected, rtol=0, atol=0.02 * amp.std(axis=0, ddof=1).max())


def test_imitate_many_of_one_demo_is_imitate():
    t, y, _, _, fwd, _ = learned("free", 0)
    dmp, std = D.imitate_many([(t, y)])
    assert_array_equal(std, 0.0)
    assert_allclose(dmp.weights, fwd.weights, rtol=1e-9, atol=1e-9 * np.abs(fwd.weights).max())
    assert_array_equal(dmp.x0, fwd.x0)


def test_imitate_many_rejects_mismatched_demos():
    t = sample_times(0.0, 1.0, 100.0)
    with pytest.raises(ValueError, match="at least one"):
        D.imitate_many([])
    with pytest.raises(ValueError, match="demonstration 1: expected 2 variables, got 3"):
        D.imitate_many([(t, np.zeros((len(t), 2))), (t, np.zeros((len(t), 3)))])


# --- input validation and module hygiene ------------------------------------------------


@pytest.mark.parametrize(
    ("t", "y", "message"),
    [
        (np.array([0.0, 1.0]), np.zeros(2), "n >= 3"),
        (np.array([0.0, 1.0, 1.0]), np.zeros(3), "strictly increasing"),
        (np.array([0.0, 1.0, 2.0]), np.zeros((4, 2)), r"expected shape \(3, m\)"),
        (np.array([0.0, 1.0, 2.0]), np.array([0.0, np.nan, 1.0]), "finite"),
    ],
)
def test_imitate_rejects_bad_demonstrations(t, y, message):
    with pytest.raises(ValueError, match=message):
        D.imitate(t, y)


def test_imitate_rejects_bad_parameters():
    t = sample_times(0.0, 1.0, 100.0)
    y = np.zeros(len(t))
    with pytest.raises(ValueError, match="n_basis"):
        D.imitate(t, y, n_basis=1)
    with pytest.raises(ValueError, match="alpha"):
        D.imitate(t, y, alpha=-1.0)
    with pytest.raises(ValueError, match="reg"):
        D.imitate(t, y, reg=float("nan"))


def test_forcing_vanishes_with_the_phase():
    fwd = learned("polish", 0)[4]
    f = D.forcing(fwd, np.array([1.0, 0.5, 1e-3, 1e-6]))
    assert f.shape == (4, 3) and np.all(np.isfinite(f))
    assert np.abs(f[-1]).max() <= 1e-6 * np.abs(fwd.weights).max() * 1.000001
    assert D.forcing(fwd, 0.5).shape == (3,)


def test_many_basis_functions_do_not_underflow():
    t = sample_times(0.0, 2.0, 1000.0)
    y = minjerk([0.0, 2.0], [0.0, 0.2], t)
    dmp = D.imitate(t, y, n_basis=400)
    assert np.all(np.isfinite(dmp.weights))
    _, x, _ = D.rollout(dmp, DT, n_steps=6000)
    assert np.all(np.isfinite(x)) and abs(x[-1, 0] - 0.2) < 1e-6


@pytest.mark.parametrize("name", ["dmp.py", "minjerk.py"])
def test_core_modules_import_only_numpy_scipy_and_stdlib(name):
    import sys

    source = (Path(D.__file__).parent / name).read_text()
    roots = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            roots.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            roots.add(node.module.split(".")[0])
    allowed = {"numpy", "scipy", "__future__"} | set(sys.stdlib_module_names)
    assert roots <= allowed, roots - allowed


def test_classic_lwr_option_reproduces_a_smooth_path_less_closely_than_the_joint_fit():
    t = np.linspace(0.0, 3.0, 3001)
    way = np.array([[0.4, 0.0, 0.3], [0.5, 0.1, 0.25], [0.45, 0.2, 0.3], [0.4, 0.1, 0.35]])
    y = minjerk([0.0, 1.0, 2.0, 3.0], way, t)  # rest to rest, as tasks are
    lwr, _ = D.imitate_pair(t, y, n_basis=50, method="lwr")
    ls, _ = D.imitate_pair(t, y, n_basis=50)
    err = {}
    for name, d in (("lwr", lwr), ("ls", ls)):
        _, x, _ = D.rollout(d, 1e-3)
        err[name] = np.abs(x - y).max()
        assert np.abs(x[-1] - y[-1]).max() < 1e-3  # both converge to the goal
    assert err["lwr"] < 0.02 and err["ls"] < 5e-4
    assert err["ls"] < err["lwr"]
    with pytest.raises(ValueError, match="method"):
        D.imitate(t, y, method="magic")
