"""``csa run``: a learned task in the simulated cell, with an operator correcting it.

The loop, once per control tick (1 kHz by default)::

    measure the cell  ->  the operator looks and gives input  ->  executor tick
        ->  gripper / tool events  ->  joint-velocity command (IK, hybrid on surfaces)
        ->  physics step  ->  quality scorer  ->  logs

Conditions (Sec. V-B): ``corrective`` (Eq. 1, the default), ``divisible`` (the operator
drives position with 4:1 robot-to-input scaling and a clutch; the robot sets the tool
orientation from the closest surface normal; the input is a position trace) and
``manual`` (a tracked hand or tool path is replayed for the input- and total-time
measures: no robot).
"""

from __future__ import annotations

import gc
import json
import math
import os
import platform
import signal
import sys
import threading
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from . import __version__
from .constants import MAX_WATCHDOG_S
from .core import executor as E
from .errors import CsaError, ExecutionError
from .files.atomic import exists, os_reason, write_text
from .files.model_file import load_model
from .learn import model_surface
from .operators.expert import ExpertConfig, ExpertOperator, Observation

CONDITIONS = ("manual", "divisible", "corrective")
#: Where a run writes its logs (RunOptions.log_writer, ``csa run --log-writer``).
LOG_WRITERS = ("auto", "process", "inline")
#: Executor flag for a joint limit that shaped the command (added by the run loop).
LIMIT_ACTIVE = 128
#: Ticks the run loop keeps before packing them into the logs (see _row_logger): a
#: tenth of a block, a fraction of a millisecond to pack, so paced live runs keep time.
LOG_BATCH = 64
#: Normal force above which the tool counts as in contact (N).
CONTACT_FORCE = 0.5
#: Surface scorers sample the contact every this many ticks (250 Hz at 1 kHz: the tool
#: moves ~0.3 mm between samples, against a 15-25 mm footprint).
SCORE_EVERY = 4
#: Safety stop: a run may take at most this many times its nominal duration.
MAX_TIME_FACTOR = 4.0
#: The log's per-tick fields in the order the loop passes them (RunLogger.ticker).
LOG_FIELDS = (
    "links", "segment", "segment_name", "mode", "phase", "direction", "rate", "input",
    "buttons", "input_stale", "correction", "correction_variables", "nominal", "commanded",
    "tool_position", "tool_orientation", "commanded_position", "nominal_position", "q", "dq",
    "tau", "wrench", "force_measured", "force_setpoint", "flags", "lateness",
)  # fmt: skip
FREE_VARIABLES = ("x", "y", "z")
SURFACE_VARIABLES = ("u", "v", "force")


@dataclass(frozen=True)
class RunOptions:
    """How a run is made (all of it goes into the logs).

    Attributes
    ----------
    condition : str
        corrective | divisible | manual.
    trace : str or None
        A ``csa.trace/1`` input file (replayed at the control rate).
    operator : str or None
        ``expert``: the simulated expert (writes its input as a trace).
    expert : ExpertConfig
    strict : bool
        Refuse (rather than clip) trace values outside [-1, 1].
    gui : bool
        pybullet GUI instead of DIRECT.
    formats : tuple
        Logs to write ("mcap", "rrd", "ros2"); empty for none.
    participant, trial : optional labels for the report.
    progress : bool
        A progress line on stderr.
    until : float, optional
        Stop after this much run time (s); the summary's status says ``cut``.
    device : str, optional
        A live device (``udp://HOST:PORT``, ``gamepad[:N]``, ``spacemouse``,
        ``keyboard``): the loop is paced to wall-clock time at the control rate, input
        older than ``watchdog`` seconds counts as zero, and everything received is
        written to ``input.csv`` (replayable with ``--trace``).
    profile : str, optional
        Device profile (``csa.device/1``).
    watchdog : float
        s: stale-input timeout of a live device.
    deadman : bool
        Live device: no correction, and a paused phase, unless the dead-man button
        (bit 1) is held.
    rerun : str, optional
        Also stream the run to a Rerun viewer: ``spawn`` (start one, where the viewer
        is installed) or a ``rerun+http://HOST:PORT/proxy`` URL to connect to.
    log_writer : str
        Where the logs are encoded and written (:data:`LOG_WRITERS`, see
        :func:`logs_inline`): ``process``, a writer process of their own beside the
        loop; ``inline``, the loop's own process, a block at a time (recorded runs
        only); ``auto`` (default), inline when this process may use one CPU only,
        else a process. The logs are the same bytes either way.
    """

    condition: str = "corrective"
    trace: str | None = None
    operator: str | None = None
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    strict: bool = False
    gui: bool = False
    formats: tuple = ("mcap", "rrd")
    participant: str | None = None
    trial: int | None = None
    progress: bool = False
    until: float | None = None
    device: str | None = None
    profile: str | None = None
    watchdog: float = 0.1
    deadman: bool = False
    rerun: str | None = None
    log_writer: str = "auto"


