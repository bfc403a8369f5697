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


def run_figure(path: Path, name: str, ticks: dict, active: np.ndarray, note: str) -> None:
    """One run's input axes, correction and force over time; input time shaded."""
    t = ticks["t"]
    step = max(1, len(t) // 800)  # the figure is ~630 px wide: more samples add nothing
    ts = t[::step]
    fig, axes = plt.subplots(3, 1, figsize=(7, 5), sharex=True)
    series = (("input", "device axes"), ("correction", "correction"))
    for ax, (key, label) in zip(axes[:2], series, strict=True):
        ax.plot(ts, ticks[key][::step], lw=0.8)
        ax.set_ylabel(label)
    axes[2].plot(ts, ticks["force_measured"][::step], lw=0.8, label="measured")
    axes[2].plot(ts, ticks["force_setpoint"][::step], lw=0.8, label="set-point")
    axes[2].set_ylabel("force (N)")
    axes[2].set_xlabel("time (s)")
    axes[2].legend(fontsize=7)
    if len(t):
        spans = _spans(ts, active[::step] > 0)
        for ax in axes:
            lo, hi = ax.get_ylim()
            # one collection of (start, width) bars: cheap however often input toggles
            ax.broken_barh(spans, (lo, hi - lo), color="0.85", zorder=0)
            ax.set_ylim(lo, hi)
    fig.suptitle(f"{name}: {note} (grey: providing input)", fontsize=8)
    # fixed margins: tight_layout costs as much as drawing, for 81 runs that counts
    fig.subplots_adjust(left=0.11, right=0.98, bottom=0.09, top=0.93, hspace=0.12)
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
