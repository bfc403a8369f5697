"""The divisible condition's maths (Sec. V-B): the clutched position mapping, the force
set-point of a commanded penetration and the tool orientation from a surface normal.

Pure (numpy and :mod:`csa_cli.core.frames`); :class:`csa_cli.conditions.divisible.Divisible`
applies them once a tick. See docs/conditions.md.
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
    x0 : array, shape (3,)
        Robot target at the first sample, world, m.
    rotation : array, shape (3, 3)
        Device axes -> world.
    scaling : float
    """

    def __init__(self, x0, rotation, scaling: float):
        self.x_anchor = np.asarray(x0, dtype=float).copy()
        self.rs = float(scaling) * np.asarray(rotation, dtype=float)
        self.p_anchor: np.ndarray | None = None
        self.x = self.x_anchor.copy()

    def update(self, p, clutch: bool) -> np.ndarray:
        """The commanded robot position (3,) for device position ``p`` (3,), m."""
        p = np.asarray(p, dtype=float)
        if clutch:
            if self.p_anchor is not None:  # just pressed: freeze the target here
                self.x_anchor = self.x.copy()
                self.p_anchor = None
            return self.x
        if self.p_anchor is None:  # first sample or just released: re-anchor
            self.p_anchor = p.copy()
        self.x = self.x_anchor + self.rs @ (p - self.p_anchor)
        return self.x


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


def nlerp(q0: np.ndarray, q1: np.ndarray, w: float) -> np.ndarray:
    """Normalised linear interpolation of two unit quaternions (arrays (4,)), the
    shorter way, with weight ``w`` in [0, 1] on ``q1``."""
    if w <= 0.0:
        return q0
    if w >= 1.0:
        return q1
    a0, a1, a2, a3 = q0.tolist()
    b0, b1, b2, b3 = q1.tolist()
    if a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3 < 0.0:
        b0, b1, b2, b3 = -b0, -b1, -b2, -b3
    v = 1.0 - w
    c0, c1, c2, c3 = v * a0 + w * b0, v * a1 + w * b1, v * a2 + w * b2, v * a3 + w * b3
    k = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2 + c3 * c3)
    return np.array([c0 / k, c1 / k, c2 / k, c3 / k])


def surface_orientation(normal, heading) -> np.ndarray:
    """Tool quaternion with z into the surface (-normal), x along ``heading`` projected
    into the tangent plane (any tangent if the heading is along the normal)."""
    n0, n1, n2 = (float(c) for c in normal)
    h0, h1, h2 = (float(c) for c in heading)
    d = h0 * n0 + h1 * n1 + h2 * n2
    x0, x1, x2 = h0 - d * n0, h1 - d * n1, h2 - d * n2
    nrm = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if nrm < 1e-9:
        a0, a1, a2 = (0.0, 1.0, 0.0) if abs(n1) < 0.9 else (1.0, 0.0, 0.0)
        d = a0 * n0 + a1 * n1 + a2 * n2
        x0, x1, x2 = a0 - d * n0, a1 - d * n1, a2 - d * n2
        nrm = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    return np.array(quat_tuple_from_axes((x0 / nrm, x1 / nrm, x2 / nrm), (-n0, -n1, -n2)))


__all__ = ["ClutchMapping", "force_setpoint", "nlerp", "smoothstep", "surface_orientation"]