def logs_inline(opts: RunOptions) -> bool:
    """Whether a run writes its logs in its own process (see ``RunOptions.log_writer``).

    A writer process costs the loop only the packing of each tick when it has a CPU of
    its own. On the loop's one CPU the writing costs about the same wherever it runs,
    and the process's start (a second interpreter, its imports) competes with the
    run's set-up: 40 s layup replays pinned to one CPU took 4.49 s inline against 4.85 s
    with a writer process (median of six; docs/run.md). A live run never writes
    inline: a block's write (several ms) would make its ticks late.
    """
    if opts.log_writer != "auto":
        return opts.log_writer == "inline"
    if opts.device is not None:
        return False
    affinity = getattr(os, "sched_getaffinity", None)
    cpus = len(affinity(0)) if affinity is not None else (os.cpu_count() or 1)
    return cpus < 2


def versions() -> dict:
    """Versions of what shapes a run's numbers."""
    return {
        "csa": __version__,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": _dist_version("scipy"),
        "pybullet": _dist_version("pybullet"),
    }


def base_config(model, out: Path, opts) -> dict:
    """The part of a run's configuration every condition shares (first keys)."""
    surface = model.doc["surface"]
    return {
        "run_id": out.name,
        "condition": opts.condition,
        "task": {"name": model.task.name, "doc": model.task.doc},
        "model": {"path": str(model.path), "sha256": model.sha256},
        "surface_sha256": surface["sha256"] if surface else None,
        "scenario": model.task.scenario,
    }


def tail_config(opts) -> dict:
    """The shared last keys of a run's configuration: how it was cut, who, versions."""
    return {
        "strict": opts.strict,
        "until": opts.until,
        "participant": opts.participant,
        "trial": opts.trial,
        "versions": versions(),
    }


def _dist_version(name: str) -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version(name)
    except PackageNotFoundError:
        return "unknown"


def warn_if_logged_elsewhere(trace, model, condition: str) -> None:
    """A trace read from a run's log (``--trace RUN/log.mcap``) replays that run only
    with its model and condition: say so on stderr when either differs (replaying one
    run's input against another model is allowed, and sometimes the point)."""
    logged_sha = trace.comments.get("log_model_sha256")
    if logged_sha is not None and logged_sha != model.sha256:
        logged_sha = logged_sha or "(none)"
        sys.stderr.write(
            f"warning: {trace.source}: logged with another model (sha256 "
            f"{logged_sha[:12]}..., this one {model.sha256[:12]}...): not a reproduction\n"
        )
    logged_condition = trace.comments.get("log_condition")
    if logged_condition and logged_condition != condition:
        sys.stderr.write(
            f"warning: {trace.source}: logged in the {logged_condition} condition, "
            f"replayed in the {condition} condition\n"
        )


