"""Aggregates (n, mean, SD per task x condition) and their tables: Markdown, CSV, LaTeX."""

from __future__ import annotations

import csv
import io
import math
from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from ..logs.schema import CONDITIONS
from .runs import RunMeasures
from .tlx import SCALES, TlxData

#: Tasks in the paper's order; other task names follow alphabetically.
TASK_ORDER = ("fasteners", "rivets", "riveting", "polishing", "layup")
INPUT = "input time (s)"
TOTAL = "total time (s)"
PASSED = "passed (fraction)"
TLX_MEASURES = ("RTLX", "weighted TLX") + SCALES


@dataclass(frozen=True)
class Cell:
    n: int
    mean: float
    sd: float  # sample SD (ddof = 1); NaN for n < 2


def cell(values: list[float]) -> Cell:
    a = np.asarray([v for v in values if math.isfinite(v)], dtype=float)
    if len(a) == 0:
        return Cell(0, math.nan, math.nan)
    return Cell(len(a), float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else math.nan)


def task_order(tasks) -> list[str]:
    tasks = set(tasks)
    known = [t for t in TASK_ORDER if t in tasks]
    return known + sorted(tasks - set(known))


def conditions_present(conds) -> list[str]:
    """The conditions that occur, in the declared order (manual, divisible, corrective)."""
    have = set(conds)
    return [c for c in CONDITIONS if c in have]


@dataclass
class Table:
    """rows: (task, measure, {condition: Cell}); conditions: the columns, in order."""

    conditions: list[str]
    rows: list[tuple[str, str, dict[str, Cell]]]


def run_table(runs: list[RunMeasures]) -> Table:
    """Table I: per task, input time, total time, then the quality scores; complete runs."""
    use = [r for r in runs if r.complete]
    conds = conditions_present(r.condition for r in runs)
    rows = []
    for task in task_order(r.task for r in runs):
        mine = [r for r in use if r.task == task]
        vals: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
        qnames: list[str] = []
        for r in mine:
            vals[INPUT][r.condition].append(r.input_time_s)
            vals[TOTAL][r.condition].append(r.total_time_s)
            for k, v in r.quality.items():
                name = PASSED if k == "passed" else f"quality: {k}"
                if name not in qnames:
                    qnames.append(name)
                vals[name][r.condition].append(v)
        qnames.sort(key=lambda m: (m != PASSED, m))
        rows.append(
            (task, "runs (n)", {c: Cell(len(vals[INPUT][c]), math.nan, math.nan) for c in conds})
        )
        for m in [INPUT, TOTAL] + qnames:
            rows.append((task, m, {c: cell(vals[m][c]) for c in conds}))
    return Table(conds, rows)


def tlx_table(tlx: TlxData, tasks_hint: list[str] | None = None) -> Table:
    conds = conditions_present(r.condition for r in tlx.responses)
    tasks = task_order({r.task for r in tlx.responses} | set(tasks_hint or []))
    rows = []
    for task in tasks:
        mine = [r for r in tlx.responses if r.task == task]
        if not mine:
            continue
        for m in TLX_MEASURES:
            cells = {}
            for c in conds:
                rs = [r for r in mine if r.condition == c]
                if m == "RTLX":
                    v = [r.raw for r in rs]
                elif m == "weighted TLX":
                    v = [r.weighted for r in rs if r.weighted is not None]
                else:
                    v = [r.ratings[m] for r in rs]
                cells[c] = cell(v)
            if m == "weighted TLX" and not any(x.n for x in cells.values()):
                continue
            rows.append((task, m, cells))
    return Table(conds, rows)


def fmt(measure: str, c: Cell) -> str:
    """'mean (SD)' as the paper prints it: times to 0.1 s, other measures 3 digits."""
    if measure == "runs (n)":
        return str(c.n)
    if c.n == 0:
        return "-"
    f = (
        (lambda x: f"{x:.1f}")
        if measure.endswith("(s)") or measure in TLX_MEASURES
        else (lambda x: f"{x:.3g}")
    )
    return f"{f(c.mean)} ({f(c.sd) if math.isfinite(c.sd) else '-'})"


