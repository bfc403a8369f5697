"""Input time (Eq. 8-9) and total time of a run, from its per-tick columns.

Input time is ``t_input = integral of 1[m(t)] dt``, summed over the ticks with each
tick's duration (:func:`tick_durations`: the forward difference of ``t``, the last tick
the median step). ``m(t)``, "the operator is giving input", depends on the condition:

- corrective: ``m(t) = ||x - x_idle|| > d`` (Eq. 8), ``x`` the device axes (normalised
  to [-1, 1], neutral ``x_idle = 0``), ``d`` :data:`DEFAULT_THRESHOLD_D` unless given;
  a held, stationary displacement counts. Stale input (no fresh device sample) never
  counts. :func:`input_time_displacement`.
- manual and divisible: ``m(t) = ||v|| > v_alpha`` (Eq. 9), ``v`` the velocity of the
  hand or device position, low-pass filtered (Butterworth of order
  :data:`FILTER_ORDER`, zero-phase ``sosfiltfilt``) before differentiation. The
  position is ``hand_position`` (m) where the log has it, or else the device axes times
  the device half-range (``config["device"]["range_m"]``, default
  :data:`DEVICE_RANGE_M`). :func:`input_time_speed`.

The one source of these equations and their defaults: the run (its summary), the
baselines (their scores) and ``csa report`` (its tables) all call these functions.
numpy and scipy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Device half-range along each axis (Force Dimension Omega 3: about 75 mm), metres.
DEVICE_RANGE_M = 0.075
#: The paper's d = 5 mm, in normalised device units: 5 mm / 75 mm.
DEFAULT_THRESHOLD_D = 0.005 / DEVICE_RANGE_M
#: The paper's v_alpha, m/s.
DEFAULT_V_ALPHA = 0.01
#: Cut-off of the low-pass filter before the speed is taken, Hz.
DEFAULT_FILTER_HZ = 5.0
#: Order of the Butterworth low-pass (run forward and backward: twice this in effect).
FILTER_ORDER = 2
#: Hz, the lowest filter cut-off accepted (a minute's period; lower ones are numerically
#: singular at 1 kHz and would flatten any task's motion anyway).
MIN_FILTER_HZ = 0.01


@dataclass(frozen=True)
class MeasureOptions:
    """The thresholds of the input-time criteria.

    Attributes
    ----------
    threshold_d : float
        ``d`` of Eq. 8, normalised device units (1 = full deflection).
    v_alpha : float
        ``v_alpha`` of Eq. 9, m/s.
    filter_hz : float
        Low-pass cut-off before the speed is taken, Hz; 0 disables the filter.
    """

    threshold_d: float = DEFAULT_THRESHOLD_D
    v_alpha: float = DEFAULT_V_ALPHA
    filter_hz: float = DEFAULT_FILTER_HZ


def tick_durations(t: np.ndarray) -> np.ndarray:
    """Duration of each tick: forward differences, the last one the median step.

    Parameters
    ----------
    t : array, shape (n,), seconds
        Tick times, increasing.

    Returns
    -------
    array, shape (n,), seconds
        Zeros when ``n < 2``.
    """
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return np.zeros(len(t))
    dt = np.diff(t)
    return np.append(dt, np.median(dt))


def total_time(t: np.ndarray) -> float:
    """Duration of the run covered by its ticks (the sum of :func:`tick_durations`), s."""
    return float(np.sum(tick_durations(t)))


def nyquist_hz(t: np.ndarray) -> float:
    """Half the sample rate of ticks at times ``t`` (s, median step), Hz; inf for < 2 ticks."""
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return math.inf
    step = float(np.median(np.diff(t)))
    return 0.5 / step if step > 0 else math.inf


def input_time_displacement(
    t: np.ndarray, x: np.ndarray, d: float, valid: np.ndarray | None = None
) -> float:
    """Eq. 8: the time during which the device is displaced, ``||x(t)|| > d``.

    Parameters
    ----------
    t : array, shape (n,), seconds
        Tick times.
    x : array, shape (n, 3), normalised device units
        Device axes relative to the neutral position.
    d : float
        Threshold, normalised device units.
    valid : bool array, shape (n,), optional
        False samples (stale input) never count.

    Returns
    -------
    float, seconds
    """
    active = np.linalg.norm(np.asarray(x, dtype=float), axis=1) > d
    if valid is not None:
        active &= np.asarray(valid, dtype=bool)
    return float(np.sum(tick_durations(t)[active]))


def filtered_speed(t: np.ndarray, pos: np.ndarray, cutoff_hz: float) -> np.ndarray:
    """Speed of a position after a zero-phase Butterworth low-pass.

    The filter (order :data:`FILTER_ORDER`, cut-off ``cutoff_hz``) runs forward and
    backward (``scipy.signal.sosfiltfilt``), so it adds no lag; ``cutoff_hz <= 0`` or
    at/above Nyquist disables it. NaN samples are interpolated for filtering and NaN
    again in the result.

    Parameters
    ----------
    t : array, shape (n,), seconds
    pos : array, shape (n, 3), metres
    cutoff_hz : float, Hz

    Returns
    -------
    array, shape (n,), m/s
        Zeros when ``n < 3``; all NaN when no sample is finite.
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
    """Eq. 9: the time during which the filtered speed of ``pos`` exceeds ``v_alpha``.

    Parameters
    ----------
    t : array, shape (n,), seconds
    pos : array, shape (n, 3), metres
        Hand or device position.
    v_alpha : float, m/s
    cutoff_hz : float, Hz
        Low-pass cut-off (:func:`filtered_speed`).

    Returns
    -------
    float, seconds
    """
    speed = filtered_speed(t, pos, cutoff_hz)
    active = np.nan_to_num(speed, nan=0.0) > v_alpha
    return float(np.sum(tick_durations(t)[active]))


