"""Inspection plots (matplotlib, headless Agg). Imported only when a plot is asked for."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .core import dmp as D
from .files.atomic import atomic_path


def plot_model(task, segments: list[dict], refs, out: str | Path) -> None:
    """Each variable's waypoints, reference and forward/backward DMP rollouts over the
    task's timeline (segments laid end to end), one panel per variable."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dt = 1.0 / task.control_rate
    rows = [("free", k, name, "m") for k, name in enumerate("xyz")]
    rows += [("surface", 0, "u", ""), ("surface", 1, "v", ""), ("surface", 2, "force", "N")]
    present = {s.mode for s in task.segments}
    rows = [r for r in rows if r[0] in present]
    fig, axes = plt.subplots(len(rows), 1, figsize=(12, 1.9 * len(rows) + 0.8), sharex=True)
    axes = np.atleast_1d(axes)
    t0 = 0.0
    for seg, entry, ref in zip(task.segments, segments, refs, strict=True):
        fwd = D.DMP.from_dict(entry["forward"])
        bwd = D.DMP.from_dict(entry["backward"])
        tf, xf, _ = D.rollout(fwd, dt)
        tb, xb, _ = D.rollout(bwd, dt)
        for ax, (mode, k, name, unit) in zip(axes, rows, strict=True):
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
