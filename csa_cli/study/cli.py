"""The ``csa study`` commands (registered by ``csa_cli.cli`` as ``study``)."""

from __future__ import annotations

import json
import sys

import click


@click.group("study")
def study_group():
    """Studies: simulated participants drawn from a population, or real ones in a
    session; counterbalanced runs."""


@study_group.command("run")
@click.argument("study_file", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Study directory (new, empty, or this study's own to resume).")  # fmt: skip
@click.option("--engine", type=click.Choice(["local", "ray"]), default="local",
              show_default=True, help="Where the runs execute.")  # fmt: skip
@click.option(
    "--workers",
    type=int,
    default=None,
    help="Local processes, or a local Ray instance's CPUs [default: the CPU count].",
)
@click.option(
    "--address", default=None, help="An existing Ray cluster's HOST:PORT (with --engine ray)."
)
@click.option("--no-report", is_flag=True, help="Skip report/ at the end.")
@click.option("--rerun-crashed", is_flag=True, help="Also redo the runs recorded as crashed.")
@click.option("--json", "as_json", is_flag=True, help="Print the outcome as one JSON object.")
def run_cmd(study_file, out_dir, engine, workers, address, no_report, rerun_crashed, as_json):
    """Run every participant x task x condition x trial of STUDY_FILE (csa.study/1) into
    STUDY_DIR, each an ordinary run directory, then the report. A half-done STUDY_DIR is
    resumed: only the missing or broken runs are made."""
    from .runner import run_study

    res = run_study(
        study_file, out_dir, engine=engine, workers=workers, address=address,
        report=not no_report, progress_bar=not as_json, rerun_crashed=rerun_crashed,
    )  # fmt: skip
    p = res.progress
    if as_json:
        click.echo(json.dumps({
            "study_dir": str(res.out), "engine": res.engine, "skipped": res.skipped,
            "ran": res.ran, "total": p.total, "passed": p.passed, "failed": p.failed,
            "unscored": p.unscored, "stopped": p.stopped, "crashed": p.crashed,
            "wall_s": res.wall_s,
            "report": None if res.report is None else str(res.report),
        }))  # fmt: skip
        return
    click.echo(
        f"study -> {res.out}: {res.ran} run(s) made on {res.engine}, {res.skipped} skipped "
        f"(done before), in {res.wall_s:.0f} s\n  {p.line()}"
        + (f"\n  report: {res.report / 'report.md'}" if res.report is not None else "")
    )


@study_group.command("status")
@click.argument("study_dir", type=click.Path(file_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print the counts as one JSON object.")
def status_cmd(study_dir, as_json):
    """What STUDY_DIR holds: runs done, passed, failed, missing, per condition."""
    from .runner import status

    s = status(study_dir)
    p = s["progress"]
    if as_json:
        click.echo(json.dumps({
            "study": s["study"], "total": p.total, "done": p.done, "passed": p.passed,
            "failed": p.failed, "unscored": p.unscored, "stopped": p.stopped,
            "crashed": p.crashed, "missing": p.missing,
            "conditions": {c: {"total": q.total, "done": q.done, "passed": q.passed}
                           for c, q in s["conditions"].items()},
        }))  # fmt: skip
        return
    out = sys.stdout
    out.write(f"study {s['study']}: {p.line()}\n")
    for c, q in s["conditions"].items():
        out.write(f"  {c}: {q.line()}\n")
    if p.missing:
        more = f" (and {len(p.missing) - 5} more)" if len(p.missing) > 5 else ""
        out.write(f"  missing: {', '.join(p.missing[:5])}{more}\n")


@study_group.command("session")
@click.argument("study_file", type=click.Path(dir_okay=False))
@click.option("--participant", required=True, help="The participant's id in the design (P01, ...).")
@click.option("-o", "--output", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Study directory (new, empty, or this study's own).")  # fmt: skip
@click.option("--no-browser", is_flag=True, help="Do not open the TLX pages in a browser.")
def session_cmd(study_file, participant, out_dir, no_browser):
    """Run one real participant's session of STUDY_FILE into STUDY_DIR: their runs in
    their counterbalanced order with the study's live device (session: in the study
    file), a prompt before each run, practice runs and the NASA-TLX page after each
    condition block. Ctrl-C pauses; the same command resumes."""
    from .session import run_session

    res = run_session(study_file, participant, out_dir, stdin=sys.stdin,
                      echo=lambda s: click.echo(s), browser=not no_browser)  # fmt: skip
    done = res.ran + res.skipped
    line = (f"{res.ran} run(s) made, {res.skipped} skipped (done before), {res.practice} "
            f"practice, {res.tlx} NASA-TLX")  # fmt: skip
    if res.paused:
        click.echo(f"\nsession {participant} paused: {done}/{res.total} runs whole ({line}); "
                   "the same command resumes it", err=True)  # fmt: skip
        raise click.exceptions.Exit(130)
    click.echo(f"session {participant} -> {res.out}: {done}/{res.total} runs whole ({line})")
