"""A human motor model: how long a person takes to make a move (pure: numpy/stdlib).

The simulated operators of the baseline conditions (:mod:`csa_cli.operators.baseline`)
time each move of their script with a :class:`MotorModel` over the move's own geometry,
so that their times emerge from the task's paths and tolerances:

- **a point-to-point move** (free space, to a target of width ``W``, ``D`` along the
  path): Fitts' law in its Shannon form (Fitts 1954; MacKenzie 1992),
  ``MT = a + b log2(D / W + 1)``;
- **following a path within a tolerance** (a tube of width ``W``, ``L`` long: a pass
  in contact with a surface, a seam followed within a declared deviation): the steering
  law for a straight tunnel (Accot & Zhai 1997), ``T = a + b L / W``;
- either way, never faster than a hand speed cap: a move that follows a profile whose
  peak speed is ``v_peak`` at time scale 1 takes at least ``T_profile v_peak /
  max_speed``.

Both laws are scale-free in (D, W) and (L, W): a move through a device at a fixed
scaling has the same index of difficulty in the device's frame as in the task's, so
the models take lengths in the task's frame (world, m). A tolerance of +-e about a
target or a path is a width ``W = 2 e``.

Units: lengths m, times s, speeds m/s; ``fitts_b`` s per bit, ``steer_b`` s per unit
of L / W. The defaults and where they come from: docs/operators.md ("Where the defaults
come from"); the two instances :data:`HAND` (the direct hand, the manual condition)
and :data:`TELEOPERATION` (the hand through the divisible condition's device).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MotorModel:
    """The movement-time laws of one way of moving (the hand, or the hand through a
    device).

    Attributes
    ----------
    fitts_a : float
        s, Fitts' law intercept.
    fitts_b : float
        s per bit, Fitts' law slope (1 / the index of performance).
    steer_a : float
        s, steering law intercept.
    steer_b : float
        s per unit of L / W, steering law slope (W / steer_b is the steady speed
        through a tube of width W).
    max_speed : float
        m/s, the largest peak speed of the moved point (the hand; through a device, the
        tool as the operator sees it move).
    width : float
        m, the width aimed at where the task declares no tolerance (a target's
        diameter, a path's tube width).
    """

    fitts_a: float = 0.1
    fitts_b: float = 0.1
    steer_a: float = 0.1
    steer_b: float = 0.05
    max_speed: float = 1.0
    width: float = 0.01

    def __post_init__(self):
        for name in ("fitts_b", "steer_b", "max_speed", "width"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"MotorModel.{name}: expected a number > 0, got {v!r}")
        for name in ("fitts_a", "steer_a"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ValueError(f"MotorModel.{name}: expected a finite number, got {v!r}")

    def fitts_time(self, distance: float, width: float | None = None) -> float:
        """s: Fitts' law, ``a + b log2(D / W + 1)`` (never below 0).

        Parameters
        ----------
        distance : float
            m, D (>= 0).
        width : float, optional
            m, W (> 0); default :attr:`width`.
        """
        w = self.width if width is None else float(width)
        return max(0.0, self.fitts_a + self.fitts_b * math.log2(float(distance) / w + 1.0))

    def steering_time(self, length: float, width: float | None = None) -> float:
        """s: the steering law through a straight tube, ``a + b L / W`` (never below 0).

        Parameters
        ----------
        length : float
            m, L (>= 0).
        width : float, optional
            m, W (> 0); default :attr:`width`.
        """
        w = self.width if width is None else float(width)
        return max(0.0, self.steer_a + self.steer_b * float(length) / w)

    def speed_time(self, duration: float, peak_speed: float) -> float:
        """s: the shortest time in which a profile of ``duration`` s whose peak speed is
        ``peak_speed`` m/s can be run, uniformly sped up or slowed down, within
        :attr:`max_speed`."""
        return float(duration) * float(peak_speed) / self.max_speed


#: The direct hand (the manual condition): see docs/operators.md for the sources.
HAND = MotorModel()
#: The hand through the divisible condition's position device (teleoperation: a larger
#: Fitts slope and intercept, slower steering, a lower speed cap): docs/operators.md.
TELEOPERATION = MotorModel(
    fitts_a=0.3, fitts_b=0.35, steer_a=0.3, steer_b=0.175, max_speed=0.5, width=0.01
)


def path_length(points: np.ndarray) -> float:
    """m: the length of a polyline (points, array shape (n, 3), m)."""
    p = np.asarray(points, dtype=float)
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def peak_speed(points: np.ndarray, dt: float) -> float:
    """m/s: the largest speed of a path sampled every ``dt`` s (points (n, 3), m)."""
    p = np.asarray(points, dtype=float)
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).max() / dt)


def move_time(model: MotorModel, points: np.ndarray, dt: float, width: float | None = None,
              steer: bool = False, peak: float | None = None) -> float:  # fmt: skip
    """s: how long ``model`` takes for a move along a sampled path.

    Parameters
    ----------
    model : MotorModel
    points : array, shape (n, 3)
        The path the move follows, m, one sample every ``dt`` s of its own (nominal)
        timing.
    dt : float
        s between samples.
    width : float, optional
        m: the tolerance's width (the target's at the end; a steered path's tube);
        default ``model.width``.
    steer : bool
        The steering law over the path's length (a path followed within a tube), else
        Fitts' law over it (a move to its end).
    peak : float, optional
        m/s: the path's peak speed at its own timing, for the speed cap; default
        :func:`peak_speed` of ``points``.

    Returns
    -------
    float
        The law's time, or the speed cap's (the path run uniformly faster or slower
        than its own timing) where that is longer.
    """
    length = path_length(points)
    law = model.steering_time(length, width) if steer else model.fitts_time(length, width)
    duration = max(len(points) - 1, 0) * dt
    peak = peak_speed(points, dt) if peak is None else float(peak)
    return max(law, model.speed_time(duration, peak))


__all__ = ["HAND", "TELEOPERATION", "MotorModel", "move_time", "path_length", "peak_speed"]
