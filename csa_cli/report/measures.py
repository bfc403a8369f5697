"""Per-run measures for the report: input time (Eq. 8-9) and total time, task quality.

The input-time and total-time maths and their defaults live in
:mod:`csa_cli.core.metrics` (the run and the baselines use them too); this module
re-exports them under the names the report always had, and adds
:func:`quality_values`, the task-quality scores of a run's summary as numbers.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..core.metrics import (
    DEFAULT_FILTER_HZ,
    DEFAULT_THRESHOLD_D,
    DEFAULT_V_ALPHA,
    DEVICE_RANGE_M,
    FILTER_ORDER,
    MIN_FILTER_HZ,
    MeasureOptions,
    filtered_speed,
    input_activity,
    input_position,
    input_time,
    input_time_displacement,
    input_time_speed,
    nyquist_hz,
    tick_durations,
    total_time,
)


def quality_values(summary: dict | None) -> dict[str, float]:
    """Task quality scores of a summary as numbers.

    Parameters
    ----------
    summary : dict or None
        A run's ``summary.json``.

    Returns
    -------
    dict
        ``passed`` (0/1) and each entry of ``summary["quality"]`` (bools as 0/1, lists
        by their mean, mappings flattened with dotted names); non-numeric and
        non-finite entries are left out, and so is the ``general`` block (the run's
        general measures: flag counts and the like, not the task's scores). Empty for no
        summary.
    """
    if not summary:
        return {}
    out: dict[str, float] = {}
    if isinstance(summary.get("passed"), bool):
        out["passed"] = float(summary["passed"])
    quality = summary.get("quality")
    if isinstance(quality, dict):
        quality = {k: v for k, v in quality.items() if k != "general"}
    _flatten(quality, "", out)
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
    "quality_values",
    "tick_durations",
    "total_time",
]
