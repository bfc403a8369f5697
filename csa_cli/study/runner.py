"""``csa study run`` and ``csa study status``: a study's runs, made and resumed.

A study directory holds:

- ``study.json`` (``csa.study-dir/1``): the study file as read, the hash of what the
  study is (:func:`study_digest`), its models' hashes and every design row with the
  participant's parameters;
- ``models/``: the tasks the study learned (a study that names models uses them where
  they are);
- ``runs/NAME/``: one ordinary run directory per design row (``csa run``'s files) plus
  ``study-row.json`` (:mod:`csa_cli.study.worker`);
- ``report/``: ``csa report`` over the runs.

Running a study into its own directory again resumes it: the runs already whole (their
``study-row.json`` holds the hash of what made them) are skipped, the missing and
broken ones are made. A directory made by another study (or csa version) is refused,
never overwritten.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from .. import __version__
from ..errors import CsaError
from ..files.atomic import write_text
from ..files.fields import sha256_file
from ..loop.options import usable_cpus
from .design import design
from .population import draw_participant, operator_configs, practised
from .spec import Study, load_study
from .worker import PARTIAL, ROW_FILE, ROW_FORMAT, Job

DIR_FORMAT = "csa.study-dir/1"
STUDY_JSON = "study.json"
#: The TLX answers csa study session (and csa tlx serve) collect in a study directory.
TLX_CSV = "tlx.csv"


def _digest(obj) -> str:
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def study_digest(study: Study, models: dict) -> str:
    """sha256 of the study file's document and of its tasks' and models' contents (not
    of where the models are, nor of the ``session:`` and ``report:`` sections: a real
    session's device and protocol, and how the runs are reported, do not change what the
    study is)."""
    doc = {k: v for k, v in study.doc.items() if k not in ("session", "report")}
    return _digest({"doc": doc,
                    "models": {k: {f: v for f, v in m.items() if f != "path"}
                               for k, m in models.items()}})  # fmt: skip


def digest_options(opts) -> dict:
    """A run's options (``RunOptions``) as its digest takes them: all but ``jit``, which
    changes how fast a run ticks, never what it does (so that a study made before the
    option existed resumes)."""
    return {k: v for k, v in asdict(opts).items() if k != "jit"}


def job_digest(row: dict, options: dict, model_sha256: str) -> str:
    """sha256 of everything that makes a run: its row, its options, its model and csa."""
    return _digest({"row": row, "options": options, "model": model_sha256,
                    "csa": __version__})  # fmt: skip


@dataclass
class Progress:
    """Counts of a study's runs (``csa study status``, the end of ``csa study run``)."""

    total: int = 0
    done: int = 0
    passed: int = 0
    failed: int = 0  # completed, its score not passed
    unscored: int = 0  # completed without a score (the manual condition's runs)
    stopped: int = 0
    crashed: int = 0
    missing: list = field(default_factory=list)
    stale: list = field(default_factory=list)

    def count(self, record: dict) -> None:
        self.done += 1
        status = record["status"]
        if status == "crashed":
            self.crashed += 1
        elif status != "completed":
            self.stopped += 1
        elif record["passed"] is None:
            self.unscored += 1
        elif record["passed"]:
            self.passed += 1
        else:
            self.failed += 1

    def line(self) -> str:
        return (f"{self.done}/{self.total} runs done: {self.passed} passed, {self.failed} "
                f"failed, {self.unscored} without a score, {self.stopped} stopped, "
                f"{self.crashed} crashed")  # fmt: skip


@dataclass(frozen=True)
class Plan:
    """What a study directory should hold: the study, its models and its jobs."""

    study: Study
    out: Path
    models: dict  # task name -> {"path": str, "sha256": str}
    jobs: list


def _learn_models(study: Study, models_dir: Path) -> dict:
    from ..learn import learn_task

    models = {}
    for t in study.tasks:
        if t.learn:
            dst = models_dir / f"{t.name}.model"
            learn_task(t.path, dst)
            models[t.name] = {"path": str(dst), "sha256": sha256_file(dst),
                              "task_sha256": sha256_file(t.path)}  # fmt: skip
        else:
            models[t.name] = {"path": str(t.path), "sha256": sha256_file(t.path)}
    return models


def _jobs(study: Study, out: Path, models: dict) -> list[Job]:
    from ..run import RunOptions

    rows = design(
        tuple(t.name for t in study.tasks), study.conditions, study.participants,
        study.trials, study.order, study.variability, study.seed,
    )  # fmt: skip
    people = {}
    jobs = []
    for r in rows:
        if r.participant not in people:
            people[r.participant] = draw_participant(study.population, study.seed, r.participant)
        human = practised(people[r.participant], r.practice)
        expert, baseline = operator_configs(human, r.operator_seed)
        opts = RunOptions(
            condition=r.condition, operator="expert", expert=expert, baseline=baseline,
            formats=study.logs, participant=r.participant, trial=r.trial,
            variability_seed=r.variability_seed, until=study.until, log_writer="inline",
        )  # fmt: skip
        row = {**r.as_dict(), "participant_parameters": people[r.participant].as_dict(),
               "practised": human.as_dict()}  # fmt: skip
        model = models[r.task]
        digest = job_digest(row, digest_options(opts), model["sha256"])
        jobs.append(Job(r.name, model["path"], str(out / "runs"), opts, row, digest))
    return jobs