def run_task(model_path: str | Path, out_dir: str | Path, opts: RunOptions) -> dict:
    """Run a model in the simulated cell and write the run directory.

    Returns
    -------
    dict
        The summary (also written to ``summary.json``).
    """
    if opts.condition not in CONDITIONS:
        raise CsaError("--condition", f"expected one of {', '.join(CONDITIONS)}")
    given = [x for x in (opts.trace, opts.operator, opts.device) if x is not None]
    if len(given) != 1:
        raise CsaError(
            "csa run", "give exactly one of --trace FILE, --operator expert or --device DEV"
        )
    if opts.operator not in (None, "expert"):
        raise CsaError("--operator", f"expected 'expert', got '{opts.operator}'")
    if opts.device is not None and opts.condition != "corrective":
        raise CsaError(
            "--device",
            f"a live device drives the corrective condition only, not '{opts.condition}' "
            "(the baselines replay recorded position traces: --trace FILE)",
        )
    if opts.log_writer not in LOG_WRITERS:
        raise CsaError(
            "--log-writer", f"expected one of {', '.join(LOG_WRITERS)}, got '{opts.log_writer}'"
        )
    if opts.log_writer == "inline" and opts.device is not None:
        raise CsaError(
            "--log-writer",
            "a live run writes its logs in a writer process: a block written inline "
            "(several ms) would make its ticks late",
        )
    if opts.gui and sys.platform.startswith("linux"):
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            # (pybullet's GUI ends the process itself when it cannot reach a display)
            raise CsaError(
                "--gui", "no display (DISPLAY is not set): runs are headless without --gui"
            )
    if opts.until is not None and not (0.0 < opts.until < math.inf):
        raise CsaError("--until", f"expected a run time > 0 s, got {opts.until}")
    if opts.operator == "expert":
        e = opts.expert
        if not (isinstance(e.seed, int) and e.seed >= 0):
            raise CsaError("--seed", f"expected an integer >= 0, got {e.seed}")
        if not (0.0 <= e.reaction_delay <= MAX_REACTION_DELAY_S):
            raise CsaError(
                "--reaction-delay",
                f"expected a delay in [0, {MAX_REACTION_DELAY_S:g}] s, got {e.reaction_delay}",
            )
        for name, value, top in (("--noise", e.noise, MAX_NOISE), ("--gain", e.gain, MAX_GAIN)):
            if not 0.0 <= value <= top:
                raise CsaError(name, f"expected a value in [0, {top:g}], got {value}")
    if opts.device is not None and not 0.0 < opts.watchdog <= MAX_WATCHDOG_S:
        raise CsaError(
            "--watchdog", f"expected seconds in (0, {MAX_WATCHDOG_S:g}], got {opts.watchdog}"
        )
    if opts.rerun is not None and not (
        opts.rerun == "spawn" or opts.rerun.startswith(("rerun+http://", "rerun+https://"))
    ):
        raise CsaError(
            "--rerun", f"expected 'spawn' or a rerun+http://HOST:PORT/proxy URL, got '{opts.rerun}'"
        )
    if not str(out_dir).strip():
        raise CsaError("-o", "expected a run directory, got an empty path")
    out = Path(out_dir)
    if exists(out) and not out.is_dir():
        raise CsaError(str(out), "exists and is not a directory (a run directory is made here)")
    for name in _run_files(opts.formats):
        if (out / name).is_dir():  # (the record could not be renamed onto it at the end)
            raise CsaError(
                str(out / name),
                "is a directory where the run writes its file: remove it or choose another -o",
            )
    inline = logs_inline(opts)
    writer = None if inline else _start_log_writer(opts.formats)
    made = None  # the run directory, when this run made it (removed if left empty)
    try:
        model = load_model(model_path)
        made = _make_run_dir(out)
        if opts.condition == "corrective":
            loop = CorrectiveRun(model, out, opts)
        else:
            from .baselines import BaselineRun

            loop = BaselineRun(model, out, opts)
        loop.log_writer = writer
        loop.log_background = not inline
        # the loop allocates little that forms cycles; the cyclic collector's pauses only
        # cost time (and lateness in live runs), so it is off while the loop runs
        gc.collect()
        gc.freeze()
        enabled = gc.isenabled()
        gc.disable()
        try:
            return loop.execute()
        finally:
            if enabled:
                gc.enable()
            gc.unfreeze()
    except BaseException:
        # a run refused or interrupted before it wrote anything leaves no run directory
        # (csa report runs/* would then stop at it)
        if made is not None and made.is_dir() and not any(made.iterdir()):
            made.rmdir()
        raise
    finally:
        if writer is not None:
            writer.discard()  # only if the run failed before its logs began


#: s, the largest --reaction-delay of the simulated expert (its delay line holds that
#: many ticks of observations)
MAX_REACTION_DELAY_S = 10.0
#: The largest --noise (standard deviation, device units: the axes span [-1, 1]) and
#: --gain of the simulated expert; beyond, its input is only ever clipped to the limits.
MAX_NOISE = 1.0
MAX_GAIN = 100.0


def _make_run_dir(out: Path) -> Path | None:
    """Make the run directory (and its parents); the directory when this call made it."""
    existed = out.is_dir()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CsaError(str(out), f"cannot make the run directory: {os_reason(exc)}") from None
    return None if existed else out


def _run_files(formats) -> tuple[str, ...]:
    """The files a run writes into its directory (with logs of ``formats``)."""
    from .logs.logger import LOG_FILES

    return ("summary.json", "input.csv", *(LOG_FILES[f] for f in formats if f in LOG_FILES))


