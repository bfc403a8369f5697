"""The study file, ``csa.study/1`` (docs/formats.md, docs/study.md).

:func:`load_study` validates every field, and loads every task or model the study
names, before anything is written; it returns a frozen :class:`Study`. Paths are
relative to the study file's folder.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import CsaError, FormatError
from ..files.fields import (
    check_float,
    check_format,
    check_int,
    check_keys,
    check_list,
    check_mapping,
    check_path,
    check_plain,
    check_str,
    join,
    load_yaml,
)
from .design import ORDERS, VARIABILITY_DRAWS
from .population import FIELDS

FORMAT = "csa.study/1"
#: The most participants and trials a study may have (a typo guard, not a limit of csa).
MAX_PARTICIPANTS = 10_000
MAX_TRIALS = 1_000
#: Log formats a study's runs may write (``csa run --log-formats``).
_KEYS = ("format", "tasks", "conditions", "participants", "trials")
_OPTIONAL = ("name", "seed", "order", "variability", "population", "logs", "until",
             "compare", "tlx", "session", "report")  # fmt: skip
#: ``report:``, the study report's options (csa report's of the same names), defaults.
REPORT_DEFAULTS = {"paired_tests": None, "correction": "holm", "figure_formats": ("png",)}


@dataclass(frozen=True)
class StudyTask:
    """One task of the study: a task file to learn, or a learned model.

    Attributes
    ----------
    name : str
        The task's name (run directories are named by it).
    path : Path
        Absolute path of the ``csa.task`` or ``csa.model`` file.
    learn : bool
        True: a task file, learned into the study directory's ``models/``.
    """

    name: str
    path: Path
    learn: bool


@dataclass(frozen=True)
class Study:
    """A validated study file (the fields of docs/formats.md, ``csa.study/1``).

    ``population`` maps each parameter of :data:`csa_cli.study.population.FIELDS` that
    the file sets to a float or a Distribution; ``doc`` is the document as read (what
    the study directory's hash is made of, less ``session``); ``session`` is the
    optional ``session:`` section of ``csa study session``
    (:class:`~csa_cli.study.session_spec.SessionSpec`).
    """

    path: Path
    name: str
    seed: int
    tasks: tuple[StudyTask, ...]
    conditions: tuple[str, ...]
    participants: int
    trials: int
    order: str
    variability: str
    population: dict
    logs: tuple[str, ...]
    until: float | None
    compare: Path | None
    tlx: Path | None
    doc: dict
    session: object = None  # a SessionSpec (csa_cli.study.session_spec) or None
    report: dict | None = None  # the report's options (REPORT_DEFAULTS' keys)


def load_study(path: str | Path) -> Study:
    """Read and check a study file (and the tasks and models it names)."""
    from .. import conditions as registry
    from ..files.task_world import number_field
    from ..logs.logger import FORMATS as LOG_FORMATS

    path = Path(path)
    src = str(path)
    doc = load_yaml(path)
    check_mapping(doc, src, "")
    check_plain(doc, src, "")
    check_format(doc, src, FORMAT)
    check_keys(doc, src, "", _KEYS, _OPTIONAL)
    base = path.resolve().parent
    name = check_str(doc.get("name", path.stem), src, "name")
    seed = check_int(doc.get("seed", 0), src, "seed", 0, 2**32 - 1)
    tasks = tuple(
        _task(t, src, join("tasks", i), base)
        for i, t in enumerate(check_list(doc["tasks"], src, "tasks", 1))
    )
    seen: dict[str, int] = {}
    for i, t in enumerate(tasks):
        if t.name in seen:
            raise FormatError(
                src, f"task '{t.name}' is also tasks[{seen[t.name]}] (run directories are "
                "named by the task: give each task once)", join("tasks", i),
            )  # fmt: skip
        seen[t.name] = i
    conds = check_list(doc["conditions"], src, "conditions", 1)
    for i, c in enumerate(conds):
        check_str(c, src, join("conditions", i), registry.names())
        if c in conds[:i]:
            raise FormatError(src, f"condition '{c}' is given twice", join("conditions", i))
    participants = check_int(doc["participants"], src, "participants", 1, MAX_PARTICIPANTS)
    trials = check_int(doc["trials"], src, "trials", 1, MAX_TRIALS)
    order = check_str(doc.get("order", "latin_square"), src, "order", ORDERS)
    variability = check_str(
        doc.get("variability", "per_participant"), src, "variability", VARIABILITY_DRAWS
    )
    pop_doc = check_mapping(doc.get("population", {}), src, "population")
    check_keys(pop_doc, src, "population", (), tuple(FIELDS))
    population = {
        k: number_field(v, src, join("population", k), FIELDS[k][0]) for k, v in pop_doc.items()
    }
    logs = check_list(doc.get("logs", ["mcap"]), src, "logs")
    for i, f in enumerate(logs):
        check_str(f, src, join("logs", i), tuple(LOG_FORMATS))
    until = doc.get("until")
    if until is not None:
        until = check_float(until, src, "until", 0.0, lo_open=True)
    compare = _file(doc.get("compare"), src, "compare", base)
    tlx = _file(doc.get("tlx"), src, "tlx", base)
    report = _report_options(doc.get("report"), src)
    session = None
    if "session" in doc:
        from .session_spec import load_session

        session = load_session(doc["session"], src, base, tuple(conds))
    return Study(
        path.resolve(), name, seed, tasks, tuple(conds), participants, trials, order,
        variability, population, tuple(dict.fromkeys(logs)), until, compare, tlx, doc,
        session, report,
    )  # fmt: skip


def _report_options(section, src: str) -> dict:
    """``report:`` checked: ``paired_tests`` (t, wilcoxon, auto, or absent: none),
    ``correction`` and ``figure_formats``, as ``csa report`` takes them."""
    from ..report.build import FIGURE_FORMATS
    from ..report.stats import CORRECTIONS, TESTS

    out = dict(REPORT_DEFAULTS)
    if section is None:
        return out
    check_mapping(section, src, "report")
    check_keys(section, src, "report", (), tuple(REPORT_DEFAULTS))
    if "paired_tests" in section:
        out["paired_tests"] = check_str(section["paired_tests"], src, "report.paired_tests",
                                        TESTS)  # fmt: skip
    if "correction" in section:
        out["correction"] = check_str(section["correction"], src, "report.correction",
                                      CORRECTIONS)  # fmt: skip
    if "figure_formats" in section:
        fmts = check_list(section["figure_formats"], src, "report.figure_formats", min_len=1)
        out["figure_formats"] = tuple(dict.fromkeys(
            check_str(f, src, join("report.figure_formats", i), FIGURE_FORMATS)
            for i, f in enumerate(fmts)
        ))  # fmt: skip
    return out


def _file(value, src: str, fld: str, base: Path) -> Path | None:
    if value is None:
        return None
    p = base / check_path(value, src, fld)
    if not p.is_file():
        raise FormatError(src, f"no such file: {p}", fld)
    return p


def _task(value, src: str, fld: str, base: Path) -> StudyTask:
    """``{task: FILE}`` or ``{model: FILE}``, or a bare path (``.model``: a model)."""
    from ..files.model_file import load_model
    from ..files.task_file import load_task

    if isinstance(value, str):
        value = {"model" if value.endswith(".model") else "task": value}
    check_mapping(value, src, fld)
    given = [k for k in ("task", "model") if k in value]
    if len(given) != 1:
        raise FormatError(src, "expected {task: FILE} or {model: FILE}", fld)
    key = given[0]
    check_keys(value, src, fld, (key,))
    p = (base / check_path(value[key], src, join(fld, key))).resolve()
    if not p.is_file():
        raise FormatError(src, f"no such {key} file: {p}", join(fld, key))
    try:
        name = load_task(p).name if key == "task" else load_model(p).task.name
    except CsaError as exc:
        raise FormatError(src, f"the {key} file is not valid: {exc.format()}",
                          join(fld, key)) from None  # fmt: skip
    return StudyTask(name, p, key == "task")
