"""The pybullet cell behind the run loop's robot-cell interface.

:class:`PybulletCell` is :class:`csa_cli.loop.cell.RobotCell` over
:class:`csa_cli.sim.cell.Cell` (a simulated Franka Panda with the task's tool, the work
piece and, for a pick-and-place task, the parts in their holder); :func:`build_cell`
makes one from a model and the run's drawn variability: the cell holds the *real* part
(:func:`real_workpiece`: moved by the world's part pose, deformed by its part shape)
while the model and the executor keep the nominal one.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import CsaError
from ..loop.cell import Unreachable
from .cell import RIVET_LENGTH, Cell, ik_solve
from .controller import LIMIT_FLAGS, UnreachableError
from .world import check_mesh

#: m: the controller's position error (across the normal on a surface) beyond which
#: the tool counts as not following its command
STALL_DISTANCE_M = 0.05
#: s: a tool that does not follow its command this long stops the run (Unreachable)
STALL_TIME_S = 0.5


class PybulletCell:
    """A :class:`~csa_cli.loop.cell.RobotCell` in pybullet (see the module docstring).

    A commanded point beyond the arm's reach sphere is refused at once. A point inside
    it that the arm still cannot reach (a joint limit, a wrist that cannot turn that
    far) leaves the tool short of its command: when the controller's position error
    stays above :data:`STALL_DISTANCE_M` for :data:`STALL_TIME_S`, :meth:`command`
    raises :class:`~csa_cli.loop.cell.Unreachable` too (as a real arm's reflex would
    stop it), so that the run ends ``stopped`` instead of completing with its tool
    elsewhere.

    Parameters
    ----------
    cell : Cell
        The simulated cell (owned: :meth:`close` closes it).
    """

    def __init__(self, cell: Cell):
        self.cell = cell
        self.has_gripper = bool(cell.robot.fingers)
        self.keyboard_events = cell.keyboard_events
        self._send = cell.send
        self._step = cell.step
        self._far = 0  # ticks in a row the tool has been farther than STALL_DISTANCE_M
        self._far_max = max(int(round(STALL_TIME_S / cell.dt)), 1)

    def link_names(self) -> tuple[str, ...]:
        return tuple(self.cell.link_names())

    def robot_description(self) -> str:
        """URDF text of the robot for the logs' viewers (``Scene.robot_urdf``)."""
        return self.cell.robot_description()

    def start(self, position, orientation):
        try:
            q0 = ik_solve(self.cell, position, orientation)
        except UnreachableError as exc:
            raise Unreachable(str(exc)) from None
        self._far = 0
        return self.cell.reset(q0)

    def command(self, action) -> bool:
        surface = action.mode == "surface"
        try:  # (Cell.send: the tick's controller without a CommandResult to build)
            bits, pos_error, _, _ = self._send(
                surface, action.position, action.orientation, action.normal if surface else None,
                action.force_setpoint if surface else 0.0, action.velocity,
            )  # fmt: skip
        except UnreachableError as exc:  # the reason names the point: a drawn offset may be why
            where = np.round(exc.pos, 4).tolist()
            raise Unreachable(f"the commanded TCP point {where} m is {exc.reason}") from None
        if pos_error > STALL_DISTANCE_M:
            self._far += 1
            if self._far >= self._far_max:
                self._stalled(action, pos_error, LIMIT_FLAGS[bits])
        else:
            self._far = 0
        return LIMIT_FLAGS[bits].bound

    def _stalled(self, action, pos_error: float, lim) -> None:
        """Raise Unreachable for a tool that has not followed its command."""
        where = np.round(np.asarray(action.position, dtype=float), 4).tolist()
        names = ("velocity", "acceleration", "jerk", "position", "torque")
        limits = [n for n in names if getattr(lim, n)]
        raise Unreachable(
            f"the tool has stayed more than {STALL_DISTANCE_M * 1e3:.0f} mm from the "
            f"commanded TCP point {where} m for {STALL_TIME_S:g} s ({pos_error * 1e3:.0f} mm "
            f"now; limits active: {', '.join(limits) or 'none'}): the arm cannot reach it"
        )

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


