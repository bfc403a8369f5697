"""The ``csa`` command line: thin commands that parse, call and map errors.

Every :class:`~csa_cli.errors.CsaError` becomes exit code 2 (or its own code) and one
line ``error: FILE: what is wrong`` on stderr. Heavy modules are imported inside the
commands so ``csa --help`` stays fast.

Why this module is long: every command's options are declared here, where click
reads them; the work of each command is in its own module.
"""

from __future__ import annotations

import json
import sys
import time

import click

from . import __version__
from .conditions import BUNDLED
from .errors import CsaError, one_line

#: The largest --smoothing (lambda) accepted.
MAX_SMOOTHING = 1e9


def _pair(value: str, option: str, lo: int, hi: int) -> tuple[int, int]:
    """Parse ``N`` or ``NxM`` into two ints in [lo, hi]."""
    from .files.fields import csv_whole  # (ASCII digits: int() also takes '1_6')

    try:
        nums = [csv_whole(p) for p in value.lower().split("x")]
    except ValueError:
        raise CsaError(option, f"expected N or NxM with whole numbers, got '{value}'") from None
    if len(nums) == 1:
        nums = nums * 2
    if len(nums) != 2:
        raise CsaError(option, f"expected N or NxM, got '{value}'")
    for n in nums:
        if not lo <= n <= hi:
            raise CsaError(option, f"expected values from {lo} to {hi}, got '{value}'")
    return nums[0], nums[1]


def _log_formats(value: str | None, no_logs: bool) -> tuple[str, ...]:
    """``--log-formats mcap,rrd,ros2`` (comma-separated) into a tuple; default mcap, rrd."""
    if value is None:
        return () if no_logs else ("mcap", "rrd")
    if no_logs:
        raise CsaError("--log-formats", "cannot be combined with --no-logs")
    from .logs.logger import FORMATS

    names = [n.strip() for n in value.split(",") if n.strip()]
    if not names or any(n not in FORMATS for n in names):
        raise CsaError(
            "--log-formats",
            f"expected a comma-separated list of {', '.join(FORMATS)}, got '{value}'",
        )
    return tuple(dict.fromkeys(names))


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="csa")
def cli():
    """Corrective shared autonomy: fit surfaces, learn nominal tasks, run them with an
    operator correcting, and report the study measures."""


#: --force of a command that writes one file.
_FORCE_FILE = click.option(
    "--force",
    is_flag=True,
    help="Replace an existing output file that is not csa's (one of csa's own kind is "
    "replaced without it).",
)


@cli.command("fit-surface")
@click.argument("mesh", type=click.Path(dir_okay=False))
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False),
    help="Output surface file (.surface.yaml).",
)
@click.option(
    "--degree", default="3", show_default=True, help="B-spline degree: K or KUxKV (1 to 5)."
)
@click.option(
    "--control-points",
    "control_points",
    default="16x16",
    show_default=True,
    help="Control net size NUxNV (each from degree+1 to 200).",
)
@click.option(
    "--smoothing",
    default=1e-6,
    show_default=True,
    type=float,
    help="Bending-penalty weight lambda (dimensionless, 0 to 1e9).",
)
@click.option(
    "--corrections",
    default=2,
    show_default=True,
    type=click.IntRange(0, 10),
    help="Parameter-correction refits (arc length first, then foot points).",
)
@click.option(
    "--units",
    default="m",
    show_default=True,
    type=click.Choice(["m", "mm"]),
    help="Length unit of the mesh file.",
)
@_FORCE_FILE
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
def fit_surface_cmd(
    mesh, output, degree, control_points, smoothing, corrections, units, force, as_json
):
    """Fit a B-spline surface model to the open mesh patch MESH (STL, OBJ, PLY, ...)."""
    from .files.outdir import check_replaceable
    from .fit import fit_mesh_file

    check_replaceable(output, b"format: csa.surface/", "csa surface", force=force)
    deg = _pair(degree, "--degree", 1, 5)
    net = _pair(control_points, "--control-points", 2, 200)
    if not (0.0 <= smoothing <= MAX_SMOOTHING):
        # (far below the limit the fit is already the bending-free surface; far above it
        # the penalty overflows the normal equations)
        raise CsaError(
            "--smoothing", f"expected a value from 0 to {MAX_SMOOTHING:g}, got {smoothing}"
        )
    t0 = time.perf_counter()
    summary = fit_mesh_file(mesh, output, deg, net, smoothing, corrections, units)
    summary["time_s"] = round(time.perf_counter() - t0, 4)
    if as_json:
        click.echo(json.dumps(summary, sort_keys=True))
    else:
        click.echo(
            f"fitted {summary['source']} -> {summary['output']}\n"
            f"  control net {net[0]} x {net[1]}, degree {deg[0]} x {deg[1]}, "
            f"{summary['n_vertices']} vertices\n"
            f"  fit RMS {summary['rms_mm']:.4f} mm, max {summary['max_mm']:.4f} mm "
            f"({summary['time_s']:.2f} s)"
        )


