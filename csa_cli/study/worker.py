"""One run of a study, as an engine's worker executes it (:func:`run_job`).

A run is made in a hidden directory beside its final place (``runs/.NAME.partial``) and
renamed to ``runs/NAME`` only once its record is whole, with ``study-row.json`` saying
what made it (its design row, the hash of its configuration and its outcome). A worker
killed mid-run leaves only the hidden directory, which the next ``csa study run``
removes and redoes.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from ..errors import CsaError

#: ``study-row.json``: the record of one run of a study.
ROW_FORMAT = "csa.study-row/1"
ROW_FILE = "study-row.json"
PARTIAL = ".partial"


@dataclass(frozen=True)
class Job:
    """What a worker needs to make one run (picklable: paths are absolute).

    Attributes
    ----------
    name : str
        The run directory's name.
    model : str
        The model file.
    runs_dir : str
        The study's ``runs/`` folder.
    options : RunOptions
    row : dict
        The design row and the participant's parameters (recorded in study-row.json).
    digest : str
        sha256 of what makes the run (:func:`csa_cli.study.runner.job_digest`).
    extra : dict, optional
        More keys for study-row.json (a real session's: ``session``, ``practice_run``).
    """

    name: str
    model: str
    runs_dir: str
    options: object
    row: dict
    digest: str
    extra: dict | None = None


def partial_dir(runs_dir: Path, name: str) -> Path:
    return runs_dir / f".{name}{PARTIAL}"


def run_job(job: Job) -> dict:
    """Make one run (see the module docstring); never raises for a run that fails.

    Returns
    -------
    dict
        ``name``, ``status`` (the run's, or ``crashed`` when it raised), ``passed``,
        ``total_time_s`` (simulated), ``wall_s`` and ``error``.
    """
    from ..run import run_task

    runs = Path(job.runs_dir)
    tmp = partial_dir(runs, job.name)
    if tmp.exists():
        shutil.rmtree(tmp)
    t0 = time.perf_counter()
    summary, error = None, None
    try:
        summary = run_task(job.model, tmp, job.options)
    except CsaError as exc:  # a run that stopped (unreachable) holds its summary
        summary = getattr(exc, "run_summary", None)
        error = exc.format()
    except Exception:  # noqa: BLE001 - a crashed run is recorded, the study goes on
        error = traceback.format_exc()
    wall = time.perf_counter() - t0
    tmp.mkdir(parents=True, exist_ok=True)
    status = summary["status"] if summary is not None else "crashed"
    passed = summary.get("passed") if summary is not None else None
    record = {
        "format": ROW_FORMAT,
        "name": job.name,
        "digest": job.digest,
        "row": job.row,
        "status": status,
        "passed": passed,
        "error": error,
        "total_time_s": None if summary is None else summary["total_time_s"],
        "wall_time_s": wall,
        **(job.extra or {}),
    }
    path = tmp / ROW_FILE
    path.write_text(json.dumps(record, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    os.replace(tmp, runs / job.name)
    return {k: record[k] for k in ("name", "status", "passed", "total_time_s", "error")} | {
        "wall_s": wall
    }
