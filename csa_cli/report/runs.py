"""Read run directories and compute each run's measures."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import CsaError, FormatError
from ..files.fields import check_name
from ..logs.schema import CONDITIONS, RunData
from .measures import (
    MeasureOptions,
    input_activity,
    nyquist_hz,
    quality_values,
    tick_durations,
)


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


def check_task_name(config: dict, src: str) -> str:
    """The run's task name, ``config["task"]["name"]`` (or ``config["task"]`` itself when
    it is a string).

    Any name is accepted, not only the bundled tasks' (a run converted from a real robot
    may name its own task), as long as it can name a table row: a non-empty string
    without leading or trailing white space or control characters, so that two runs of
    one task cannot form two rows that look alike and no line break splits a table row
    (:func:`~csa_cli.files.fields.check_name`, the rule ``csa learn`` applies too).
    """
    task = config.get("task")
    where = "config.task.name" if isinstance(task, dict) or task is None else "config.task"
    name = task.get("name") if isinstance(task, dict) else task
    if name is None:
        raise FormatError(src, "missing: expected the task's name, a non-empty string", where)
    return check_name(name, src, where, "task's name")


def check_condition(config: dict, src: str) -> str:
    """The run's condition, ``config["condition"]``: one of ``CONDITIONS``."""
    condition = config.get("condition")
    expected = ", ".join(CONDITIONS)
    if condition is None:
        raise FormatError(src, f"missing: expected one of: {expected}", "config.condition")
    if condition not in CONDITIONS:
        raise FormatError(
            src,
            f"unknown condition {condition!r} (expected one of: {expected})",
            "config.condition",
        )
    return condition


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
    task_name = check_task_name(cfg, src)
    condition = check_condition(cfg, src)
    if condition != "corrective" and opts.filter_hz > 0:
        nyq = nyquist_hz(run.ticks["t"])
        if opts.filter_hz >= nyq:
            raise CsaError(
                "--filter-hz",
                f"{opts.filter_hz:g} Hz is at or above the Nyquist frequency of {src}'s "
                f"ticks ({nyq:g} Hz): no low-pass there (0 for none)",
            )
    active, criterion = input_activity(run.ticks, cfg, condition, opts)
    durations = tick_durations(run.ticks["t"])
    participant = cfg.get("participant")
    trial = cfg.get("trial")
    complete, warnings = run.complete, list(run.warnings)
    status = run.summary.get("status") if isinstance(run.summary, dict) else None
    if complete and status is not None and status != "completed":
        # a whole log of a run that did not finish its task (cut with --until, Ctrl-C,
        # stopped, timed out, crashed): its times are not the task's
        complete = False
        warnings.append(f"{src}: the run ended '{status}', not completed")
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
        complete=complete,
        warnings=warnings,
        run=run,
        active=active,
    )


def input_mask(run: RunData, condition: str, opts: MeasureOptions) -> np.ndarray:
    """m(t) per tick (for figures)."""
    return input_activity(run.ticks, run.config, condition, opts)[0]