def _read_dir(out: Path) -> dict | None:
    """The study directory's ``study.json``, or None for a missing or empty folder."""
    if not out.exists():
        return None
    if not out.is_dir():
        raise CsaError(str(out), "exists and is not a directory (a study directory is made here)")
    path = out / STUDY_JSON
    if not path.is_file():
        if any(out.iterdir()):
            raise CsaError(str(out), "is not empty and holds no study.json: not a study "
                           "directory (choose a new or empty folder)")  # fmt: skip
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise CsaError(str(path), f"cannot read it: {exc}") from None
    if not isinstance(doc, dict) or doc.get("format") != DIR_FORMAT:
        raise CsaError(str(path), f"expected format '{DIR_FORMAT}'", "format")
    return doc


def prepare(study_path, out_dir) -> Plan:
    """Check the study and its directory; learn its models if the directory is new.

    Nothing is written for a bad study file or a directory that belongs to another
    study. A new directory is built beside ``out_dir`` and renamed onto it once its
    models are learned.
    """
    study = load_study(study_path)
    out = Path(out_dir).resolve()
    old = _read_dir(out)
    if old is not None:
        models = old["models"]
        for name, m in models.items():
            if not Path(m["path"]).is_file() or sha256_file(m["path"]) != m["sha256"]:
                raise CsaError(m["path"], f"the model of task '{name}' is missing or changed "
                               "since the study began")  # fmt: skip
        for t in study.tasks:
            if t.learn and models.get(t.name, {}).get("task_sha256") != sha256_file(t.path):
                raise CsaError(
                    str(out), f"was made by another study: task '{t.name}' ({t.path}) has "
                    "changed since (use a new STUDY_DIR)",
                )  # fmt: skip
        if old.get("digest") != study_digest(study, models):
            raise CsaError(str(out), f"was made by another study file than {study.path} "
                           "(use a new STUDY_DIR)")  # fmt: skip
        return Plan(study, out, models, _jobs(study, out, models))
    tmp = out.parent / f".{out.name}{PARTIAL}"
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        (tmp / "runs").mkdir(parents=True)
        learned = _learn_models(study, tmp / "models")
        # (paths as they will be once the directory is renamed into place)
        models = {k: {**v, "path": v["path"].replace(str(tmp), str(out), 1)}
                  for k, v in learned.items()}  # fmt: skip
        jobs = _jobs(study, out, models)
        doc = {
            "format": DIR_FORMAT, "csa_version": __version__, "study_file": str(study.path),
            "study": study.doc, "digest": study_digest(study, models), "models": models,
            "rows": [j.row for j in jobs],
        }  # fmt: skip
        write_text(tmp / STUDY_JSON, json.dumps(doc, indent=1, allow_nan=False) + "\n")
        tmp.replace(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return Plan(study, out, models, jobs)


def scan(plan: Plan) -> tuple[Progress, list[Job]]:
    """Which runs are whole (counted), which are to do; half-made ones are removed."""
    runs = plan.out / "runs"
    prog = Progress(total=len(plan.jobs))
    todo = []
    for job in plan.jobs:
        d = runs / job.name
        partial = runs / f".{job.name}{PARTIAL}"
        if partial.exists():
            shutil.rmtree(partial)
        record = _row_record(d)
        if record is None:
            if d.exists():  # a run directory without its record: half made by hand?
                shutil.rmtree(d)
            prog.missing.append(job.name)
            todo.append(job)
        elif record.get("digest") != job.digest:
            prog.stale.append(job.name)
        else:
            prog.count(record)
    return prog, todo


def _row_record(d: Path) -> dict | None:
    """A run's study-row.json if the run is whole, else None."""
    try:
        rec = json.loads((d / ROW_FILE).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or rec.get("format") != ROW_FORMAT:
        return None
    if rec.get("status") != "crashed" and not (d / "summary.json").is_file():
        return None
    return rec


@dataclass(frozen=True)
class RunResult:
    """What ``csa study run`` did."""

    out: Path
    skipped: int
    ran: int
    progress: Progress
    report: Path | None
    engine: str
    wall_s: float


def run_study(study_path, out_dir, engine: str = "local", workers: int | None = None,
              address: str | None = None, report: bool = True, progress_bar: bool = True,
              rerun_crashed: bool = False) -> RunResult:  # fmt: skip
    """Make every missing run of a study (see the module docstring), then its report.

    Parameters
    ----------
    study_path : path
        A ``csa.study/1`` file.
    out_dir : path
        The study directory (new, empty, or this study's to resume).
    engine : {"local", "ray"}
    workers : int, optional
        Local processes (default: the CPUs this process may use), or the CPUs of a local
        Ray instance.
    address : str, optional
        An existing Ray cluster's ``HOST:PORT``.
    report : bool
        Write ``report/`` at the end.
    progress_bar : bool
        A progress bar on stderr when it is a terminal.
    rerun_crashed : bool
        Also redo runs recorded as crashed.
    """
    from .engine import make_engine

    if workers is not None and workers < 1:
        raise CsaError("--workers", f"expected at least 1, got {workers}")
    if address is not None and engine != "ray":
        raise CsaError("--address", "applies to --engine ray only")
    workers = workers or usable_cpus()
    t0 = time.perf_counter()
    # the engine is checked (a Ray address that does not answer) before anything is written
    eng = make_engine(engine, workers, address) if engine == "ray" else None
    try:
        plan = prepare(study_path, out_dir)
        if rerun_crashed:
            _drop_crashed(plan)
        prog, todo = scan(plan)
        if prog.stale:
            raise CsaError(
                str(plan.out), f"{len(prog.stale)} run(s) were made by another csa version or "
                f"model (e.g. {prog.stale[0]}): use a new STUDY_DIR",
            )  # fmt: skip
        skipped = prog.done
        todo = longest_first(todo)
        if eng is None:
            eng = make_engine(engine, workers, address)
        bar = _bar(len(todo), progress_bar)
        for res in eng.run(todo) if todo else ():
            prog.count(res)
            if bar is not None:
                bar.set_postfix(passed=prog.passed, failed=prog.failed + prog.stopped,
                                crashed=prog.crashed, refresh=False)  # fmt: skip
                bar.update(1)
        if bar is not None:
            bar.close()
    finally:
        if eng is not None:
            eng.close()
    rep = _report(plan) if report else None
    return RunResult(plan.out, skipped, len(todo), prog, rep, eng.describe(),
                     time.perf_counter() - t0)  # fmt: skip


def longest_first(jobs: list[Job]) -> list[Job]:
    """The jobs in the order they are handed to the engine: the tasks of the longest
    nominal duration first (so that no long run is left alone at the end of a study
    while the other workers idle), then the design's order. Only when a run executes
    depends on it, never what it gives."""
    from ..files.model_file import load_model

    nominal: dict[str, float] = {}
    for j in jobs:
        if j.model not in nominal:
            nominal[j.model] = sum(s.duration for s in load_model(j.model).task.segments)
    order = {j.name: i for i, j in enumerate(jobs)}
    return sorted(jobs, key=lambda j: (-nominal[j.model], order[j.name]))


def _drop_crashed(plan: Plan) -> None:
    """Remove the runs recorded as crashed (``--rerun-crashed``): they are made again."""
    runs = plan.out / "runs"
    for job in plan.jobs:
        rec = _row_record(runs / job.name)
        if rec is not None and rec["status"] == "crashed":
            shutil.rmtree(runs / job.name)


def _bar(total: int, enabled: bool):
    if not enabled or total == 0:
        return None
    from tqdm import tqdm

    # disable=None: quiet when stderr is not a terminal
    return tqdm(total=total, unit="run", file=sys.stderr, disable=None, dynamic_ncols=True)


def _report(plan: Plan) -> Path | None:
    """``report/`` over the study's whole runs (crashed ones have no run to report)."""
    from ..report.build import ReportOptions, make_report

    runs = plan.out / "runs"
    dirs = [runs / j.name for j in plan.jobs if (runs / j.name / "summary.json").is_file()]
    if not dirs:
        return None
    rep = plan.study.report or {}
    opts = ReportOptions(run_figures=False, paired_tests=rep.get("paired_tests"),
                         correction=rep.get("correction", "holm"),
                         figure_formats=rep.get("figure_formats", ("png",)))  # fmt: skip
    if plan.study.compare is not None:
        opts = replace(opts, compare=str(plan.study.compare))
    tlx = str(plan.study.tlx) if plan.study.tlx is not None else None
    if tlx is None and (plan.out / TLX_CSV).is_file():  # csa study session's answers
        tlx = str(plan.out / TLX_CSV)
    make_report(dirs, plan.out / "report", tlx, opts)
    return plan.out / "report"


def status(out_dir) -> dict:
    """What a study directory holds: counts, and the runs not yet whole."""
    out = Path(out_dir).resolve()
    doc = _read_dir(out)
    if doc is None:
        raise CsaError(str(out), "is not a study directory (no study.json)")
    runs = out / "runs"
    prog = Progress(total=len(doc["rows"]))
    by_condition: dict[str, Progress] = {}
    for row in doc["rows"]:
        rec = _row_record(runs / row["name"])
        bc = by_condition.setdefault(row["condition"], Progress())
        bc.total += 1
        if rec is None:
            prog.missing.append(row["name"])
            bc.missing.append(row["name"])
        else:
            prog.count(rec)
            bc.count(rec)
    return {"study": doc["study"].get("name", Path(doc["study_file"]).stem),
            "progress": prog, "conditions": by_condition}  # fmt: skip
