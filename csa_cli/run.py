"""``csa run``: a learned task in the simulated cell, with an operator correcting it.

:func:`run_task` checks the options, loads the model, makes the run directory and puts
the run together: the condition (:mod:`csa_cli.conditions`), the robot cell (the
pybullet cell, or a tracked hand for a condition without a robot), the input source (a
trace, a live device or the condition's simulated operator), the scores and the logs;
:class:`~csa_cli.loop.loop.RunLoop` ticks them until the run ends, and the record
(``summary.json``, ``input.csv``, the logs) is written whatever ended it.
"""

from __future__ import annotations

import sys
import time
from dataclasses import asdict
from pathlib import Path

from .errors import CsaError
from .files.atomic import exists, os_reason
from .files.model_file import load_model
from .files.outdir import claim, write_marker
from .learn import model_surface
from .loop import record as rec
from .loop.options import (  # noqa: F401 - the run's options, re-exported
    LOG_WRITERS,
    RunOptions,
    check_options,
    logs_inline,
)
from .loop.record import Outcome, write_record  # noqa: F401 - the record's API, re-exported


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
        "variability_seed": opts.variability_seed,
        "versions": rec.versions(),
    }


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


def run_task(
    model_path: str | Path, out_dir: str | Path, opts: RunOptions, cell=None, force: bool = False
) -> dict:
    """Run a model in the simulated cell (or in ``cell``) and write the run directory.

    Parameters
    ----------
    model_path : str or Path
        A ``csa.model/1`` file (``csa learn``).
    out_dir : str or Path
        The run directory (made if missing).
    opts : RunOptions
    cell : RobotCell, optional
        The robot cell to drive (:class:`csa_cli.loop.cell.RobotCell`; owned: closed at
        the end). Default: the task's simulated pybullet cell (a tracked hand for a
        condition without a robot).
    force : bool
        Write into an existing directory that is not a previous run's (its other files
        are kept; :mod:`csa_cli.files.outdir`).

    Returns
    -------
    dict
        The summary (also written to ``summary.json``).
    """
    check_options(opts)
    if not str(out_dir).strip():
        raise CsaError("-o", "expected a run directory, got an empty path")
    out = Path(out_dir)
    if exists(out) and not out.is_dir():
        raise CsaError(str(out), "exists and is not a directory (a run directory is made here)")
    claimed = claim(out, "run", force, legacy=_legacy_run)
    for name in _run_files(opts.formats):
        if (out / name).is_dir():  # (the record could not be renamed onto it at the end)
            raise CsaError(
                str(out / name),
                "is a directory where the run writes its file: remove it or choose another -o",
            )
        if name in claimed.foreign:
            raise CsaError(
                str(out / name),
                "is not a file of an earlier csa run here, and the run writes this name: "
                "move it or choose another -o",
            )
    inline = logs_inline(opts)
    writer = None if inline else _start_log_writer(opts.formats)
    made = None  # the run directory, when this run made it (removed if left empty)
    try:
        model = load_model(model_path)
        made = _make_run_dir(out)
        return execute(model, out, opts, writer, background=not inline, cell=cell,
                       ours=claimed.ours)  # fmt: skip
    except BaseException:
        # a run refused or interrupted before it wrote anything leaves no run directory
        # (csa report runs/* would then stop at it)
        if made is not None and made.is_dir() and not any(made.iterdir()):
            made.rmdir()
        raise
    finally:
        if writer is not None:
            writer.discard()  # only if the run failed before its logs began


def _make_run_dir(out: Path) -> Path | None:
    """Make the run directory (and its parents); the directory when this call made it."""
    existed = out.is_dir()
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CsaError(str(out), f"cannot make the run directory: {os_reason(exc)}") from None
    return None if existed else out


def _legacy_run(out: Path) -> frozenset | None:
    """The files of a run directory written before output markers (its summary.json
    tells it), or None."""
    from .logs.logger import FORMAT_FILES

    if not (out / "summary.json").is_file():
        return None
    names = {"summary.json", "input.csv", *(n for f in FORMAT_FILES.values() for n in f)}
    return frozenset(n for n in names if (out / n).is_file())


