"""``make_report``: read runs (+ TLX), write the report directory atomically."""

from __future__ import annotations

import os
import shutil
import tempfile
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

from ..errors import CsaError
from ..files.atomic import current_umask, exists, os_reason
from .measures import MeasureOptions
from .outdir import check_out, swap
from .runs import RunMeasures, read_run, run_measures
from .tables import (
    INPUT,
    TOTAL,
    long_csv,
    md_cell,
    run_table,
    runs_csv,
    table_csv,
    table_markdown,
    table_tex,
    tests_csv,
    tlx_table,
)
from .tlx import SCALES

CAPTION = "Input and total time for each task. Values denote mean (SD)."
TLX_CAPTION = "NASA-TLX per task and condition (0-100, lower is better). Values denote mean (SD)."
TESTS_CAPTION = (
    "Paired tests between conditions, across participants. Mean diff.: mean of the first "
    "condition minus the second, with its 95 % CI; p_adj corrected across the report's "
    "comparisons; * p_adj < 0.05, ** < 0.01, *** < 0.001."
)
EXAMPLE_BANNER = (
    "**EXAMPLE DATA: the NASA-TLX responses are marked as example data; they are not "
    "study results.**"
)


#: The figures' file formats (``csa report --figure-format``), in the order report.md
#: prefers them.
FIGURE_FORMATS = ("png", "svg", "pdf")


@dataclass(frozen=True)
class ReportOptions:
    measures: MeasureOptions = MeasureOptions()
    paired_tests: str | None = None  # None, "t", "wilcoxon" or "auto"
    run_figures: bool = True
    compare: str | None = None  # a csa.reference/1 table printed beside the runs'
    correction: str = "holm"  # of the paired tests' p: "holm", "bonferroni" or "none"
    figure_formats: tuple[str, ...] = ("png",)  # of "png", "svg", "pdf"


@dataclass
class ReportResult:
    out_dir: Path
    n_runs: int
    n_incomplete: int
    warnings: list[str]
    files: list[str]
    tests: list[dict] | None = None  # the paired tests' rows (stats.paired_tests)


def make_report(
    run_dirs: list[str | Path],
    out_dir: str | Path,
    tlx_path: str | Path | None = None,
    options: ReportOptions = ReportOptions(),
    force: bool = False,
) -> ReportResult:
    """Read every run (and TLX CSV), then write report.md, table.csv, table.tex,
    measures.csv, runs.csv, [tlx.csv, tests.csv] and PNG figures into ``out_dir``.

    All input is read and validated before anything is written; the directory is built
    beside ``out_dir`` and renamed onto it, so a failure leaves no partial report.
    An existing ``out_dir`` must be an earlier report (its ``.csa-output.json``), or
    ``force`` given; either way only the report's own entries are replaced and
    anything else in it is kept (:mod:`csa_cli.files.outdir`).
    """
    _check_options(options)
    out = Path(out_dir)
    exists(out)  # (a name too long for the file system: one error line)
    if out.is_symlink():  # the report replaces the directory the link points to
        out = out.resolve()
    claimed = check_out(out, force)
    _check_distinct(run_dirs)
    runs, pngs = _read_runs(run_dirs, _names(run_dirs), options)
    tasks = {r.task for r in runs}
    warnings = [w for r in runs for w in r.warnings]
    tlx = None
    if tlx_path is not None:
        from .tlx import read_tlx

        tlx = _tlx_of_runs(read_tlx(tlx_path), runs, warnings)
    incomplete = [r for r in runs if not r.complete]
    if incomplete:
        warnings.append(
            f"{len(incomplete)} incomplete run(s) left out of the aggregates: "
            + ", ".join(r.name for r in incomplete)
        )
    reference = None
    if options.compare is not None:
        from .compare import read_reference

        reference = read_reference(options.compare)
    table = run_table(runs)
    ttable = tlx_table(tlx, sorted(tasks)) if tlx else None
    tests = None
    if options.paired_tests:
        from .stats import paired_tests

        vals = []
        for r in runs:
            if r.complete:
                vals.append((r.task, INPUT, r.condition, r.participant, r.input_time_s))
                vals.append((r.task, TOTAL, r.condition, r.participant, r.total_time_s))
        if tlx:
            for x in tlx.responses:
                vals.append((x.task, "RTLX", x.condition, x.participant, x.raw))
            for x in tlx.responses:  # the subscales after RTLX: the TLX figure's marks
                for s in SCALES:
                    vals.append((x.task, s, x.condition, x.participant, x.ratings[s]))
        tests = paired_tests(vals, options.paired_tests, options.correction)

    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
        os.chmod(tmp, 0o777 & ~current_umask())  # mkdtemp's is 0700; a directory's usual mode
    except OSError as exc:
        raise CsaError(str(out), f"cannot write the report here: {os_reason(exc)}") from None
    try:
        files = _write(tmp, runs, pngs, table, ttable, tlx, tests, warnings, options,
                       reference)  # fmt: skip
        swap(tmp, out, claimed)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise CsaError(str(out), f"cannot write the report: {os_reason(exc)}") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ReportResult(out, len(runs), len(incomplete), warnings, files, tests)


