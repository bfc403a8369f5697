"""``csa demos from-runs``: run records in, ``csa.demo/1`` demonstrations out.

A run's log (``RUN_DIR/log.mcap``, :func:`csa_cli.logs.mcap_read.read_mcap`) holds,
per tick, the running segment, its mode and the commanded state in the segment's
variables (free: x, y, z m; surface: u, v, force N) and the tool's measured
orientation. Each complete run becomes one demonstration of its task: the commanded
state over the run's time, every segment in the task's order, sampled at ``rate`` (the
first and last tick of every segment kept), orientations where the run measured them.
So a set of runs over varied trials (``csa run --trial N``, a study) is a set of
demonstrations for ``csa learn --demo`` (docs/learn.md): the loop demo -> learn -> run
closes inside the toolkit.

All runs are read and checked before anything is written; each demonstration is
written atomically.
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from .errors import CsaError, FormatError

#: Default sampling rate of the demonstrations written, Hz.
DEFAULT_RATE_HZ = 50.0
#: Significant digits of the numbers written (a tenth of a micrometre on a metre scale).
DIGITS = 7
_MODES = ("free", "surface")


def run_segments(run_dir: str | Path, rate: float = DEFAULT_RATE_HZ):
    """One run's demonstration: the task's name and its segments as sampled.

    Parameters
    ----------
    run_dir : path
        A run directory with ``log.mcap``.
    rate : float
        Hz, > 0: the samples kept per second of the run.

    Returns
    -------
    task : str
    segments : list of (name, mode, t, y, q)
        t (k,) s; y (k, 3) the commanded state; q (k, 4) or None.

    Raises
    ------
    FormatError
        The run did not complete, left a segment out or out of order, or logged no
        commanded state for a segment (a manual run on a surface: the hand only).
    """
    from .logs.mcap_read import read_mcap

    run_dir = Path(run_dir)
    log = run_dir / "log.mcap"
    src = str(log)
    if not log.is_file():
        raise FormatError(str(run_dir), "no log.mcap: not a run directory (or a --no-logs run)")
    data = read_mcap(log)
    status = (data.summary or {}).get("status")
    if not data.complete or status != "completed":
        raise FormatError(
            src, f"the run did not complete (status {status!r}): a demonstration covers "
            "the whole task", "summary.status",
        )  # fmt: skip
    task = data.config.get("task")
    task = str(task.get("name") if isinstance(task, dict) else task)
    ticks = data.ticks
    seg = ticks["segment"]
    names = {int(s["segment"]): s["segment_name"] for s in data.segments}
    modes = {int(s["segment"]): s["mode"] for s in data.segments}
    change = np.flatnonzero(np.diff(seg)) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(seg)]])
    order = [int(seg[a]) for a in starts]
    if order != list(range(len(order))) or len(order) != len(names):
        raise FormatError(
            src, f"expected the segments 0 to {len(names) - 1} once each in order, got "
            f"{order[:8]}{'...' if len(order) > 8 else ''} (a run that went back across a "
            "segment boundary)", "ticks.segment",
        )  # fmt: skip
    step = max(1, round(1.0 / (rate * float(np.median(np.diff(ticks["t"]))))))
    out = []
    for k, (a, b) in enumerate(zip(starts, ends, strict=True)):
        idx = np.unique(np.concatenate([np.arange(a, b, step), [b - 1]]))
        mode = modes[k]
        if np.any(ticks["mode"][idx] != _MODES.index(mode)):
            raise FormatError(
                src, f"segment {k} ({names[k]}) is a {mode} segment but the run logged "
                "another mode in it (a manual run logs the hand in free space only)",
                "ticks.mode",
            )  # fmt: skip
        y = ticks["commanded"][idx]
        if not np.all(np.isfinite(y)):
            raise FormatError(
                src, f"segment {k} ({names[k]}): no commanded state logged", "ticks.commanded"
            )  # fmt: skip
        q = None
        if mode == "free":
            q = ticks["tool_orientation"][idx]
            q = q if np.all(np.isfinite(q)) else None
        out.append((names[k], mode, ticks["t"][idx], y, q))
    return task, out


def demos_from_runs(run_dirs, out_dir: str | Path, rate: float = DEFAULT_RATE_HZ) -> dict:
    """Write one ``csa.demo/1`` file per run, ``OUT_DIR/RUN_NAME.demo.csv``.

    Parameters
    ----------
    run_dirs : paths
        Complete runs of one task.
    out_dir : path
        Made if missing.
    rate : float
        Hz: samples kept per second of each run.

    Returns
    -------
    dict
        ``task``, ``demos`` (the paths written), ``samples``.
    """
    from .files.atomic import write_text
    from .files.demo_file import demo_text

    if not run_dirs:
        raise CsaError("RUN_DIR", "expected one run directory or more")
    if not rate > 0.0:
        raise CsaError("--rate", f"expected a rate > 0 Hz, got {rate:g}")
    done = []
    for r in run_dirs:
        task, segs = run_segments(r, rate)
        if done and task != done[0][1]:
            raise FormatError(
                str(Path(r) / "log.mcap"), f"a run of task '{task}', the first of "
                f"'{done[0][1]}': demonstrations are of one task", "config.task",
            )  # fmt: skip
        done.append((Path(r), task, segs))
    names = [p.resolve().name for p, _, _ in done]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise CsaError("RUN_DIR", f"two runs named {twice[0]}: each gives RUN_NAME.demo.csv")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths, samples = [], 0
    for (_, task, segs), name in zip(done, names, strict=True):
        path = out_dir / f"{name}.demo.csv"
        write_text(path, demo_text(task, segs, DIGITS))
        paths.append(str(path))
        samples += sum(len(s[2]) for s in segs)
    return {"task": done[0][1], "demos": paths, "samples": samples}


@click.group("demos")
def demos_group():
    """Demonstrations (csa.demo/1) for `csa learn --demo`."""


@demos_group.command("from-runs")
@click.argument("run_dirs", nargs=-1, type=click.Path(file_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(file_okay=False),
              help="Folder to write RUN_NAME.demo.csv into.")  # fmt: skip
@click.option("--rate", default=DEFAULT_RATE_HZ, show_default=True, type=float,
              help="Samples kept per second of each run, Hz.")  # fmt: skip
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
def from_runs_cmd(run_dirs, output, rate, as_json):
    """Turn complete runs (RUN_DIR with log.mcap) of one task into demonstrations:
    the commanded state of every segment, for `csa learn TASK --demo ...`."""
    import json

    s = demos_from_runs(run_dirs, output, rate)
    if as_json:
        click.echo(json.dumps(s, sort_keys=True))
    else:
        click.echo(f"{len(s['demos'])} demonstrations of {s['task']} -> {output} "
                   f"({s['samples']} samples)")  # fmt: skip


__all__ = ["DEFAULT_RATE_HZ", "demos_from_runs", "demos_group", "run_segments"]