def input_position(ticks: dict[str, np.ndarray], config: dict) -> tuple[np.ndarray, str]:
    """The position Eq. 9 differentiates, and where it came from.

    Parameters
    ----------
    ticks : dict of arrays
        A run's per-tick columns: ``hand_position`` (n, 3) m, used when it has a finite
        sample, else ``input`` (n, 3) normalised device units.
    config : dict
        The run's config; ``config["device"]["range_m"]`` (m, > 0) scales ``input``,
        default :data:`DEVICE_RANGE_M`.

    Returns
    -------
    pos : array, shape (n, 3), metres
    source : str
        ``"hand_position"`` or ``"input x R m"``.
    """
    hand = ticks.get("hand_position")
    if hand is not None and np.any(np.isfinite(hand)):
        return np.asarray(hand, dtype=float), "hand_position"
    dev = config.get("device") if isinstance(config.get("device"), dict) else {}
    rng = dev.get("range_m", DEVICE_RANGE_M)
    rng = float(rng) if isinstance(rng, (int, float)) and rng > 0 else DEVICE_RANGE_M
    return np.asarray(ticks["input"], dtype=float) * rng, f"input x {rng:g} m"


def input_activity(
    ticks: dict[str, np.ndarray], config: dict, condition: str, opts: MeasureOptions
) -> tuple[np.ndarray, str]:
    """``m(t)`` of one run (Eq. 8 for ``corrective``, Eq. 9 otherwise).

    Parameters
    ----------
    ticks : dict of arrays
        A run's per-tick columns: ``t`` (n,) s, ``input`` (n, 3), optionally
        ``input_stale`` (n,) bool and ``hand_position`` (n, 3) m.
    config : dict
        The run's config (:func:`input_position`).
    condition : str
        ``corrective``, ``divisible`` or ``manual``.
    opts : MeasureOptions

    Returns
    -------
    active : bool array, shape (n,)
        True while the operator gives input.
    criterion : str
        The criterion used, for a table's notes.
    """
    t = ticks["t"]
    if condition == "corrective":
        active = np.linalg.norm(np.asarray(ticks["input"], dtype=float), axis=1) > opts.threshold_d
        active &= ~np.asarray(ticks.get("input_stale", np.zeros(len(t), bool)), dtype=bool)
        return active, f"||x|| > {opts.threshold_d:.4g}"
    pos, source = input_position(ticks, config)
    speed = filtered_speed(t, pos, opts.filter_hz)
    low_pass = f"{opts.filter_hz:g} Hz" if opts.filter_hz > 0 else "unfiltered"
    return (
        np.nan_to_num(speed, nan=0.0) > opts.v_alpha,
        f"|v| > {opts.v_alpha:g} m/s ({source}, {low_pass})",
    )


def input_time(
    ticks: dict[str, np.ndarray], config: dict, condition: str, opts: MeasureOptions
) -> tuple[float, str]:
    """Input time of one run (s) and the criterion used (:func:`input_activity`)."""
    active, criterion = input_activity(ticks, config, condition, opts)
    return float(np.sum(tick_durations(ticks["t"])[active])), criterion


__all__ = [
    "DEFAULT_FILTER_HZ",
    "DEFAULT_THRESHOLD_D",
    "DEFAULT_V_ALPHA",
    "DEVICE_RANGE_M",
    "FILTER_ORDER",
    "MIN_FILTER_HZ",
    "MeasureOptions",
    "filtered_speed",
    "input_activity",
    "input_position",
    "input_time",
    "input_time_displacement",
    "input_time_speed",
    "nyquist_hz",
    "tick_durations",
    "total_time",
]
