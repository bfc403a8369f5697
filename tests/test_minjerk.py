"""Minimum-jerk interpolation: waypoints, rest conditions, analytic derivatives, grids."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from csa_cli.core.minjerk import check_waypoints, minjerk, minjerk_fraction, sample_times


def _waypoints(rng, k=5, m=3):
    t_way = np.cumsum(np.r_[0.0, rng.uniform(0.3, 2.0, k - 1)])
    y_way = rng.uniform(-1.0, 1.0, (k, m))
    return t_way, y_way


def test_passes_through_waypoints_at_rest():
    t_way, y_way = _waypoints(np.random.default_rng(1))
    assert_allclose(minjerk(t_way, y_way, t_way), y_way, rtol=0, atol=1e-15)
    assert_array_equal(minjerk(t_way, y_way, t_way, derivative=1), 0.0)
    assert_array_equal(minjerk(t_way, y_way, t_way, derivative=2), 0.0)


def test_quintic_profile_midpoint_and_symmetry():
    t_way = np.array([1.0, 3.0])
    y_way = np.array([[0.0, 2.0], [1.0, -2.0]])
    y = minjerk(t_way, y_way, np.array([1.5, 2.0, 2.5]))
    assert_allclose(y[1], [0.5, 0.0], atol=1e-15)  # p(1/2) = 1/2
    assert_allclose(y[0] + y[2], y_way[0] + y_way[1], atol=1e-15)  # p(s) + p(1-s) = 1
    # peak speed of a quintic rest-to-rest move: 15/8 * distance / duration
    t = np.linspace(1.0, 3.0, 2001)
    v = minjerk(t_way, y_way, t, derivative=1)
    assert_allclose(np.abs(v).max(axis=0), 15 / 8 * np.array([1.0, 4.0]) / 2.0, rtol=1e-12)


def test_derivatives_match_finite_differences():
    t_way, y_way = _waypoints(np.random.default_rng(2))
    t = np.linspace(t_way[0], t_way[-1], 20001)
    y = minjerk(t_way, y_way, t)
    v = minjerk(t_way, y_way, t, derivative=1)
    a = minjerk(t_way, y_way, t, derivative=2)
    assert_allclose(np.gradient(y, t, axis=0), v, atol=1e-4)
    assert_allclose(np.gradient(v, t, axis=0), a, atol=2e-2 * np.abs(a).max())


def test_clamped_outside_the_span():
    t_way, y_way = _waypoints(np.random.default_rng(3), k=3, m=2)
    t = np.array([t_way[0] - 5.0, t_way[-1] + 5.0])
    assert_array_equal(minjerk(t_way, y_way, t), y_way[[0, -1]])
    assert_array_equal(minjerk(t_way, y_way, t, derivative=1), 0.0)
    idx, frac = minjerk_fraction(t_way, t)
    assert_array_equal(idx, [0, 1])
    assert_array_equal(frac, [0.0, 1.0])


def test_one_dimensional_values_give_one_column():
    y = minjerk([0.0, 1.0], [2.0, 4.0], np.array([0.0, 0.5, 1.0]))
    assert y.shape == (3, 1)
    assert_allclose(y[:, 0], [2.0, 3.0, 4.0], atol=1e-15)


def test_fraction_reconstructs_the_interpolation():
    t_way, y_way = _waypoints(np.random.default_rng(4), k=6, m=4)
    t = np.linspace(t_way[0], t_way[-1], 777)
    idx, frac = minjerk_fraction(t_way, t)
    assert idx.min() >= 0 and idx.max() <= len(t_way) - 2
    assert np.all((frac >= 0.0) & (frac <= 1.0))
    y = (1.0 - frac)[:, None] * y_way[idx] + frac[:, None] * y_way[idx + 1]
    assert_allclose(y, minjerk(t_way, y_way, t), atol=1e-14)
    # an interior waypoint time starts the next segment
    idx, frac = minjerk_fraction(t_way, t_way[2:3])
    assert idx[0] == 2 and frac[0] == 0.0


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.floats(0.05, 5.0), min_size=1, max_size=6),
    st.lists(st.floats(-100.0, 100.0), min_size=7, max_size=7),
    st.floats(0.0, 1.0),
)
def test_stays_between_neighbouring_waypoints(steps, values, where):
    t_way = np.cumsum(np.r_[0.0, steps])
    y_way = np.asarray(values[: len(t_way)])
    t = np.array([t_way[0] + where * (t_way[-1] - t_way[0])])
    idx, _ = minjerk_fraction(t_way, t)
    y = minjerk(t_way, y_way, t)[0, 0]
    lo, hi = sorted((y_way[idx[0]], y_way[idx[0] + 1]))
    assert lo - 1e-12 <= y <= hi + 1e-12


def test_sample_times_grid():
    t = sample_times(0.0, 10.0, 1000.0)
    assert t.shape == (10001,)
    assert t[0] == 0.0 and t[-1] == 10.0
    assert_allclose(np.diff(t), 1e-3, rtol=1e-9)
    assert_array_equal(t, sample_times(0.0, 10.0, 1000.0))
    t = sample_times(0.5, 0.5037, 1000.0)  # not a whole number of periods
    assert t.shape == (5,) and t[0] == 0.5 and t[-1] == 0.5037


@pytest.mark.parametrize(
    ("args", "message"),
    [((1.0, 1.0, 100.0), "t0 < t1"), ((0.0, 1.0, 0.0), "positive"), ((0.0, np.nan, 1.0), "t0")],
)
def test_sample_times_rejects(args, message):
    with pytest.raises(ValueError, match=message):
        sample_times(*args)


@pytest.mark.parametrize(
    ("t_way", "y_way", "message"),
    [
        ([0.0], [[1.0]], "k >= 2"),
        ([0.0, 1.0, 1.0], [1.0, 2.0, 3.0], r"t\[1\] = 1.0 followed by t\[2\] = 1.0"),
        ([0.0, 1.0], [[1.0], [2.0], [3.0]], "to match the 2 waypoint times"),
        ([0.0, 1.0], [1.0, np.inf], "finite"),
    ],
)
def test_check_waypoints_rejects(t_way, y_way, message):
    with pytest.raises(ValueError, match=message):
        check_waypoints(t_way, y_way)


def test_rejects_bad_derivative_order():
    with pytest.raises(ValueError, match="0, 1 or 2"):
        minjerk([0.0, 1.0], [0.0, 1.0], [0.5], derivative=3)
