"""``csa study session``: one real participant's session of a study (docs/study.md).

The participant's rows of the design, in their counterbalanced order, each run with the
live device of the study file's ``session:`` section (or, for a condition no live device
drives, the position trace the lab recorded for it), a prompt before each run, an
optional practice run before each condition block and the NASA-TLX page after it.

Every run is made as ``csa study run`` makes one (:func:`csa_cli.study.worker.run_job`:
a hidden directory renamed into ``runs/NAME`` when whole), and its ``study-row.json``
carries the design row's digest, so ``csa study run`` and ``csa study status`` count it
as that row's run (the simulated participants fill the others) and ``csa report``
reads it like any other. Practice runs go to ``practice/NAME-pK`` (flagged
``practice_run``), outside ``runs/``: no report measures them.

Ctrl-C (or the end of the input) pauses the session; the run under way is dropped, and
the same command resumes: whole runs, a practice already made and TLX answers already
given are skipped.
"""

from __future__ import annotations

import json
import shutil
import sys
from dataclasses import dataclass, replace
from pathlib import Path

from ..errors import CsaError
from .design import participant_id, seed_of
from .runner import TLX_CSV, Plan, job_digest, prepare
from .spec import load_study
from .worker import ROW_FILE, Job, run_job

PRACTICE_DIR = "practice"


class Paused(Exception):
    """The session stopped at a prompt (Ctrl-C, the end of the input)."""


@dataclass
class SessionResult:
    """What a session did: runs made and skipped (done before), practice runs, TLX pages."""

    out: Path
    participant: str
    ran: int = 0
    skipped: int = 0
    practice: int = 0
    tlx: int = 0
    total: int = 0
    paused: bool = False


def check_participant(study, participant: str) -> None:
    """A participant id of the design (``P01`` ... ``Pnn``), else a CsaError."""
    ids = [participant_id(p) for p in range(study.participants)]
    if participant not in ids:
        raise CsaError("--participant", f"'{participant}' is not a participant of the study "
                       f"{study.name} (its design lists {ids[0]} to {ids[-1]})")  # fmt: skip


def _check_device(spec) -> None:
    """Open and close the live device once, so a missing one stops the session before
    anything is written."""
    from ..devices.registry import open_device

    if spec.device == "keyboard":  # (its keys come from the run's window)
        return
    src = open_device(spec.device, None if spec.profile is None else str(spec.profile))
    src.close()


def _live_options(plan: Plan, job: Job, practice: str | None = None):
    """The RunOptions of a job run by the participant (its design row's draw, the
    session's device or the lab's position trace); ``practice``: the name of a practice
    run of the job's task and condition."""
    from .. import conditions

    spec = plan.study.session
    o = job.options
    src = {"device": spec.device, "profile": None if spec.profile is None else str(spec.profile),
           "watchdog": spec.watchdog, "deadman": spec.deadman, "gui": spec.gui}  # fmt: skip
    if not conditions.condition_class(o.condition).live:
        src = {"trace": str(spec.traces / f"{practice or job.name}.csv"), "gui": spec.gui}
    vseed = o.variability_seed
    if practice is not None:  # (its own draw: not the cell of the measured trial 1)
        vseed = seed_of(plan.study.seed, "practice", o.participant, o.condition)
    from ..run import RunOptions

    return RunOptions(
        condition=o.condition, formats=o.formats, participant=o.participant, trial=o.trial,
        variability_seed=vseed, until=o.until, **src,
    )  # fmt: skip