def drop_stale_logs(out: Path, formats) -> None:
    """Remove the logs of formats this run does not write, so a reused run directory
    never pairs this run's summary with an earlier run's log; called once the run's
    input has been read and found good (a refused run leaves the directory as it was)."""
    from .logs.logger import LOG_FILES

    for fmt, name in LOG_FILES.items():
        old = out / name
        if fmt not in formats and old.is_file():
            old.unlink()


def _start_log_writer(formats):
    """The log writer's process, started now so that it imports its writers (most of a
    second of CPU) while the run loads the model and builds the cell; None without
    logs (or with an unknown format: RunLogger says so)."""
    from .logs.logger import FORMATS

    if not formats or any(f not in FORMATS for f in formats):
        return None
    from .logs.worker import LoggerProcess

    return LoggerProcess(tuple(formats))


class CorrectiveRun:
    """The corrective condition in the pybullet cell."""

    def __init__(self, model, out: Path, opts: RunOptions):
        self.model = model
        self.out = out
        self.opts = opts
        self.task = model.task
        self.dt = 1.0 / self.task.control_rate
        self.surface = model_surface(model)
        cfg = E.ExecutorConfig(
            dt=self.dt, input_rotation=self.task.input_rotation, edge_margin=self.task.edge_margin
        )
        from .accel.tick import CompiledExecutor

        # the core executor with its steady tick compiled: the same commands, bit for bit
        self.executor = CompiledExecutor(E.plans_from_model(model), self.surface, cfg)
        self.executor_config = cfg
        self.log_writer = None  # a log writer process started beforehand (run_task)
        self.log_background = True  # the logs written by a writer process (logs_inline)

    # -- set-up ----------------------------------------------------------------------
    def config(self) -> dict:
        """The run's full configuration (written into every log)."""
        o = self.opts
        return {
            **base_config(self.model, self.out, o),
            "operator": {"kind": o.operator or ("device" if o.device else "trace"),
                         "trace": o.trace, "device": o.device, "profile": o.profile,
                         "watchdog_s": o.watchdog if o.device else None,
                         "deadman": o.deadman if o.device else None,
                         "expert": asdict(o.expert) if o.operator == "expert" else None},
            "executor": {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                         for k, v in asdict(self.executor_config).items()},
            **tail_config(o),
        }  # fmt: skip

    def _source(self, cell=None):
        o = self.opts
        if o.operator == "expert":
            return ExpertOperator(self.task, self.surface, o.expert, self.dt)
        if o.device is not None:
            from .devices.realtime import Watchdog
            from .devices.registry import open_device

            kw = {}
            if o.device == "keyboard":
                if not o.gui or cell is None:
                    raise CsaError("--device", "keyboard input needs the --gui window")
                kw["poll_keys"] = cell.keyboard_events
            return Watchdog(open_device(o.device, o.profile, **kw), o.watchdog, o.deadman)
        from .devices.trace import TraceSource

        src = TraceSource(o.trace, strict=o.strict)
        warn_if_logged_elsewhere(src.trace, self.model, o.condition)
        if src.trace.clipped:
            sys.stderr.write(
                f"warning: {o.trace}: {src.trace.clipped} axis values outside [-1, 1] "
                "were clipped (--strict refuses them)\n"
            )
        return src

    def _cell(self):
        return build_cell(self.model, self.opts.gui, self.dt)

    def _scene(self, cell):
        return build_scene(self.model, self.surface, cell)

    # -- the loop --------------------------------------------------------------------
    def execute(self) -> dict:
        from .core.quality import batched, scorer_for
        from .devices.trace import TraceSource, TraceWriter
        from .sim import UnreachableError, ik_solve

        ex = self.executor
        cfg = self.config()
        cell = self._cell()
        try:
            source = self._source(cell)
        except BaseException:
            cell.close()
            raise
        drop_stale_logs(self.out, self.opts.formats)  # (the input is good: the run starts)
        logger = log_rows = None
        deferred: list[tuple] = []  # ticks not yet packed into the logs (_row_logger)
        writer = TraceWriter(
            self.out / "input.csv",
            comments={"source": source.info()["name"], "task": self.task.name},
        )
        outcome = Outcome()
        t_wall = time.perf_counter()
        k = 0
        progress = None  # the progress line (Progress), when shown
        # seconds in: input (+ trace), executor, command (IK), physics, read + scoring,
        # logging
        split = [0.0] * 6
        try:
            with outcome:
                if self.opts.formats:
                    from .logs.logger import RunLogger

                    logger = RunLogger(
                        self.out, cfg, self._scene(cell), self.opts.formats,
                        rerun_live=self.opts.rerun, background=self.log_background,
                        process=self.log_writer,
                    )  # fmt: skip
                    log_rows = _row_logger(logger.ticker(LOG_FIELDS), ex.plans, deferred)
                first = _peek_first(ex)
                try:
                    q0 = ik_solve(cell, first.position, first.orientation)
                except UnreachableError as exc:
                    raise ExecutionError(
                        str(self.model.path), f"the task's first pose is unreachable ({exc})"
                    ) from None
                cell.reset(q0)
                nominal_uv = _nominal_uv(ex.plans)
                scorer = scorer_for(self.task.name, self.task.scenario, self.surface, nominal_uv)
                # surface scores: contact samples scored a batch at a time (ScoreBatch)
                scoring = batched(scorer, self.surface, _compiled_closest(self.surface))
                score_add = scoring.add if scoring is not None else None
                last_normal = _first_normal(ex, self.surface)
                f_meas = 0.0
                tool_on = self.task.tool != "pad"
                nominal_total = sum(p.forward.duration for p in ex.plans)
                t_max = MAX_TIME_FACTOR * nominal_total + 10.0
                state = cell.measure()
                expert = source if isinstance(source, ExpertOperator) else None
                if self.opts.progress:
                    progress = Progress(nominal_total)
                from .logs.schema import POSE_RATE_HZ as pose_rate

                last_pose_k = None
                clock = time.perf_counter
                pacer = None
                if self.opts.device is not None:
                    from .devices.realtime import Pacer

                    pacer = Pacer(self.task.control_rate)
                lateness = math.nan
                n_watch = 0
                # the loop's attribute look-ups, once
                dt, until = self.dt, self.opts.until
                read_input, write_input, tick = source.read, writer.write, ex.tick
                command_hybrid, command_pose = cell.command_hybrid, cell.command_pose
                physics_step, read_state = cell.physics_step, cell.read
                if logger is not None:  # the writer has opened the logs: the loop starts
                    logger.wait_ready()
                # a recorded trace: the executor runs ahead of the cell (see _ahead)
                ahead = deque() if isinstance(source, TraceSource) else None
                t_wall = time.perf_counter()  # the loop's wall time from here
                outcome.stop_at_tick()  # Ctrl-C: the loop stops between two ticks
                while not ex.done or ahead:
                    if outcome.interrupt_requested:
                        raise KeyboardInterrupt
                    t = k * dt
                    if t > t_max:
                        outcome.status = "timeout"
                        break
                    if until is not None and t >= until:
                        outcome.status = "cut"
                        break
                    if ahead is not None:
                        if not ahead:  # (never empty after: this tick passed the checks)
                            # (its time: input and executor, in the split's shares)
                            s_in, s_ex = _ahead(ex, read_input, ahead, k, dt, f_meas,
                                                t_max, until, clock)  # fmt: skip
                            split[0] += s_in
                            split[1] += s_ex
                        c0 = clock()
                        sample, cmd = ahead.popleft()
                        write_input(t, sample.axes, sample.buttons)
                        c1 = c2 = clock()
                    else:
                        if expert is not None:
                            plan = ex.plan
                            expert.observe(
                                Observation(t, plan.name, plan.mode, state.tcp_pos, f_meas)
                            )
                        if pacer is not None:
                            lateness = pacer.wait()
                        c0 = clock()
                        sample = read_input(t)
                        write_input(t, sample.axes, sample.buttons)
                        hold = False
                        if pacer is not None:
                            hold = source.paused
                            while n_watch < len(source.events):
                                if logger is not None:
                                    if deferred:  # (rows and events reach the logs in order)
                                        log_rows()
                                    logger.event(t, "watchdog", source.events[n_watch])
                                n_watch += 1
                        c1 = clock()
                        cmd = tick(sample.axes, f_meas, hold)
                        c2 = clock()
                    for ev in cmd.events:
                        tool_on = apply_task_event(cell, scorer, ev, tool_on)
                        if logger is not None:
                            if deferred:  # (rows and events reach the logs in order)
                                log_rows()
                            logger.event(t, "task_event", {"event": ev, "segment": cmd.segment})
                    try:
                        if cmd.mode == "surface":
                            res = command_hybrid(cmd.position, cmd.orientation, cmd.normal,
                                                 cmd.force_setpoint, cmd.velocity)  # fmt: skip
                            last_normal = cmd.normal
                        else:
                            res = command_pose(cmd.position, cmd.orientation, cmd.velocity)
                    except UnreachableError as exc:
                        raise ExecutionError(
                            str(self.model.path),
                            f"segment {ex.plans[cmd.segment].name} at t = {t:.3f} s: "
                            f"unreachable ({exc.reason if hasattr(exc, 'reason') else exc})",
                        ) from None
                    c3 = clock()
                    physics_step()
                    c4 = clock()
                    state = read_state()
                    f_meas = state.normal_force(last_normal)
                    flags = cmd.flags | (LIMIT_ACTIVE if res.limits.any else 0)
                    contact = f_meas > CONTACT_FORCE
                    if score_add is not None and cmd.mode == "surface" and k % SCORE_EVERY == 0:
                        score_add(state.sequences[3], f_meas, contact, tool_on)
                    c5 = clock()
                    if log_rows is not None:
                        # the tick's (immutable) values now, packed LOG_BATCH at a time
                        pose_k = math.floor(t * pose_rate + 1e-9)
                        links = None
                        if pose_k != last_pose_k:
                            links, last_pose_k = cell.link_poses(), pose_k
                        deferred.append((t, links, cmd, sample, state, f_meas, flags, lateness))
                        if len(deferred) >= LOG_BATCH:
                            log_rows()
                    c6 = clock()
                    split[0] += c1 - c0
                    split[1] += c2 - c1
                    split[2] += c3 - c2
                    split[3] += c4 - c3
                    split[4] += c5 - c4
                    split[5] += c6 - c5
                    k += 1
                    if progress is not None and t >= progress.next:
                        progress.show(t, time.perf_counter() - t_wall)
        finally:
            if deferred:  # the last ticks, whatever ended the loop
                try:
                    log_rows()
                except Exception as exc:  # noqa: BLE001 - a value the logs refused: a bug
                    outcome.fail(exc)
            wall = time.perf_counter() - t_wall
            if progress is not None:  # closed before the warnings below
                progress.finish(k * self.dt, wall)
            close_input_record(writer, outcome)
            scored = locals().get("scoring") or locals().get("scorer")
            summary = self._summary(outcome.status, outcome.error, k, wall, cfg, scored, source)
            if locals().get("pacer") is not None:
                summary["realtime"] = pacer.summary()
                summary["realtime"]["watchdog_events"] = list(source.events)
                summary["realtime"]["stale_ticks"] = source.stale_ticks
                if pacer.overruns:
                    sys.stderr.write(
                        f"warning: {pacer.overruns} of {pacer.ticks} ticks overran the "
                        f"{1e3 / self.task.control_rate:g} ms period "
                        f"(max lateness {pacer.summary()['lateness_max_s'] * 1e3:.1f} ms)\n"
                    )
            names = ("input", "executor", "command_ik", "physics", "read_score", "logging")
            summary["timing_us_per_tick"] = {
                n: (v / k * 1e6 if k else 0.0) for n, v in zip(names, split, strict=True)
            }
            write_record(self.out, summary, logger, (cell, source))
        outcome.reraise(summary)
        return summary

    def _summary(self, status, error, n_ticks, wall, cfg, scorer, source) -> dict:
        from .report.measures import DEFAULT_THRESHOLD_D

        total = n_ticks * self.dt
        trace = self.out / "input.csv"
        input_time = None
        if trace.exists() and n_ticks:  # (no rows: the run failed before its first tick)
            from .devices.trace import read_trace

            tr = read_trace(trace)
            if len(tr):
                ax = np.asarray(tr.axes, dtype=float)
                active = np.linalg.norm(ax, axis=1) > DEFAULT_THRESHOLD_D
                input_time = float(active.sum() * self.dt)
        quality = scorer.summary() if scorer is not None else None
        return {
            "format": "csa.summary/1",
            "status": status,
            "error": error,
            "task": self.task.name,
            "condition": self.opts.condition,
            "total_time_s": total,
            "input_time_s": input_time,
            "input_threshold": DEFAULT_THRESHOLD_D,
            "quality": quality,
            "passed": None if quality is None else bool(quality["passed"]),
            "ticks": n_ticks,
            "wall_time_s": wall,
            "real_time_factor": total / wall if wall > 0 else math.inf,
            "input_sha256": _input_sha256(trace) if trace.exists() else None,
            "source": source.info(),
            "versions": cfg["versions"],
            "config": cfg,
        }


