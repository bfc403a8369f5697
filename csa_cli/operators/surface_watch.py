"""What the simulated operator of the corrective condition works out of the surface
under the tool: its closest point and frame (compiled), the direction of the planned
path there, and its watch over a declared region (and the redo of one missed).

What runs every tick is on Python floats and 3-tuples, as in
:mod:`csa_cli.operators.expert` (numpy's per-call cost on 3-vectors would dominate a
tick).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ..core.surface import patch_closest_point, patch_frame


def surface_under(breaks_u, breaks_v, coeffs, px, py, pz, u, v):
    """The closest surface point to (px, py, pz) from the seed (u, v) and the frame
    there: the core's :func:`~csa_cli.core.surface.patch_closest_point`, then its
    :func:`~csa_cli.core.surface.patch_frame` (one compiled call a tick, not two).

    Returns
    -------
    u, v : float
    r : tuple of 3 floats
        The point, m.
    r_u, r_v : tuple of 3 floats
        m per unit u, v.
    n : tuple of 3 floats
        The unit normal.
    """
    u, v, _dist = patch_closest_point(breaks_u, breaks_v, coeffs, px, py, pz, u, v)
    r, ru, rv, n = patch_frame(breaks_u, breaks_v, coeffs, u, v)
    return u, v, r, ru, rv, n


@functools.cache
def compiled_surface_under():
    """:func:`surface_under` compiled (:func:`csa_cli.accel.compile_reference`)."""
    from ..accel import (
        compile_reference,
        spatial,  # noqa: F401 (registers the core's surface helpers)
    )

    return compile_reference(surface_under)


def combine(a: float, x, b: float, y) -> tuple[float, float, float]:
    """a x + b y of two 3-vectors, component by component."""
    return a * x[0] + b * y[0], a * x[1] + b * y[1], a * x[2] + b * y[2]


def plan_tangent(seg, u: float, v: float) -> tuple[float, float]:
    """The direction of a surface segment's planned path (its waypoints' polyline in
    (u, v)) at its point nearest (u, v)."""
    p = np.asarray(seg.values[:, :2], dtype=float)
    d = p[1:] - p[:-1]
    length2 = np.maximum((d * d).sum(axis=1), 1e-18)
    w = np.clip(((np.array([u, v]) - p[:-1]) * d).sum(axis=1) / length2, 0.0, 1.0)
    near = p[:-1] + w[:, None] * d
    k = int(np.argmin(((near - [u, v]) ** 2).sum(axis=1)))
    t = d[k] / math.sqrt(length2[k])
    return float(t[0]), float(t[1])


class RegionWatch:
    """What the operator saw of one region on its way over it, and its redo.

    ``watch``: counts the ticks inside the region and those pressed for it; on leaving
    with too few pressed (``redo_fraction``), and where the segment can reverse, the
    redo starts: ``back_in`` (push against the motion: the task runs backward) until
    the tool is seen inside the region again, ``back_out`` until it is seen past its
    start, then ``slow`` (push less against the motion, so the task goes forward at
    ``redo_rate``, and press the region's force) until it is seen past the region's
    end; then ``done`` (a region is redone once). The operator acts on what it sees
    with its reaction delay, as always."""

    def __init__(self):
        self.state = "watch"
        self.was_inside = False
        self.ticks = 0
        self.good = 0
        self.forward = None  # the direction of motion in (u, v) when the redo began
        self.t = 0.0

    def step(self, obs, inside: bool, force: float, heading, cfg, dt: float) -> str:
        """Account for this tick (``force``: what counts as pressed for the region, N;
        ``heading``: the tool's direction of motion in (u, v), or None where the
        segment cannot reverse); the state after it."""
        was, self.was_inside = self.was_inside, inside
        if self.state == "watch":
            if inside:
                self.ticks += 1
                self.good += obs.force >= force
            elif was:  # just left the region: was it worked?
                frac = self.good / self.ticks if self.ticks else 1.0
                if frac < cfg.redo_fraction and heading is not None:
                    self.state, self.forward, self.t = "back_in", heading, 0.0
                else:
                    self.ticks = self.good = 0
            return self.state
        if self.state in ("back_in", "back_out"):
            self.t += dt
            if self.t >= cfg.redo_time:
                self.state = "slow"
            elif self.state == "back_in" and inside:
                self.state = "back_out"
            elif self.state == "back_out" and not inside:
                self.state = "slow"
        elif self.state == "slow" and was and not inside:
            self.state = "done"
        return self.state