def _record(d: Path) -> dict | None:
    try:
        rec = json.loads((d / ROW_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return rec if isinstance(rec, dict) and rec.get("status") != "crashed" else None


def _clear(d: Path) -> None:
    """Remove a run directory that is not whole (a crashed run's record, a run left
    without its record), so the run made again can be renamed onto its place."""
    if d.exists() and _record(d) is None:
        shutil.rmtree(d)


def _simulated(d: Path) -> bool:
    """A whole run made by ``csa study run`` (not by a session)."""
    rec = _record(d)
    return rec is not None and "session" not in rec


def _blocks(jobs: list[Job]) -> list[list[Job]]:
    out: list[list[Job]] = []
    for j in jobs:
        if out and out[-1][0].options.condition == j.options.condition:
            out[-1].append(j)
        else:
            out.append([j])
    return out


class _Prompt:
    def __init__(self, stdin, echo):
        self.stdin, self.echo = stdin, echo

    def ask(self, text: str, redo: bool) -> str:
        """'' (Enter) or 'r' (redo the practice run, when ``redo``)."""
        keys = "Enter to start" + (", r to redo the practice run" if redo else "")
        while True:
            self.echo(f"{text}\n  [{keys}; Ctrl-C pauses the session] ")
            line = self.stdin.readline()
            if not line:
                raise Paused("end of input")
            answer = line.strip().lower()
            if answer == "" or (redo and answer == "r"):
                return answer
            self.echo(f"  (not understood: '{answer[:20]}')")


def run_session(study_path, participant: str, out_dir, stdin=None, echo=None,
                browser: bool = True) -> SessionResult:  # fmt: skip
    """Walk ``participant``'s rows (see the module docstring).

    Parameters
    ----------
    study_path : path
        A ``csa.study/1`` file with a ``session:`` section.
    participant : str
        One of the design's ids (``P01`` ...).
    out_dir : path
        The study directory (new, empty, or this study's own).
    stdin : file, optional
        Where the answers to the prompts are read (default: ``sys.stdin``).
    echo : callable, optional
        Where the prompts and outcomes are written, a line at a time (default: stdout).
    browser : bool
        Open each TLX page in the default browser (when there is a display).
    """
    stdin = sys.stdin if stdin is None else stdin
    echo = echo or (lambda s: print(s, flush=True))
    study = load_study(study_path)
    if study.session is None:
        raise CsaError(
            str(study.path),
            "no 'session:' section: csa study session needs the live device "
            "(session: {device: ...}, docs/study.md)",
            "session",
        )
    check_participant(study, participant)
    _check_device(study.session)
    from .. import accel

    accel.choose(True)  # (the session's live runs need the compiled tick, whatever runs first)
    plan = prepare(study_path, out_dir)  # (refuses another study's directory)
    jobs = [j for j in plan.jobs if j.row["participant"] == participant]
    simulated = [j.name for j in jobs if _simulated(plan.out / "runs" / j.name)]
    if simulated:
        raise CsaError(str(plan.out), f"{participant}'s runs here were simulated (csa study "
                       f"run; e.g. {simulated[0]}): a real session needs a study directory "
                       "without them (a new STUDY_DIR)")  # fmt: skip
    res = SessionResult(plan.out, participant, total=len(jobs))
    prompt = _Prompt(stdin, echo)
    try:
        for block in _blocks(jobs):
            _block(plan, block, prompt, echo, res, browser)
    except (Paused, KeyboardInterrupt):
        res.paused = True
    return res


def _block(plan: Plan, block: list[Job], prompt: _Prompt, echo, res: SessionResult,
           browser: bool) -> None:  # fmt: skip
    spec = plan.study.session
    runs = plan.out / "runs"
    condition = block[0].options.condition
    # (a block begun without its practice, in an earlier session, goes on without it)
    begun = any(_record(runs / j.name) is not None for j in block)
    practised = begun or _practice_count(plan, block[0]) > 0
    for i, job in enumerate(block):
        if _record(runs / job.name) is not None:
            res.skipped += 1
            continue
        if spec.practice and not practised:
            _practice(plan, block[0], prompt, echo, res)
            practised = True
        n = res.ran + res.skipped + 1
        text = (f"Run {n}/{res.total}: task {job.row['task']}, condition {condition}, "
                f"trial {job.row['trial']}.")  # fmt: skip
        while True:  # until the run is whole (a crashed one is asked for again)
            a = prompt.ask(text, redo=spec.practice and i == 0)
            if a == "r":
                _practice(plan, block[0], prompt, echo, res, ask=False)
                continue
            if not _input_ready(plan, job, echo):
                continue
            opts = _live_options(plan, job)
            extra = {"practice_run": False, "session": _session_info(opts)}
            _clear(runs / job.name)
            out = run_job(replace(job, options=opts, extra=extra))
            echo(_outcome(job.name, out))
            if out["status"] != "crashed":
                break
        res.ran += 1
    if spec.tlx:
        _tlx(plan, block, echo, res, browser)


def _practice_count(plan: Plan, job: Job) -> int:
    d = plan.out / PRACTICE_DIR
    return sum(1 for k in range(1, 100) if _record(d / f"{job.name}-p{k}") is not None)


def _practice(plan: Plan, job: Job, prompt: _Prompt, echo, res: SessionResult,
              ask: bool = True) -> None:  # fmt: skip
    """One practice run of ``job``'s task and condition (``practice/NAME-pK``)."""
    k = _practice_count(plan, job) + 1
    name = f"{job.name}-p{k}"
    text = (f"Practice run {k}: task {job.row['task']}, condition "
            f"{job.options.condition} (not measured).")  # fmt: skip
    while True:
        if ask:
            prompt.ask(text, redo=False)
        ask = True
        if _input_ready(plan, job, echo, practice=name):
            break
    opts = _live_options(plan, job, practice=name)
    row = {**job.row, "name": name}
    digest = job_digest(row, {"practice": True, "device": opts.device, "trace": opts.trace},
                        plan.models[job.row["task"]]["sha256"])  # fmt: skip
    extra = {"practice_run": True, "session": _session_info(opts)}
    out_dir = plan.out / PRACTICE_DIR
    out_dir.mkdir(exist_ok=True)
    _clear(out_dir / name)
    out = run_job(Job(name, job.model, str(out_dir), opts, row, digest, extra))
    res.practice += 1
    echo(_outcome(name, out))


def _input_ready(plan: Plan, job: Job, echo, practice: str | None = None) -> bool:
    """A condition fed by a recorded position trace: is the run's trace there yet?"""
    opts = _live_options(plan, job, practice)
    if opts.trace is None or Path(opts.trace).is_file():
        return True
    echo(f"  no position trace yet for this run: {opts.trace} (record it, then press Enter)")
    return False


def _session_info(opts) -> dict:
    return {"operator": "live" if opts.device else "trace", "device": opts.device,
            "trace": opts.trace}  # fmt: skip


def _outcome(name: str, out: dict) -> str:
    if out["status"] == "crashed":
        err = (out["error"] or "").strip().splitlines()
        return f"  {name}: crashed ({err[-1] if err else 'no message'}): to be run again"
    t = out["total_time_s"]
    return f"  {name}: {out['status']}, {t:.1f} s" + (
        "" if out["passed"] is None else (", passed" if out["passed"] else ", not passed")
    )


def _tlx(plan: Plan, block: list[Job], echo, res: SessionResult, browser: bool) -> None:
    """The NASA-TLX page of each task of the block whose answers are not in yet."""
    from ..tlx.form import TlxStore
    from ..tlx.server import TlxServer, open_browser

    participant = block[0].row["participant"]
    condition = block[0].options.condition
    tasks = list(dict.fromkeys(j.row["task"] for j in block))
    for task in tasks:
        if TlxStore(plan.out / TLX_CSV).find(participant, task, condition) is not None:
            continue
        srv = TlxServer(plan.out / TLX_CSV, participant, task, condition,
                        plan.study.session.pairwise)  # fmt: skip
        try:
            echo(f"NASA-TLX for {participant}, task {task}, condition {condition}: "
                 f"{srv.url} (waiting for the answers; Ctrl-C pauses the session)")  # fmt: skip
            if browser:
                open_browser(srv.url)
            while not srv.wait(0.2):
                pass
            res.tlx += 1
            echo(f"  NASA-TLX received -> {plan.out / TLX_CSV}")
        finally:
            srv.close()
