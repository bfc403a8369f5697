"""One tick loop for every condition: :class:`RunLoop`.

Per control tick (``dt`` = 1 / the task's control rate)::

    stop?  (--until, the condition is done, the time-out)
    the simulated operator looks          condition.observation -> source.observe
    input                                 source.read(t) -> input.csv
    the condition decides                 condition.step(t, sample, hold) -> action
    task events                           scores.event, cell.gripper
    the robot                             cell.command(action); cell.step() -> state
    measured force, scores                condition.measured_force, condition.score
    logs                                  condition.log_row + the cell's state, a batch
                                          at a time

The loop never knows which condition it runs, where the input comes from (a trace, a
device, a simulated operator) or which robot it drives (:class:`~.cell.RobotCell`).
"""

from __future__ import annotations

import math
import time

from ..conditions.base import CONDITION_FIELDS
from ..errors import ExecutionError
from .cell import Unreachable

#: The log's per-tick fields the loop fills from the cell (after the condition's).
CELL_FIELDS = (
    "tool_position", "tool_orientation", "q", "dq", "tau", "wrench", "force_measured",
    "flags", "lateness",
)  # fmt: skip
#: The log's per-tick fields in the order the loop passes them (RunLogger.ticker).
LOG_FIELDS = ("links", *CONDITION_FIELDS, *CELL_FIELDS)
#: Flag for a joint limit that shaped the command (added by the loop to the action's).
LIMIT_ACTIVE = 128
#: Ticks the loop keeps before packing them into the logs (a tenth of a log block).
LOG_BATCH = 64
#: The shares of a tick's wall time the summary reports (``timing_us_per_tick``).
SPLIT = ("input", "condition", "command_ik", "physics", "read_score", "logging")


