"""Read run directories and compute each run's measures."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FormatError
from ..logs.schema import CONDITIONS, RunData
from .measures import MeasureOptions, input_activity, quality_values, tick_durations


def read_run(run_dir: str | Path) -> RunData:
    """Read a run from its ``log.mcap`` (a run directory, or the .mcap file itself)."""
    from ..logs.mcap_read import read_mcap

    p = Path(run_dir)
    if p.is_dir():
        log = p / "log.mcap"
        if not log.exists():
            raise FormatError(str(p), "no log.mcap in this run directory")
        return read_mcap(log)
    if not p.exists():
        raise FormatError(str(p), "no such run directory")
    return read_mcap(p)


@dataclass
class RunMeasures:
    name: str
    path: str
    task: str
    condition: str
    participant: str
    trial: str
    input_time_s: float
    total_time_s: float
    criterion: str
    quality: dict[str, float]
    complete: bool
    warnings: list[str] = field(default_factory=list)
    run: RunData | None = None
    active: np.ndarray | None = field(default=None, repr=False)  # m(t) per tick


def run_measures(run: RunData, name: str, opts: MeasureOptions) -> RunMeasures:
    """Validate a run's config (task, condition) and compute its measures."""
    src = run.path
    cfg = run.config
    task = cfg.get("task")
    task_name = task.get("name") if isinstance(task, dict) else task
    if not isinstance(task_name, str) or not task_name:
        raise FormatError(src, "expected a task name (config.task.name)", "config.task.name")
    condition = cfg.get("condition")
    if condition not in CONDITIONS:
        raise FormatError(
            src,
            f"unknown condition {condition!r} (expected one of: {', '.join(CONDITIONS)})",
            "config.condition",
        )
    active, criterion = input_activity(run.ticks, cfg, condition, opts)
    durations = tick_durations(run.ticks["t"])
    participant = cfg.get("participant")
    trial = cfg.get("trial")
    return RunMeasures(
        name=name,
        path=src,
        task=task_name,
        condition=condition,
        participant="" if participant is None else str(participant),
        trial="" if trial is None else str(trial),
        input_time_s=float(np.sum(durations[active])),
        total_time_s=float(np.sum(durations)),
        criterion=criterion,
        quality=quality_values(run.summary),
        complete=run.complete,
        warnings=list(run.warnings),
        run=run,
        active=active,
    )


def input_mask(run: RunData, condition: str, opts: MeasureOptions) -> np.ndarray:
    """m(t) per tick (for figures)."""
    return input_activity(run.ticks, run.config, condition, opts)[0]