def _input_sha256(path: Path) -> str:
    """sha256 of a trace's data (header row and rows, not the ``#`` comment lines): the
    same input gives the same hash whether it came from a device, an operator model or
    a replayed file."""
    import hashlib

    h = hashlib.sha256()
    with open(path, "rb") as f:
        for line in f:
            if not line.startswith(b"#"):
                h.update(line)
    return h.hexdigest()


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


def build_cell(model, gui: bool, dt: float):
    """The simulated cell of a model's task: the tool, the work piece at its pose, and for
    the rivets task the rivets standing in their holder."""
    from .sim import Cell

    task = model.task
    wp = pose = None
    if model.mesh_path is not None:
        wp = str(model.mesh_path)
        pose = (task.workpiece_position, task.workpiece_orientation)
    try:
        cell = Cell.create(tool=task.tool, workpiece=wp, workpiece_pose=pose, gui=gui, dt=dt,
                           tcp_pos=task.tcp)  # fmt: skip
    except RuntimeError as exc:
        if not gui:
            raise
        display = os.environ.get("DISPLAY") or "not set"
        raise CsaError(
            "--gui", f"pybullet could not open its window (DISPLAY {display}): {exc}"
        ) from None
    scn = task.scenario
    if task.tool == "gripper" and "holder" in scn:
        from .sim.cell import RIVET_LENGTH

        holders = np.asarray(scn["holder"], dtype=float)
        for h in holders:  # rivet heads at the holder points, standing upright
            cell.add_rivet(h - np.array([0.0, 0.0, RIVET_LENGTH / 2]))
        cell.add_box(
            center=holders.mean(axis=0) - np.array([0.0, 0.0, RIVET_LENGTH + 0.005]),
            half_extents=(0.03, np.ptp(holders[:, 1]) / 2 + 0.03, 0.005),
        )
    return cell


