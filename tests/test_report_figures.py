"""The report's figures as a paper prints them: formats and resolution, no text over
other text at 1, 3 and 5 tasks, units on every axis, legends, significance brackets,
zero-height bars that show; --figure-format on the command line."""

from __future__ import annotations

import io
import struct
import zlib

import numpy as np
import pytest
from figure_checks import assert_text_apart

from csa_cli.cli import main as csa_main
from csa_cli.logs.logger import write_logs
from csa_cli.logs.synthetic import Window, synthetic_run
from csa_cli.report import figures
from csa_cli.report.build import ReportOptions, make_report
from csa_cli.report.stats import mark
from csa_cli.report.tables import INPUT, TLX_MEASURES, TOTAL, Cell, Table

CONDS = ["manual", "divisible", "corrective"]
TASK_NAMES = ["polishing", "layup", "rivets", "a much longer task name", "sanding"]


def _table(tasks, measures, zero=None) -> Table:
    """A table of made-up means and SDs; ``zero``: (task, measure, condition) at 0."""
    rows = []
    for ti, task in enumerate(tasks):
        for mi, m in enumerate(measures):
            cells = {}
            for ci, c in enumerate(CONDS):
                mean = 10.0 + 7.0 * ((ti + 2 * mi + 3 * ci) % 8)
                cells[c] = Cell(4, 0.0 if (task, m, c) == zero else mean, 2.0 + ci)
            rows.append((task, m, cells))
    return Table(list(CONDS), rows)


def _tests(tasks, measures, p=0.0004) -> list[dict]:
    """Every pair of conditions significant at ``p`` for every task and measure."""
    pairs = [("manual", "divisible"), ("manual", "corrective"), ("divisible", "corrective")]
    return [
        {"task": t, "measure": m, "a": a, "b": b, "mark": mark(p), "p_adjusted": p}
        for t in tasks for m in measures for a, b in pairs
    ]  # fmt: skip


@pytest.mark.parametrize("n_tasks", [1, 3, 5])
def test_times_and_tlx_figures_keep_their_text_apart(tmp_path, saved, n_tasks):
    tasks = TASK_NAMES[:n_tasks]
    tlx_measures = [m for m in TLX_MEASURES if m != "weighted TLX"]
    times = _table(tasks, [INPUT, TOTAL], zero=(tasks[-1], INPUT, "corrective"))
    tlx = _table(tasks, tlx_measures, zero=(tasks[0], "physical", "manual"))
    names = figures.times_figure(tmp_path / "times", times, _tests(tasks, [INPUT, TOTAL]))
    assert names == ["times.png"]
    figures.tlx_figure(tmp_path / "tlx", tlx, True, _tests(tasks, tlx_measures), ("png",))
    (_f1, times_fig), (_f2, tlx_fig) = saved
    for fig in (times_fig, tlx_fig):
        assert_text_apart(fig)
        panels = [ax for ax in fig.axes if ax.get_visible()]
        assert [ax.get_title() for ax in panels] == tasks
        for ax in panels:  # units on every value axis
            label = ax.get_ylabel() or panels[0].get_ylabel()
            assert "(" in label and ")" in label, label
            # three brackets with their mark per measure, none drawn for nothing
            marks = [t for t in ax.texts if t.get_text() == "***"]
            assert len(marks) == 3 * len(ax.get_xticks())
            # the brackets fit in the panel
            top = ax.get_ylim()[1]
            assert all(t.get_position()[1] < top for t in marks)
        [legend] = fig.legends
        assert [t.get_text() for t in legend.get_texts()] == CONDS
    assert "EXAMPLE DATA" in tlx_fig.get_suptitle()
    assert all(ax.get_ylim()[0] == 0 for ax in tlx_fig.axes if ax.get_visible())