def _check_options(options: ReportOptions) -> None:
    """The options a caller of make_report (not only the command line) may get wrong."""
    from .stats import CORRECTIONS, TESTS

    bad = [f for f in options.figure_formats if f not in FIGURE_FORMATS]
    if bad or not options.figure_formats:
        raise CsaError("figure_formats", f"expected some of {', '.join(FIGURE_FORMATS)}, "
                       f"got {list(options.figure_formats)}")  # fmt: skip
    if options.paired_tests is not None and options.paired_tests not in TESTS:
        raise CsaError("paired_tests", f"expected one of {', '.join(TESTS)}, got "
                       f"{options.paired_tests!r}")  # fmt: skip
    if options.correction not in CORRECTIONS:
        raise CsaError("correction", f"expected one of {', '.join(CORRECTIONS)}, got "
                       f"{options.correction!r}")  # fmt: skip


def _tlx_of_runs(tlx, runs, warnings: list[str]):
    """The TLX responses of the runs' tasks, participants (when the runs name any) and
    conditions; the others are left out with one note in ``warnings`` (a TLX file of a
    whole study read beside a few of its runs). None when no response is left."""
    from dataclasses import replace

    keys = {
        "task": {r.task for r in runs},
        "participant": {r.participant for r in runs if r.participant},
        "condition": {r.condition for r in runs},
    }
    kept, left = [], {k: set() for k in keys}
    for x in tlx.responses:
        out = [k for k, have in keys.items() if have and getattr(x, k) not in have]
        for k in out:
            left[k].add(getattr(x, k))
        if not out:
            kept.append(x)
    if len(kept) < len(tlx.responses):
        which = "; ".join(f"{k} {', '.join(sorted(v))}" for k, v in left.items() if v)
        warnings.append(
            f"{tlx.source}: {len(tlx.responses) - len(kept)} TLX row(s) left out, not of "
            f"these runs ({which})"
        )
    return replace(tlx, responses=kept) if kept else None


def _names(run_dirs) -> list[str]:
    """A unique name per run (its directory's, or its .mcap file's stem), in order: a
    name already taken gets -2, -3, ... (the first free one: a run may itself be named
    X-2), so no two runs share a table row's name or a figure's file."""
    bases = []
    for rd in run_dirs:
        p = Path(rd)
        base = (p.stem if p.suffix == ".mcap" else p.name) or "run"
        if p.suffix == ".mcap" and p.stem == "log":
            base = p.parent.name
        bases.append(base)
    # each name's first run keeps it; the others take the first suffix no run has
    first = {b: i for i, b in reversed(list(enumerate(bases)))}
    used, names = set(bases), []
    for i, base in enumerate(bases):
        name, k = base, 1
        if first[base] != i:
            while name in used:
                k += 1
                name = f"{base}-{k}"
            used.add(name)
        names.append(name)
    return names


def _check_distinct(run_dirs) -> None:
    """The same log given twice (a run directory and its log.mcap, a path written two
    ways) would count one run twice: refused."""
    seen: dict[Path, str] = {}
    for rd in run_dirs:
        p = Path(rd)
        log = p / "log.mcap" if p.is_dir() else p
        try:
            key = log.resolve()
        except OSError:
            continue  # (read_run names what is wrong with it)
        if key in seen:
            raise CsaError(str(rd), f"the same run log as '{seen[key]}', given twice")
        seen[key] = str(rd)