def build_scene(model, surface, cell=None):
    """What the logs show that never changes: link names, the work piece, the surface."""
    from .logs.schema import Mesh, Scene

    task = model.task
    wp = sf = None
    if model.mesh_path is not None:
        from .files.mesh import load_mesh

        m = load_mesh(model.mesh_path)
        pose = np.concatenate([task.workpiece_position, task.workpiece_orientation])
        wp = Mesh(m.vertices, m.faces, pose)
    if surface is not None:
        from .core.surface import to_mesh

        v, f = to_mesh(surface, 48, 48)
        sf = Mesh(v, f)
    links = tuple(cell.link_names()) if cell is not None else ()
    return Scene(link_names=links, workpiece=wp, surface=sf)


def _rivet_type():
    from .core.quality import RivetScore

    return RivetScore


def apply_task_event(cell, scorer, event: str, tool_on: bool) -> bool:
    """Carry out a task event in the cell (every condition's loop): close or open the
    gripper (a rivet let go is scored where it lies), or switch the surface tool on or
    off. Returns whether the tool is on after the event."""
    if event == "gripper_close":
        cell.gripper(True)
    elif event == "gripper_open":
        held = cell.grasped
        if held is not None and isinstance(scorer, _rivet_type()):
            scorer.release(cell.body_pose(held)[0])
        cell.gripper(False)
    elif event == "tool_on":
        return True
    elif event == "tool_off":
        return False
    return tool_on