class RunLoop:
    """Input source -> condition -> robot cell -> scores -> logger, one :meth:`step` a
    tick (see the module docstring).

    Parameters
    ----------
    run : RunContext
    condition : Condition
    cell : RobotCell
    source : InputSource
        Gives :class:`~csa_cli.devices.base.InputSample` s; a simulated operator also
        has ``observe(obs)``; a live device (watchdog) ``paused`` and ``events``.
    writer : TraceWriter
        ``input.csv``: every sample read, as it was read.
    outcome : Outcome
    logger : RunLogger, optional
    scores : Scores, optional
    pacer : Pacer, optional
        A live run: each tick waits for its wall-clock time.
    progress : Progress, optional
    """

    def __init__(self, run, condition, cell, source, writer, outcome, logger=None,
                 scores=None, pacer=None, progress=None):  # fmt: skip
        self.context = run
        self.condition = condition
        self.cell = cell
        self.source = source
        self.outcome = outcome
        self.logger = logger
        self.scores = scores
        self.pacer = pacer
        self.progress = progress
        self.dt = run.dt
        self.until = run.opts.until
        self.t_max = condition.time_limit(source)
        self.k = 0
        self.state = None
        self.force = 0.0
        self.lateness = math.nan
        self.split = [0.0] * len(SPLIT)
        self._observe = source.observe if getattr(source, "observes", False) else None
        if condition.input_kind == "axes":
            self._record = lambda t, s: writer.write(t, s.axes, s.buttons)
        else:
            self._record = lambda t, s: writer.write(t, buttons=s.buttons, positions=s.position)
        self._deferred: list[tuple] = []
        self._log_tick = None
        self._links = bool(cell.link_names())
        self._last_pose_k = None
        self._n_watch = 0
        if logger is not None:
            from ..logs.schema import POSE_RATE_HZ

            self._pose_rate = POSE_RATE_HZ
            self._log_tick = logger.ticker(LOG_FIELDS)

    # -- start -----------------------------------------------------------------------
    def begin(self) -> None:
        """Put the cell at the condition's start pose."""
        pos, quat = self.condition.start_pose()
        try:
            self.state = self.cell.start(pos, quat)
        except Unreachable as exc:
            raise ExecutionError(
                str(self.context.model.path), f"the task's first pose is unreachable ({exc.reason})"
            ) from None
        self.condition.begin(self.cell, self.scores, self.source)

    # -- one tick --------------------------------------------------------------------
    def stop_status(self, t: float) -> str | None:
        """Why the run ends before the tick at ``t``, or None. ``--until`` first: a
        replay of a run cut at T with ``--until T`` is cut there too."""
        if self.until is not None and t >= self.until:
            return "cut"
        done = self.condition.done(t)
        if done is not None:
            return done
        if t > self.t_max:
            return "timeout"
        return None

    def step(self) -> str | None:
        """One control tick; returns None, or the status the run ends with (then no tick
        was made)."""
        if self.outcome.interrupt_requested:  # Ctrl-C or SIGTERM came: a whole tick ends
            raise self.outcome.interruption()
        cond, cell, clock = self.condition, self.cell, time.perf_counter
        t = self.k * self.dt
        status = self.stop_status(t)
        if status is not None:
            return status
        if self._observe is not None:
            obs = cond.observation(t, self.state, self.force)
            if obs is not None:
                self._observe(obs)
        if self.pacer is not None:
            self.lateness = self.pacer.wait()
        c0 = clock()
        sample = self.source.read(t)
        self._record(t, sample)
        hold = False
        if self.pacer is not None:
            hold = self.source.paused
            self._watchdog_events(t)
        c1 = clock()
        act = cond.step(t, sample, hold)
        c2 = clock()
        for ev in act.events:
            self._event(t, ev, act)
        try:
            limited = cell.command(act)
        except Unreachable as exc:
            raise ExecutionError(
                str(self.context.model.path), cond.unreachable(t, act, exc.reason)
            ) from None
        c3 = clock()
        state = self.state = cell.step()
        c4 = clock()
        f = self.force = cond.measured_force(act, state)
        flags = act.flags | (LIMIT_ACTIVE if limited else 0)
        if self.scores is not None:
            cond.score(self.k, act, state, f, self.scores)
            seg = cond.tool_segment(act, state) if self.scores.tracks_path else None
            self.scores.tick(act, state, f, flags, seg)
        c5 = clock()
        if self._log_tick is not None:
            links = None
            if self._links:
                pose_k = math.floor(t * self._pose_rate + 1e-9)
                if pose_k != self._last_pose_k:
                    links, self._last_pose_k = cell.link_poses(), pose_k
            self._deferred.append((t, links, act, sample, state, f, flags, self.lateness))
            if len(self._deferred) >= LOG_BATCH:
                self.flush_logs()
        c6 = clock()
        sp = self.split
        sp[0] += c1 - c0
        sp[1] += c2 - c1
        sp[2] += c3 - c2
        sp[3] += c4 - c3
        sp[4] += c5 - c4
        sp[5] += c6 - c5
        self.k += 1
        if self.progress is not None and t >= self.progress.next:
            self.progress.show(t, self.progress.wall())
        return None

    def run(self) -> str:
        """Tick until the run ends; the status it ends with."""
        step = self.step
        while True:
            status = step()
            if status is not None:
                return status

    # -- events and logs ---------------------------------------------------------------
    def _event(self, t: float, ev: str, act) -> None:
        if self.scores is not None:
            self.scores.event(ev, self.cell)
        if ev.startswith("gripper_") and self.cell.has_gripper:
            self.cell.gripper(ev == "gripper_close")
        if self.logger is not None:
            self.flush_logs()  # (rows and events reach the logs in order)
            self.logger.event(t, "task_event", {"event": ev, "segment": act.segment})

    def _watchdog_events(self, t: float) -> None:
        events = self.source.events
        while self._n_watch < len(events):
            if self.logger is not None:
                self.flush_logs()
                self.logger.event(t, "watchdog", events[self._n_watch])
            self._n_watch += 1

    def flush_logs(self) -> None:
        """Pack the ticks kept so far into the logs, in order."""
        if not self._deferred:
            return
        batch = self._deferred[:]
        self._deferred.clear()  # (before packing: a failing row is not packed twice)
        log_tick, row = self._log_tick, self.condition.log_row
        for t, links, act, sample, st, f, flags, lateness in batch:
            # (arrays as lists: the packing takes Python floats fastest)
            log_tick(t, links, *row(act, sample), st.tcp_pos.tolist(), st.tcp_quat.tolist(),
                     st.q.tolist(), st.dq.tolist(), st.tau.tolist(), st.wrench_world.tolist(),
                     f, flags, lateness)  # fmt: skip

    def timing(self) -> dict:
        """Microseconds a tick in each share of :data:`SPLIT`."""
        k = self.k
        return {n: (v / k * 1e6 if k else 0.0) for n, v in zip(SPLIT, self.split, strict=True)}


__all__ = ["CELL_FIELDS", "LIMIT_ACTIVE", "LOG_FIELDS", "RunLoop"]
