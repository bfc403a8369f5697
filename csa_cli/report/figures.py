"""Report figures (matplotlib Agg, headless); the only module that imports matplotlib.

Every figure is written in each of the requested formats (``png``, ``svg``, ``pdf``;
``csa report --figure-format``): PNG at
:data:`DPI` dots per inch, SVG and PDF as vector graphics (text kept as text in SVG,
fonts embedded in PDF), without creation dates, so the same report gives the same
bytes. The layout is matplotlib's constrained layout: titles, tick labels and legends
are placed so that none overlaps another, whatever the number of tasks (the axes
wrap onto rows of at most :data:`MAX_COLUMNS`) and conditions; a test renders them
and checks the text boxes.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..figure_files import DPI, FILE_RC, METADATA  # noqa: E402
from .tables import INPUT, TLX_MEASURES, TOTAL, Table  # noqa: E402

COLORS = {"manual": "#4c72b0", "divisible": "#dd8452", "corrective": "#55a868"}
#: Most task panels side by side; more wrap onto further rows.
MAX_COLUMNS = 3
#: matplotlib settings of every figure: a paper's font sizes, reproducible vector files.
STYLE = {
    "font.size": 8,
    "axes.titlesize": 8,
    "axes.labelsize": 8,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "legend.fontsize": 7,
    "figure.titlesize": 8,
    **FILE_RC,
}
#: Short tick labels of the TLX scales (``performance*``: 0 perfect, 100 failure).
TLX_TICKS = {
    "RTLX": "RTLX", "mental": "mental", "physical": "physical", "temporal": "temporal",
    "performance": "perform.*", "effort": "effort", "frustration": "frustr.",
}  # fmt: skip

matplotlib.rcParams.update(STYLE)


def save(fig, path, fmt: str, pdf_fonttype: int = 42) -> None:
    """Write ``fig`` to ``path`` (a path or a binary file) as ``fmt`` (png, svg or pdf);
    a PDF's fonts embedded as TrueType (42, what publishers ask for) or as Type 3 (3:
    about a third of the time, for the per-run figures)."""
    with matplotlib.rc_context({"pdf.fonttype": pdf_fonttype}):
        fig.savefig(path, format=fmt, dpi=DPI, metadata=METADATA[fmt])


def save_all(fig, stem: Path, formats) -> list[str]:
    """``fig`` as ``stem.<fmt>`` for each format; the files' names."""
    names = []
    for fmt in formats:
        p = stem.with_suffix(f".{fmt}")
        save(fig, p, fmt)
        names.append(p.name)
    return names


def _grid(n: int, panel_w: float, panel_h: float, extra_w: float = 0.0, **kw):
    """A figure of ``n`` panels, at most MAX_COLUMNS a row, constrained layout; the
    unused slots of the last row hidden. Returns (fig, list of the n axes)."""
    cols = max(1, min(n, MAX_COLUMNS))
    rows = max(1, math.ceil(n / cols))
    fig, axes = plt.subplots(
        rows, cols, figsize=(panel_w * cols + extra_w, panel_h * rows + 0.5),
        squeeze=False, layout="constrained", **kw,
    )  # fmt: skip
    flat = list(axes.ravel())
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def _bars(ax, table: Table, task: str, measures: list[str], labels: list[str]):
    """One task's bars: per measure a slot, per condition a bar (mean, SD error bar),
    an outline so a zero-height bar shows as a line, its value written above it.
    Returns ({condition: the bars' x}, each slot's highest mean + SD, whether a slot
    has a "0" label), for the brackets."""
    rows = {m: cells for t, m, cells in table.rows if t == task}
    conds = table.conditions
    width = 0.8 / max(len(conds), 1)
    x = np.arange(len(measures))
    centres: dict[str, np.ndarray] = {}
    tops = np.zeros(len(measures))
    labelled = np.zeros(len(measures), bool)
    for k, c in enumerate(conds):
        means = np.array([rows[m][c].mean if m in rows else math.nan for m in measures])
        sds = np.array([rows[m][c].sd if m in rows else math.nan for m in measures])
        sds = np.where(np.isfinite(sds), sds, 0.0)
        xs = x + (k - (len(conds) - 1) / 2) * width
        centres[c] = xs
        colour = COLORS.get(c, None)
        ax.bar(xs, means, width, yerr=sds, capsize=1.5, color=colour, label=c,
               edgecolor="0.2", linewidth=0.4, error_kw={"elinewidth": 0.6})  # fmt: skip
        tops = np.fmax(tops, np.where(np.isfinite(means), means + sds, 0.0))
        labelled |= means == 0
        for xi, mi in zip(xs, means, strict=True):
            if mi == 0:  # no bar to see: a baseline mark in the bar's colour, and "0"
                ax.plot([xi - width / 2, xi + width / 2], [0, 0], color=colour, lw=1.5,
                        solid_capstyle="butt", clip_on=False, zorder=3)  # fmt: skip
                ax.annotate("0", (xi, 0), xytext=(0, 1.5), textcoords="offset points",
                            ha="center", va="bottom", fontsize=5)  # fmt: skip
    ax.set_xticks(x, labels, rotation=35, ha="right", rotation_mode="anchor")
    ax.set_title(task)
    return centres, tops, labelled