#: Ticks the executor runs ahead of the cell on a recorded trace (see _ahead).
AHEAD_TICKS = 64


def _ahead(ex, read_input, queue, k, dt, f_meas, t_max, until, clock) -> tuple:
    """Tick the executor ahead of the cell, for ticks ``k, k+1, ...``, up to AHEAD_TICKS
    of them: ``(input sample, command)`` pairs onto ``queue``; returns the seconds spent
    reading the input and in the executor.

    Only for a recorded trace: its input at any tick is known beforehand (reading it is
    pure), and the executor's command depends on the cell only through the measured
    force, which it reads only while a surface segment's force builds up (on-loading).
    So the first tick here gets the force the cell measured last, and the batch ends at
    the first tick after which the executor waits for force again, the tick that then
    gets the cell's next measurement; nor does it pass the run's end (``until``, the
    time-out, the task done). The commands are those of ticking in step with the cell,
    bit for bit (the replay tests compare every tick with the expert's run, which ticks
    in step). Why: ticked in a run of 64, the executor's code and data stay in the
    caches, where one tick between two physics steps finds them cold (25 against 17 us
    a tick, measured on the layup replay).
    """
    s_in = s_ex = 0.0
    tick = ex.tick
    for j in range(k, k + AHEAD_TICKS):
        t = j * dt
        if ex.done or t > t_max or (until is not None and t >= until):
            break
        c0 = clock()
        sample = read_input(t)
        c1 = clock()
        queue.append((sample, tick(sample.axes, f_meas, False)))
        s_in += c1 - c0
        s_ex += clock() - c1
        if not ex.onload_done:  # the next tick needs the force this one makes
            break
    return s_in, s_ex


