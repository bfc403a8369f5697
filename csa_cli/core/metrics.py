"""Input time (Eq. 8-9): when the operator gave input (temporary: see the merge)."""

from __future__ import annotations

import math

import numpy as np

#: Device half-range along each axis (Force Dimension Omega 3: about 75 mm), metres.
DEVICE_RANGE_M = 0.075
#: The paper's d = 5 mm, in normalised device units: 5 mm / 75 mm.
DEFAULT_THRESHOLD_D = 0.005 / DEVICE_RANGE_M
DEFAULT_V_ALPHA = 0.01  # m/s (the paper's v_alpha)
DEFAULT_FILTER_HZ = 5.0
FILTER_ORDER = 2


def tick_durations(t: np.ndarray) -> np.ndarray:
    """Duration of each tick, s: forward differences, the last one the median step."""
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return np.zeros(len(t))
    dt = np.diff(t)
    return np.append(dt, np.median(dt))


#: Hz, the lowest --filter-hz cut-off (a minute's period; lower ones are numerically
#: singular at 1 kHz and would flatten any task's motion anyway).
MIN_FILTER_HZ = 0.01


def filtered_speed(t: np.ndarray, pos: np.ndarray, cutoff_hz: float) -> np.ndarray:
    """Speed of ``pos`` (n, 3) after a zero-phase Butterworth low-pass, shape (n,).

    The filter (order FILTER_ORDER, cut-off ``cutoff_hz``) runs forward and backward
    (``scipy.signal.sosfiltfilt``), so it adds no lag; ``cutoff_hz <= 0`` or at/above
    Nyquist disables it. NaN samples are interpolated for filtering and NaN again after.
    """
    from scipy.signal import butter, sosfiltfilt

    t = np.asarray(t, dtype=float)
    pos = np.array(pos, dtype=float)
    n = len(t)
    if n < 3:
        return np.zeros(n)
    bad = ~np.all(np.isfinite(pos), axis=1)
    if bad.all():
        return np.full(n, np.nan)
    if bad.any():
        for k in range(pos.shape[1]):
            pos[bad, k] = np.interp(t[bad], t[~bad], pos[~bad, k])
    nyq = nyquist_hz(t)
    if 0 < cutoff_hz < nyq:
        sos = butter(FILTER_ORDER, cutoff_hz, fs=2.0 * nyq, output="sos")
        padlen = min(3 * (2 * len(sos) + 1), n - 1)
        pos = sosfiltfilt(sos, pos, axis=0, padlen=padlen)
    speed = np.linalg.norm(np.gradient(pos, t, axis=0), axis=1)
    speed[bad] = np.nan
    return speed


def input_time_speed(t: np.ndarray, pos: np.ndarray, v_alpha: float, cutoff_hz: float) -> float:
    """Eq. 9 with m(t) = ||v(t)|| > v_alpha, v the filtered velocity of ``pos`` (m)."""
    speed = filtered_speed(t, pos, cutoff_hz)
    active = np.nan_to_num(speed, nan=0.0) > v_alpha
    return float(np.sum(tick_durations(t)[active]))


def nyquist_hz(t) -> float:
    """Half the sample rate of ticks at times ``t`` (median step); inf for < 2 ticks."""
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return math.inf
    step = float(np.median(np.diff(t)))
    return 0.5 / step if step > 0 else math.inf


