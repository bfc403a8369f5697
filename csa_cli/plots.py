"""Inspection plots (matplotlib, headless Agg). Imported only when a plot is asked for."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .core import dmp as D
from .files.atomic import atomic_path


def plot_model(task, segments: list[dict], refs, out: str | Path) -> None:
    """Each variable's waypoints, reference and forward/backward DMP rollouts over the
    task's timeline (segments laid end to end), one panel per variable; with learned
    corrections (``learned`` entries), two panels more: the learned scale along each
    principal direction and the components of the first direction, along the path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dt = 1.0 / task.control_rate
    rows = [("free", k, name, "m") for k, name in enumerate("xyz")]
    rows += [("surface", 0, "u", ""), ("surface", 1, "v", ""), ("surface", 2, "force", "N")]
    present = {s.mode for s in task.segments}
    rows = [r for r in rows if r[0] in present]
    learned = any("learned" in e for e in segments)
    n_rows = len(rows) + (2 if learned else 0)
    fig, axes = plt.subplots(n_rows, 1, figsize=(12, 1.9 * n_rows + 0.8), sharex=True)
    axes = np.atleast_1d(axes)
    t0 = 0.0
    for seg, entry, ref in zip(task.segments, segments, refs, strict=True):
        fwd = D.DMP.from_dict(entry["forward"])
        bwd = D.DMP.from_dict(entry["backward"])
        tf, xf, _ = D.rollout(fwd, dt)
        tb, xb, _ = D.rollout(bwd, dt)
        if "learned" in entry:
            _plot_learned(axes[len(rows) :], t0, fwd.duration, entry["learned"])
        for ax, (mode, k, name, unit) in zip(axes, rows, strict=False):
            if seg.mode != mode:
                continue
            ax.plot(t0 + ref.t, ref.y[:, k], color="0.6", lw=3, label="reference")
            ax.plot(t0 + tf, xf[:, k], color="C0", lw=1, label="DMP forward")
            ax.plot(t0 + fwd.duration - tb, xb[:, k], color="C3", lw=1, ls="--",
                    label="DMP backward (reversed)")  # fmt: skip
            if seg.t is not None and len(seg.t) and not entry.get("demo_std"):
                ax.plot(t0 + seg.t, seg.values[:, k], "k.", ms=4, label="waypoints")
            ax.set_ylabel(f"{name} ({unit})" if unit else name)
        for ax in axes:
            ax.axvline(t0, color="0.85", lw=0.8)
        t0 += fwd.duration
    if learned:
        axes[len(rows)].set_ylabel("learned scale\n(x scale)")
        axes[len(rows)].set_ylim(0.0, 1.05)
        axes[len(rows) + 1].set_ylabel("1st direction")
        axes[len(rows) + 1].set_ylim(-1.05, 1.05)
        for ax in axes[len(rows) :]:
            ax.legend(*_unique(ax), loc="upper right", ncol=3, fontsize=7, frameon=False)
    handles, labels = axes[0].get_legend_handles_labels()
    uniq = dict(zip(labels, handles, strict=True))
    fig.legend(uniq.values(), uniq.keys(), loc="upper center", ncol=4, frameon=False)
    axes[-1].set_xlabel("task time (s), segments end to end")
    fig.suptitle(f"{task.name}: reference and learned DMPs", y=0.995, fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.96))
    out = Path(out)
    with atomic_path(out) as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def _unique(ax):
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles, strict=True))
    return list(uniq.values()), list(uniq.keys())


#: The learned variables' colours, in this order (C3, C4, ...).
_VARIABLE_ORDER = ("x", "y", "z", "u", "v", "force")


def _plot_learned(axes, t0: float, duration: float, entry: dict) -> None:
    """A segment's learned scales (one line per principal direction) and its first
    direction's components (one line per learned variable) over its stretch of time."""
    t = t0 + duration * np.asarray(entry["phase"])
    scales = np.asarray(entry["scales"])
    first = np.asarray(entry["directions"])[:, :, 0]
    for k in range(scales.shape[1]):
        axes[0].plot(t, scales[:, k], color=f"C{k}", lw=1.2, label=f"direction {k + 1}")
    for j, name in enumerate(entry["variables"]):
        color = f"C{_VARIABLE_ORDER.index(name) + 3}"
        axes[1].plot(t, first[:, j], color=color, lw=1.2, label=name)
    for ax in axes:
        ax.axvspan(t0, t0 + duration, color="C2", alpha=0.06, lw=0)
