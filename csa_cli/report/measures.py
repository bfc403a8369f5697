"""Per-run measures: input time (Eq. 8-9), total time, task quality. numpy/scipy only.

Input time t_input = integral of 1[m(t)] dt, summed over the ticks with each tick's
duration (the forward difference of t; the last tick gets the median step):

- corrective condition: m(t) = ||x - x_idle|| > d, x the device axes (normalised to
  [-1, 1], neutral x_idle = 0); a held, stationary displacement counts. Stale input
  (no fresh device sample) never counts.
- manual and divisible: m(t) = ||v|| > v_alpha, v the velocity of the hand/device
  position, low-pass filtered (Butterworth, zero-phase ``sosfiltfilt``) before
  differentiation. The position is ``hand_position`` (metres) where the log has it, or
  else the device axes times the device half-range (``config["device"]["range_m"]``,
  default 0.075 m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

#: Device half-range along each axis (Force Dimension Omega 3: about 75 mm), metres.
DEVICE_RANGE_M = 0.075
#: The paper's d = 5 mm, in normalised device units: 5 mm / 75 mm.
DEFAULT_THRESHOLD_D = 0.005 / DEVICE_RANGE_M
DEFAULT_V_ALPHA = 0.01  # m/s (the paper's v_alpha)
DEFAULT_FILTER_HZ = 5.0
FILTER_ORDER = 2


@dataclass(frozen=True)
class MeasureOptions:
    threshold_d: float = DEFAULT_THRESHOLD_D
    v_alpha: float = DEFAULT_V_ALPHA
    filter_hz: float = DEFAULT_FILTER_HZ


def tick_durations(t: np.ndarray) -> np.ndarray:
    """Duration of each tick, s: forward differences, the last one the median step."""
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return np.zeros(len(t))
    dt = np.diff(t)
    return np.append(dt, np.median(dt))


def total_time(t: np.ndarray) -> float:
    """Duration of the run covered by its ticks, s."""
    return float(np.sum(tick_durations(t)))


def input_time_displacement(
    t: np.ndarray, x: np.ndarray, d: float, valid: np.ndarray | None = None
) -> float:
    """Eq. 8 with m(t) = ||x(t)|| > d (x relative to the neutral position).

    t : array, shape (n,), s;  x : array, shape (n, 3), device units;  d : threshold
    valid : bool array, shape (n,), optional; False samples never count.
    """
    active = np.linalg.norm(np.asarray(x, dtype=float), axis=1) > d
    if valid is not None:
        active &= np.asarray(valid, dtype=bool)
    return float(np.sum(tick_durations(t)[active]))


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


def input_position(ticks: dict[str, np.ndarray], config: dict) -> tuple[np.ndarray, str]:
    """Hand/device position (n, 3) for the speed criterion and where it came from."""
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
    """m(t) of one run: bool array, shape (n,), True while the operator gives input
    (Eq. 8-9), and a note on the criterion used."""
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


def nyquist_hz(t) -> float:
    """Half the sample rate of ticks at times ``t`` (median step); inf for < 2 ticks."""
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return math.inf
    step = float(np.median(np.diff(t)))
    return 0.5 / step if step > 0 else math.inf


def input_time(
    ticks: dict[str, np.ndarray], config: dict, condition: str, opts: MeasureOptions
) -> tuple[float, str]:
    """Input time of one run (s) and a note on the criterion used."""
    active, criterion = input_activity(ticks, config, condition, opts)
    return float(np.sum(tick_durations(ticks["t"])[active])), criterion


def quality_values(summary: dict | None) -> dict[str, float]:
    """Task quality scores of a summary as numbers: ``passed`` (0/1) and each entry of
    ``summary["quality"]`` (bools as 0/1, lists by their mean, mappings flattened with
    dotted names). Non-numeric entries are left out."""
    if not summary:
        return {}
    out: dict[str, float] = {}
    if isinstance(summary.get("passed"), bool):
        out["passed"] = float(summary["passed"])
    _flatten(summary.get("quality"), "", out)
    return out


def _flatten(value: Any, name: str, out: dict[str, float]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(v, f"{name}.{k}" if name else str(k), out)
    elif isinstance(value, bool):
        out[name] = float(value)
    elif isinstance(value, (int, float)):
        if np.isfinite(value):
            out[name] = float(value)
    elif (
        isinstance(value, list) and value and all(isinstance(v, (bool, int, float)) for v in value)
    ):
        out[name] = float(np.mean([float(v) for v in value]))