def _run_files(formats) -> tuple[str, ...]:
    """The files a run writes into its directory (with logs of ``formats``)."""
    from .logs.logger import FORMAT_FILES

    return ("summary.json", "input.csv",
            *(name for f in formats if f in FORMAT_FILES for name in FORMAT_FILES[f]))  # fmt: skip


def drop_stale_logs(out: Path, formats, ours: frozenset = frozenset()) -> None:
    """Remove an earlier run's logs (among ``ours``, the files it wrote) of formats this
    run does not write, so a reused run directory never pairs this run's summary with
    an earlier run's log; then mark the directory as this run's. Called once the run's
    input has been read and found good (a refused run leaves the directory as it was)."""
    from .logs.logger import FORMAT_FILES

    for fmt, names in FORMAT_FILES.items():
        for name in names:  # (the log and the files beside it)
            old = out / name
            if fmt not in formats and name in ours and old.is_file():
                old.unlink()
    kept = {n for n in ours if (out / n).exists()}
    if kept:
        sys.stderr.write(f"note: {out}: replaces the csa run made there before\n")
    write_marker(out, "run", kept | set(_run_files(formats)))


def _start_log_writer(formats):
    """The log writer's process, started now so that it imports its writers (most of a
    second of CPU) while the run loads the model and builds the cell; None without
    logs (or with an unknown format: RunLogger says so)."""
    from .logs.logger import FORMATS

    if not formats or any(f not in FORMATS for f in formats):
        return None
    from .logs.worker import LoggerProcess

    return LoggerProcess(tuple(formats))


def run_config(run, condition) -> dict:
    """The run's full configuration (written into every log and the summary)."""
    o = run.opts
    live = o.device is not None
    return {
        **base_config(run.model, run.out, o),
        "operator": {
            "kind": o.operator or ("device" if live else "trace"),
            "trace": o.trace, "device": o.device, "profile": o.profile,
            "watchdog_s": o.watchdog if live else None,
            "deadman": o.deadman if live else None,
            "expert": asdict(o.expert) if o.operator == "expert" else None,
            "baseline": asdict(o.baseline) if o.operator == "expert" else None,
        },
        **condition.config(),
        "variability": run.world.drawn,
        **tail_config(o),
    }  # fmt: skip


def _source(run, condition, cell):
    """The run's input source: the condition's simulated operator, a live device (with
    its watchdog) or a recorded trace."""
    o = run.opts
    if o.operator == "expert":
        op = condition.simulated_operator()
        if op is None:
            raise CsaError(
                "--operator", f"the {condition.name} condition has no simulated operator"
            )
        return op
    if o.device is not None:
        from .devices.realtime import Watchdog
        from .devices.registry import open_device

        kw = {}
        if o.device == "keyboard":
            if not o.gui or not hasattr(cell, "keyboard_events"):
                raise CsaError("--device", "keyboard input needs the --gui window")
            kw["poll_keys"] = cell.keyboard_events
        return Watchdog(open_device(o.device, o.profile, **kw), o.watchdog, o.deadman)
    from .devices.trace import TraceSource, read_trace

    trace = read_trace(o.trace, o.strict, until=o.until)  # (--until: read no further)
    if condition.input_kind == "positions" and trace.positions is None:
        if str(o.trace).endswith(".mcap"):  # a run's log: its ticks' hand_position
            has = "this log has no hand or device position on every tick (hand_position)"
        else:
            has = "this trace has axes only (ax, ay, az)"
        raise CsaError(
            str(o.trace),
            f"the {condition.name} condition needs a position trace: columns px, py, pz "
            f"({condition.position_help}, m); {has}",
        )
    src = TraceSource(trace, columns=condition.input_kind)
    warn_if_logged_elsewhere(src.trace, run.model, o.condition)
    if condition.input_kind == "axes" and src.trace.clipped:
        sys.stderr.write(
            f"warning: {o.trace}: {src.trace.clipped} axis values outside [-1, 1] "
            "were clipped (--strict refuses them)\n"
        )
    return src