def _write(tmp, runs, pngs, table, ttable, tlx, tests, warnings, options,
           reference=None) -> list[str]:  # fmt: skip
    from . import figures

    files = {}
    compared = None
    if reference is not None:
        from .compare import comparison, comparison_csv, comparison_markdown

        rows = comparison(table, reference)
        files["comparison.csv"] = comparison_csv(rows)
        compared = comparison_markdown(rows, reference)
    files["table.csv"] = table_csv(table)
    files["table.tex"] = table_tex(table, CAPTION, ttable, TLX_CAPTION, tests, TESTS_CAPTION)
    files["measures.csv"] = long_csv(table)
    files["runs.csv"] = runs_csv(runs)
    if ttable:
        files["tlx.csv"] = long_csv(ttable)
    if tests is not None:
        files["tests.csv"] = tests_csv(tests)
    formats = options.figure_formats
    marks = _marks_note(tests)
    figs = []  # (the files of one figure, its caption)
    if table.rows:
        names = figures.times_figure(tmp / "times", table, tests, formats)
        figs.append(
            (
                names,
                "Input time and total time per task and condition (mean; error bars are SD)."
                + marks,
            )
        )
    if ttable and ttable.rows:
        names = figures.tlx_figure(tmp / "tlx", ttable, tlx.example, tests, formats)
        figs.append(
            (
                names,
                "NASA-TLX subscales and raw TLX per task and condition "
                "(mean; error bars are SD). Lower is better on every scale; the "
                "performance scale runs from perfect (0) to failure (100)."
                + marks
                + (" EXAMPLE DATA, not study results." if tlx.example else ""),
            )
        )
    run_figs = []  # the first format's file of each run (report.md links it)
    run_files = []
    if pngs is not None:
        (tmp / "runs").mkdir()
        for r, by_fmt in zip(runs, pngs, strict=True):
            for k, fmt in enumerate(formats):
                run_files.append(f"runs/{r.name}.{fmt}")
                (tmp / run_files[-1]).write_bytes(by_fmt[fmt])
                if k == 0:
                    run_figs.append(run_files[-1])
    files["report.md"] = _markdown(
        runs, table, ttable, tlx, tests, warnings, options.measures, figs, run_figs, compared
    )
    for name, text in files.items():
        (tmp / name).write_text(text, encoding="utf-8")
    return sorted(list(files) + [f for names, _ in figs for f in names] + run_files)


def _marks_note(tests) -> str:
    """The figures' caption on their significance marks."""
    if tests is None:
        return ""
    how = {"holm": "Holm-corrected ", "bonferroni": "Bonferroni-corrected ", "none": ""}
    corr = next((r["correction"] for r in tests if r["correction"]), "none")
    return (
        f" Brackets: paired tests between two conditions, {how[corr]}p < 0.05 (*), "
        "< 0.01 (**), < 0.001 (***)."
    )