def test_a_zero_height_bar_is_marked_and_labelled(tmp_path, saved):
    table = _table(["polishing"], [INPUT, TOTAL], zero=("polishing", INPUT, "divisible"))
    figures.times_figure(tmp_path / "t", table)
    [(_fmt, fig)] = saved
    [ax] = [a for a in fig.axes if a.get_visible()]
    bars = {bc.get_label(): bc for bc in ax.containers if hasattr(bc, "patches")}
    zero = bars["divisible"].patches[0]
    assert zero.get_height() == 0 and zero.get_linewidth() > 0  # an outline
    x = zero.get_x() + zero.get_width() / 2
    lines = [ln for ln in ax.get_lines() if np.allclose(ln.get_ydata(), 0)]
    assert any(np.isclose(np.mean(ln.get_xdata()), x) and ln.get_linewidth() >= 1 for ln in lines)
    labels = [t for t in ax.texts if t.get_text() == "0"]
    assert len(labels) == 1 and np.isclose(labels[0].xy[0], x)
    # a bar that is not zero gets neither
    assert len([ln for ln in lines if ln.get_linewidth() >= 1]) == 1


def test_no_brackets_without_significant_tests(tmp_path, saved):
    table = _table(["polishing"], [INPUT, TOTAL])
    figures.times_figure(tmp_path / "t", table, _tests(["polishing"], [INPUT, TOTAL], p=0.2))
    [(_fmt, fig)] = saved
    assert not [t for t in fig.axes[0].texts if "*" in t.get_text()]


def test_run_figure_text_apart_and_one_unit_per_panel(saved):
    w = [Window(0.1, 0.4, (0.5, 0.2, 0), (0.1, 0, 0))]
    run = synthetic_run(1.0, windows=w, condition="corrective", seed=1)
    active = np.zeros(len(run.ticks["t"]), bool)
    active[100:400] = True
    got = figures.run_figure_bytes("a run", run.ticks, active, "a note", ("png", "svg"))
    assert got["png"][:8] == b"\x89PNG\r\n\x1a\n" and b"<svg" in got["svg"][:400]
    fig = saved[-1][1]
    assert_text_apart(fig)
    units = [ax.get_ylabel() for ax in fig.axes]
    assert len(units) == 4 and all("(" in u for u in units)
    assert sum("(N)" in u for u in units) == 1 and sum("(m)" in u for u in units) == 1


def _png_dpi(data: bytes) -> float:
    """The PNG's resolution from its pHYs chunk, dots per inch."""
    pos = 8
    while pos < len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        if kind == b"pHYs":
            x, _y, unit = struct.unpack(">IIB", body)
            assert unit == 1  # per metre
            return x * 0.0254
        pos += 12 + length
    raise AssertionError("no pHYs chunk")


def _runs(root, tasks=("polishing",)):
    dirs = []
    for ti, task in enumerate(tasks):
        for ci, cond in enumerate(CONDS):
            for p in range(3):
                w = [Window(0.1, 0.2 + 0.05 * (p + ci), (0.4, 0, 0), (0.05, 0, 0))]
                dur, seed = 0.5 + 0.1 * ci + 0.03 * p, p + 3 * ci + ti
                run = synthetic_run(dur, windows=w, condition=cond, task=task,
                                    participant=f"P{p}", seed=seed)  # fmt: skip
                d = root / f"{task}-{cond}-{p}"
                write_logs(d, run.config, run.scene, run.ticks, run.events, run.summary,
                           formats=("mcap",))  # fmt: skip
                dirs.append(d)
    return dirs


def test_report_writes_every_format_at_print_resolution_and_the_same_bytes(tmp_path):
    dirs = _runs(tmp_path / "runs")[::3]  # one run per condition
    opts = ReportOptions(figure_formats=("png", "svg", "pdf"))
    make_report(dirs, tmp_path / "a", options=opts)
    make_report(dirs, tmp_path / "b", options=opts)  # the same bytes, below
    a = tmp_path / "a"
    for stem in ("times", "runs/polishing-corrective-0"):
        png = (a / f"{stem}.png").read_bytes()
        assert _png_dpi(png) == pytest.approx(figures.DPI, abs=0.5)
        assert figures.DPI >= 300
        svg = (a / f"{stem}.svg").read_text()
        assert "<svg" in svg and "<image" not in svg  # vector, not an embedded raster
        assert "<text" in svg  # text kept as text
        assert (a / f"{stem}.pdf").read_bytes()[:5] == b"%PDF-"
        for fmt in ("png", "svg", "pdf"):  # no dates: the same report, the same bytes
            assert (a / f"{stem}.{fmt}").read_bytes() == (
                tmp_path / "b" / f"{stem}.{fmt}"
            ).read_bytes()
    md = (a / "report.md").read_text()
    assert "![times.png](times.png)" in md and "[times.svg](times.svg)" in md
    assert "(runs/polishing-corrective-0.png)" in md


