"""Report figures (PNG, matplotlib Agg, headless); the only module that imports matplotlib."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .tables import INPUT, TLX_MEASURES, TOTAL, Table  # noqa: E402

COLORS = {"manual": "#4c72b0", "divisible": "#dd8452", "corrective": "#55a868"}
DPI = 90


def _bars(ax, table: Table, task: str, measures: list[str], labels: list[str]) -> None:
    rows = {m: cells for t, m, cells in table.rows if t == task}
    conds = table.conditions
    width = 0.8 / max(len(conds), 1)
    x = np.arange(len(measures))
    for k, c in enumerate(conds):
        means = [rows[m][c].mean if m in rows else math.nan for m in measures]
        sds = [rows[m][c].sd if m in rows else math.nan for m in measures]
        sds = [0.0 if not math.isfinite(s) else s for s in sds]
        ax.bar(
            x + (k - (len(conds) - 1) / 2) * width,
            means,
            width,
            yerr=sds,
            capsize=2,
            color=COLORS.get(c, None),
            label=c,
        )
    ax.set_xticks(x, labels, rotation=30, ha="right")
    ax.set_title(task)


def tlx_figure(path: Path, table: Table, example: bool) -> None:
    """NASA-TLX subscales and RTLX per task and condition (like the paper's Fig. 4)."""
    tasks = list(dict.fromkeys(t for t, _m, _c in table.rows))
    measures = [m for m in TLX_MEASURES if m != "weighted TLX"]
    labels = [m if m != "performance" else "performance*" for m in measures]
    fig, axes = plt.subplots(
        1, len(tasks), figsize=(4.2 * len(tasks), 3.6), squeeze=False, sharey=True
    )
    for ax, task in zip(axes[0], tasks, strict=True):
        _bars(ax, table, task, measures, labels)
        ax.set_ylim(0, 100)
    axes[0][0].set_ylabel("rating (0-100, lower is better)")
    axes[0][-1].legend(fontsize=8)
    title = "NASA-TLX (error bars: SD; * performance: 0 perfect, 100 failure)"
    if example:
        title = "EXAMPLE DATA, not study results. " + title
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def times_figure(path: Path, table: Table) -> None:
    """Input time and total time per task and condition, mean with SD error bars."""
    tasks = list(dict.fromkeys(t for t, _m, _c in table.rows))
    fig, axes = plt.subplots(1, len(tasks), figsize=(3.4 * len(tasks), 3.2), squeeze=False)
    for ax, task in zip(axes[0], tasks, strict=True):
        _bars(ax, table, task, [INPUT, TOTAL], ["input time", "total time"])
        ax.set_ylabel("s")
    axes[0][-1].legend(fontsize=8)
    fig.suptitle("Input vs total time (mean, error bars: SD)", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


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


class RunFigure:
    """The per-run figure, built once and redrawn with each run's data.

    Creating the figure (three axes, their ticks, the legend) cost about as much as
    drawing it; a report draws one per run, so the figure is kept and only its lines,
    shading, limits and title change. Every limit is recomputed from the run's data in
    the order a new figure would, so the image is the one a new figure would give,
    whatever was drawn before (a test compares them).
    """

    def __init__(self, n_input: int, n_correction: int):
        # at the saving dpi: savefig then need not re-lay the figure out at another dpi
        fig, axes = plt.subplots(3, 1, figsize=(7, 5), sharex=True, dpi=DPI)
        empty = np.zeros(0)
        self.fig, self.axes = fig, axes
        self.lines = []
        for ax, (n, label) in zip(
            axes[:2], ((n_input, "device axes"), (n_correction, "correction")), strict=True
        ):
            self.lines.append(ax.plot(empty, np.zeros((0, n)), lw=0.8))
            ax.set_ylabel(label)
        self.lines.append(
            [
                axes[2].plot(empty, empty, lw=0.8, label="measured")[0],
                axes[2].plot(empty, empty, lw=0.8, label="set-point")[0],
            ]
        )
        axes[2].set_ylabel("force (N)")
        axes[2].set_xlabel("time (s)")
        axes[2].legend(fontsize=7)
        self.title = fig.suptitle("", fontsize=8)
        # fixed margins: tight_layout costs as much as drawing, for 81 runs that counts
        fig.subplots_adjust(left=0.11, right=0.98, bottom=0.09, top=0.93, hspace=0.12)
        self.shading: list = []

    def fits(self, ticks: dict) -> bool:
        """Whether this figure has as many lines as the run has input/correction axes."""
        return (len(self.lines[0]), len(self.lines[1])) == (
            _width(ticks["input"]),
            _width(ticks["correction"]),
        )

    def draw(self, path, name: str, ticks: dict, active: np.ndarray, note: str) -> None:
        """Draw one run and save it as PNG to ``path`` (a path or a binary file)."""
        t = ticks["t"]
        step = max(1, len(t) // 800)  # the figure is ~630 px wide: more samples add nothing
        ts = t[::step]
        for lines, key in zip(self.lines[:2], ("input", "correction"), strict=True):
            y = np.asarray(ticks[key]).reshape(len(t), -1)[::step]
            for k, line in enumerate(lines):
                line.set_data(ts, y[:, k])
        self.lines[2][0].set_data(ts, ticks["force_measured"][::step])
        self.lines[2][1].set_data(ts, ticks["force_setpoint"][::step])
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
                self.shading.append(ax.broken_barh(spans, (lo, hi - lo), color="0.85", zorder=0))
                ax.set_ylim(lo, hi)
        self.title.set_text(f"{name}: {note} (grey: providing input)")
        self.fig.savefig(path, dpi=DPI, format="png")


def _width(a) -> int:
    a = np.asarray(a)
    return a.shape[1] if a.ndim == 2 else 1


_RUN_FIGURE: RunFigure | None = None


def run_figure(path, name: str, ticks: dict, active: np.ndarray, note: str) -> None:
    """One run's input axes, correction and force over time; input time shaded.

    ``path``: a path or a binary file the PNG is written to. The figure is kept for the
    next run (see :class:`RunFigure`).
    """
    global _RUN_FIGURE
    if _RUN_FIGURE is None or not _RUN_FIGURE.fits(ticks):
        if _RUN_FIGURE is not None:
            plt.close(_RUN_FIGURE.fig)
        _RUN_FIGURE = RunFigure(_width(ticks["input"]), _width(ticks["correction"]))
    _RUN_FIGURE.draw(path, name, ticks, active, note)