def _all_brackets(fig, axes, tasks, measures, drawn, tests) -> None:
    """Each panel's brackets (:func:`_brackets`), placed once the layout has sized the
    panels (a level's height is in points)."""
    if not tests:
        return
    fig.draw_without_rendering()
    for ax, task, (centres, tops, labelled) in zip(axes, tasks, drawn, strict=True):
        _brackets(ax, task, measures, centres, tops, labelled, tests)


#: Height of one bracket level (the bracket and its mark), points.
BRACKET_PT = 11.0
#: Height of a zero-height bar's "0" label above the axis, points.
ZERO_LABEL_PT = 8.0


def _brackets(ax, task, measures, centres, tops, labelled, tests) -> None:
    """A bracket with its mark (*, **, ***: the corrected p) between the two bars of
    each significant comparison, stacked above the measure's bars, one level
    BRACKET_PT high; the y range grows to hold them."""
    levels: list[list[tuple]] = []
    for m in measures:
        mine = [
            r for r in tests
            if r["task"] == task and r["measure"] == m and r["mark"]
            and r["a"] in centres and r["b"] in centres
        ]  # fmt: skip
        levels.append(mine)
    if not any(levels):
        return
    ax.relim()
    ax.autoscale_view()
    lo, hi = ax.get_ylim()
    fig = ax.get_figure()
    height_pt = ax.get_position().height * fig.get_size_inches()[1] * 72
    f = BRACKET_PT / max(height_pt, 1.0)  # one level, as a fraction of the y range
    span = hi - lo
    # a slot with a "0" label: its brackets start above the label
    tops = np.where(labelled, np.fmax(tops, lo + ZERO_LABEL_PT / BRACKET_PT * f * span), tops)
    for top, mine in zip(tops, levels, strict=True):
        if mine:  # the range the top level fits in: (top - lo) + f span (n + 0.3) <= span
            span = max(span, (top - lo) / max(1 - f * (len(mine) + 0.3), 0.2))
    step = f * span
    for i, mine in enumerate(levels):
        for level, r in enumerate(mine):
            x1, x2 = centres[r["a"]][i], centres[r["b"]][i]
            y = tops[i] + step * (0.15 + level)
            h = step * 0.25
            ax.plot([x1, x1, x2, x2], [y, y + h, y + h, y], lw=0.6, color="0.1", zorder=4)
            ax.text((x1 + x2) / 2, y + h, r["mark"], ha="center", va="bottom", fontsize=6,
                    zorder=4)  # fmt: skip
    ax.set_ylim(lo, lo + span)


def _legend(fig, ax) -> None:
    """The conditions' legend, one row below the panels (outside every axes; the title
    is above them)."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncols=len(labels), frameon=False,
               title="condition", title_fontsize=7)  # fmt: skip


def tlx_figure(stem: Path, table: Table, example: bool, tests=None,
               formats=("png",)) -> list[str]:  # fmt: skip
    """NASA-TLX subscales and RTLX per task and condition, like the paper's Fig. 4:
    mean with SD error bars, significance brackets from ``tests``. Written as
    ``stem.<fmt>`` per format; returns the files' names."""
    tasks = list(dict.fromkeys(t for t, _m, _c in table.rows))
    measures = [m for m in TLX_MEASURES if m != "weighted TLX"]
    labels = [TLX_TICKS[m] for m in measures]
    fig, axes = _grid(len(tasks), 2.6, 2.3, sharey=True)
    drawn = []
    for ax, task in zip(axes, tasks, strict=True):
        ax.set_ylim(0, 100)
        drawn.append(_bars(ax, table, task, measures, labels))
        ax.set_yticks(np.arange(0, 101, 20))
        if ax.get_subplotspec().is_first_col():
            ax.set_ylabel("rating (0-100)")
        ax.set_xlabel("NASA-TLX scale")
    _legend(fig, axes[-1])
    _all_brackets(fig, axes, tasks, measures, drawn, tests)
    title = "NASA-TLX (mean, error bars: SD; lower is better; *perform.: 0 = perfect)"
    if example:
        title = "EXAMPLE DATA, not study results. " + title
    fig.suptitle(title, wrap=True)
    names = save_all(fig, stem, formats)
    plt.close(fig)
    return names


