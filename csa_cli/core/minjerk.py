"""Minimum-jerk interpolation through timed waypoints.

Between two consecutive waypoints the path is the quintic that starts and ends at rest
(zero velocity and zero acceleration at *every* waypoint, the minimum-jerk profile of
Flash and Hogan), so the motion stops briefly at each waypoint::

    y(t) = y_k + (y_{k+1} - y_k) p(s),    s = (t - t_k) / (t_{k+1} - t_k)
    p(s) = 10 s^3 - 15 s^4 + 6 s^5

This is how a task's waypoints become the reference trajectory a DMP learns from.
Orientation waypoints are not interpolated here: :func:`minjerk_fraction` gives the
segment index and the fraction ``p(s)`` so that quaternions can be nlerp'ed with the
same timing (see :func:`csa_cli.core.frames.quat_nlerp`).

Times outside ``[t_way[0], t_way[-1]]`` are clamped: before the first waypoint the path
holds the first value, after the last it holds the last, with zero derivatives.
"""

from __future__ import annotations

import numpy as np

__all__ = ["check_waypoints", "minjerk", "minjerk_fraction", "sample_times"]


def check_waypoints(t_way, y_way=None) -> tuple[np.ndarray, np.ndarray | None]:
    """Validate waypoint times (and values) and return them as float arrays.

    Parameters
    ----------
    t_way : array_like, shape (k,)
        Waypoint times, seconds, strictly increasing, k >= 2.
    y_way : array_like, shape (k, m) or (k,), optional
        Waypoint values; a 1-D array is taken as m = 1.

    Returns
    -------
    t_way : array, shape (k,)
    y_way : array, shape (k, m), or None when not given

    Raises
    ------
    ValueError
        Saying what was expected and what came.
    """
    t_way = np.asarray(t_way, dtype=float)
    if t_way.ndim != 1 or t_way.shape[0] < 2:
        raise ValueError(f"waypoint times: expected shape (k,) with k >= 2, got {t_way.shape}")
    if not np.all(np.isfinite(t_way)):
        raise ValueError("waypoint times: expected finite numbers, got NaN or inf")
    steps = np.diff(t_way)
    if np.any(steps <= 0.0):
        i = int(np.argmax(steps <= 0.0))
        raise ValueError(
            "waypoint times: expected strictly increasing times, got "
            f"t[{i}] = {float(t_way[i])!r} followed by t[{i + 1}] = {float(t_way[i + 1])!r}"
        )
    if y_way is None:
        return t_way, None
    y_way = np.asarray(y_way, dtype=float)
    if y_way.ndim == 1:
        y_way = y_way[:, None]
    if y_way.ndim != 2 or y_way.shape[0] != t_way.shape[0]:
        raise ValueError(
            f"waypoint values: expected shape ({t_way.shape[0]}, m) to match the "
            f"{t_way.shape[0]} waypoint times, got {y_way.shape}"
        )
    if not np.all(np.isfinite(y_way)):
        raise ValueError("waypoint values: expected finite numbers, got NaN or inf")
    return t_way, y_way


