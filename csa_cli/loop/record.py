"""How a run ends and what it leaves: :class:`Outcome`, the summary, the record."""

from __future__ import annotations

import hashlib
import json
import math
import platform
import signal
import threading
from pathlib import Path

import numpy as np

from .. import __version__
from ..errors import CsaError, ExecutionError
from ..files.atomic import write_text

#: The summary's format.
SUMMARY_FORMAT = "csa.summary/1"


def error_text(exc: BaseException) -> str:
    """What a crashed run's summary says went wrong: a CsaError's line (without
    ``error: ``), else the exception's type and message."""
    return exc.format() if isinstance(exc, CsaError) else f"{type(exc).__name__}: {exc}"


class Outcome:
    """How a run's loop ended, as its summary's ``status``.

    Used as ``with outcome:`` around the loop: Ctrl-C becomes ``interrupted`` and an
    unreachable target (``ExecutionError``) ``stopped``, both held back until the
    record is written (:meth:`reraise`); any other exception is ``crashed`` (its message
    the summary's ``error``) and goes on at once (the caller's ``finally`` still writes
    the record). The loop itself sets ``cut`` or ``timeout``.
    """

    def __init__(self):
        self.status = "completed"
        self.error: str | None = None
        self._held: BaseException | None = None
        #: Ctrl-C came while the loop ran (see :meth:`stop_at_tick`): the loop stops at
        #: its next tick's start
        self.interrupt_requested = False
        self._sigint = None  # the SIGINT handler stop_at_tick replaced

    def __enter__(self) -> Outcome:
        return self

    def stop_at_tick(self) -> None:
        """From here until the ``with`` block ends, a first Ctrl-C only sets
        :attr:`interrupt_requested`; the loop checks it at the top of each tick and
        raises ``KeyboardInterrupt`` there, so the logs, ``input.csv`` and the summary all
        end on the same whole tick. A second Ctrl-C interrupts at once (a tick that
        hangs). Only in the main thread, and only over Python's own Ctrl-C handler (a
        caller's handler, or SIGINT ignored, is left as it is)."""
        if threading.current_thread() is not threading.main_thread():
            return
        if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
            return
        self._sigint = signal.signal(signal.SIGINT, self._on_sigint)

    def _on_sigint(self, signum, frame) -> None:
        if self.interrupt_requested:
            raise KeyboardInterrupt
        self.interrupt_requested = True

    def __exit__(self, exc_type, exc, tb) -> bool:
        if self._sigint is not None:
            signal.signal(signal.SIGINT, self._sigint)
            self._sigint = None
        if exc_type is None:
            if self.interrupt_requested:  # Ctrl-C during the last tick: it was whole
                self.status, self._held = "interrupted", KeyboardInterrupt()
            return False
        if issubclass(exc_type, KeyboardInterrupt):
            self.status, self._held = "interrupted", exc
            return True
        if issubclass(exc_type, ExecutionError):
            self.status, self.error, self._held = "stopped", exc.format(), exc
            return True
        self.status = "crashed"
        self.error = error_text(exc)  # in the summary too (the error line goes to stderr)
        return False

    def fail(self, exc: Exception) -> None:
        """A part of the record could not be written (``input.csv`` on a full disk, a
        log row the logs refused): the run is ``crashed`` if nothing else ended it, and
        ``exc`` is raised once the rest of the record is written (unless something
        already is)."""
        if self.status in ("completed", "cut", "timeout"):
            self.status, self.error = "crashed", error_text(exc)
        if self._held is None:
            self._held = exc

    def reraise(self, summary: dict | None = None) -> None:
        """Raise what ended the run early, once its record is written; the exception
        carries the run's ``summary`` (``run_summary``: ``csa run --json`` prints it)."""
        if self._held is not None:
            self._held.run_summary = summary
            raise self._held


def close_input_record(writer, outcome: Outcome) -> None:
    """Close ``input.csv``; when it cannot be finished (a full disk), the run's outcome
    says so and the summary is still written (see :meth:`Outcome.fail`)."""
    try:
        writer.close()
    except CsaError as exc:
        outcome.fail(exc)


def write_record(out: Path, summary: dict, logger, closers=()) -> None:
    """The end of every run, whatever ended it: close the logs with the summary, write
    ``summary.json`` atomically, release the cell and the input source."""
    try:
        if logger is not None:
            logger.close(summary)
    except Exception as exc:  # the logs failed at the end: the summary says so
        if summary.get("status") in ("completed", "cut", "timeout"):
            summary["status"], summary["error"] = "crashed", error_text(exc)
        raise
    finally:  # a log that cannot be finished (disk full) still leaves the summary
        write_text(out / "summary.json", json.dumps(summary, indent=1) + "\n")
        for thing in closers:
            if thing is not None:
                thing.close()


def input_sha256(path: Path) -> str:
    """sha256 of a trace's data (header row and rows, not the ``#`` comment lines): the
    same input gives the same hash whether it came from a device, an operator model or
    a replayed file."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for line in f:
            if not line.startswith(b"#"):
                h.update(line)
    return h.hexdigest()


def versions() -> dict:
    """Versions of what shapes a run's numbers."""
    return {
        "csa": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": _dist_version("scipy"),
        "pybullet": _dist_version("pybullet"),
    }


def _dist_version(name: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return "unknown"


def summary(
    *, status, error, run, condition, ticks: int, wall: float, cfg: dict, quality, source,
    input_fields: dict, quality_note=None,
) -> dict:  # fmt: skip
    """A run's ``summary.json`` (format ``csa.summary/1``; docs/formats.md)."""
    total = ticks * run.dt
    trace = run.out / "input.csv"
    return {
        "format": SUMMARY_FORMAT,
        "status": status,
        "error": error,
        "task": run.task.name,
        "condition": condition,
        "total_time_s": total,
        "input_time_s": input_fields.get("input_time_s"),
        "input_threshold": input_fields.get("input_threshold"),
        "input_criterion": input_fields.get("input_criterion"),
        "quality": quality,
        "quality_note": quality_note,
        "passed": None if quality is None else bool(quality["passed"]),
        "ticks": ticks,
        "wall_time_s": wall,
        "real_time_factor": total / wall if wall > 0 else math.inf,
        "input_sha256": input_sha256(trace) if trace.exists() else None,
        "source": source.info(),
        "variability": run.world.drawn,
        "versions": cfg["versions"],
        "config": cfg,
    }