def times_figure(stem: Path, table: Table, tests=None, formats=("png",)) -> list[str]:
    """Input time and total time per task and condition, mean with SD error bars and
    significance brackets from ``tests``. Written as ``stem.<fmt>`` per format;
    returns the files' names."""
    tasks = list(dict.fromkeys(t for t, _m, _c in table.rows))
    fig, axes = _grid(len(tasks), 2.0, 2.2, extra_w=0.6)
    drawn = []
    for ax, task in zip(axes, tasks, strict=True):
        drawn.append(_bars(ax, table, task, [INPUT, TOTAL], ["input time", "total time"]))
        ax.set_ylim(bottom=0)
        ax.set_ylabel("time (s)")
    _legend(fig, axes[-1])
    _all_brackets(fig, axes, tasks, [INPUT, TOTAL], drawn, tests)
    fig.suptitle("Input and total time per task (mean, error bars: SD)", wrap=True)
    names = save_all(fig, stem, formats)
    plt.close(fig)
    return names


def _spans(t: np.ndarray, on: np.ndarray) -> list[tuple[float, float]]:
    """(start, width) of each run of True in ``on`` (sampled at times ``t``), each run
    lasting until the next sample."""
    if not len(t):
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(np.int8), [0]])))
    ends = np.append(t[1:], t[-1] + (t[-1] - t[-2] if len(t) > 1 else 0.0))
    return [
        (float(t[a]), float(ends[b - 1] - t[a]))
        for a, b in zip(edges[::2], edges[1::2], strict=True)
    ]


#: The per-run figure's panels: (title, y label with the unit, legend labels of its
#: lines). One unit per
#: panel: a free segment's correction is x, y, z in m, a surface segment's u, v on the
#: surface's [0, 1] parameter domain and its normal force in N (drawn with the forces).
RUN_PANELS = (
    ("device axes", "normalised (-1..1)", ("axis 1", "axis 2", "axis 3")),
    ("position correction (free segments)", "position (m)", ("x", "y", "z")),
    ("surface correction (surface segments)", "u, v (domain 0..1)", ("u", "v")),
    ("normal force", "force (N)", ("measured", "set-point", "force correction")),
)
SURFACE_MODE = 1  # ticks["mode"] of a surface segment (0: free)
#: The per-run figures' PDF fonts: Type 3 (embedding TrueType subsets costs more than
#: drawing the figure, and a report draws one per run).
RUN_PDF_FONTTYPE = 3


def run_series(ticks: dict) -> list[list[np.ndarray]]:
    """The per-run figure's lines, panel by panel (:data:`RUN_PANELS`): each an array of
    shape (n ticks,), NaN where the line does not apply (a free segment has no surface
    correction, a surface segment no position correction)."""
    t = ticks["t"]
    n = len(t)
    inp = np.asarray(ticks["input"], float).reshape(n, -1)
    cor = np.asarray(ticks["correction"], float).reshape(n, -1)
    mode = np.asarray(ticks.get("mode", np.zeros(n))).reshape(n)
    # a log read back holds 0/1, a run's own ticks "free"/"surface"
    surface = mode == ("surface" if mode.dtype.kind in "US" else SURFACE_MODE)
    free_cor = np.where(surface[:, None], np.nan, cor)
    surf_cor = np.where(surface[:, None], cor, np.nan)
    return [
        [inp[:, k] for k in range(inp.shape[1])],
        [free_cor[:, k] for k in range(3)],
        [surf_cor[:, k] for k in range(2)],
        [np.asarray(ticks["force_measured"], float), np.asarray(ticks["force_setpoint"], float),
         surf_cor[:, 2]],
    ]  # fmt: skip


