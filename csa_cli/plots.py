"""Inspection plots (matplotlib, headless Agg). Imported only when a plot is asked for."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .core import dmp as D
from .figure_files import DPI, FILE_RC, METADATA
from .files.atomic import atomic_path

#: ``--plot`` formats, by the file's suffix; anything else is PNG.
FORMATS = {".png": "png", ".svg": "svg", ".pdf": "pdf"}
#: The start of a file of each format (``csa learn --plot`` replaces only these).
SIGNATURES = {"png": b"\x89PNG", "svg": b"<svg", "pdf": b"%PDF"}

#: The variables' rows, grouped by what they share: a unit, and one deviation panel.
#: (mode, [(column, name)], unit, deviation unit, factor from unit to deviation unit)
_GROUPS = (
    ("free", [(0, "x"), (1, "y"), (2, "z")], "m", "mm", 1e3),
    ("surface", [(0, "u"), (1, "v")], "", "", 1.0),
    ("surface", [(2, "force")], "N", "N", 1.0),
)
#: Each variable's colour where a panel's lines are told apart by variable (the
#: deviations, the learned directions): none of the rollouts' own colours (C0, C3).
_VARIABLE_COLOURS = {"x": "C4", "y": "C8", "z": "C9", "u": "C4", "v": "C8", "force": "C2"}


def figure_format(path) -> str:
    """The format ``--plot PATH`` is written in: ``png``, ``svg`` or ``pdf``."""
    return FORMATS.get(Path(path).suffix.lower(), "png")


def plot_model(task, segments: list[dict], refs, out: str | Path) -> None:
    """What ``csa learn`` learned, over the task's timeline (segments laid end to end).

    From the top: the segments by name; per variable, its waypoints, its reference and
    the forward and (reversed) backward DMP rollouts; below the variables of a unit, the
    rollouts' deviation from the reference (mm, or the variable's unit), on an axis of
    its own, where a difference too small to see above shows; with learned corrections
    (``learned`` entries), the learned scale along each principal direction and the
    components of the first direction. Written as PNG (300 dpi), SVG or PDF by the
    suffix of ``out`` (:func:`figure_format`), atomically.
    """
    import matplotlib

    matplotlib.use("Agg")
    with matplotlib.rc_context(FILE_RC):
        _plot_model(task, segments, refs, Path(out))


def _plot_model(task, segments: list[dict], refs, out: Path) -> None:
    import matplotlib.pyplot as plt

    dt = 1.0 / task.control_rate
    present = {s.mode for s in task.segments}
    groups = [g for g in _GROUPS if g[0] in present]
    learned = any("learned" in e for e in segments)
    rows: list[tuple] = [("segments",)]
    for g in groups:
        rows += [("variable", g, col, name) for col, name in g[1]] + [("deviation", g)]
    if learned:
        rows += [("learned scale",), ("learned direction",)]
    ratios = [0.55 if r[0] == "segments" else 1.0 for r in rows]
    fig, axes = plt.subplots(
        len(rows), 1, figsize=(10, 0.35 + 1.45 * sum(ratios)), sharex=True,
        gridspec_kw={"height_ratios": ratios}, layout="constrained",
    )  # fmt: skip
    axes = np.atleast_1d(axes)
    panel = dict(zip([_key(r) for r in rows], axes, strict=True))
    rollouts = [_rollouts(entry, dt) for entry in segments]
    starts = np.concatenate([[0.0], np.cumsum([r["duration"] for r in rollouts])])
    demos = any("demo_std" in e for e in segments)
    ref_label = "reference (1st demonstration)" if demos else "reference"
    for seg, entry, ref, roll, t0 in zip(task.segments, segments, refs, rollouts, starts,
                                         strict=False):  # fmt: skip
        if "learned" in entry:
            _plot_learned(panel["learned scale"], panel["learned direction"], t0,
                          roll["duration"], entry["learned"])  # fmt: skip
        for g in groups:
            if seg.mode != g[0]:
                continue
            dev_ax = panel[("deviation", g[2])]
            for col, name in g[1]:
                ax = panel[("variable", name)]
                ax.plot(t0 + ref.t, ref.y[:, col], color="0.72", lw=3.2, label=ref_label)
                ax.plot(t0 + roll["tf"], roll["xf"][:, col], color="C0", lw=1,
                        label="DMP forward")  # fmt: skip
                ax.plot(t0 + roll["tb"], roll["xb"][:, col], color="C3", lw=1, ls="--",
                        label="DMP backward (reversed)")  # fmt: skip
                if seg.t is not None and len(seg.t) and not entry.get("demo_std"):
                    ax.plot(t0 + seg.t, seg.values[:, col], "k.", ms=3.5, label="waypoints")
                fwd_dev, bwd_dev = _deviation(ref, roll, col)
                color = _VARIABLE_COLOURS[name]
                t = t0 + roll["duration"] * ref.t / ref.t[-1]
                dev_ax.plot(t, g[4] * fwd_dev, color=color, lw=1, label=f"{name} forward")
                dev_ax.plot(t, g[4] * bwd_dev, color=color, lw=1, ls="--",
                            label=f"{name} backward")  # fmt: skip
    for ax in axes[1:]:
        for t0 in starts[1:-1]:
            ax.axvline(t0, color="0.88", lw=0.7, zorder=0)
    for r, ax in zip(rows, axes, strict=True):
        _label(ax, r, demos)
    axes[-1].set_xlabel("task time (s), segments end to end")
    axes[-1].set_xlim(starts[0], starts[-1])
    _segment_names(fig, panel["segments"], [e["name"] for e in segments], starts)
    handles, labels = _unique(axes[1])
    fig.legend(handles, labels, loc="outside lower center", ncol=len(labels), frameon=False,
               fontsize=8)  # fmt: skip
    what = "DMPs learned from demonstrations" if demos else "DMPs learned from waypoints"
    fig.suptitle(f"{task.name}: {what}", fontsize=10)
    fmt = figure_format(out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format=fmt, dpi=DPI, metadata=METADATA[fmt])
    plt.close(fig)


def _key(row: tuple):
    """A row's key in the panel map: a name, or (kind, variable or group unit)."""
    if row[0] == "variable":
        return ("variable", row[3])
    if row[0] == "deviation":
        return ("deviation", row[1][2])
    return row[0]


