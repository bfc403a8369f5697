"""Real-time helpers for the run loop: a pacer, a watchdog and a recorder.

Pacing policy (:class:`Pacer`): tick k is due at ``anchor + k * period``. ``wait()``
sleeps until the due time (``time.sleep`` until ``spin`` s before it, then a busy spin
for sub-millisecond accuracy) and returns the lateness, ``now - due``. A tick more than
one period late is an *overrun*: it is counted, and the schedule is re-anchored at the
current time, so the ticks that were missed are skipped, never run in a catch-up burst.
"""

from __future__ import annotations

import math
import time
from array import array
from collections.abc import Callable
from typing import Any

from .base import BUTTON_DEADMAN, ZERO_AXES, InputSample, InputSource
from .trace import TraceWriter

#: Default busy-spin margin before a tick's due time, s.
DEFAULT_SPIN = 0.0004


class Pacer:
    """Pace a loop to wall-clock time at ``rate_hz`` (see the module docstring).

    Parameters
    ----------
    rate_hz : float
    clock : callable
        Monotonic clock, s.
    sleep : callable
        Sleep function, s.
    spin : float
        Busy-spin margin, s (0: sleep only).

    Examples
    --------
    >>> pacer = Pacer(1000.0)        # doctest: +SKIP
    >>> for k in range(3000):
    ...     pacer.wait()
    ...     tick(pacer.t)
    """

    def __init__(
        self,
        rate_hz: float,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        spin: float = DEFAULT_SPIN,
    ):
        if not (rate_hz > 0.0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate must be a positive number, got {rate_hz}")
        self.rate_hz = float(rate_hz)
        self.period = 1.0 / self.rate_hz
        self.clock = clock
        self.sleep = sleep
        self.spin = float(spin)
        self.ticks = 0
        self.overruns = 0
        self.skipped = 0
        self._lateness = array("d")
        self._start: float | None = None
        self._anchor = 0.0
        self._k = 0  # ticks since the anchor
        self._t_anchor = 0.0  # run time of the anchor, s since start
        #: Run time of the last tick, s since start: ``k * period`` on the schedule
        #: (exact multiples, no clock noise), re-anchored to the clock after an overrun.
        self.t = 0.0

    def start(self) -> None:
        """Anchor the schedule now (the first ``wait()`` returns at once)."""
        now = self.clock()
        self._start = now
        self._anchor = now
        self._k = 0
        self._t_anchor = 0.0

    def wait(self) -> float:
        """Wait for the next tick; returns its lateness, s (>= 0)."""
        if self._start is None:
            self.start()
        due = self._anchor + self._k * self.period
        clock = self.clock
        remaining = due - clock()
        if remaining > self.spin:
            self.sleep(remaining - self.spin)
        now = clock()
        while now < due:
            now = clock()
        lateness = now - due
        self.ticks += 1
        self._lateness.append(lateness)
        self.t = self._t_anchor + self._k * self.period
        if lateness > self.period:
            self.overruns += 1
            self.skipped += int(lateness / self.period)
            self._anchor = now
            self._t_anchor = now - self._start  # type: ignore[operator]
            self.t = self._t_anchor
            self._k = 1
        else:
            self._k += 1
        return lateness

    def summary(self) -> dict[str, Any]:
        """Ticks, overruns, skipped periods and lateness statistics (s)."""
        lat = sorted(self._lateness)
        n = len(lat)

        def pct(q: float) -> float:
            return lat[min(n - 1, int(math.ceil(q * n)) - 1)] if n else 0.0

        return {
            "rate_hz": self.rate_hz,
            "ticks": self.ticks,
            "overruns": self.overruns,
            "skipped": self.skipped,
            "lateness_median_s": pct(0.5),
            "lateness_p99_s": pct(0.99),
            "lateness_max_s": lat[-1] if n else 0.0,
        }


class Watchdog(InputSource):
    """Zero the input of a source that went quiet; optionally require a dead-man.

    Input older than ``timeout`` (the sample's ``age``, measured by the source on the
    local clock), or flagged stale by the source, is returned as zeros with
    ``stale=True`` and no buttons, so the corrections decay through their own
    dynamics. A source that comes back resumes. Changes are logged in
    :attr:`events` as ``{"t": t_run, "event": "stale" | "fresh", "age": s}``; the
    first read logs the initial state.

    With ``deadman=True`` the axes are zero unless the dead-man button (bit 1) is held;
    :attr:`paused` tells the executor to pause the phase.

    Parameters
    ----------
    source : InputSource
    timeout : float
        s.
    deadman : bool
    """

    def __init__(self, source: InputSource, timeout: float = 0.1, deadman: bool = False):
        self.source = source
        self.timeout = float(timeout)
        self.deadman = bool(deadman)
        self.events: list[dict[str, Any]] = []
        self.stale: bool | None = None
        self.paused = False
        self.stale_ticks = 0
        self.paused_ticks = 0

    def read(self, t_run: float) -> InputSample:
        s = self.source.read(t_run)
        stale = s.stale or s.age > self.timeout
        if stale != self.stale:
            age = s.age if math.isfinite(s.age) else None
            self.events.append({"t": t_run, "event": "stale" if stale else "fresh", "age": age})
            self.stale = stale
        if stale:
            self.stale_ticks += 1
            out = InputSample(t=s.t, axes=ZERO_AXES, buttons=0, seq=s.seq, stale=True, age=s.age)
        else:
            out = s
        if self.deadman:
            self.paused = not (out.buttons & BUTTON_DEADMAN)
            if self.paused:
                self.paused_ticks += 1
                if out.axes != ZERO_AXES:
                    out = InputSample(
                        t=out.t,
                        axes=ZERO_AXES,
                        buttons=out.buttons,
                        seq=out.seq,
                        stale=out.stale,
                        age=out.age,
                    )
        return out

    def close(self) -> None:
        self.source.close()

    def info(self) -> dict[str, Any]:
        inner = self.source.info()
        counters = dict(inner.get("counters", {}))
        counters.update(stale_ticks=self.stale_ticks, paused_ticks=self.paused_ticks)
        return {
            **inner,
            "watchdog": {"timeout_s": self.timeout, "deadman": self.deadman},
            "events": list(self.events),
            "counters": counters,
        }


class RecordingSource(InputSource):
    """Pass samples through and write each tick's sample to a :class:`TraceWriter`.

    Row ``t`` is the tick's run time; axes and buttons are exactly the values returned,
    so replaying the trace through :class:`~.trace.TraceSource` at the same tick times
    gives identical axes and buttons. :meth:`close` closes the source and the writer.
    """

    def __init__(self, source: InputSource, writer: TraceWriter):
        self.source = source
        self.writer = writer

    def read(self, t_run: float) -> InputSample:
        s = self.source.read(t_run)
        self.writer.write(t_run, s.axes, s.buttons)
        return s

    def close(self) -> None:
        try:
            self.source.close()
        finally:
            self.writer.close()

    def info(self) -> dict[str, Any]:
        inner = self.source.info()
        return {**inner, "recording": {"path": str(self.writer.path), "rows": self.writer.rows}}
