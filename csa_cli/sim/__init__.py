"""Simulated robot cell (pybullet): the only package in csa that imports pybullet.

A Franka Panda with one task tool (``"gripper"``, ``"pad"``, ``"roller"``), static
work-piece meshes and rivets, stepped at 1 kHz and commanded one tick at a time::

    from csa_cli.sim import Cell, ik_solve, UnreachableError

    cell = Cell.create(tool="pad", workpiece=(vertices, faces), workpiece_pose=(pos, quat))
    cell.reset(ik_solve(cell, start_pos, start_quat))
    while running:
        state = cell.measure()        # CellState: t, q, dq, tau, tcp_pos, tcp_quat,
                                      # tcp_vel, wrench_world, limits
        res = cell.command_hybrid(pos, quat, normal, force_set, vel_ff=None)
        # or: res = cell.command_pose(pos, quat, vel_ff=None)   (free space)
        # res: CommandResult(dq, limits, pos_error, rot_error, force, onloaded)
        cell.step()
    cell.close()

Modules: :mod:`~csa_cli.sim.world` (client, settings, determinism, collision groups),
:mod:`~csa_cli.sim.panda` (URDF assembly, the chain's joint origins, the reach),
:mod:`~csa_cli.sim.tools` (tool table), :mod:`~csa_cli.sim.controller` (configuration,
limit flags, tables), :mod:`~csa_cli.sim.kernel` (the controller's equations, compiled),
:mod:`~csa_cli.sim.kinematics` (the arm's chain, compiled), :mod:`~csa_cli.sim.readout`
(joints, TCP and F/T read-out, compiled), :mod:`~csa_cli.sim.records` (CellState,
CommandResult), :mod:`~csa_cli.sim.parts` (work pieces, rivets, grasp),
:mod:`~csa_cli.sim.ik` (IK), :mod:`~csa_cli.sim.cell` (the cell). Importing this package
imports pybullet, so nothing outside it should import it at CLI start-up.
"""

import os as _os
import sys as _sys


def _import_pybullet_quietly() -> None:
    """Import pybullet with its C-level 'pybullet build time' banner kept off the
    terminal (csa's stdout is for results, e.g. ``--json``; stderr for errors)."""
    if "pybullet" in _sys.modules:
        return
    import ctypes

    fds = []
    for stream in (_sys.stdout, _sys.stderr):
        try:
            stream.flush()
            fds.append(stream.fileno())
        except (AttributeError, OSError, ValueError):  # captured streams: no fd
            pass
    saved = [_os.dup(fd) for fd in fds]
    try:
        with open(_os.devnull, "w") as null:
            for fd in fds:
                _os.dup2(null.fileno(), fd)
            import pybullet  # noqa: F401

            ctypes.CDLL(None).fflush(None)  # the banner may sit in C's stdio buffer
    finally:
        for fd, old in zip(fds, saved, strict=True):
            _os.dup2(old, fd)
            _os.close(old)


_import_pybullet_quietly()

from csa_cli.sim.cell import Cell  # noqa: E402
from csa_cli.sim.controller import ControllerConfig, LimitFlags, UnreachableError  # noqa: E402
from csa_cli.sim.ik import ik_solve  # noqa: E402
from csa_cli.sim.parts import RIVET_LENGTH  # noqa: E402
from csa_cli.sim.records import CellState, CommandResult  # noqa: E402
from csa_cli.sim.tools import TOOL_NAMES, ToolSpec, get_tool  # noqa: E402

__all__ = [
    "Cell",
    "CellState",
    "CommandResult",
    "ControllerConfig",
    "LimitFlags",
    "RIVET_LENGTH",
    "TOOL_NAMES",
    "ToolSpec",
    "UnreachableError",
    "get_tool",
    "ik_solve",
]