def _rollouts(entry: dict, dt: float) -> dict:
    """A segment's forward rollout and its backward one on forward time (reversed)."""
    fwd = D.DMP.from_dict(entry["forward"])
    bwd = D.DMP.from_dict(entry["backward"])
    tf, xf, _ = D.rollout(fwd, dt)
    tb, xb, _ = D.rollout(bwd, dt)
    return {"duration": fwd.duration, "tf": tf, "xf": xf, "tb": fwd.duration - tb, "xb": xb}


def _deviation(ref, roll: dict, col: int) -> tuple[np.ndarray, np.ndarray]:
    """The forward and backward rollouts minus the reference, at the reference's phases
    (its times scaled onto the rollout's duration), column ``col``; shapes (n,)."""
    t = roll["duration"] * ref.t / ref.t[-1]
    fwd = np.interp(t, roll["tf"], roll["xf"][:, col])
    bwd = np.interp(t, roll["tb"][::-1], roll["xb"][::-1, col])
    return fwd - ref.y[:, col], bwd - ref.y[:, col]


def _label(ax, row: tuple, demos: bool) -> None:
    """A panel's y label with its unit, and the legend of a panel that has its own."""
    kind = row[0]
    if kind == "segments":
        ax.set_yticks([])
        ax.set_ylabel("segment", fontsize=8)
        for side in ("left", "right", "top"):
            ax.spines[side].set_visible(False)
        return
    if kind == "variable":
        unit = row[1][2]
        ax.set_ylabel(f"{row[3]} ({unit})" if unit else row[3])
        return
    if kind == "deviation":
        unit = row[1][3]
        ax.set_ylabel(f"rollout −\nreference ({unit})" if unit else "rollout −\nreference",
                      fontsize=8)  # fmt: skip
        ax.axhline(0.0, color="0.5", lw=0.6, zorder=0)
    elif kind == "learned scale":
        ax.set_ylabel("learned scale\n(× segment scale)", fontsize=8)
        ax.set_ylim(0.0, 1.05)
    else:
        ax.set_ylabel("1st direction\n(components)", fontsize=8)
        ax.set_ylim(-1.05, 1.05)
    handles, labels = _unique(ax)
    if handles:
        ax.legend(handles, labels, loc="upper left", bbox_to_anchor=(1.005, 1.0),
                  fontsize=7, frameon=False)  # fmt: skip


def _segment_names(fig, ax, names: list[str], starts: np.ndarray) -> None:
    """Shade the segments in turn on ``ax`` and write each name inside its stretch:
    across where it fits, upright where only that fits, else left out (a task of many
    short segments: the bands still show where each one is)."""
    fig.draw_without_rendering()  # (the layout sets the axes' size the fit depends on)
    renderer = fig.canvas.get_renderer()
    x_per_pixel = (starts[-1] - starts[0]) / max(ax.get_window_extent(renderer).width, 1.0)
    height = ax.get_window_extent(renderer).height
    ax.set_ylim(0.0, 1.0)
    for k, name in enumerate(names):
        a, b = starts[k], starts[k + 1]
        ax.axvspan(a, b, color="0.93" if k % 2 else "0.82", lw=0)
        width = (b - a) / x_per_pixel
        text = ax.text((a + b) / 2, 0.5, name, ha="center", va="center", fontsize=7)
        box = text.get_window_extent(renderer)
        if box.width <= width - 4 and box.height <= height - 2:
            continue
        text.set_rotation(90)
        if box.height <= width - 2 and box.width <= height - 2:
            continue
        text.remove()


def _unique(ax):
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles, strict=True))
    return list(uniq.values()), list(uniq.keys())


def _plot_learned(scale_ax, direction_ax, t0: float, duration: float, entry: dict) -> None:
    """A segment's learned scales (one line per principal direction) and its first
    direction's components (one line per learned variable) over its stretch of time."""
    t = t0 + duration * np.asarray(entry["phase"])
    scales = np.asarray(entry["scales"])
    first = np.asarray(entry["directions"])[:, :, 0]
    for k in range(scales.shape[1]):
        scale_ax.plot(t, scales[:, k], color=f"C{k}", lw=1.2, label=f"direction {k + 1}")
    for j, name in enumerate(entry["variables"]):
        direction_ax.plot(t, first[:, j], color=_VARIABLE_COLOURS[name], lw=1.2, label=name)
    for ax in (scale_ax, direction_ax):
        ax.axvspan(t0, t0 + duration, color="C2", alpha=0.06, lw=0)
