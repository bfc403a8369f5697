"""Segment plans: what the executor needs of each segment of a model, and the records
the tick reads (:mod:`csa_cli.core.tick`), built from them once.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from . import dmp as D
from .correction import discretise
from .learned import mapping_table
from .surface import Surface, point_frame
from .tick import DIRECTION_STEP, SEGMENT

#: Below this nominal speed (m/s; on a surface, of the surface point) the direction of
#: motion is taken from the last faster tick: at rest, and in the first ticks of a
#: segment where a learned DMP may creep either way, the direction is not defined.
SPEED_EPS = 1e-3


@dataclass(frozen=True)
class SegmentPlan:
    """What the executor needs of one segment (built from a model segment).

    Attributes
    ----------
    name, mode : str
    forward, backward : DMP
    scale : tuple of 3 floats
        Correction at full input per variable (0: not correctable).
    stiffness : float
        k_c of the correction dynamics, 1/s^2.
    gamma : float
    force_cap : float
    orient_t, orient_q : arrays or None
        Free space orientation waypoints.
    orientation_mode : str or None
        "fixed" or "motion" on a surface.
    heading : array, shape (3,) or None
    start_events, end_events : tuple of str
    """

    name: str
    mode: str
    forward: D.DMP
    backward: D.DMP
    scale: tuple
    stiffness: float
    gamma: float
    force_cap: float
    orient_t: np.ndarray | None
    orient_q: np.ndarray | None
    orientation_mode: str | None
    heading: np.ndarray | None
    start_events: tuple
    end_events: tuple
    near_surface: bool = False
    heading_list: list | None = None
    #: Unit forward direction of the nominal path per DIRECTION_STEP of path time, in
    #: the correction frame (see :func:`direction_table`); rows are lists of 3 floats.
    directions: list | None = None
    #: Learned corrections' input mapping per phase sample, shape (n, 3, 3)
    #: (:func:`~csa_cli.core.learned.mapping_table`), or None: the plain scales.
    mapping: np.ndarray | None = None

    def __post_init__(self):
        if self.heading is not None and self.heading_list is None:
            object.__setattr__(self, "heading_list", [float(c) for c in self.heading])


def surface_frame_rows(surface: Surface | None) -> list | None:
    """The correction frame's axes e_u, e_v, n as rows of three floats (None without a
    surface)."""
    if surface is None:
        return None
    f = np.asarray(surface.frame, dtype=float)
    return [list(map(float, f[:, k])) for k in range(3)]


def with_directions(plans: list, surface: Surface | None) -> list:
    """``plans`` with every plan's :func:`direction_table` filled in (a plan that has
    one already is kept as it is)."""
    rows = surface_frame_rows(surface)
    return [
        p if p.directions is not None
        else dataclasses.replace(p, directions=direction_table(p, surface, rows))
        for p in plans
    ]  # fmt: skip


def direction_table(plan: SegmentPlan, surface: Surface | None, frame_rows) -> list:
    """Forward direction of the nominal path along the segment, in the correction frame.

    The forward DMP is rolled out from its own start at ``DIRECTION_STEP``; each
    sample's velocity (free: world; surface: the world velocity of the surface point,
    in e_u, e_v components) is normalised. Where the path is (nearly) at rest, below
    ``SPEED_EPS``, the nearest moving sample's direction is used; a segment that never
    moves has no direction (rows of None), and the rate heuristic then leaves the rate
    at 1. Eq. 7 compares the operator's push with *this* direction: the way the task
    moves at this point of its path, not the DMP's transient back towards its path
    after a transition moved its start.
    """
    dmp = plan.forward
    n = int(math.ceil(dmp.duration / DIRECTION_STEP)) + 1
    _, x, xd = D.rollout(dmp, dmp.duration / (n - 1), n_steps=n)
    rows: list = []
    for k in range(n):
        if plan.mode == "free":
            v = xd[k].tolist()
        else:
            _, ru, rv, _ = point_frame(surface, float(x[k, 0]), float(x[k, 1]))
            w = ru * float(xd[k, 0]) + rv * float(xd[k, 1])
            eu, ev, _ = frame_rows
            v = [float(w @ eu), float(w @ ev), 0.0]
        speed = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
        rows.append([c / speed for c in v] if speed >= SPEED_EPS else None)
    moving = [k for k, r in enumerate(rows) if r is not None]
    if not moving:
        return rows
    filled, j = [], 0
    for k in range(n):  # nearest moving sample (ties: the earlier one)
        while j + 1 < len(moving) and abs(moving[j + 1] - k) < abs(moving[j] - k):
            j += 1
        filled.append(rows[moving[j]])
    return filled


def plans_from_model(model) -> list[SegmentPlan]:
    """Segment plans from a loaded :class:`~csa_cli.files.model_file.Model`."""
    plans = []
    segs = model.segments
    for i, seg in enumerate(segs):
        spec = seg.spec
        corr = spec.corrections
        scale = tuple(float(corr.scale.get(v, 0.0)) for v in spec.variables)
        stiffness = corr.stiffness if corr.stiffness is not None else 2.0 * seg.forward.alpha
        learned = getattr(seg, "learned", None)
        near = spec.mode == "free" and (
            (i > 0 and segs[i - 1].mode == "surface")
            or (i + 1 < len(segs) and segs[i + 1].mode == "surface")
        )
        plans.append(
            SegmentPlan(
                name=spec.name,
                mode=spec.mode,
                forward=D.prepare(seg.forward),
                backward=D.prepare(seg.backward),
                scale=scale,
                stiffness=float(stiffness),
                gamma=corr.gamma,
                force_cap=spec.force_cap,
                orient_t=seg.orient_t,
                orient_q=seg.orient_q,
                orientation_mode=spec.orientation_mode,
                heading=spec.heading,
                start_events=spec.start_events,
                end_events=spec.end_events,
                near_surface=near,
                mapping=None if learned is None else mapping_table(learned, scale),
            )
        )
    return plans


def record(dtype: np.dtype) -> np.ndarray:
    """An array of one zeroed record of ``dtype``."""
    return np.zeros(1, dtype=dtype)


def frozen(a) -> np.ndarray:
    """A read-only float64 C array (the tick's constant arrays, one type each)."""
    out = np.array(a, dtype=np.float64, order="C")
    out.setflags(write=False)
    return out


def dmp_step(dmp: D.DMP):
    """The step record and forcing table of a (3-variable) DMP."""
    table, goal, s_end, pos_scale = D.forcing_table(dmp)
    rec = record(D.STEP)
    r = rec[0]
    r["goal"], r["s_end"], r["pos_scale"] = goal, s_end, pos_scale
    r["alpha"], r["beta"], r["tau"], r["a_s"] = dmp.alpha, dmp.beta, dmp.duration, dmp.a_s
    rec.setflags(write=False)
    return rec, frozen(table)


def segment_records(plan: SegmentPlan, dt: float, frame_rows) -> tuple:
    """A segment's constants for :func:`~csa_cli.core.tick.tick`: (seg, fwd, fwd_table,
    bwd, bwd_table, directions, headings, mapping, orient_t, orient_q)."""
    f, b = plan.forward, plan.backward
    if f.n_vars != 3 or b.n_vars != 3:
        raise ValueError(f"segment {plan.name!r}: expected 3 variables, got {f.n_vars}")
    seg = record(SEGMENT)
    r = seg[0]
    surface = plan.mode == "surface"
    r["free"] = plan.mode == "free"
    r["near"] = plan.near_surface
    r["motion"] = surface and plan.orientation_mode == "motion"
    rows = plan.directions
    r["moves"] = rows[0] is not None
    r["learned"] = plan.mapping is not None
    r["scale"] = [float(c) for c in plan.scale]
    r["coeffs"] = discretise(plan.stiffness, dt)
    r["gamma"], r["force_cap"] = float(plan.gamma), float(plan.force_cap)
    r["t_fwd"] = -f.duration / f.a_s
    r["t_bwd"] = b.duration / b.a_s
    if plan.heading_list is not None:
        r["heading"] = plan.heading_list
    g = (f.goal - f.x0).tolist()
    r["start_dir"] = g[:2]
    directions = np.zeros((len(rows), 3))
    headings = np.zeros((len(rows), 3))
    if r["moves"]:
        directions[:] = rows
        if r["motion"]:  # the heading (world) of each direction row
            eu, ev, _ = frame_rows
            headings[:] = [
                (d[0] * eu[0] + d[1] * ev[0], d[0] * eu[1] + d[1] * ev[1],
                 d[0] * eu[2] + d[1] * ev[2])
                for d in rows
            ]  # fmt: skip
    orient_t, orient_q = [0.0, 1.0], [[[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0]]]
    if plan.orient_t is not None:
        orient_t = [float(t) for t in plan.orient_t]
        qs = [[float(c) for c in q] for q in plan.orient_q]
        orient_q = []
        for q0, q1 in zip(qs[:-1], qs[1:], strict=True):
            if q0[0] * q1[0] + q0[1] * q1[1] + q0[2] * q1[2] + q0[3] * q1[3] < 0.0:
                q1 = [-c for c in q1]  # the shorter way round
            orient_q.append([q0, q1])
    seg.setflags(write=False)
    return (
        seg, *dmp_step(f), *dmp_step(b), frozen(directions), frozen(headings),
        frozen(np.zeros((2, 3, 3)) if plan.mapping is None else plan.mapping),
        frozen(orient_t), frozen(orient_q),
    )  # fmt: skip
