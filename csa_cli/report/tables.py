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
    "~": r"\textasciitilde{}",
    "^": r"\textasciicircum{}",
    "<": r"\textless{}",
    ">": r"\textgreater{}",
    "|": r"\textbar{}",
}


def tex(s: str) -> str:
    """``s`` as LaTeX text: every special character escaped."""
    return "".join(_TEX.get(ch, ch) for ch in str(s))


#: A quality key's trailing ``_<suffix>`` and the unit it declares (``peak_force_n``:
#: N, ``largest_gap_mm``: mm). Keys name their unit this way (docs/tasks.md).
UNIT_SUFFIXES = {
    "mm": "mm", "m": "m", "n": "N", "nm": "N m", "s": "s", "ms": "ms", "deg": "deg",
    "rad": "rad", "hz": "Hz", "pct": "%", "ticks": "ticks",
}  # fmt: skip
#: The NASA-TLX subscales' names as the instrument gives them.
TLX_NAMES = {
    "mental": "Mental demand", "physical": "Physical demand", "temporal": "Temporal demand",
    "performance": "Performance", "effort": "Effort", "frustration": "Frustration",
    "RTLX": "Raw TLX", "weighted TLX": "Weighted TLX",
}  # fmt: skip
QUALITY_PREFIX = "quality: "


def human_name(measure: str) -> str:
    """A measure key as a paper's row label, with its unit.

    The report's own measures keep their names, capitalised (``input time (s)``:
    ``Input time (s)``); a quality key (``quality: peak_force_n``) reads as words, its
    unit taken from its trailing suffix (``Peak force (N)``, :data:`UNIT_SUFFIXES`),
    a dotted key's parts joined by a colon; a TLX scale gets the instrument's name.
    """
    if measure in TLX_NAMES:
        return TLX_NAMES[measure]
    if not measure.startswith(QUALITY_PREFIX):
        return measure[:1].upper() + measure[1:]
    parts = []
    unit = ""
    for part in measure[len(QUALITY_PREFIX) :].split("."):
        words = part.split("_")
        if len(words) > 1 and words[-1].lower() in UNIT_SUFFIXES:
            unit = UNIT_SUFFIXES[words.pop().lower()]
        parts.append(" ".join(w for w in words if w))
    text = ": ".join(parts)
    text = text[:1].upper() + text[1:]
    return f"{text} ({unit})" if unit else text


def row_decimals(measure: str, cells) -> int | None:
    """The decimals of one table row, the same for every cell's mean and SD: times
    and TLX ratings 1 (as the paper prints them); other measures enough for 3
    significant digits of the row's largest mean, 0 to 4; None for the run counts."""
    if measure == "runs (n)":
        return None
    if measure.endswith("(s)") or measure in TLX_MEASURES:
        return 1
    means = [abs(c.mean) for c in cells if c.n and math.isfinite(c.mean)]
    big = max(means, default=0.0)
    if big == 0:
        return 2
    return int(min(4, max(0, 2 - math.floor(math.log10(big)))))


def fmt_fixed(c: Cell, decimals: int | None) -> str:
    """'mean (SD)' at ``decimals`` (None: the count n); '-' for no value or SD."""
    if decimals is None:
        return str(c.n)
    if c.n == 0 or not math.isfinite(c.mean):
        return "-"
    sd = f"{c.sd:.{decimals}f}" if math.isfinite(c.sd) else "-"
    return f"{c.mean:.{decimals}f} ({sd})"


#: The labels of table.tex's tables, for \ref.
TEX_LABELS = {"table": "tab:csa-table1", "tlx": "tab:csa-tlx", "tests": "tab:csa-tests"}


def _tex_table(table: Table, caption: str, label: str, first: str) -> list[str]:
    cols = table.conditions
    out = [
        r"\begin{table}[t]",
        r"\centering",
        rf"\caption{{{tex(caption)}}}",
        rf"\label{{{label}}}",
        r"\begin{tabular}{ll" + "c" * len(cols) + "}",
        r"\toprule",
        f"{first} & Measure & " + " & ".join(c.capitalize() for c in cols) + r" \\",
    ]
    last = None
    for task, m, cells in table.rows:
        if task != last:
            out.append(r"\midrule")
        shown = tex(task[:1].upper() + task[1:]) if task != last else ""
        last = task
        dec = row_decimals(m, [cells[c] for c in cols])
        vals = " & ".join(tex(fmt_fixed(cells[c], dec)) for c in cols)
        out.append(f"{shown} & {tex(human_name(m))} & {vals} " + r"\\")
    out += [r"\bottomrule", r"\end{tabular}", r"\end{table}", ""]
    return out