@cli.command("migrate")
@click.argument("task", type=click.Path(dir_okay=False))
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="The csa.task/2 file to write.")  # fmt: skip
@click.option("--force", is_flag=True, help="Replace OUTPUT if it exists.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
def migrate_cmd(task, output, force, as_json):
    """Rewrite a csa.task/1 file as csa.task/2: its scenario becomes the variability,
    fixtures and quality blocks it stands for (the same task once loaded)."""
    from .migrate import migrate_task

    s = migrate_task(task, output, force)
    if as_json:
        click.echo(json.dumps(s, sort_keys=True))
    else:
        click.echo(f"migrated {s['source']} -> {s['output']} ({s['format']}: "
                   f"{s['variabilities']} variabilities, {s['measures']} measures)")  # fmt: skip


@cli.command("learn")
@click.argument("task", type=click.Path(dir_okay=False))
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False),
    help="Output model file (.model).",
)
@click.option(
    "--demo",
    "demos",
    multiple=True,
    type=click.Path(dir_okay=False),
    help="Learn from this csa.demo/1 demonstration instead of the waypoints (repeat for several).",
)
@click.option(
    "--plot",
    type=click.Path(dir_okay=False),
    help="Write a figure of what was learned: segments, waypoints, reference, "
    "forward/backward rollouts and their deviation (PNG at 300 dpi, or SVG or PDF by the "
    "file's suffix).",
)
@click.option(
    "--allow-outside",
    is_flag=True,
    help="Read the surface and mesh the task names even where they lie outside the task "
    "file's folder (refused by default).",
)
@click.option(
    "--max-memory",
    default=None,
    metavar="SIZE",
    help="Refuse a task that needs more memory than this to learn (e.g. 800M, 2G; "
    "default: half the available memory).",
)
@_FORCE_FILE
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
def learn_cmd(task, output, demos, plot, allow_outside, max_memory, force, as_json):
    """Learn the nominal behaviour of TASK (a csa.task/1 or /2 file): forward and
    backward DMPs for every segment, written to a csa.model/2 file; with --demo, also
    the corrections of the segments that choose `corrections.learned`. Tool orientations
    that will fight the surface are reported as warnings on stderr."""
    from .files.outdir import check_replaceable
    from .learn import learn_task, parse_size

    check_replaceable(output, b'"format":"csa.model/', "csa model", force=force)
    if plot is not None:
        from .plots import SIGNATURES, figure_format

        fmt = figure_format(plot)
        check_replaceable(plot, SIGNATURES[fmt], f"{fmt.upper()} file", "--plot", force)
    budget = None if max_memory is None else parse_size(max_memory)
    summary = learn_task(
        task, output, tuple(demos), plot, allow_outside=allow_outside, max_memory=budget
    )
    for w in summary["warnings"]:
        click.echo(f"warning: {one_line(w)}", err=True)
    if as_json:
        click.echo(json.dumps(summary, sort_keys=True))
    else:
        click.echo(
            f"learned {summary['task']} -> {summary['output']}\n"
            f"  {summary['segments']} segments, {summary['samples']} reference samples "
            f"from {summary['source']}, {summary['learn_ms']:.1f} ms"
            + (f"\n  plot: {plot}" if plot else "")
        )


