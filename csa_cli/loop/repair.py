"""``csa repair RUN_DIR``: the summary of a run whose process was killed, from its log.

A run killed by SIGKILL (or a power cut) writes no ``summary.json``; its ``input.csv``
holds the rows flushed before the kill and its ``log.mcap`` every whole chunk of ticks
(:mod:`csa_cli.logs.wholefile`). :func:`repair_run` reads the log and writes a
``csa.summary/1`` summary with status ``killed`` and ``"rebuilt": true``: what the log
knows (task, condition, the ticks logged and their time, the configuration, the input's
sha256); what only the loop knew (wall time, the quality scores, the input time) is
null.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..errors import CsaError
from ..files.atomic import write_text
from .record import SUMMARY_FORMAT, input_sha256

#: The status of a rebuilt summary.
KILLED = "killed"


def repair_run(run_dir: str | Path, force: bool = False) -> dict:
    """Write ``RUN_DIR/summary.json`` from ``RUN_DIR/log.mcap``; return it.

    Parameters
    ----------
    run_dir : str or Path
        A run directory (``csa run -o``) without a ``summary.json``.
    force : bool
        Rebuild even over an existing ``summary.json``.

    Raises
    ------
    CsaError
        No such run directory, no log, a summary already there (without ``force``).
    FormatError
        A log that is not a csa run log or holds no whole chunk of ticks.
    """
    from ..logs.mcap_read import read_mcap

    out = Path(run_dir)
    if not out.is_dir():
        raise CsaError(str(out), "no such run directory")
    log = out / "log.mcap"
    if not log.is_file():
        raise CsaError(str(out), "no log.mcap in this run directory: nothing to rebuild from")
    if (out / "summary.json").exists() and not force:
        raise CsaError(
            str(out / "summary.json"),
            "the run has its summary already (--force rebuilds it from the log)",
        )
    data = read_mcap(log)
    cfg = data.config
    t = np.asarray(data.ticks["t"], dtype=float)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    task = cfg.get("task")
    trace = out / "input.csv"
    logged = data.summary if isinstance(data.summary, dict) else None
    summary = {
        "format": SUMMARY_FORMAT,
        "status": logged.get("status", KILLED) if logged else KILLED,
        "error": "the run's process was killed: this summary was rebuilt from its log",
        "task": task.get("name") if isinstance(task, dict) else task,
        "condition": cfg.get("condition"),
        "total_time_s": float(len(t) * dt),
        "input_time_s": None,
        "input_threshold": None,
        "input_criterion": None,
        "quality": None,
        "quality_note": "not scored: the run was killed (summary rebuilt from its log)",
        "passed": None,
        "ticks": int(len(t)),
        "wall_time_s": None,
        "real_time_factor": None,
        "input_sha256": input_sha256(trace) if trace.is_file() else None,
        "source": cfg.get("operator"),
        "variability": cfg.get("variability"),
        "versions": cfg.get("versions"),
        "config": cfg,
        "rebuilt": True,
        "rebuilt_from": "log.mcap",
        "log_complete": bool(data.complete),
    }
    write_text(out / "summary.json", json.dumps(summary, indent=1) + "\n")
    return summary


__all__ = ["KILLED", "repair_run"]