def same_decimals(values: list[float]) -> list[str]:
    """``values`` at one number of decimals: 3 significant digits of the largest."""
    big = max((abs(v) for v in values if math.isfinite(v)), default=0.0)
    dec = 2 if big == 0 else int(min(6, max(0, 2 - math.floor(math.log10(big)))))
    return [f"{v:.{dec}f}" for v in values]


def _tex_p(p: float) -> str:
    if not math.isfinite(p):
        return "--"
    return r"$<$0.001" if p < 0.001 else f"{p:.3f}"


def _tex_tests(rows: list[dict], caption: str) -> list[str]:
    out = [
        r"\begin{table}[t]",
        r"\centering",
        r"\small",
        rf"\caption{{{tex(caption)}}}",
        rf"\label{{{TEX_LABELS['tests']}}}",
        r"\begin{tabular}{lllrlrrrrr}",
        r"\toprule",
        r"Task & Measure & Conditions & $n$ & Test & Statistic & $p$ & $p_\mathrm{adj}$ & "
        r"Effect & Mean diff.\ [95\,\% CI] \\",
        r"\midrule",
    ]
    for r in rows:
        test = {"paired t": "t", "Wilcoxon signed-rank": "W"}.get(r["test"], "--")
        if math.isfinite(r["statistic"]):
            df = f"({r['df']:.0f})" if math.isfinite(r["df"]) else ""
            stat = f"${r['statistic_name']}{df} = {r['statistic']:.2f}$"
            eff = "$d_z" if r["effect_name"] == "d_z" else "$r_\\mathrm{rb}"
            eff += f" = {r['effect']:.2f}$"
            mean, lo, hi = same_decimals([r["mean_diff"], r["ci_low"], r["ci_high"]])
            diff = f"{mean} [{lo}, {hi}]"
        else:
            stat = eff = "--"
            diff = f"{r['mean_diff']:.3g}" if math.isfinite(r["mean_diff"]) else "--"
        p_adj = _tex_p(r["p_adjusted"]) + (r["mark"] if r["mark"] else "")
        out.append(
            f"{tex(r['task'])} & {tex(human_name(r['measure']))} & "
            f"{r['a'][:3]}.\\ vs {r['b'][:3]}. & {r['n']} & {test} & {stat} & "
            f"{_tex_p(r['p'])} & {p_adj} & {eff} & {tex(diff)} " + r"\\"
        )
    out += [r"\bottomrule", r"\end{tabular}", r"\end{table}", ""]
    return out


def table_tex(
    table: Table,
    caption: str,
    tlx: Table | None = None,
    tlx_caption: str = "",
    tests: list[dict] | None = None,
    tests_caption: str = "",
) -> str:
    """table.tex: Table I, and the TLX table and the paired tests when given, each a
    ``table`` float with its ``\\label`` (:data:`TEX_LABELS`), rows labelled by
    :func:`human_name`, each row's cells at one precision (:func:`row_decimals`).
    Needs ``\\usepackage{booktabs}``."""
    out = [r"% written by csa report; needs \usepackage{booktabs}"]
    out += _tex_table(table, caption, TEX_LABELS["table"], "Task")
    if tlx is not None and tlx.rows:
        out += _tex_table(tlx, tlx_caption, TEX_LABELS["tlx"], "Task")
    if tests:
        out += _tex_tests(tests, tests_caption)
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


#: tests.csv's columns, each a key of a :func:`csa_cli.report.stats.paired_tests` row.
TEST_COLUMNS = (
    "task", "measure", "a", "b", "n", "test", "chosen", "statistic_name", "statistic",
    "df", "p", "p_adjusted", "correction", "mark", "effect_name", "effect", "mean_diff",
    "ci_low", "ci_high", "ci_method", "note",
)  # fmt: skip
_TEST_HEADER = {"a": "condition_a", "b": "condition_b"}


def tests_csv(rows: list[dict]) -> str:
    """tests.csv: one row per comparison, numbers to 6 significant digits ("" for none)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([_TEST_HEADER.get(c, c) for c in TEST_COLUMNS])
    for r in rows:
        w.writerow([_num(r[c]) if isinstance(r[c], float) else r[c] for c in TEST_COLUMNS])
    return buf.getvalue()
