"""How a run ends and what it leaves: :class:`Outcome`, the summary, the record."""

from __future__ import annotations

import contextlib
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


class Terminated(KeyboardInterrupt):
    """SIGTERM, taken like Ctrl-C (:func:`sigterm_as_interrupt`): a subclass, so every
    clean-up made for Ctrl-C holds for it; the run's status is ``terminated``."""


def raise_terminated(signum, frame) -> None:
    """The SIGTERM handler of :func:`sigterm_as_interrupt`: raise :class:`Terminated`
    (as Python's own SIGINT handler raises ``KeyboardInterrupt``)."""
    raise Terminated


@contextlib.contextmanager
def sigterm_as_interrupt():
    """Within the block, SIGTERM raises :class:`Terminated` (in the main thread only):
    ``csa run`` ends on SIGTERM as on Ctrl-C, with its record written (inside the loop
    at a tick's end: :meth:`Outcome.stop_at_tick`). A caller's own SIGTERM handler, or
    SIGTERM ignored, is left as it is."""
    if threading.current_thread() is not threading.main_thread() or signal.getsignal(
        signal.SIGTERM
    ) not in (signal.SIG_DFL, None):
        yield
        return
    old = signal.signal(signal.SIGTERM, raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


class Outcome:
    """How a run's loop ended, as its summary's ``status``.

    Used as ``with outcome:`` around the loop: Ctrl-C becomes ``interrupted``, SIGTERM
    (under :func:`sigterm_as_interrupt`) ``terminated``, and an
    unreachable target (``ExecutionError``) ``stopped``, both held back until the
    record is written (:meth:`reraise`); any other exception is ``crashed`` (its message
    the summary's ``error``) and goes on at once (the caller's ``finally`` still writes
    the record). The loop itself sets ``cut`` or ``timeout``.
    """

    def __init__(self):
        self.status = "completed"
        self.error: str | None = None
        self._held: BaseException | None = None
        #: Ctrl-C or SIGTERM came while the loop ran (see :meth:`stop_at_tick`): the
        #: loop stops at its next tick's start (raising :meth:`interruption`)
        self.interrupt_requested = False
        self._signal: type[KeyboardInterrupt] = KeyboardInterrupt  # which one came
        self._replaced: dict = {}  # the handlers stop_at_tick replaced

    def __enter__(self) -> Outcome:
        return self

    def stop_at_tick(self) -> None:
        """From here until the ``with`` block ends, a first Ctrl-C (or SIGTERM, under
        :func:`sigterm_as_interrupt`) only sets :attr:`interrupt_requested`; the loop
        checks it at the top of each tick and raises :meth:`interruption` there, so the
        logs, ``input.csv`` and the summary all end on the same whole tick. A second
        signal interrupts at once (a tick that hangs). Only in the main thread, and only
        over Python's own Ctrl-C handler and :func:`raise_terminated` (a caller's
        handler, or a signal ignored, is left as it is)."""
        if threading.current_thread() is not threading.main_thread():
            return
        for signum, default in (
            (signal.SIGINT, signal.default_int_handler), (signal.SIGTERM, raise_terminated)
        ):  # fmt: skip
            if signal.getsignal(signum) is default:
                self._replaced[signum] = signal.signal(signum, self._on_signal)

    def _on_signal(self, signum, frame) -> None:
        kind = Terminated if signum == signal.SIGTERM else KeyboardInterrupt
        if self.interrupt_requested:
            raise kind
        self.interrupt_requested, self._signal = True, kind

    def interruption(self) -> KeyboardInterrupt:
        """The exception the loop raises at a tick's start once a signal came:
        ``KeyboardInterrupt`` (Ctrl-C) or :class:`Terminated` (SIGTERM)."""
        return self._signal()

    def __exit__(self, exc_type, exc, tb) -> bool:
        for signum, handler in self._replaced.items():
            signal.signal(signum, handler)
        self._replaced.clear()
        if exc_type is None:
            if self.interrupt_requested:  # a signal during the last tick: it was whole
                exc_type, exc = self._signal, self.interruption()
            else:
                return False
        if issubclass(exc_type, KeyboardInterrupt):
            self.status = "terminated" if issubclass(exc_type, Terminated) else "interrupted"
            self._held = exc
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