def _input_writer(run, condition, source):
    """``input.csv``: what the run reads, as the condition takes it."""
    from .devices.trace import TraceWriter

    # (in place: a killed run's input.csv holds every row flushed before the kill)
    comments = {"source": source.info()["name"], "task": run.task.name}
    if condition.input_kind == "axes":
        return TraceWriter(run.out / "input.csv", comments=comments, in_place=True)
    comments.update(condition=condition.name, positions=condition.position_comment)
    return TraceWriter(
        run.out / "input.csv", axes=False, positions=True, buttons=True, comments=comments,
        in_place=True,
    )  # fmt: skip


def build_scene(model, surface, cell, world=None):
    """What the logs show that never changes: link names, the work piece, the surface.

    The work piece is the real part (:func:`csa_cli.sim.robot_cell.real_workpiece`:
    where ``world``, the run's drawn variability, moves or deforms it), with the part
    as modelled beside it where the two differ; the surface is the model's."""
    import numpy as np

    from .logs.schema import Mesh, Scene

    task = model.task
    wp = nominal = sf = None
    if model.mesh_path is not None:
        from .files.mesh import load_mesh

        m = load_mesh(model.mesh_path)
        pose = np.concatenate([task.workpiece_position, task.workpiece_orientation])
        wp = Mesh(m.vertices, m.faces, pose)
        if world is not None and (world.part_pose is not None or world.part_shape is not None):
            from .sim.robot_cell import real_workpiece

            mesh, (position, quat) = real_workpiece(model, world)
            v, f = (m.vertices, m.faces) if isinstance(mesh, str) else mesh
            wp, nominal = Mesh(v, f, np.concatenate([position, quat])), wp
    if surface is not None:
        from .core.surface import to_mesh

        v, f = to_mesh(surface, 48, 48)
        sf = Mesh(v, f)
    # (a cell that can say what it looks like: the simulated one; logs/robot.py)
    describe = getattr(cell, "robot_description", None)
    return Scene(link_names=tuple(cell.link_names()), workpiece=wp, surface=sf,
                 workpiece_model=nominal,
                 robot_urdf=describe() if describe is not None else None)  # fmt: skip