def _row_logger(log_tick, plans, deferred: list):
    """``log_rows()``: pack the ``deferred`` ticks into the logs with ``log_tick`` (a
    ``RunLogger.ticker(LOG_FIELDS)``), in order, and empty the list.

    A deferred tick is ``(t, links, command, sample, state, f_meas, flags, lateness)``:
    the loop keeps references to values no later tick changes (a new Command, input
    sample and cell state each tick; tuples and fresh arrays inside) and packs them
    LOG_BATCH at a time. The bytes are those of packing each tick at once; a batch
    packs in about half the time, its code and data staying in the caches, where one
    row between two physics steps finds them cold. Ticks still waiting when the loop
    ends are packed before the logs close (the logger keeps a whole block in memory
    anyway, so a killed run loses no more than before).
    """

    def log_rows() -> None:
        batch = deferred[:]
        deferred.clear()  # (before packing: a failing row is not packed twice)
        for t, links, cmd, sample, state, f_meas, flags, lateness in batch:
            # positional values in LOG_FIELDS order (the state's sequences as pybullet
            # gave them: no arrays)
            sq, sdq, stau, spos, squat, _vel, swrench = state.sequences
            mode = cmd.mode
            log_tick(
                t, links, cmd.segment, plans[cmd.segment].name, mode,
                cmd.phase, cmd.direction, cmd.rate, sample.axes, sample.buttons,
                sample.stale, cmd.correction,
                FREE_VARIABLES if mode == "free" else SURFACE_VARIABLES,
                cmd.nominal, cmd.commanded, spos, squat, cmd.position.tolist(),
                cmd.nominal_position.tolist(), sq, sdq, stau, swrench, f_meas,
                cmd.force_setpoint, flags, lateness,
            )  # fmt: skip

    return log_rows


def _compiled_closest(surface):
    """The scorers' closest points compiled (``accel.spatial.ClosestPoints``: 1-3 us a
    point against 8-10 with the core's vectorised Newton, 2.6 us a tick of a layup run),
    or None (no surface, not a patch net, no numba: the core's)."""
    if surface is None:
        return None
    from .accel.spatial import ClosestPoints

    closest = ClosestPoints(surface)
    return closest if closest.available else None


def _peek_first(ex: E.Executor):
    """The first command of a fresh executor (then reset): the start pose."""
    cmd = ex.tick((0.0, 0.0, 0.0))
    ex.reset()
    return cmd


def _first_normal(ex: E.Executor, surface):
    if surface is None:
        return np.array([0.0, 0.0, 1.0])
    from .core.surface import point_frame

    for p in ex.plans:
        if p.mode == "surface":
            return point_frame(surface, float(p.forward.x0[0]), float(p.forward.x0[1]))[3]
    return np.array([0.0, 0.0, 1.0])


def _nominal_uv(plans) -> np.ndarray:
    """(u, v) of the nominal path on the surface, sampled every 10 ms, for the scorers
    (each surface segment's forward DMP from its own start)."""
    from .core import dmp as D

    out = []
    for p in plans:
        if p.mode == "surface":
            n = int(math.ceil(p.forward.duration / 0.01)) + 1
            _, x, _ = D.rollout(p.forward, p.forward.duration / (n - 1), n_steps=n)
            out.append(x[:, :2])
    return np.concatenate(out) if out else np.zeros((0, 2))


class Progress:
    """The progress line of a recorded run on stderr (a terminal): task time against the
    nominal total and the real-time factor so far, rewritten in place once a second of
    task time (:meth:`show` when ``t >= next``); :meth:`finish` shows where the run
    ended and closes the line, if one was shown, before any warning is written."""

    def __init__(self, total: float):
        self.total = total
        self.next = 0.0
        self.shown = False

    def show(self, t: float, wall: float) -> None:
        _progress(t, self.total, wall)
        self.shown = True
        self.next = t + 1.0

    def finish(self, t: float, wall: float) -> None:
        if self.shown:
            _progress(t, self.total, wall)
            sys.stderr.write("\n")
            self.shown = False


def _progress(t: float, total: float, wall: float) -> None:
    rtf = t / wall if wall > 0 else 0.0
    sys.stderr.write(f"\r  {t:6.1f} / {total:.1f} s nominal   ({rtf:4.1f}x real time)  ")
    sys.stderr.flush()


__all__ = ["CONDITIONS", "RunOptions", "run_task"]
