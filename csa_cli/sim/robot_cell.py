"""The pybullet cell behind the run loop's robot-cell interface.

:class:`PybulletCell` is :class:`csa_cli.loop.cell.RobotCell` over
:class:`csa_cli.sim.cell.Cell` (a simulated Franka Panda with the task's tool, the work
piece and, for a pick-and-place task, the parts in their holder); :func:`build_cell`
makes one from a model.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import CsaError
from ..loop.cell import Unreachable
from .cell import RIVET_LENGTH, Cell, ik_solve
from .controller import UnreachableError


class PybulletCell:
    """A :class:`~csa_cli.loop.cell.RobotCell` in pybullet (see the module docstring).

    Parameters
    ----------
    cell : Cell
        The simulated cell (owned: :meth:`close` closes it).
    """

    def __init__(self, cell: Cell):
        self.cell = cell
        self.has_gripper = bool(cell.robot.fingers)
        self.keyboard_events = cell.keyboard_events
        self._pose = cell.command_pose
        self._hybrid = cell.command_hybrid
        self._step = cell.step

    def link_names(self) -> tuple[str, ...]:
        return tuple(self.cell.link_names())

    def start(self, position, orientation):
        try:
            q0 = ik_solve(self.cell, position, orientation)
        except UnreachableError as exc:
            raise Unreachable(str(exc)) from None
        return self.cell.reset(q0)

    def command(self, action) -> bool:
        try:
            if action.mode == "surface":
                res = self._hybrid(action.position, action.orientation, action.normal,
                                   action.force_setpoint, action.velocity)  # fmt: skip
            else:
                res = self._pose(action.position, action.orientation, action.velocity)
        except UnreachableError as exc:
            raise Unreachable(getattr(exc, "reason", str(exc))) from None
        return res.limits.any

    def step(self):
        return self._step()

    def gripper(self, close: bool) -> None:
        self.cell.gripper(close)

    def held_position(self):
        held = self.cell.grasped
        return None if held is None else self.cell.body_pose(held)[0]

    def link_poses(self):
        return self.cell.link_poses()

    def close(self) -> None:
        self.cell.close()


def build_cell(model, gui: bool, dt: float) -> PybulletCell:
    """The simulated cell of a model's task: the tool, the work piece at its pose, and
    for a gripper task with a ``holder`` in its scenario the parts standing in it."""
    task = model.task
    wp = pose = None
    if model.mesh_path is not None:
        wp = str(model.mesh_path)
        pose = (task.workpiece_position, task.workpiece_orientation)
    try:
        cell = Cell.create(tool=task.tool, workpiece=wp, workpiece_pose=pose, gui=gui, dt=dt,
                           tcp_pos=task.tcp)  # fmt: skip
    except RuntimeError as exc:
        if not gui:
            raise
        display = os.environ.get("DISPLAY") or "not set"
        raise CsaError(
            "--gui", f"pybullet could not open its window (DISPLAY {display}): {exc}"
        ) from None
    scn = task.scenario
    if task.tool == "gripper" and "holder" in scn:
        holders = np.asarray(scn["holder"], dtype=float)
        for h in holders:  # rivet heads at the holder points, standing upright
            cell.add_rivet(h - np.array([0.0, 0.0, RIVET_LENGTH / 2]))
        cell.add_box(
            center=holders.mean(axis=0) - np.array([0.0, 0.0, RIVET_LENGTH + 0.005]),
            half_extents=(0.03, np.ptp(holders[:, 1]) / 2 + 0.03, 0.005),
        )
    return PybulletCell(cell)


__all__ = ["PybulletCell", "build_cell"]
