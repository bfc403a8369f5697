"""The nominal path of a model, sampled with zero input: what the baseline conditions
and their simulated operators follow.

Pure (numpy and the core executor): :func:`nominal_reference` rolls the executor out
once with no input and keeps every sample's pose, surface coordinates, force and
heading.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import executor as E

#: Sampling step (s) of the nominal reference path.
REF_DT = 0.01


@dataclass(frozen=True)
class Reference:
    """The nominal path, sampled every ``dt`` of nominal time (zero input).

    Attributes
    ----------
    dt : float
        s between samples; sample k is at nominal time k dt.
    segment : array of int, shape (n,)
    surface : array of bool, shape (n,)
        Sample of a surface segment.
    position : array, shape (n, 3)
        Tool point, world, m (on a surface: r(u, v)).
    orientation : array, shape (n, 4)
        [x, y, z, w].
    uv : array, shape (n, 2)
        Surface coordinates (NaN in free space).
    force : array, shape (n,)
        Nominal force set-point, N (0 in free space).
    heading : array, shape (n, 3)
        Surface samples: the unit heading the tool x axis follows (zeros in free space).
    force_cap : array, shape (n,)
        N, the sample's segment cap.
    starts : array of int, shape (n_segments + 1,)
        First sample of each segment; the last entry is n.
    names, modes : tuple of str
        Per segment.
    start_events, end_events : tuple of tuples of str
        Per segment.
    """

    dt: float
    segment: np.ndarray
    surface: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    uv: np.ndarray
    force: np.ndarray
    heading: np.ndarray
    force_cap: np.ndarray
    starts: np.ndarray
    names: tuple
    modes: tuple
    start_events: tuple
    end_events: tuple

    @property
    def duration(self) -> float:
        """Nominal time of the last sample, s."""
        return (len(self.segment) - 1) * self.dt


def nominal_reference(model, surface, dt: float = REF_DT, plans=None) -> Reference:
    """Roll a model's nominal path out with zero input (see :class:`Reference`);
    ``plans``: the model's (:func:`csa_cli.core.executor.plans_from_model`), if made."""
    task = model.task
    plans = E.plans_from_model(model) if plans is None else plans
    cfg = E.ExecutorConfig(dt=dt, input_rotation=task.input_rotation, edge_margin=task.edge_margin)
    cmds = E.Executor(plans, surface, cfg).run(np.zeros((0, 3)))
    n = len(cmds)
    seg = np.array([c.segment for c in cmds], dtype=np.int64)
    surf = np.array([c.mode == "surface" for c in cmds])
    pos = np.array([c.position for c in cmds], dtype=float)
    quat = np.array([c.orientation for c in cmds], dtype=float)
    uv = np.full((n, 2), np.nan)
    force = np.zeros(n)
    for k in np.flatnonzero(surf):
        uv[k] = cmds[k].commanded[:2]
        force[k] = cmds[k].commanded[2]
    starts = np.searchsorted(seg, np.arange(len(plans) + 1), side="left")
    heading = np.zeros((n, 3))
    cap = np.array([plans[s].force_cap for s in seg], dtype=float)
    for i, p in enumerate(plans):
        a, b = int(starts[i]), int(starts[i + 1])
        if p.mode != "surface" or b <= a:
            continue
        if p.orientation_mode == "motion":
            heading[a:b] = motion_heading(pos[a:b], dt)
        else:
            heading[a:b] = np.asarray(p.heading, dtype=float)
    return Reference(
        dt=dt, segment=seg, surface=surf, position=pos, orientation=quat, uv=uv,
        force=force, heading=heading, force_cap=cap, starts=starts,
        names=tuple(p.name for p in plans), modes=tuple(p.mode for p in plans),
        start_events=tuple(tuple(p.start_events) for p in plans),
        end_events=tuple(tuple(p.end_events) for p in plans),
    )  # fmt: skip


def motion_heading(pos: np.ndarray, dt: float) -> np.ndarray:
    """Unit direction of motion (m, 3) of a path; at rest, the nearest moving sample's."""
    if len(pos) < 2:
        return np.tile([1.0, 0.0, 0.0], (len(pos), 1))
    vel = np.gradient(pos, dt, axis=0)
    speed = np.linalg.norm(vel, axis=1)
    moving = np.flatnonzero(speed >= E.SPEED_EPS)
    if not len(moving):
        return np.tile([1.0, 0.0, 0.0], (len(pos), 1))
    idx = moving[np.clip(np.searchsorted(moving, np.arange(len(pos))), 0, len(moving) - 1)]
    return vel[idx] / speed[idx, None]


__all__ = ["REF_DT", "Reference", "motion_heading", "nominal_reference"]
