"""The simulated robot cell: a Panda with one tool, work pieces and parts, one tick at a time.

Usage::

    cell = Cell.create(tool="pad", workpiece=(vertices, faces), workpiece_pose=(pos, quat))
    q0 = ik_solve(cell, pos, quat)         # start configuration near home
    cell.reset(q0)
    for each tick:
        state = cell.measure()             # CellState of the current tick
        cell.command_hybrid(pos, quat, normal, force_set)   # or command_pose(...)
        cell.step()                        # physics + read-out of the next state
    cell.close()

Conventions: world frame = robot base frame (the Panda stands at the origin); metres,
seconds, radians, newtons; quaternions [x, y, z, w]; twists and Jacobian rows are
[linear; angular], world axes, at the TCP.

The force-torque sensor sits at the flange joint (``panda_joint8``), as the paper's ATI
Axia80 does. :attr:`CellState.wrench_world` is the *external* wrench the environment
exerts on the tool: force (N) and torque about the TCP (N m), world axes, with the
static weight of everything beyond the sensor (tool, fingers; not a held part)
removed. A free tool at rest therefore reads about zero; accelerating it reads its
inertia (``m a``, about 1 N for 1 kg at 1 m/s^2). Pressing on a surface with outward
normal ``n`` reads ``wrench_world[:3] @ n > 0`` (:meth:`CellState.normal_force`).

Per tick the cell makes three pybullet calls through pybullet's Python API:
``setJointMotorControlArray`` (in ``command_*``), ``stepSimulation`` and
``getJointStates`` (in :meth:`Cell.step`), plus one
``setJointMotorControlArray(TORQUE_CONTROL)`` for the springs of the pad or roller (see
:mod:`csa_cli.sim.tools`). Joints are driven in ``VELOCITY_CONTROL`` with the motor
force capped at ``PANDA_TAU_MAX``. ``command_*`` (and :meth:`Cell.send`, the same without
building a :class:`~csa_cli.sim.records.CommandResult`: the run loop's path) is one call of
the compiled controller
(:func:`csa_cli.sim.kernel.command`: twist, the TCP Jacobian from the Panda's kinematic
chain, damped least squares, limits); the read-out one call of
:func:`csa_cli.sim.readout.state`: the TCP pose and twist are the forward kinematics
of the measured joints (as the Panda's own ``O_T_EE``; they match pybullet's flange link
carried to the TCP to 1e-7 m, where ``getLinkState`` rounds to single precision), then
the wrench and the force filter. The admittance law reads the contact force through a
first-order low-pass (``ControllerConfig.force_filter_hz``); ``CommandResult.force`` is
that filtered value, ``CellState.wrench_world`` the raw sensor.

Limits: every command passes the joint limits of the controller (velocity, position,
acceleration, jerk; :func:`csa_cli.sim.kernel.limit_into`); ``CellState.limits``
and ``CommandResult.limits`` say which one shaped the command and whether a motor hit
``PANDA_TAU_MAX`` during the step.

Work pieces, fixtures, rivets and the gripper's grasp: :mod:`csa_cli.sim.parts`.

Why this module is long: the cell is one pybullet client's whole lifetime behind one
class (build, reset, the tick's physics, read-out and command, the optional inertia
update of the jerk steps); its parts, tools and maths are in the modules named above.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pybullet as p

from csa_cli.core.constants import PANDA_Q_MAX, PANDA_Q_MIN, PANDA_TAU_MAX
from csa_cli.sim import kernel as _kernel
from csa_cli.sim import panda as _panda
from csa_cli.sim.controller import (
    LIMIT_FLAGS,
    ControllerConfig,
    LimitFlags,
    UnreachableError,
    controller_tables,
    limit_rows_into,
    torque_rate_rows_into,
)
from csa_cli.sim.ik import ik_solve  # noqa: F401  (csa_cli.sim.cell.ik_solve, as before)
from csa_cli.sim.kinematics import chain_table, link_poses
from csa_cli.sim.parts import RIVET_DIAMETER, RIVET_LENGTH, RIVET_MASS, Parts
from csa_cli.sim.readout import N_VALUES
from csa_cli.sim.readout import state as _read_state
from csa_cli.sim.records import CellState, CommandResult, check_vector
from csa_cli.sim.tools import CONTACT_PROCESSING_THRESHOLD, ToolSpec, get_tool
from csa_cli.sim.world import GRAVITY, GROUP_TOOL, World

#: Ticks between two reads of the arm's inertia for the limit tables (Cell._read_inertia).
INERTIA_PERIOD = 50
#: A joint's torque counts as saturated from this fraction of PANDA_TAU_MAX.
TORQUE_SATURATION = 0.99
_FF_SIZES = (3, 6)


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


class Cell:
    """A Panda with a tool in a pybullet world. Build it with :meth:`create`."""

    def __init__(
        self,
        world: World,
        tool: ToolSpec,
        robot: _panda.LoadedPanda,
        tcp_pos: np.ndarray,
        config: ControllerConfig,
    ):
        self.world = world
        self.tool = tool
        self.robot = robot
        self.config = config
        self.dt = world.dt
        self.parts = Parts(world, robot, tool)
        self._c = world.client
        self._tcp_rot, self._tcp_pos = _panda.tcp_transform(tool, tcp_pos)
        self._reach = _panda.reach_radius(self._tcp_pos)
        self._read_joints = [*robot.arm, robot.flange_joint]
        self._read_joints.extend(robot.springs)
        springs = tool.springs
        self._spring_k = [k for _name, k, _c in springs]  # N/m, and N s/m
        self._spring_c = [c for _name, _k, c in springs]
        # the sprung joints' (position m, velocity m/s) as last read, their dampers' force
        # (N; ToolSpec.spring_relaxation)
        self._spring_state = [(0.0, 0.0)] * len(springs)
        self._damper = [0.0] * len(springs)
        relax = self.tool.spring_relaxation
        # its exact step over dt, the velocity held: f += (1 - e^(-dt / tau)) (c v - f)
        self._damper_gain = -math.expm1(-self.dt / relax) if relax > 0.0 else 1.0
        self._arm = list(robot.arm)
        self._forces = PANDA_TAU_MAX.tolist()
        fc = config.force_filter_hz
        alpha = 1.0 - math.exp(-2.0 * math.pi * fc * world.dt) if fc > 0 else 1.0
        # the F/T read-out's constants (readout.SENSOR_CONSTS): sensor frame to TCP frame
        # (row-major), the tool's centre of mass and the TCP (TCP frame), its weight, ...,
        # the sensor's reference point. pybullet reports the flange joint's reaction in
        # the flange link's centre-of-mass frame, about that centre (the tool's fixed
        # parts are merged into the link, panda.merge_fixed_links)
        info = p.getDynamicsInfo(robot.body, robot.flange_joint, physicsClientId=world.client)
        com_rot = np.array(p.getMatrixFromQuaternion(info[4])).reshape(3, 3)
        tt = self._tcp_rot.T
        self._k_sensor = np.array(
            [
                *(tt @ com_rot).reshape(-1), *(tt @ tool.com), *(tt @ self._tcp_pos),
                float(tool.mass * GRAVITY[2]), alpha, *(TORQUE_SATURATION * PANDA_TAU_MAX),
                *(tt @ np.asarray(info[3])),
            ],
            dtype=np.float64,
        )  # fmt: skip
        # the compiled controller's constant inputs (csa_cli/sim/kernel.py)
        self._k_params, self._k_limits = controller_tables(
            config, world.dt, self._reach, _panda.SHOULDER
        )
        # the torque rate the command's jerk causes through the inertia, read every
        # INERTIA_PERIOD ticks (ControllerConfig.dtau_scale): in free space lower jerk
        # steps (decision 0025); on a surface the jerk limit's steps and the limiter's
        # scaling by the inertia's rows (decision 0027)
        self._k_limits_free = self._k_limits.copy()
        self._inertia_age = INERTIA_PERIOD  # ticks since the inertia was read
        self._free_inertia = None  # an inertia read that the free table does not have yet
        self._k_chain = chain_table(_panda._arm_chain(), self._tcp_rot, self._tcp_pos)
        self._ff_none = np.zeros(6)
        self._f_filt = (0.0, 0.0, 0.0)
        self._tick = 0
        self._dq_cmd = _read_only(np.zeros(7))  # previous command, rad/s
        # the command's state (kernel.limit_into): previous command and its change
        self._k_prev = np.zeros((2, 7))
        self._flags = LimitFlags()
        self._state: CellState | None = None

    # -- construction ------------------------------------------------------------------
    @classmethod
    def create(
        cls,
        tool: str | ToolSpec = "pad",
        workpiece=None,
        workpiece_pose=None,
        *,
        gui: bool = False,
        dt: float = 1e-3,
        tcp_pos=None,
        config: ControllerConfig | None = None,
        q=None,
        solver_iterations: int | None = None,
        arm_collision: bool = False,
    ) -> Cell:
        """Build a cell.

        Parameters
        ----------
        tool : {"gripper", "pad", "roller"} or ToolSpec
            A tool of the table, or a variant of one (``dataclasses.replace`` of
            :func:`csa_cli.sim.tools.get_tool`, e.g. another collision shape).
        workpiece : path or (vertices (n, 3), faces (k, 3)), optional
            Static concave mesh, metres.
        workpiece_pose : (pos (3,), quat (4,)), optional
            Work-piece pose in the world; identity by default.
        gui : bool
            Open the pybullet GUI (default headless DIRECT).
        dt : float
            s, physics and control period.
        tcp_pos : array, shape (3,), optional
            TCP position in the flange frame, overriding the tool's default.
        config : ControllerConfig, optional
        q : array, shape (7,), optional
            Initial configuration (default: home).
        solver_iterations : int, optional
        arm_collision : bool
            Keep the arm links' collision meshes (slower; they then collide with
            work pieces like the tool does).
        """
        spec = tool if isinstance(tool, ToolSpec) else get_tool(tool)
        tcp = spec.tcp_pos if tcp_pos is None else check_vector(tcp_pos, 3, "tcp_pos")
        cfg = config if config is not None else ControllerConfig()
        kw = {} if solver_iterations is None else {"solver_iterations": solver_iterations}
        world = World(dt=dt, gui=gui, **kw)
        try:
            robot = _panda.load(world.client, spec, tcp, arm_collision=arm_collision, visual=gui)
            cell = cls(world, spec, robot, tcp, cfg)
            cell._setup_robot(arm_collision)
            if workpiece is not None:
                pos, quat = workpiece_pose if workpiece_pose is not None else (None, None)
                cell.add_workpiece(workpiece, pos, quat)
            cell.reset(q)
        except BaseException:
            world.close()
            raise
        return cell

    def _setup_robot(self, arm_collision: bool) -> None:
        c, r = self._c, self.robot
        for link in r.tool_links:
            self.world.set_group(r.body, link, GROUP_TOOL)
            p.changeDynamics(
                r.body,
                link,
                lateralFriction=self.tool.lateral_friction,
                contactProcessingThreshold=CONTACT_PROCESSING_THRESHOLD,
                physicsClientId=c,
            )
        if arm_collision:
            for link in r.arm_links:
                self.world.set_group(r.body, link, GROUP_TOOL)
        for j in r.springs:  # free slides: the cell applies the spring forces
            p.setJointMotorControl2(r.body, j, p.VELOCITY_CONTROL, force=0.0, physicsClientId=c)
        p.enableJointForceTorqueSensor(r.body, r.flange_joint, True, physicsClientId=c)

    # -- the scene (csa_cli.sim.parts) -------------------------------------------------
    @property
    def workpieces(self) -> list[int]:
        """Body ids of the work-piece meshes."""
        return self.parts.workpieces

    def add_workpiece(self, mesh, pos=None, quat=None) -> int:
        """Add a static concave mesh (path or (vertices, faces)) at a pose; returns body id."""
        return self.parts.add_workpiece(mesh, pos, quat)

    def add_box(self, center, half_extents, quat=(0.0, 0.0, 0.0, 1.0)) -> int:
        """Add a static box (a fixture such as the rivet holder); returns its body id.

        It collides like a work piece (with the tool and with parts).
        """
        return self.parts.add_box(center, half_extents, quat)

    def add_rivet(
        self,
        pos,
        quat=(0.0, 0.0, 0.0, 1.0),
        diameter: float = RIVET_DIAMETER,
        length: float = RIVET_LENGTH,
        mass: float = RIVET_MASS,
    ) -> int:
        """Add a graspable rivet (cylinder, axis = its z) at a pose; returns its body id.

        :meth:`reset` puts it back at this pose.
        """
        return self.parts.add_rivet(pos, quat, diameter, length, mass)

    def body_pose(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) and quaternion (4,) of a body (rivet, work piece)."""
        return self.world.body_pose(body)

    def gripper(self, close: bool, grasp_tol: float = 0.01) -> int | None:
        """Close (grasp the nearest rivet within ``grasp_tol`` m of the TCP) or open.

        Returns the grasped rivet's body id, or None (opened, or nothing in reach).
        Raises RuntimeError if the tool is not the gripper.
        """
        if not self.robot.fingers:
            raise RuntimeError(f"gripper: the {self.tool.name!r} tool has no fingers")
        if close:
            return self.parts.grasp(self._state.tcp_pos, grasp_tol)
        self.parts.release()
        self.parts.set_fingers(self.tool.finger_max)
        return None

    @property
    def grasped(self) -> int | None:
        """Body id of the rivet held by the gripper, or None."""
        return self.parts.grasped

    def keyboard_events(self) -> dict:
        """pybullet's keyboard events of the GUI window ({key: state flags})."""
        return p.getKeyboardEvents(physicsClientId=self._c)

    def link_names(self) -> list[str]:
        """Names of the links :meth:`link_poses` reports (arm links, then the TCP)."""
        r = self.robot
        names = []
        for link in self._pose_links():
            info = p.getJointInfo(r.body, link, physicsClientId=self._c)
            names.append(info[12].decode())
        return [*names, _panda.TCP_LINK]

    def robot_description(self) -> str:
        """URDF text of the arm, its tool and the TCP frame, for the logs' viewers
        (:func:`csa_cli.sim.panda.display_urdf`)."""
        return _panda.display_urdf(self.tool, self._tcp_rot, self._tcp_pos)

    def _pose_links(self) -> list[int]:
        """The pybullet links of :meth:`link_poses` (all but the last, the TCP frame)."""
        return [k for k in self.robot.arm_links if k >= 0]

    def link_poses(self) -> np.ndarray:
        """World poses of the arm links and the TCP, shape (n, 7) [x y z qx qy qz qw]
        (w >= 0), of the measured joints: the URDF's link frames by the arm's chain
        (:func:`csa_cli.sim.kinematics.link_poses`; pybullet's ``getLinkStates`` agree to
        its single precision, a test checks)."""
        return link_poses(self._state.q, self._k_chain)

    @property
    def t(self) -> float:
        """Simulated time since the last reset, s."""
        return self._tick * self.dt

    # -- reset -------------------------------------------------------------------------
    def reset(self, q=None) -> CellState:
        """Put the robot at ``q`` (default home) at rest, parts back, gripper open, t = 0.

        A run after a reset is bit-identical to the same run in a fresh cell (see
        :mod:`csa_cli.sim.world`). The wrench reads zero until the first :meth:`step`:
        pybullet keeps the previous run's joint reaction forces across a reset.
        """
        q = self.config.q_home.copy() if q is None else check_vector(q, 7, "q")
        if np.any(q < PANDA_Q_MIN) or np.any(q > PANDA_Q_MAX):
            raise ValueError(f"q: outside the Panda's joint limits: {np.round(q, 4).tolist()}")
        c, r = self._c, self.robot
        self.parts.release()
        self.parts.set_fingers(self.tool.finger_max)
        for j, qj in zip(r.arm, q, strict=True):
            p.resetJointState(r.body, j, float(qj), 0.0, physicsClientId=c)
        self.parts.reset_fingers()
        for j in r.springs:
            p.resetJointState(r.body, j, 0.0, 0.0, physicsClientId=c)
        self._damper = [0.0] * len(r.springs)
        self.parts.reset_rivets()
        p.setJointMotorControlArray(
            r.body,
            self._arm,
            p.VELOCITY_CONTROL,
            targetVelocities=[0.0] * 7,
            forces=self._forces,
            physicsClientId=c,
        )
        self._tick = 0
        self._dq_cmd = _read_only(np.zeros(7))
        self._k_prev = np.zeros((2, 7))
        self._inertia_age = INERTIA_PERIOD
        self._flags = LimitFlags()
        return self.read()

    # -- one tick ----------------------------------------------------------------------
    def measure(self) -> CellState:
        """The state of the current tick (read once per :meth:`step`)."""
        return self._state

    def step(self) -> CellState:
        """Advance physics one tick and read the new state (:meth:`physics_step`, :meth:`read`)."""
        self.physics_step()
        return self.read()

    def physics_step(self) -> None:
        """First half of :meth:`step`: the tool's spring force, then ``stepSimulation``."""
        r = self.robot
        if r.springs:
            forces = []
            for i, (x, v) in enumerate(self._spring_state):
                c = self._spring_c[i] * v
                if self._damper_gain == 1.0:  # a plain damper
                    self._damper[i] = c
                else:
                    self._damper[i] = self._damper[i] + self._damper_gain * (c - self._damper[i])
                forces.append(-self._spring_k[i] * x - self._damper[i])
            p.setJointMotorControlArray(
                r.body, r.springs, p.TORQUE_CONTROL, forces=forces, physicsClientId=self._c
            )
        self.world.step()
        self._tick += 1

    def read(self) -> CellState:
        """Second half of :meth:`step`: read joints, TCP and sensor into a new state."""
        r = self.robot
        # (the client positionally: pybullet parses keywords by name)
        js = p.getJointStates(r.body, self._read_joints, self._c)
        q, dq, _, taus = zip(*js[:7], strict=True)
        for i in range(len(r.springs)):
            self._spring_state[i] = js[8 + i][:2]
        # TCP pose and twist from the measured joints, the wrench, the force filter and
        # the torque check; on the first read after a reset the reaction pybullet holds
        # is the old run's: zero instead
        v = np.empty(N_VALUES)
        self._f_filt, saturated = _read_state(
            q, dq, js[7][2], taus, self._f_filt, self._tick == 0, self._k_sensor,
            self._k_chain, v,
        )  # fmt: skip
        v.setflags(write=False)
        flags = self._flags
        if saturated:
            flags = dataclasses.replace(flags, torque=True)
        self._state = CellState(self._tick * self.dt, v, flags)
        return self._state

    def command_pose(self, pos, quat, vel_ff=None) -> CommandResult:
        """One tick of free-space tracking of a TCP pose (takes effect at :meth:`step`).

        Parameters
        ----------
        pos : array, shape (3,)
            Commanded TCP position, metres, world frame.
        quat : array, shape (4,)
            Commanded TCP orientation [x, y, z, w].
        vel_ff : array, shape (3,) or (6,), optional
            Feed-forward TCP velocity [v] or [v; w], world frame.

        Raises
        ------
        UnreachableError
            If ``pos`` lies outside the arm's reach sphere.
        """
        return self._command(False, pos, quat, None, 0.0, vel_ff)

    def command_hybrid(self, pos, quat, normal, force_set: float, vel_ff=None) -> CommandResult:
        """One tick of hybrid control: admittance along ``normal``, position across it.

        Parameters
        ----------
        pos : array, shape (3,)
            Commanded TCP position (its normal component is ignored), metres.
        quat : array, shape (4,)
            Commanded TCP orientation [x, y, z, w].
        normal : array, shape (3,)
            Outward surface normal at the contact, world frame (normalised here).
        force_set : float
            N, normal-force set-point (>= 0).
        vel_ff : array, shape (3,) or (6,), optional
            Feed-forward TCP velocity (the commanded surface point's motion); its normal
            component is kept, so the tool follows the surface's rise and fall and the
            admittance only corrects the force.

        Raises
        ------
        UnreachableError
            If ``pos`` lies outside the arm's reach sphere.
        """
        f_set = float(force_set)
        if not f_set >= 0.0:
            raise ValueError(f"force_set: expected >= 0 N, got {force_set}")
        return self._command(True, pos, quat, normal, f_set, vel_ff)

    def _command(self, hybrid: bool, pos, quat, normal, f_set: float, vel_ff) -> CommandResult:
        """One tick of the controller (:meth:`send`) and what it sent, as a CommandResult."""
        bits, pos_err, rot_err, f = self.send(hybrid, pos, quat, normal, f_set, vel_ff)
        flags = self._flags
        if hybrid:
            return CommandResult(self._dq_cmd, flags, pos_err, rot_err, f, f >= 0.5 * f_set)
        return CommandResult(self._dq_cmd, flags, pos_err, rot_err)

    def send(self, hybrid: bool, pos, quat, normal, f_set: float, vel_ff):
        """:meth:`command_hybrid` (``hybrid``) or :meth:`command_pose` without building
        their CommandResult (a run loop's tick): one call of the compiled controller
        (:func:`csa_cli.sim.kernel.command`), the joint velocities to the motors.

        The inputs' shapes are checked here (:func:`~csa_cli.sim.records.check_vector`:
        an input that is already a C-contiguous float64 array of its size is taken as it
        is), their values by the kernel;
        ``f_set`` (N, >= 0) is read when ``hybrid``, ``normal`` ignored otherwise.

        Returns
        -------
        bits : int
            The kernel's limit bits (:data:`csa_cli.sim.controller.LIMIT_FLAGS` names
            them; the command's flags are also the next state's ``limits``).
        pos_error, rot_error, force : float
            As in :class:`~csa_cli.sim.records.CommandResult`.
        """
        cp = check_vector(pos, 3, "pos", None)
        cq = check_vector(quat, 4, "quat", None)
        if hybrid:
            f_set = float(f_set)
            if not f_set >= 0.0:
                raise ValueError(f"force_set: expected >= 0 N, got {f_set}")
            cn = check_vector(normal, 3, "normal", None)
        else:
            cn = cp
        if vel_ff is None:
            ff, n_ff = self._ff_none, 0
        else:
            ff = check_vector(vel_ff, _FF_SIZES, "vel_ff", None)
            n_ff = ff.shape[0]
        s = self._state
        cfg = self.config
        # the tables that take rows from the inertia (ControllerConfig.dtau_scale): the
        # free one its jerk steps, the surface one its torque-rate rows
        free = not hybrid and cfg.dtau_scale is not None
        rated = hybrid and cfg.dtau_scale is not None and cfg.tau_rate_surface
        if free or rated:
            if self._inertia_age >= INERTIA_PERIOD:
                self._read_inertia(s.q)
            self._inertia_age += 1
        limits = self._k_limits
        if free:
            if self._free_inertia is not None:  # (built when a free command first uses it)
                limit_rows_into(self._k_limits_free, cfg, self.dt, self._free_inertia)
                self._free_inertia = None
            limits = self._k_limits_free
        dq = np.empty(7)
        status, bits, pos_err, rot_err, f = _kernel.command(
            hybrid, cp, cq, cn, f_set, ff, n_ff, s.values, self._f_filt, self._k_prev,
            self._k_params, limits, self._k_chain, dq,
        )  # fmt: skip
        if status:
            self._reject(status, cp, cq, cn)
        dq.setflags(write=False)
        p.setJointMotorControlArray(
            self.robot.body,
            self._arm,
            p.VELOCITY_CONTROL,
            targetVelocities=dq.tolist(),
            forces=self._forces,
            physicsClientId=self._c,
        )
        self._dq_cmd = dq  # the next tick's previous command
        self._flags = LIMIT_FLAGS[bits]
        return bits, pos_err, rot_err, f

    def _read_inertia(self, q) -> None:
        """The limit tables' torque-rate rows for the arm's inertia at ``q``: the
        free-space table's jerk steps (:func:`csa_cli.sim.controller.jerk_steps`), and,
        with ``tau_rate_surface``, the surface table's inertia rows
        (:func:`csa_cli.sim.controller.torque_rate_rows_into`); either way the command's
        jerk then changes no joint's torque through that inertia by more than its share
        of PANDA_DTAU_MAX. The free-space table is filled at the next free-space command
        (:meth:`send`), from this inertia."""
        inertia = _panda.inertia_matrix(self._c, self.robot, q)
        self._free_inertia = inertia
        if self.config.tau_rate_surface:
            torque_rate_rows_into(self._k_limits, self.config, self.dt, inertia)
        self._inertia_age = 0

    def _reject(self, status: int, cp, cq, cn) -> None:
        """Raise the error :func:`csa_cli.sim.kernel.command` reported."""
        if status == _kernel.BAD_POS:
            raise ValueError(f"pos: expected finite values, got {cp.tolist()}")
        if status == _kernel.BAD_QUAT:
            raise ValueError(f"quat: expected a non-zero finite vector, got {cq.tolist()}")
        if status == _kernel.BAD_NORMAL:
            raise ValueError(f"normal: expected a non-zero finite vector, got {cn.tolist()}")
        if status == _kernel.UNREACHABLE:
            raise UnreachableError(cp, f"farther than {self._reach:.3f} m from the shoulder")
        if status == _kernel.NOT_PD:
            raise RuntimeError(
                "controller: the damped least-squares system is not positive definite "
                f"(measured joints {self._state.q.tolist()})"
            )
        raise RuntimeError(f"controller kernel: unknown status {status}")

    # -- lifetime ----------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect the physics client (a closed cell's calls raise pybullet's error)."""
        self.world.close()

    def __enter__(self) -> Cell:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