def test_a_pdf_only_report_has_no_png(tmp_path):
    dirs = _runs(tmp_path / "runs")[:3]
    make_report(
        dirs, tmp_path / "r", options=ReportOptions(figure_formats=("pdf",), run_figures=False)
    )
    names = sorted(p.name for p in (tmp_path / "r").iterdir())
    assert "times.pdf" in names and not [n for n in names if n.endswith((".png", ".svg"))]
    assert "![times.pdf](times.pdf)" in (tmp_path / "r" / "report.md").read_text()


def _csa(args, capsys):
    code = csa_main([str(a) for a in args])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


@pytest.mark.parametrize("value", ["jpeg", "png,gif", "", "svg,,pdf"])
def test_bad_figure_format_exits_2_with_one_line(tmp_path, capsys, value):
    dirs = _runs(tmp_path / "runs")[:1]
    out = tmp_path / "r"
    code, _out, err = _csa(["report", *dirs, "-o", out, "--figure-format", value], capsys)
    assert code == 2
    assert len(err.splitlines()) == 1 and err.startswith("error: --figure-format: "), err
    assert not out.exists()


def test_figure_format_repeatable_and_comma_lists(tmp_path, capsys):
    dirs = _runs(tmp_path / "runs")[:3]
    out = tmp_path / "r"
    code, _out, err = _csa(["report", *dirs, "-o", out, "--no-run-figures", "--figure-format",
                            "SVG,pdf", "--figure-format", "png"], capsys)  # fmt: skip
    assert code == 0, err
    assert {"times.png", "times.svg", "times.pdf"} <= {p.name for p in out.iterdir()}


def test_png_pixels_follow_the_dpi():
    """A PNG's pixel size is its figure size x DPI (print size, not a screen shot)."""
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(2, 1))
    buf = io.BytesIO()
    figures.save(fig, buf, "png")
    plt.close(fig)
    data = buf.getvalue()
    w, h = struct.unpack(">II", data[16:24])
    assert (w, h) == (2 * figures.DPI, 1 * figures.DPI)
    assert zlib.crc32(data[12:29]) == struct.unpack(">I", data[29:33])[0]  # a whole IHDR


@pytest.mark.parametrize(
    "opts, field",
    [
        (ReportOptions(figure_formats=("jpeg",)), "figure_formats"),
        (ReportOptions(figure_formats=()), "figure_formats"),
        (ReportOptions(paired_tests="z"), "paired_tests"),
        (ReportOptions(correction="fdr"), "correction"),
    ],
)
def test_make_report_refuses_bad_options_before_reading(tmp_path, opts, field):
    from csa_cli.errors import CsaError

    with pytest.raises(CsaError) as exc:
        make_report([tmp_path / "no-such-run"], tmp_path / "r", options=opts)
    assert exc.value.source == field and not (tmp_path / "r").exists()


def test_brackets_over_zero_height_bars_clear_their_labels(tmp_path, saved):
    """Every bar of a slot at 0 and every pair significant: the brackets start above
    the "0" labels."""
    table = _table(["polishing"], [INPUT, TOTAL])
    rows = [(t, m, {c: Cell(4, 0.0, 0.0) for c in CONDS} if m == INPUT else cells)
            for t, m, cells in table.rows]  # fmt: skip
    figures.times_figure(tmp_path / "t", Table(CONDS, rows), _tests(["polishing"], [INPUT]))
    [(_fmt, fig)] = saved
    assert len([t for t in fig.axes[0].texts if t.get_text() == "0"]) == 3
    assert len([t for t in fig.axes[0].texts if t.get_text() == "***"]) == 3
    assert_text_apart(fig)  # (draws the figure)
    ax = fig.axes[0]
    r = fig.canvas.get_renderer()
    label_top = max(t.get_window_extent(r).y1 for t in ax.texts if t.get_text() == "0")
    brackets = [ln for ln in ax.get_lines() if len(ln.get_xdata()) == 4]
    assert len(brackets) == 3
    for ln in brackets:
        bottom = ax.transData.transform((0, min(ln.get_ydata())))[1]
        assert bottom >= label_top - 0.5, (bottom, label_top)
