"""The ``csa report`` command (registered by ``csa_cli.cli`` as ``report``)."""

from __future__ import annotations

import click

from ..errors import CsaError


def parse_formats(values) -> tuple[str, ...]:
    """``--figure-format`` values (each a format or a comma list; none: png) as formats
    in FIGURE_FORMATS' order, each once; a CsaError naming a value that is not one."""
    from .build import FIGURE_FORMATS

    got = []
    for v in values:
        for part in str(v).split(","):
            f = part.strip().lower()
            if f not in FIGURE_FORMATS:
                raise CsaError("--figure-format", f"expected {', '.join(FIGURE_FORMATS)} or a "
                               f"comma list of them, got '{part.strip()}'")  # fmt: skip
            got.append(f)
    return tuple(f for f in FIGURE_FORMATS if f in got) or ("png",)


@click.command("report")
@click.argument("run_dirs", nargs=-1, required=True, type=click.Path())
@click.option("--tlx", "tlx_path", type=click.Path(), help="NASA-TLX responses (long CSV).")
@click.option(
    "-o",
    "--output",
    "out_dir",
    required=True,
    type=click.Path(file_okay=False),
    help="Report directory (written whole, or not at all).",
)
@click.option(
    "--threshold-d",
    type=float,
    default=None,
    help="Corrective input threshold d, normalised device units "
    "[default: 0.0667 = 5 mm of a 75 mm half-range].",
)
@click.option(
    "--v-alpha",
    type=float,
    default=0.01,
    show_default=True,
    help="Speed threshold for manual/divisible input, m/s.",
)
@click.option(
    "--filter-hz",
    type=float,
    default=5.0,
    show_default=True,
    help="Low-pass cut-off for the hand/device speed (2nd-order Butterworth, "
    "zero phase); 0 disables it.",
)
@click.option(
    "--paired-tests",
    "paired",
    is_flag=True,
    help="Paired tests across participants between conditions.",
)
@click.option(
    "--test",
    "test",
    type=click.Choice(["t", "wilcoxon", "auto"]),
    default="t",
    show_default=True,
    help="Paired test: paired t-test, Wilcoxon signed-rank, or auto (Wilcoxon where a "
    "Shapiro-Wilk test of the differences gives p < 0.05).",
)
@click.option(
    "--correction",
    type=click.Choice(["holm", "bonferroni", "none"]),
    default="holm",
    show_default=True,
    help="Multiple-comparison correction of the paired tests' p across the report.",
)
@click.option(
    "--figure-format",
    "figure_format",
    multiple=True,
    help="Figure format: png (300 dpi), svg or pdf; repeatable or a comma list [default: png].",
)
@click.option(
    "--compare",
    "compare",
    type=click.Path(dir_okay=False),
    default=None,
    help="A published table (csa.reference/1 CSV) to print beside the runs' own.",
)
@click.option(
    "--force",
    is_flag=True,
    help="Write into an existing directory that is not an earlier report (only the "
    "report's own files are written; nothing else there is touched).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the outcome as one JSON object.")
@click.option(
    "--run-figures/--no-run-figures",
    default=True,
    show_default=True,
    help="One time-series PNG per run.",
)
def report_cmd(
    run_dirs, tlx_path, out_dir, threshold_d, v_alpha, filter_hz, paired, test, correction,
    figure_format, compare, force, as_json, run_figures,
):  # fmt: skip
    """Tables (Markdown, CSV, LaTeX) and figures from run logs RUN_DIR... (+ NASA-TLX)."""
    from .build import ReportOptions, make_report
    from .measures import DEFAULT_THRESHOLD_D, MIN_FILTER_HZ, MeasureOptions

    d = DEFAULT_THRESHOLD_D if threshold_d is None else threshold_d
    if not (0 < d < 1.8):
        raise CsaError("--threshold-d", f"expected a value in (0, 1.8) device units, got {d}")
    if not (0 < v_alpha < float("inf")):
        raise CsaError("--v-alpha", f"expected a positive speed in m/s, got {v_alpha}")
    if not (filter_hz == 0 or MIN_FILTER_HZ <= filter_hz < float("inf")):
        raise CsaError(
            "--filter-hz",
            f"expected 0 (unfiltered) or a cut-off >= {MIN_FILTER_HZ:g} Hz, got {filter_hz}",
        )
    formats = parse_formats(figure_format)
    opts = ReportOptions(
        MeasureOptions(d, v_alpha, filter_hz), test if paired else None, run_figures, compare,
        correction, formats,
    )  # fmt: skip
    res = make_report(list(run_dirs), out_dir, tlx_path, opts, force=force)
    if as_json:
        import json

        click.echo(json.dumps({
            "report_dir": str(res.out_dir), "runs": res.n_runs,
            "incomplete": res.n_incomplete, "files": res.files, "warnings": res.warnings,
            "tests": None if res.tests is None else [_json_row(r) for r in res.tests],
        }))  # fmt: skip
        return
    for w in res.warnings:
        click.echo(f"warning: {w}", err=True)
    click.echo(f"report of {res.n_runs} run(s) -> {res.out_dir} ({len(res.files)} files)")


def _json_row(row: dict) -> dict:
    """A paired test's row for JSON: NaN as null."""
    return {k: (None if isinstance(v, float) and v != v else v) for k, v in row.items()}