@cli.command("run")
@click.argument("model", type=click.Path(dir_okay=False))
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(file_okay=False),
    help="Run directory to write (summary.json, input.csv, log.mcap, log.rrd; "
    "log.ros2.mcap with --log-formats ros2).",
)
@click.option(
    "--trace",
    type=click.Path(dir_okay=False),
    help="Operator input from a recorded csa.trace/1 file, or a run's log.mcap (the "
    "input it logged: reproduces that run).",
)
@click.option(
    "--operator",
    type=click.Choice(["expert"]),
    help="A simulated operator: 'expert' knows the scenario's injected errors.",
)
@click.option(
    "--device",
    default=None,
    help="A live device: udp://HOST:PORT[?allow=HOST,...&key=FILE], gamepad[:N], "
    "spacemouse, keyboard (paced to real time; the input is recorded to input.csv).",
)
@click.option(
    "--insecure",
    is_flag=True,
    help="Let a udp:// --device listen on a non-loopback address with neither an "
    "allow-list nor a key (any host that reaches the port can steer the robot).",
)
@click.option(
    "--profile",
    default=None,
    type=click.Path(dir_okay=False),
    help="Device profile (csa.device/1) for --device.",
)
@click.option(
    "--watchdog",
    default=0.1,
    show_default=True,
    type=float,
    help="Live input older than this (s) counts as zero.",
)
@click.option(
    "--rerun",
    "rerun_live",
    default=None,
    help="Also stream to a Rerun viewer: 'spawn' (where one is installed) or a "
    "rerun+http:// URL to connect to.",
)
@click.option(
    "--deadman",
    is_flag=True,
    help="Live input: no correction and a paused phase unless button 1 is held.",
)
@click.option(
    "--condition",
    default="corrective",
    show_default=True,
    type=click.Choice(sorted(BUNDLED, key=lambda n: n != "corrective")),
)
@click.option(
    "--seed", default=0, show_default=True, type=int, help="Seed of the simulated operator's noise."
)
@click.option(
    "--reaction-delay",
    default=0.25,
    show_default=True,
    type=float,
    help="Simulated operator's reaction delay (s).",
)
@click.option(
    "--noise",
    default=0.02,
    show_default=True,
    type=float,
    help="Simulated operator's input noise (device units, std).",
)
@click.option(
    "--gain",
    default=1.0,
    show_default=True,
    type=float,
    help="Simulated operator's gain (1: exact corrections).",
)
@click.option("--strict", is_flag=True, help="Refuse trace values outside [-1, 1] (default: clip).")
@click.option("--gui", is_flag=True, help="Show the pybullet GUI (default: headless DIRECT).")
@click.option("--no-logs", is_flag=True, help="Skip log.mcap and log.rrd.")
@click.option(
    "--log-formats",
    default=None,
    metavar="LIST",
    help="Logs to write, comma-separated: mcap (log.mcap), rrd (log.rrd), ros2 "
    "(log.ros2.mcap: ROS 2 messages for ros2 bag). Default: mcap,rrd.",
)
@click.option(
    "--log-writer",
    default="auto",
    show_default=True,
    metavar="WHERE",
    help="Where the logs are written: process (a writer process beside the run), "
    "inline (the run's own process, recorded runs only) or auto (inline when the run "
    "may use one CPU only). The logs are the same either way.",
)
@click.option(
    "--jit",
    default="auto",
    show_default=True,
    metavar="WHEN",
    help="Whether the tick runs compiled by numba: on; off (interpreted: a quicker, "
    "smaller start, ticks 5 to 10 times slower; not with --device); or auto (off for "
    "a recorded, headless run cut by --until to 500 ticks or fewer, where compiling pays "
    "little). The results are the same bits either way.",
)
@click.option(
    "--until",
    default=None,
    type=float,
    help="Stop after this much run time (s); the summary says 'cut'.",
)
@click.option("--participant", default=None, help="Participant label for the report.")
@click.option("--trial", default=1, type=int, help="Trial (>= 1): a label; draws the variability.")
@click.option("--variability-seed", default=0, type=int, help="Seed of the variability draw.")
@click.option(
    "--force",
    is_flag=True,
    help="Write into an existing directory that is not a previous run's (only the run's "
    "own files are written; nothing else there is touched).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
def run_cmd(
    model,
    output,
    trace,
    operator,
    device,
    insecure,
    profile,
    watchdog,
    deadman,
    rerun_live,
    condition,
    seed,
    reaction_delay,
    noise,
    gain,
    strict,
    gui,
    no_logs,
    log_formats,
    log_writer,
    jit,
    until,
    participant,
    trial,
    variability_seed,
    force,
    as_json,
):
    """Run MODEL in the simulated cell (pybullet, Franka Panda) with an operator
    correcting it: from a recorded --trace, a simulated --operator or a live --device."""
    import sys as _sys

    from .operators.expert import ExpertConfig
    from .run import RunOptions, run_task

    _refuse_options_that_do_not_apply(operator, device)
    if insecure:
        from .devices.udp_auth import insecure_url

        device = insecure_url(device, "--insecure")
    formats = _log_formats(log_formats, no_logs)
    opts = RunOptions(
        condition=condition, trace=trace, operator=operator,
        expert=ExpertConfig(reaction_delay=reaction_delay, gain=gain, noise=noise, seed=seed),
        strict=strict, gui=gui, formats=formats,
        participant=participant, trial=trial, variability_seed=variability_seed,
        progress=_sys.stderr.isatty() and not as_json,
        until=until, device=device, profile=profile, watchdog=watchdog, deadman=deadman,
        rerun=rerun_live, log_writer=log_writer, jit=jit,
    )  # fmt: skip
    from .loop.record import sigterm_as_interrupt

    try:
        with sigterm_as_interrupt():  # (SIGTERM ends the run as Ctrl-C: its record written)
            s = run_task(model, output, opts, force=force)
    except (CsaError, KeyboardInterrupt) as exc:
        # a run that stopped (unreachable target) or was interrupted wrote its record:
        # --json still prints its summary, then the error line follows on stderr
        held = getattr(exc, "run_summary", None)
        if as_json and held is not None:
            click.echo(_summary_json(held))
        raise
    if as_json:
        click.echo(_summary_json(s))
        return
    q = s["quality"]
    verdict = "n/a" if q is None else ("passed" if q["passed"] else "FAILED")
    click.echo(
        f"ran {s['task']} ({s['condition']}) -> {output}\n"
        f"  total time {s['total_time_s']:.2f} s, input time {s['input_time_s'] or 0:.2f} s, "
        f"{s['real_time_factor']:.1f}x real time\n"
        f"  quality: {verdict} " + (json.dumps({k: v for k, v in q.items() if k != 'passed'})
                                     if q else "")
    )  # fmt: skip


@cli.command("repair")
@click.argument("run_dir", type=click.Path(file_okay=False))
@click.option("--force", is_flag=True, help="Rebuild over an existing summary.json.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as one JSON object.")
def repair_cmd(run_dir, force, as_json):
    """Rebuild RUN_DIR/summary.json from RUN_DIR/log.mcap, for a run whose process was
    killed (SIGKILL): status 'killed', marked "rebuilt": true."""
    from .loop.repair import repair_run

    s = repair_run(run_dir, force=force)
    if as_json:
        click.echo(_summary_json(s))
        return
    click.echo(
        f"rebuilt {run_dir}/summary.json from its log: {s['task']} ({s['condition']}), "
        f"status {s['status']}, {s['ticks']} ticks ({s['total_time_s']:.2f} s)"
    )


#: ``csa run`` options that only one input source reads: (parameter, option, source)
_SOURCE_OPTIONS = (
    ("seed", "--seed", "operator"), ("reaction_delay", "--reaction-delay", "operator"),
    ("noise", "--noise", "operator"), ("gain", "--gain", "operator"),
    ("profile", "--profile", "device"), ("watchdog", "--watchdog", "device"),
    ("deadman", "--deadman", "device"),
)  # fmt: skip


def _refuse_options_that_do_not_apply(operator, device) -> None:
    """An option given on the command line that the run's input source never reads
    (``--seed`` with a recorded trace, ``--watchdog`` without a device) is a mistake
    about what the run does: refused rather than ignored."""
    ctx = click.get_current_context()
    for param, option, needs in _SOURCE_OPTIONS:
        if ctx.get_parameter_source(param) is not click.core.ParameterSource.COMMANDLINE:
            continue
        if needs == "operator" and operator is None:
            raise CsaError(option, "applies to --operator expert only (a trace or a device "
                           "is replayed as it came)")  # fmt: skip
        if needs == "device" and device is None:
            raise CsaError(option, "applies to a live --device only")


@cli.group("surface")
def surface_group():
    """Inspect a surface model (csa.surface/1): points, normals, tool orientations and
    the correction frame, for writing tasks."""


_TASK_OPTION = click.option(
    "--task",
    "task_file",
    type=click.Path(dir_okay=False),
    help="Give world coordinates: the work-piece pose of this task (on this surface).",
)


@surface_group.command(
    "eval",
    context_settings={"ignore_unknown_options": True},  # (so that "-0.1" is a value)
    short_help="Point, normal, derivatives and tool orientation at (u, v).",
)
@click.argument("surface_file", type=click.Path(dir_okay=False))
@click.argument("uv", nargs=-1, metavar="U V [U V]...")
@click.option(
    "--heading",
    nargs=3,
    type=float,
    default=None,
    metavar="HX HY HZ",
    help="Tool x direction, projected into the tangent plane (default: r_u).",
)
@_TASK_OPTION
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
def surface_eval_cmd(surface_file, uv, heading, task_file, as_json):
    """Point r(u, v), normal, r_u, r_v and tool orientation (z into the surface,
    quaternion xyzw) of SURFACE_FILE at each U V in [0, 1]."""
    from .surface_cmd import eval_text, evaluate_points

    res = evaluate_points(surface_file, uv, heading, task_file)
    click.echo(json.dumps(res, sort_keys=True) if as_json else eval_text(res))


@surface_group.command(
    "info", short_help="Degrees, control net, bounding box and correction frame."
)
@click.argument("surface_file", type=click.Path(dir_okay=False))
@_TASK_OPTION
@click.option("--json", "as_json", is_flag=True, help="Print the result as one JSON object.")
def surface_info_cmd(surface_file, task_file, as_json):
    """Degrees, control net, bounding box and Eq. 6 frame of SURFACE_FILE."""
    from .surface_cmd import info_text, surface_info

    res = surface_info(surface_file, task_file)
    click.echo(json.dumps(res, sort_keys=True) if as_json else info_text(res))


def _summary_json(summary: dict) -> str:
    """``csa run --json``: the summary as one line, without the (long) configuration."""
    return json.dumps({k: v for k, v in summary.items() if k != "config"}, sort_keys=True)


def _register_subgroups() -> None:
    from .demos import demos_group
    from .devices.cli import device
    from .report.cli import report_cmd
    from .study.cli import study_group
    from .tlx.cli import tlx_group

    cli.add_command(demos_group, "demos")
    cli.add_command(device, "device")
    cli.add_command(report_cmd, "report")
    cli.add_command(study_group, "study")
    cli.add_command(tlx_group, "tlx")


_register_subgroups()


def main(argv=None) -> int:
    """Entry point: run the CLI, turning CsaError into ``error: ...`` and exit 2."""
    try:
        cli.main(args=argv, prog_name="csa", standalone_mode=False)
    except CsaError as exc:
        click.echo(f"error: {one_line(exc.format())}", err=True)
        return exc.exit_code
    except (click.exceptions.Abort, KeyboardInterrupt) as exc:
        from .loop.record import Terminated

        cause = exc if isinstance(exc, KeyboardInterrupt) else exc.__context__
        if isinstance(cause, Terminated):  # SIGTERM during csa run
            click.echo("error: terminated", err=True)
            return 143
        click.echo("error: interrupted", err=True)
        return 130
    except click.UsageError as exc:  # a bad option or argument: one line, as csa's own
        msg = " ".join(exc.format_message().split())
        click.echo(f"error: {msg} (see 'csa {_command_of(argv)}--help')", err=True)
        return 2
    except click.ClickException as exc:
        exc.show()
        return exc.exit_code
    except click.exceptions.Exit as exc:
        return exc.exit_code
    return 0


def _command_of(argv) -> str:
    """'report ' for ``csa report ...`` (the sub-command a usage error is about), or ''."""
    args = sys.argv[1:] if argv is None else list(argv)
    names = set(cli.commands)
    for a in args:
        if a in names:
            return f"{a} "
        if not a.startswith("-"):
            break
    return ""


if __name__ == "__main__":
    sys.exit(main())


def run() -> None:
    """Console-script entry point."""
    sys.exit(main())