def execute(model, out: Path, opts: RunOptions, log_writer=None, background: bool = True,
            cell=None, ours: frozenset = frozenset()):  # fmt: skip
    """Run ``model`` under ``opts`` into the run directory ``out`` (which exists);
    returns the summary. ``log_writer``: a log writer process started beforehand;
    ``background``: the logs are written by a writer process (:func:`logs_inline`);
    ``cell``: the robot cell to drive (default: the simulated one); ``ours``: the files
    of an earlier run in ``out`` (:func:`drop_stale_logs`)."""
    from . import accel
    from .loop.options import jit_wanted

    # (before anything that may import a compiled module: a short run imports no numba)
    compiled = accel.choose(jit_wanted(opts, model.task.control_rate))
    from .conditions import condition_class
    from .loop.cell import TrackedHand
    from .loop.context import RunContext
    from .loop.loop import RunLoop
    from .loop.scores import Scores
    from .loop.startup import SlowStart

    if opts.jit == "on" and not compiled:
        sys.stderr.write("warning: --jit on: numba is not importable or NUMBA_DISABLE_JIT "
                         "is set, the tick runs interpreted\n")  # fmt: skip
    elif opts.device is not None and not compiled:
        sys.stderr.write("warning: the tick runs interpreted (numba is not importable, "
                         "NUMBA_DISABLE_JIT is set, or an earlier run in this process "
                         "chose it): this live run's ticks may be late\n")  # fmt: skip
    starting = SlowStart(compiled and sys.stderr.isatty() and not opts.gui)
    try:
        run = RunContext(model, model_surface(model), opts, out)
        condition = condition_class(opts.condition)(run)
        cfg = run_config(run, condition)
        if cell is None and condition.uses_robot:
            from .sim import robot_cell

            cell = robot_cell.build_cell(model, opts.gui, run.dt, world=run.world)
        elif cell is None:
            cell = TrackedHand(run.dt)
        try:
            source = _source(run, condition, cell)
        except BaseException:
            cell.close()
            raise
    except BaseException:
        starting.cancel()
        raise
    drop_stale_logs(out, opts.formats, ours)  # (the input is good: the run starts)
    writer = _input_writer(run, condition, source)
    outcome = Outcome()
    logger = loop = pacer = progress = None
    t_wall = time.perf_counter()
    try:
        with outcome:
            if opts.formats:
                from .logs.logger import RunLogger

                logger = RunLogger(
                    out, cfg, build_scene(model, run.surface, cell, run.world), opts.formats,
                    rerun_live=opts.rerun, background=background, process=log_writer,
                )  # fmt: skip
            scores = Scores(run) if condition.uses_robot else None
            loop = RunLoop(run, condition, cell, source, writer, outcome, logger, scores)
            loop.begin()
            if logger is not None:  # the writer has opened the logs: the loop starts
                logger.wait_ready()
            if opts.device is not None:  # (paced from here: after the logs are ready)
                from .devices.realtime import Pacer

                pacer = loop.pacer = Pacer(run.task.control_rate)
            t_wall = time.perf_counter()  # the loop's wall time from here
            outcome.stop_at_tick()  # Ctrl-C: the loop stops between two ticks
            first = loop.step()  # (numba compiles here what it has not compiled yet)
            starting.done()  # (before the progress line, which the next tick shows)
            if opts.progress:
                progress = loop.progress = Progress(condition.expected_duration(source), t_wall)
            outcome.status = first if first is not None else loop.run()
    finally:
        starting.cancel()
        if loop is not None:
            try:  # the last ticks, whatever ended the loop
                loop.flush_logs()
            except Exception as exc:  # noqa: BLE001 - a value the logs refused: a bug
                outcome.fail(exc)
        wall = time.perf_counter() - t_wall
        ticks = loop.k if loop is not None else 0
        if progress is not None:  # closed before the warnings below
            progress.finish(ticks * run.dt, wall)
        rec.close_input_record(writer, outcome)
        scores = loop.scores if loop is not None else None
        quality = scores.summary(outcome.status) if scores is not None else None
        summary = rec.summary(
            status=outcome.status, error=outcome.error, run=run, condition=condition.name,
            ticks=ticks, wall=wall, cfg=cfg, quality=quality, source=source,
            input_fields=_input_fields(condition, out, ticks),
            quality_note=condition.quality_note,
        )  # fmt: skip
        if pacer is not None:
            summary["realtime"] = _realtime(pacer, source, run)
        summary["timing_us_per_tick"] = loop.timing() if loop is not None else {}
        summary["tick"] = "compiled" if compiled else "interpreted"
        write_record(out, summary, logger, (cell, source))
    outcome.reraise(summary)
    return summary


def _input_fields(condition, out: Path, ticks: int) -> dict:
    """The summary's input time (the condition's, from ``input.csv``); none without
    ticks, or when ``input.csv`` could not be finished (a full disk: the summary says
    so, and the rows written before are in the file as they are)."""
    if not ticks:
        return {}
    try:
        return condition.input_time(out)
    except CsaError:
        return {}


def _realtime(pacer, source, run) -> dict:
    """The summary's ``realtime`` block of a live run (and a warning on overruns)."""
    out = pacer.summary()
    out["watchdog_events"] = list(source.events)
    out["stale_ticks"] = source.stale_ticks
    if pacer.overruns:
        sys.stderr.write(
            f"warning: {pacer.overruns} of {pacer.ticks} ticks overran the "
            f"{1e3 / run.task.control_rate:g} ms period "
            f"(max lateness {out['lateness_max_s'] * 1e3:.1f} ms)\n"
        )
    return out


class Progress:
    """The progress line of a recorded run on stderr (a terminal): task time against the
    nominal total and the real-time factor so far, rewritten in place once a second of
    task time (:meth:`show` when ``t >= next``); :meth:`finish` shows where the run
    ended and closes the line, if one was shown, before any warning is written."""

    def __init__(self, total: float, t0: float | None = None):
        self.total = total
        self.next = 0.0
        self.shown = False
        self.t0 = time.perf_counter() if t0 is None else t0

    def wall(self) -> float:
        """Wall-clock seconds since the loop started."""
        return time.perf_counter() - self.t0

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


__all__ = ["RunOptions", "run_task"]