class RunFigure:
    """The per-run figure, built once and redrawn with each run's data.

    Creating the figure (its axes, ticks, legends) cost about as much as drawing it; a
    report draws one per run, so the figure is kept and only its lines, shading, limits
    and title change. Every limit is recomputed from the run's data in the order a new
    figure would, so the image is the one a new figure would give, whatever was drawn
    before (a test compares them).
    """

    def __init__(self, n_input: int):
        fig, axes = plt.subplots(4, 1, figsize=(7, 6), sharex=True, dpi=DPI)
        empty = np.zeros(0)
        self.fig, self.axes = fig, axes
        self.lines = []
        for ax, (title, label, names) in zip(axes, RUN_PANELS, strict=True):
            if ax is axes[0]:
                names = tuple(f"axis {k + 1}" for k in range(n_input))
            self.lines.append([ax.plot(empty, empty, lw=0.7, label=nm)[0] for nm in names])
            ax.set_title(title, loc="left", fontsize=7, pad=2)
            ax.set_ylabel(label)
            ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
                      frameon=False, handlelength=1.2)  # fmt: skip
        axes[-1].set_xlabel("time (s)")
        self.title = fig.suptitle("")
        # fixed margins: a layout engine costs as much as drawing, for 81 runs that counts
        fig.subplots_adjust(left=0.12, right=0.80, bottom=0.08, top=0.92, hspace=0.28)
        self.shading: list = []

    def fits(self, ticks: dict) -> bool:
        """Whether this figure has as many lines as the run has input axes."""
        return len(self.lines[0]) == _width(ticks["input"])

    def draw(self, path, name: str, ticks: dict, active: np.ndarray, note: str,
             fmt: str = "png") -> None:  # fmt: skip
        """Draw one run and save it as ``fmt`` to ``path`` (a path or a binary file)."""
        self.update(name, ticks, active, note)
        save(self.fig, path, fmt, RUN_PDF_FONTTYPE)

    def update(self, name: str, ticks: dict, active: np.ndarray, note: str) -> None:
        """Set the figure's lines, shading, limits and title to one run's."""
        t = ticks["t"]
        step = max(1, len(t) // 800)  # the figure is ~630 pt wide: more samples add nothing
        ts = t[::step]
        for lines, series in zip(self.lines, run_series(ticks), strict=True):
            for line, y in zip(lines, series, strict=True):
                line.set_data(ts, y[::step])
        for bars in self.shading:
            bars.remove()
        self.shading = []
        for ax in self.axes:
            ax.relim()
            ax.set_autoscale_on(True)
            ax.autoscale_view()
            if not any(np.isfinite(ln.get_ydata()).any() for ln in ax.get_lines()):
                # nothing finite to scale to (a manual run's forces): relim keeps the
                # limits of the run drawn before, so the figure would depend on it
                ax.set_ylim(-1.0, 1.0)
        if len(t):
            spans = _spans(ts, active[::step] > 0)
            for ax in self.axes:
                lo, hi = ax.get_ylim()
                # one collection of (start, width) bars: cheap however often input toggles
                self.shading.append(ax.broken_barh(spans, (lo, hi - lo), color="0.88", zorder=0))
                ax.set_ylim(lo, hi)
        self.title.set_text(f"{name}: {note} (grey: providing input)")


def _width(a) -> int:
    a = np.asarray(a)
    return a.shape[1] if a.ndim == 2 else 1


_RUN_FIGURE: RunFigure | None = None


def run_figure(path, name: str, ticks: dict, active: np.ndarray, note: str,
               fmt: str = "png") -> None:  # fmt: skip
    """One run's device axes, position and surface correction, and forces over time;
    input time shaded.

    ``path``: a path or a binary file the figure is written to as ``fmt``. The figure
    is kept for the next run (see :class:`RunFigure`).
    """
    run_figure_bytes(name, ticks, active, note, (fmt,), path)


def run_figure_bytes(name: str, ticks: dict, active: np.ndarray, note: str, formats,
                     path=None) -> dict[str, bytes]:  # fmt: skip
    """:func:`run_figure` in each of ``formats``: {format: the file's bytes} (with
    ``path``, one format, written there instead: {})."""
    import io

    global _RUN_FIGURE
    if _RUN_FIGURE is None or not _RUN_FIGURE.fits(ticks):
        if _RUN_FIGURE is not None:
            plt.close(_RUN_FIGURE.fig)
        _RUN_FIGURE = RunFigure(_width(ticks["input"]))
    _RUN_FIGURE.update(name, ticks, active, note)
    if path is not None:
        (fmt,) = formats
        save(_RUN_FIGURE.fig, path, fmt, RUN_PDF_FONTTYPE)
        return {}
    out = {}
    for fmt in formats:
        buf = io.BytesIO()
        save(_RUN_FIGURE.fig, buf, fmt, RUN_PDF_FONTTYPE)
        out[fmt] = buf.getvalue()
    return out