def _segments(t_way: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Segment index, linear fraction in [0, 1] and segment length for each time."""
    idx = np.searchsorted(t_way, t, side="right") - 1
    np.clip(idx, 0, t_way.shape[0] - 2, out=idx)
    length = t_way[idx + 1] - t_way[idx]
    s = (t - t_way[idx]) / length
    np.clip(s, 0.0, 1.0, out=s)
    return idx, s, length


def minjerk_fraction(t_way, t) -> tuple[np.ndarray, np.ndarray]:
    """Segment index and min-jerk fraction of each query time.

    Parameters
    ----------
    t_way : array_like, shape (k,)
        Waypoint times, seconds, strictly increasing, k >= 2.
    t : array_like, shape (n,)
        Query times, seconds; clamped to ``[t_way[0], t_way[-1]]``.

    Returns
    -------
    idx : array of int, shape (n,)
        Segment index in ``[0, k - 2]``: time ``t[j]`` lies between waypoints
        ``idx[j]`` and ``idx[j] + 1``. A time equal to an interior waypoint time
        belongs to the segment that starts there (fraction 0).
    frac : array, shape (n,)
        ``p(s) = 10 s^3 - 15 s^4 + 6 s^5`` of the linear fraction ``s`` of the segment,
        in [0, 1]; interpolate ``(1 - frac) a + frac b`` (or nlerp for quaternions).
    """
    t_way, _ = check_waypoints(t_way)
    t = np.atleast_1d(np.asarray(t, dtype=float))
    idx, s, _ = _segments(t_way, t)
    frac = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
    return idx, frac


def minjerk(t_way, y_way, t, derivative: int = 0) -> np.ndarray:
    """Minimum-jerk interpolation through waypoints (rest at every waypoint).

    Parameters
    ----------
    t_way : array_like, shape (k,)
        Waypoint times, seconds, strictly increasing, k >= 2.
    y_way : array_like, shape (k, m) or (k,)
        Waypoint values, any unit (metres, newtons, surface coordinates).
    t : array_like, shape (n,)
        Query times, seconds; clamped to ``[t_way[0], t_way[-1]]``.
    derivative : {0, 1, 2}
        0: values; 1: time derivatives (unit/s); 2: second derivatives (unit/s^2).
        The derivatives are exact (analytic), and zero outside the waypoint span.

    Returns
    -------
    array, shape (n, m)
        Always 2-D, also for a 1-D ``y_way`` (m = 1).
    """
    if derivative not in (0, 1, 2):
        raise ValueError(f"derivative: expected 0, 1 or 2, got {derivative!r}")
    t_way, y_way = check_waypoints(t_way, y_way)
    t = np.atleast_1d(np.asarray(t, dtype=float))
    if t.ndim != 1:
        raise ValueError(f"query times: expected shape (n,), got {t.shape}")
    idx, s, length = _segments(t_way, t)
    delta = y_way[idx + 1] - y_way[idx]
    if derivative == 0:
        p = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
        return y_way[idx] + p[:, None] * delta
    inside = (t >= t_way[0]) & (t <= t_way[-1])
    if derivative == 1:
        dp = 30.0 * s * s * (1.0 + s * (-2.0 + s)) / length
    else:
        dp = 60.0 * s * (1.0 + s * (-3.0 + 2.0 * s)) / (length * length)
    dp = np.where(inside, dp, 0.0)
    return dp[:, None] * delta


def sample_times(t0: float, t1: float, rate_hz: float) -> np.ndarray:
    """Inclusive uniform time grid from ``t0`` to ``t1`` at about ``rate_hz``.

    ``n = round((t1 - t0) * rate_hz) + 1`` samples, ``np.linspace(t0, t1, n)``: the
    first and last samples are exactly ``t0`` and ``t1``; the spacing is
    ``(t1 - t0) / (n - 1)``, equal to ``1 / rate_hz`` when the span is a whole number of
    periods. Deterministic: the same arguments give the same bits.

    Parameters
    ----------
    t0, t1 : float
        Start and end time, seconds, ``t1 > t0``.
    rate_hz : float
        Sample rate, Hz, > 0.

    Returns
    -------
    array, shape (n,), seconds, n >= 2
    """
    t0 = float(t0)
    t1 = float(t1)
    rate_hz = float(rate_hz)
    if not (np.isfinite(t0) and np.isfinite(t1) and t1 > t0):
        raise ValueError(f"time span: expected finite t0 < t1, got t0={t0!r}, t1={t1!r}")
    if not (np.isfinite(rate_hz) and rate_hz > 0.0):
        raise ValueError(f"rate_hz: expected a positive number, got {rate_hz!r}")
    n = max(int(round((t1 - t0) * rate_hz)) + 1, 2)
    return np.linspace(t0, t1, n)