def _markdown(runs, table, ttable, tlx, tests, warnings, m, figs, run_figs,
              compared=None) -> str:  # fmt: skip
    lines = ["# csa report", ""]
    if tlx is not None and tlx.example:
        lines += [EXAMPLE_BANNER, ""]
    if warnings:
        lines += ["## Warnings", ""] + [f"- {w}" for w in warnings] + [""]
    n_ok = sum(r.complete for r in runs)
    lines += [
        f"{len(runs)} run(s), {n_ok} complete (only complete runs enter the aggregates).",
        "",
        "## Input and total time (Table I)",
        "",
        CAPTION + " SD is the sample standard deviation (n - 1); '-' where n < 2.",
        "",
        table_markdown(table),
        "",
        "Input time (Eq. 8-9): in the corrective condition the device counts as giving "
        f"input while displaced from neutral by more than d = {m.threshold_d:.4g} of its "
        "normalised range (5 mm of the Omega 3's ~75 mm half-range by default; a held, "
        "stationary displacement counts); in the manual and divisible conditions while the "
        f"hand/device speed exceeds v_alpha = {m.v_alpha:g} m/s "
        + (
            f"after a 2nd-order Butterworth low-pass at {m.filter_hz:g} Hz run forward "
            "and backward (zero phase)"
            if m.filter_hz > 0
            else "(unfiltered: --filter-hz 0)"
        )
        + ". Total time: the time covered by the run's ticks.",
        "",
    ]
    if compared is not None:
        lines += compared
    if ttable is not None:
        lines += ["## NASA-TLX", ""]
        if tlx.example:
            lines += [EXAMPLE_BANNER, ""]
        lines += [
            "Raw TLX (RTLX) is the mean of the six subscales; weighted TLX is the sum of "
            "weight x rating over 15 (only where weights were given). Lower is better on "
            "every scale: performance runs from perfect (0) to failure (100), as in the "
            "paper.",
            "",
            table_markdown(ttable),
            "",
        ]
    if tests is not None:
        from .stats import tests_markdown

        lines += tests_markdown(tests)
    if figs:
        lines += ["## Figures", ""]
        for names, cap in figs:
            f = names[0]
            also = ", ".join(f"[{x}]({x})" for x in names[1:])
            lines += [f"![{f}]({f})", "", cap + (f" Also as {also}." if also else ""), ""]
    lines += [
        "## Runs",
        "",
        "| run | task | condition | participant | trial | complete | "
        "input time (s) | total time (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in runs:
        name = md_cell(r.name)
        png = f"runs/{r.name}.png"
        link = f"[{name}]({urllib.parse.quote(png)})" if png in run_figs else name
        lines.append(
            f"| {link} | {md_cell(r.task)} | {r.condition} | {md_cell(r.participant)} | "
            f"{md_cell(r.trial)} | "
            f"{'yes' if r.complete else 'NO'} | {r.input_time_s:.2f} | "
            f"{r.total_time_s:.2f} |"
        )
    lines.append("")
    return "\n".join(lines)


_JOB: tuple | None = None  # (run_dirs, names, options) for forked workers


def _read_one(i: int):
    """Read, measure and (with run figures) draw run ``i``: (RunMeasures, {format:
    the figure's bytes} or None), or the CsaError's (class, source, message, field) to
    raise in the parent (a CsaError does not survive pickling)."""
    run_dirs, names, options = _JOB
    try:
        run = read_run(run_dirs[i])
        r = run_measures(run, names[i], options.measures)
    except CsaError as exc:
        return None, (type(exc), exc.source, exc.message, exc.field)
    png = None
    if options.run_figures:
        from . import figures

        note = f"{r.task}, {r.condition}, input {r.input_time_s:.2f} s of {r.total_time_s:.2f} s"
        png = figures.run_figure_bytes(r.name, run.ticks, r.active, note,
                                       options.figure_formats)  # fmt: skip
    r.run = r.active = None  # the ticks stay in the worker: the report needs the measures
    return r, png


def _read_runs(run_dirs, names, options) -> tuple[list[RunMeasures], list[dict] | None]:
    """Every run's measures and, with ``options.run_figures``, its figure's bytes per
    format,
    in the order given; the first bad run (in that order) raises its CsaError.

    Many runs are read, measured and drawn by forked worker processes (reading a run
    and drawing its figure is CPU-bound, and matplotlib is single-threaded):
    they inherit the run list instead of receiving it and send back only the measures
    and the PNG; matplotlib (and scipy.signal) are imported before forking, once. The
    results are the same either way.
    """
    import multiprocessing as mp

    global _JOB
    _JOB = (list(run_dirs), names, options)
    try:
        workers = min(len(names) // 4, os.cpu_count() or 1, 4)
        if workers >= 2 and "fork" in mp.get_all_start_methods():
            import scipy.signal  # noqa: F401 - for the workers' filters

            from . import figures  # noqa: F401 - matplotlib, for the workers' figures

            with mp.get_context("fork").Pool(workers, _init_worker) as pool:
                results = _collect(pool.imap(_read_one, range(len(names))))
        else:
            results = _collect(map(_read_one, range(len(names))))
    finally:
        _JOB = None
    runs = [r for r, _png in results]
    return runs, [png for _r, png in results] if options.run_figures else None


def _init_worker() -> None:
    """Default signal dispositions in a worker: a SIGTERM handler the parent had (SDL
    installs one once pygame is initialised, turning SIGTERM into an event) must not
    keep Pool.terminate from ending the worker; Ctrl-C is for the parent to handle."""
    import signal

    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _collect(results) -> list:
    out = []
    for r, extra in results:
        if r is None:
            cls, source, message, field = extra
            raise cls(source, message, field)
        out.append((r, extra))
    return out
