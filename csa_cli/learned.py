"""Learned corrections in ``csa learn``: the task's ``corrections.learned`` choices
learned from the demonstrations (:mod:`csa_cli.core.learned` does the maths), and the
checks on their number.
"""

from __future__ import annotations

import numpy as np

from .core.learned import learn_corrections, learned_to_dict
from .errors import CsaError
from .files.task_file import Task


def check_learned_demos(task: Task, n_demos: int) -> None:
    """A task with learned corrections needs two demonstrations or more."""
    for i, seg in enumerate(task.segments):
        if seg.corrections.learned is not None and n_demos < 2:
            raise CsaError(
                str(task.path), f"learned corrections need 2 demonstrations or more "
                f"(--demo), got {n_demos}", f"segments[{i}].corrections.learned",
            )  # fmt: skip


def learned_entry(task: Task, i: int, runs, warnings: list | None = None) -> dict:
    """A segment's learned corrections (:func:`csa_cli.core.learned.learn_corrections`)
    from its demonstrations ``runs`` (DemoSegments), as the model's ``learned`` entry;
    a segment where they do not vary gets its lower bound and a line in ``warnings``."""
    seg = task.segments[i]
    choice = seg.corrections.learned
    scale = np.array([seg.corrections.scale.get(v, 0.0) for v in seg.variables])
    index = tuple(seg.variables.index(v) for v in choice.variables)
    lc = learn_corrections(
        [(r.t, r.y) for r in runs], index, choice.variables, scale, choice.k_std,
        choice.floor, choice.smooth,
    )  # fmt: skip
    if not lc.varies and warnings is not None:
        warnings.append(
            f"{task.path}: segments[{i}].corrections.learned: the demonstrations do not "
            f"vary in this segment: its corrections are at their lower bound "
            f"(floor {choice.floor:g} x scale)"
        )
    return learned_to_dict(lc)


__all__ = ["check_learned_demos", "learned_entry"]
