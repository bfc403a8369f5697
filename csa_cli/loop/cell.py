"""The robot cell as the run loop sees it: :class:`RobotCell`.

The loop talks to a robot only through this interface, so the pybullet cell
(:class:`csa_cli.sim.robot_cell.PybulletCell`), a tracked hand (:class:`TrackedHand`,
the manual condition's) and a fake in the tests are interchangeable, and so would be a
real Franka Panda (docs/robot-cell.md says what one must provide).

The measured state a cell returns (:class:`CellStateLike`) has, at least:

- ``t`` (s), ``q``, ``dq``, ``tau`` (7,) rad, rad/s, N m;
- ``tcp_pos`` (3,) m and ``tcp_quat`` (4,) xyzw of the tool centre point, world;
- ``wrench_world`` (6,) N, N m: the force the tool exerts on the work, world;
- ``normal_force(normal)``: N pressed along ``-normal`` (into the surface).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np


class Unreachable(Exception):  # noqa: N818 - a condition of the cell, not a bug
    """The cell cannot reach a commanded pose (``reason`` says why)."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class CellStateLike(Protocol):
    """What a measured cell state provides (see the module docstring)."""

    t: float
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    tcp_pos: np.ndarray
    tcp_quat: np.ndarray
    wrench_world: np.ndarray

    def normal_force(self, normal) -> float: ...


@runtime_checkable
class RobotCell(Protocol):
    """A robot cell the run loop drives, one control tick at a time.

    Call order: :meth:`start` once, then per tick :meth:`command` and :meth:`step`;
    :meth:`close` at the end (idempotent). Every call returns within a fraction of the
    control period.
    """

    #: Whether the tool can grasp (``gripper_*`` task events are carried out).
    has_gripper: bool

    def link_names(self) -> tuple[str, ...]:
        """Names of the links whose poses :meth:`link_poses` gives (the logs' frames)."""
        ...

    def start(self, position, orientation) -> CellStateLike:
        """Move to the tool pose (position (3,) m, quaternion (4,) xyzw) and return the
        measured state there. Raises :class:`Unreachable`."""
        ...

    def command(self, action) -> bool:
        """Send one tick's command: ``action`` has ``mode`` ("free": pose control;
        "surface": hybrid force/position control along ``normal`` to
        ``force_setpoint`` N), ``position`` (3,), ``orientation`` (4,), ``normal`` (3,)
        or None and ``velocity`` (3,) m/s feed-forward. Returns whether a joint limit
        shaped the command. Raises :class:`Unreachable`."""
        ...

    def step(self) -> CellStateLike:
        """Let one control period pass; the measured state at its end."""
        ...

    def gripper(self, close: bool) -> None:
        """Close or open the gripper (cells without one ignore it)."""
        ...

    def held_position(self) -> np.ndarray | None:
        """Where the object the gripper holds is (3,), m, or None."""
        ...

    def link_poses(self) -> np.ndarray | None:
        """Poses of :meth:`link_names`' links, shape (n, 7) (position, xyzw), or None."""
        ...

    def close(self) -> None: ...


_NAN3 = np.full(3, math.nan)
_NAN4 = np.full(4, math.nan)
_NAN6 = np.full(6, math.nan)
_NAN7 = np.full(7, math.nan)


@dataclass(frozen=True, slots=True)
class HandState:
    """The measured state of a :class:`TrackedHand`: the hand's position; the joints,
    the tool's orientation and the wrench are not measured (NaN)."""

    t: float
    tcp_pos: np.ndarray
    q = _NAN7
    dq = _NAN7
    tau = _NAN7
    tcp_quat = _NAN4
    wrench_world = _NAN6

    def normal_force(self, normal) -> float:
        return math.nan


class TrackedHand:
    """A cell with no robot: the tool is a tracked hand (or hand-held tool), and the
    commanded position is where it is (the manual condition). No joints, no force."""

    has_gripper = False

    def __init__(self, dt: float):
        self.dt = dt
        self.t = 0.0
        self._pos = _NAN3

    def link_names(self) -> tuple[str, ...]:
        return ()

    def start(self, position, orientation) -> HandState:
        self._pos = np.asarray(position, dtype=float)
        return HandState(self.t, self._pos)

    def command(self, action) -> bool:
        self._pos = action.position
        return False

    def step(self) -> HandState:
        self.t += self.dt
        return HandState(self.t, self._pos)

    def gripper(self, close: bool) -> None:
        pass

    def held_position(self):
        return None

    def link_poses(self):
        return None

    def close(self) -> None:
        pass


__all__ = ["CellStateLike", "HandState", "RobotCell", "TrackedHand", "Unreachable"]