def table_csv(table: Table) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["task", "measure", *table.conditions])
    for task, m, cells in table.rows:
        w.writerow([task, m, *(fmt(m, cells[c]) for c in table.conditions)])
    return buf.getvalue()


def long_csv(table: Table) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["task", "measure", "condition", "n", "mean", "sd"])
    for task, m, cells in table.rows:
        if m == "runs (n)":
            continue
        for c in table.conditions:
            x = cells[c]
            w.writerow([task, m, c, x.n, _num(x.mean), _num(x.sd)])
    return buf.getvalue()


def _num(x: float) -> str:
    return "" if not math.isfinite(x) else f"{x:.6g}"


def md_cell(value) -> str:
    """Text for one cell of a Markdown table: ``|`` escaped and line breaks as spaces, so
    a task, measure or participant name cannot split a row or shift its columns."""
    return " ".join(str(value).split()).replace("|", "\\|")


def table_markdown(table: Table) -> str:
    head = ["task", "measure", *table.conditions]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    last = None
    for task, m, cells in table.rows:
        shown = md_cell(task) if task != last else ""
        last = task
        lines.append(
            "| "
            + " | ".join([shown, md_cell(m), *(fmt(m, cells[c]) for c in table.conditions)])
            + " |"
        )
    return "\n".join(lines)


_TEX = {
    "\\": r"\textbackslash{}",
    "&": r"\&",
    "%": r"\%",
    "_": r"\_",
    "#": r"\#",
    "$": r"\$",
    "{": r"\{",
    "}": r"\}",
}


def _tex(s: str) -> str:
    return "".join(_TEX.get(ch, ch) for ch in s)


def table_tex(table: Table, caption: str) -> str:
    cols = table.conditions
    out = [
        r"% written by csa report; needs \usepackage{booktabs}",
        r"\begin{table}[t]",
        r"\centering",
        rf"\caption{{{_tex(caption)}}}",
        r"\begin{tabular}{ll" + "c" * len(cols) + "}",
        r"\toprule",
        "Task & Metric & " + " & ".join(c.capitalize() for c in cols) + r" \\",
    ]
    last = None
    for task, m, cells in table.rows:
        if task != last:
            out.append(r"\midrule")
        shown = _tex(task.capitalize()) if task != last else ""
        last = task
        vals = " & ".join(_tex(fmt(m, cells[c])) for c in cols)
        out.append(f"{shown} & {_tex(m[0].upper() + m[1:])} & {vals} " + r"\\")
    out += [r"\bottomrule", r"\end{tabular}", r"\end{table}", ""]
    return "\n".join(out)


def runs_csv(runs: list[RunMeasures]) -> str:
    qkeys: list[str] = []
    for r in runs:
        for k in r.quality:
            if k not in qkeys:
                qkeys.append(k)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        [
            "run",
            "task",
            "condition",
            "participant",
            "trial",
            "complete",
            "input_time_s",
            "total_time_s",
            "input_criterion",
            *qkeys,
        ]
    )
    for r in runs:
        w.writerow(
            [
                r.name,
                r.task,
                r.condition,
                r.participant,
                r.trial,
                "yes" if r.complete else "no",
                f"{r.input_time_s:.4f}",
                f"{r.total_time_s:.4f}",
                r.criterion,
                *(_num(r.quality[k]) if k in r.quality else "" for k in qkeys),
            ]
        )
    return buf.getvalue()


def tests_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        ["task", "measure", "condition_a", "condition_b", "n", "test", "statistic", "p", "note"]
    )
    for r in rows:
        w.writerow(
            [
                r["task"],
                r["measure"],
                r["a"],
                r["b"],
                r["n"],
                r["test"],
                _num(r["statistic"]),
                _num(r["p"]),
                r["note"],
            ]
        )
    return buf.getvalue()
