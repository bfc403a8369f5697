"""The divisible condition's maths (Sec. V-B): the clutched position mapping, the force
set-point of a commanded penetration and the tool orientation from a surface normal.

Pure (numpy and :mod:`csa_cli.core.frames`); :class:`csa_cli.conditions.divisible.Divisible`
applies them once a tick. They work on Python floats (vectors as tuples of floats), as
the executor's scalar path does: a tick's few 3-vectors cost less as floats than as
numpy arrays, and float arithmetic rounds the same way on every machine. See
docs/conditions.md.
"""

from __future__ import annotations

import math

import numpy as np

from .frames import quat_tuple_from_axes


class ClutchMapping:
    """Device position -> commanded robot position with a clutch (relative mapping).

    ``x = x_anchor + scaling * R_in (p - p_anchor)`` while the clutch is released; while
    it is held the robot target stays where it was and the device may be re-centred;
    the anchors are re-taken when it is released (and at the first sample).

    Parameters
    ----------
    x0 : array_like, shape (3,)
        Robot target at the first sample, world, m.
    rotation : array_like, shape (3, 3)
        Device axes -> world.
    scaling : float
    """

    def __init__(self, x0, rotation, scaling: float):
        self.x_anchor = tuple(float(c) for c in x0)
        rs = float(scaling) * np.asarray(rotation, dtype=float)
        self.rs = tuple(tuple(row) for row in rs.tolist())  # (3 rows of 3 floats)
        self.p_anchor: tuple | None = None
        self.x = self.x_anchor

    def update(self, p, clutch: bool) -> tuple[float, float, float]:
        """The commanded robot position (3 floats, m) for device position ``p`` (3
        floats, m)."""
        if clutch:
            if self.p_anchor is not None:  # just pressed: freeze the target here
                self.x_anchor = self.x
                self.p_anchor = None
            return self.x
        p0, p1, p2 = float(p[0]), float(p[1]), float(p[2])
        if self.p_anchor is None:  # first sample or just released: re-anchor
            self.p_anchor = (p0, p1, p2)
        a0, a1, a2 = self.p_anchor
        d0, d1, d2 = p0 - a0, p1 - a1, p2 - a2
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self.rs
        x0, x1, x2 = self.x_anchor
        self.x = (
            x0 + (r00 * d0 + r01 * d1 + r02 * d2),
            x1 + (r10 * d0 + r11 * d1 + r12 * d2),
            x2 + (r20 * d0 + r21 * d1 + r22 * d2),
        )
        return self.x


def nearest_in_window(points, px: float, py: float, pz: float, lo: int, hi: int) -> int:
    """Index of the row of ``points[lo:hi]`` (array, shape (n, 3), m) nearest to (px,
    py, pz): the smallest squared distance ``dx * dx + dy * dy + dz * dz``, the first
    of equally near rows (the first NaN distance if there is one, as numpy's
    ``argmin`` of the rows' sums of squares); ``lo`` for an empty window.

    Plain Python on an array, so that numba compiles it as it is
    (:mod:`csa_cli.accel.spatial`): the divisible condition tracks the tool's nearest
    sample of the nominal path in a window about the last one, every tick."""
    k = lo
    best = math.inf
    for i in range(lo, hi):
        dx = points[i, 0] - px
        dy = points[i, 1] - py
        dz = points[i, 2] - pz
        d = dx * dx + dy * dy + dz * dz
        if d != d:
            return i
        if d < best:
            best = d
            k = i
    return k


def force_setpoint(depth: float, k_virtual: float, cap: float) -> tuple[float, bool]:
    """Normal-force set-point (N) of a commanded penetration ``depth`` (m) and whether
    the cap clipped it: ``min(k_virtual * max(depth, 0), cap)``."""
    f = k_virtual * max(float(depth), 0.0)
    if f > cap:
        return float(cap), True
    return f, False


def smoothstep(x: float) -> float:
    x = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def nlerp(q0, q1, w: float):
    """Normalised linear interpolation of two unit quaternions (4 floats each, [x, y,
    z, w]), the shorter way, with weight ``w`` in [0, 1] on ``q1``: ``q0`` itself at
    ``w <= 0``, ``q1`` itself at ``w >= 1``, else a tuple of 4 floats."""
    if w <= 0.0:
        return q0
    if w >= 1.0:
        return q1
    a0, a1, a2, a3 = q0
    b0, b1, b2, b3 = q1
    if a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3 < 0.0:
        b0, b1, b2, b3 = -b0, -b1, -b2, -b3
    v = 1.0 - w
    c0, c1, c2, c3 = v * a0 + w * b0, v * a1 + w * b1, v * a2 + w * b2, v * a3 + w * b3
    k = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2 + c3 * c3)
    return (c0 / k, c1 / k, c2 / k, c3 / k)


def surface_orientation(normal, heading) -> tuple[float, float, float, float]:
    """Tool quaternion [x, y, z, w] (4 floats) with z into the surface (-normal, 3
    floats), x along ``heading`` (3 floats) projected into the tangent plane (any
    tangent if the heading is along the normal)."""
    n0, n1, n2 = normal
    h0, h1, h2 = heading
    d = h0 * n0 + h1 * n1 + h2 * n2
    x0, x1, x2 = h0 - d * n0, h1 - d * n1, h2 - d * n2
    nrm = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if nrm < 1e-9:
        a0, a1, a2 = (0.0, 1.0, 0.0) if abs(n1) < 0.9 else (1.0, 0.0, 0.0)
        d = a0 * n0 + a1 * n1 + a2 * n2
        x0, x1, x2 = a0 - d * n0, a1 - d * n1, a2 - d * n2
        nrm = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    return quat_tuple_from_axes((x0 / nrm, x1 / nrm, x2 / nrm), (-n0, -n1, -n2))


__all__ = [
    "ClutchMapping", "force_setpoint", "nearest_in_window", "nlerp", "smoothstep",
    "surface_orientation",
]  # fmt: skip