def build_cell(model, gui: bool, dt: float, world=None) -> PybulletCell:
    """The simulated cell of a model's task: the tool, the *real* work piece (see
    :func:`real_workpiece`) and the task's fixtures (a part holder: the parts standing
    in it).

    Parameters
    ----------
    model : Model
    gui : bool
    dt : float
        s, the control period.
    world : csa_cli.core.variability.World, optional
        The run's drawn variability (default: none, the part as modelled).
    """
    task = model.task
    wp = pose = None
    if model.mesh_path is not None:
        wp, pose = real_workpiece(model, world)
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
    for fixture in task.fixtures:
        if fixture.kind == "part_holder" and task.tool == "gripper":
            _add_holder(cell, np.asarray(fixture.positions, dtype=float))
    return PybulletCell(cell)


def _add_holder(cell: Cell, holders: np.ndarray) -> None:
    """Rivets with their heads at ``holders`` (n, 3), standing upright on a plate."""
    for h in holders:
        cell.add_rivet(h - np.array([0.0, 0.0, RIVET_LENGTH / 2]))
    cell.add_box(
        center=holders.mean(axis=0) - np.array([0.0, 0.0, RIVET_LENGTH + 0.005]),
        half_extents=(0.03, np.ptp(holders[:, 1]) / 2 + 0.03, 0.005),
    )


#: A bumped part is meshed with edges no longer than this fraction of the bump's
#: radius (and no shorter than :data:`BUMP_MIN_EDGE_M`), so that its shape is there.
BUMP_EDGE_FRACTION = 0.25
BUMP_MIN_EDGE_M = 0.004


def real_workpiece(model, world=None):
    """The real part: its mesh and its pose in the world.

    The model's mesh (part coordinates) is deformed by ``world.part_shape``
    (:func:`csa_cli.core.part.shaped_vertices`; a bumped mesh is first
    subdivided so that its edges resolve the bump) and placed at the task's work piece
    pose composed with ``world.part_pose`` (rotation about the work piece's origin,
    then translation, world axes). The model, and the executor, keep the nominal part.

    Returns
    -------
    mesh : str or (vertices (n, 3), faces (k, 3))
        The model's mesh file (a part as modelled), or the deformed mesh, m, part
        coordinates.
    pose : (position (3,), quaternion (4,) [x, y, z, w])
    """
    from ..core.frames import matrix_from_quat, matrix_from_rotvec, quat_from_matrix

    task = model.task
    mesh = str(model.mesh_path)  # (read by the cell as it always is)
    position = np.asarray(task.workpiece_position, dtype=float)
    quat = np.asarray(task.workpiece_orientation, dtype=float)
    shape = None if world is None else world.part_shape
    if shape is not None:
        vertices, faces = check_mesh(mesh)
        surface = None
        if shape.bump is not None:
            import trimesh.remesh

            from ..core.part import bump_radius_m
            from ..files.surface_file import load_surface

            surface, _ = load_surface(model.surface_path)  # (part coordinates)
            edge = max(BUMP_EDGE_FRACTION * bump_radius_m(shape.bump, surface), BUMP_MIN_EDGE_M)
            vertices, faces = trimesh.remesh.subdivide_to_size(vertices, faces, edge, max_iter=8)
        from ..core.part import shaped_vertices

        mesh = (shaped_vertices(shape, vertices, surface), np.asarray(faces, dtype=np.int64))
    part_pose = None if world is None else world.part_pose
    if part_pose is not None:
        r = matrix_from_rotvec(part_pose.rotation) @ matrix_from_quat(quat)
        position, quat = position + part_pose.translation, quat_from_matrix(r)
    return mesh, (position, quat)


__all__ = ["PybulletCell", "build_cell", "real_workpiece"]
