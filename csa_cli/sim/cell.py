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

Per tick the cell makes three pybullet calls: ``setJointMotorControlArray`` (in
``command_*``), ``stepSimulation`` and ``getJointStates`` (in :meth:`Cell.step`),
plus one ``setJointMotorControlArray(TORQUE_CONTROL)`` for the spring of the pad or
roller (see :mod:`csa_cli.sim.tools`); where pybullet's C API can be reached
(:mod:`csa_cli.sim.capi`) it makes the same calls through it from compiled code, the
same simulation bit for bit. Joints are driven in
``VELOCITY_CONTROL`` with the motor force capped at ``PANDA_TAU_MAX``. The admittance
law reads the contact force through a first-order low-pass
(``ControllerConfig.force_filter_hz``); ``CommandResult.force`` is that filtered value,
``CellState.wrench_world`` the raw sensor. ``command_*`` is one call of the compiled
controller (:func:`csa_cli.sim.kernel.command`: twist, the TCP Jacobian from the
Panda's kinematic chain, damped least squares, limits), which computes what the
reference functions of :mod:`csa_cli.sim.controller` compute (tests compare them);
the read-out is one call of :func:`csa_cli.sim.kernel.state`: the TCP pose and twist
are the forward kinematics of the measured joints (as the Panda's own ``O_T_EE``;
they match pybullet's flange link carried to the TCP to 1e-7 m, where
``getLinkState`` rounds to single precision), then the wrench and the filter. Values
stay plain floats: pybullet returns tuples, and small numpy arrays cost more than the
arithmetic on them; a :class:`CellState` turns its fields into arrays only when they
are read.

Limits: every command passes :class:`csa_cli.sim.controller.JointLimiter` (velocity,
acceleration, position); ``CellState.limits`` and ``CommandResult.limits`` say which
one shaped the command and whether a motor hit ``PANDA_TAU_MAX`` during the step.

Rivets (gripper tool): the fingers are driven in position control but never push a
part (a part's collision group excludes the tool). ``gripper(True)`` attaches the
nearest registered rivet whose centre lies within ``grasp_tol`` of the TCP with a
fixed constraint at its current relative pose (no jump) and closes the fingers onto
its diameter; ``gripper(False)`` removes the constraint and opens the fingers. This
is robust at 1 ms where friction grasps of a 6 mm cylinder are not, and the part
still collides with work pieces and other parts, so an insertion meets the surface.
"""

from __future__ import annotations

import math
from dataclasses import FrozenInstanceError

import numpy as np
import pybullet as p

from csa_cli.constants import PANDA_Q_MAX, PANDA_Q_MIN, PANDA_TAU_MAX
from csa_cli.core.frames import quat_from_matrix
from csa_cli.sim import capi as _capi
from csa_cli.sim import kernel as _kernel
from csa_cli.sim import panda as _panda
from csa_cli.sim.controller import (
    NULL_DAMPING,
    ControllerConfig,
    JointLimiter,
    LimitFlags,
    UnreachableError,
    dls_velocity_f,
    hybrid_twist_f,
    ik_iterate,
    pose_twist_f,
)
from csa_cli.sim.tools import CONTACT_PROCESSING_THRESHOLD, ToolSpec, get_tool
from csa_cli.sim.world import GRAVITY, GROUP_TOOL, World

_SHOULDER = tuple(_panda.SHOULDER.tolist())
#: A joint's torque counts as saturated from this fraction of PANDA_TAU_MAX.
TORQUE_SATURATION = 0.99
#: Default rivet (paper: 6.35 mm rivets): diameter, length (m), mass (kg).
RIVET_DIAMETER = 0.00635
RIVET_LENGTH = 0.02
RIVET_MASS = 0.005


_NEW, _SET = object.__new__, object.__setattr__
_F64 = np.dtype(np.float64)
_FF_SHAPES = ((3,), (6,))


def _lazy_array(k: int, doc: str) -> property:
    def get(self) -> np.ndarray:
        a = self._arrays[k]
        if a is None:
            a = self._arrays[k] = np.array(self._raw[k])
        return a

    return property(get, doc=doc)


class _Frozen:
    """Immutable slotted instances: fields are set once with ``object.__setattr__``."""

    __slots__ = ()

    def __setattr__(self, name, value):
        raise FrozenInstanceError(f"cannot assign to field {name!r}")

    def __delattr__(self, name):
        raise FrozenInstanceError(f"cannot delete field {name!r}")


class CellState(_Frozen):
    """The cell's state at one tick (immutable).

    Attributes
    ----------
    t : float
        s since the last reset.
    q, dq, tau : array, shape (7,)
        Arm joint positions (rad), velocities (rad/s), motor torques (N m).
    tcp_pos : array, shape (3,)
        TCP position, metres, world frame.
    tcp_quat : array, shape (4,)
        TCP orientation [x, y, z, w].
    tcp_vel : array, shape (6,)
        TCP twist [v (m/s); w (rad/s)], world frame.
    wrench_world : array, shape (6,)
        External wrench on the tool [F (N); torque about the TCP (N m)], world axes,
        tool weight compensated.
    limits : LimitFlags
        Limits that shaped the command that led to this state, and torque saturation
        during the step.

    The arrays may be given as float sequences; each becomes an array the first time it
    is read (a run without logs reads one or two of the seven per tick, and seven small
    arrays cost several microseconds, every tick).
    """

    __slots__ = ("t", "limits", "_raw", "_arrays")

    def __init__(self, t, q, dq, tau, tcp_pos, tcp_quat, tcp_vel, wrench_world, limits):
        raw = (q, dq, tau, tcp_pos, tcp_quat, tcp_vel, wrench_world)
        arrays = [x if isinstance(x, np.ndarray) else None for x in raw]
        setattr_ = object.__setattr__
        setattr_(self, "t", t)
        setattr_(self, "limits", limits)
        setattr_(self, "_raw", raw)
        setattr_(self, "_arrays", arrays)

    q = _lazy_array(0, "Arm joint positions (7,), rad.")
    dq = _lazy_array(1, "Arm joint velocities (7,), rad/s.")
    tau = _lazy_array(2, "Arm motor torques (7,), N m.")
    tcp_pos = _lazy_array(3, "TCP position (3,), metres, world frame.")
    tcp_quat = _lazy_array(4, "TCP orientation (4,) [x, y, z, w].")
    tcp_vel = _lazy_array(5, "TCP twist (6,) [v (m/s); w (rad/s)], world frame.")
    wrench_world = _lazy_array(6, "External wrench on the tool (6,) [F (N); torque (N m)].")

    def __repr__(self) -> str:
        return (
            f"CellState(t={self.t!r}, q={self.q!r}, dq={self.dq!r}, tau={self.tau!r}, "
            f"tcp_pos={self.tcp_pos!r}, tcp_quat={self.tcp_quat!r}, tcp_vel={self.tcp_vel!r}, "
            f"wrench_world={self.wrench_world!r}, limits={self.limits!r})"
        )

    def __reduce__(self):
        return (
            CellState,
            (self.t, self.q, self.dq, self.tau, self.tcp_pos, self.tcp_quat, self.tcp_vel,
             self.wrench_world, self.limits),
        )  # fmt: skip

    @classmethod
    def _of_sequences(cls, t: float, raw: tuple, limits) -> CellState:
        """``CellState(t, *raw, limits)`` for seven float sequences, built without
        ``__init__``'s look for arrays among them: 0.6 instead of 1.9 us, every tick
        (an array given here is copied when first read, instead of kept)."""
        obj = _NEW(cls)
        _SET(obj, "t", t)
        _SET(obj, "limits", limits)
        _SET(obj, "_raw", raw)
        _SET(obj, "_arrays", [None] * 7)
        return obj

    @property
    def sequences(self) -> tuple:
        """``(q, dq, tau, tcp_pos, tcp_quat, tcp_vel, wrench_world)`` as they were given
        (float tuples or lists from pybullet, or arrays): for loggers, which turn a
        block of them into arrays at once, so no array is made per tick."""
        return self._raw

    def normal_force(self, normal) -> float:
        """Contact force (N) along the unit outward normal (3,); positive when pressing."""
        w = self._raw[6]
        fx, fy, fz = w[:3].tolist() if isinstance(w, np.ndarray) else w[:3]
        nx, ny, nz = normal.tolist() if isinstance(normal, np.ndarray) else map(float, normal)
        return fx * nx + fy * ny + fz * nz


class CommandResult(_Frozen):
    """What one ``command_*`` call sent and why (immutable).

    Attributes
    ----------
    dq : array, shape (7,)
        Joint velocity command, rad/s (after limits).
    limits : LimitFlags
        Limits active on this command.
    pos_error : float
        m, |commanded - measured| TCP position (hybrid: tangent-plane part only).
    rot_error : float
        rad, orientation error angle.
    force : float
        N, measured normal force (NaN in free space).
    onloaded : bool
        Hybrid: the measured normal force has reached half the set-point (the paper's
        force on-loading gate); False in free space.

    ``dq`` may be given as a float sequence; it becomes an array when first read (a run
    reads it rarely, and the loop makes one of these every tick).
    """

    __slots__ = ("_dq", "limits", "pos_error", "rot_error", "force", "onloaded")

    def __init__(self, dq, limits, pos_error, rot_error, force=float("nan"), onloaded=False):
        setattr_ = object.__setattr__
        setattr_(self, "_dq", dq)
        setattr_(self, "limits", limits)
        setattr_(self, "pos_error", pos_error)
        setattr_(self, "rot_error", rot_error)
        setattr_(self, "force", force)
        setattr_(self, "onloaded", onloaded)

    @property
    def dq(self) -> np.ndarray:
        """Joint velocity command (7,), rad/s (after limits)."""
        a = self._dq
        if not isinstance(a, np.ndarray):
            a = np.array(a, dtype=float)
            object.__setattr__(self, "_dq", a)
        return a

    def __repr__(self) -> str:
        return (
            f"CommandResult(dq={self.dq!r}, limits={self.limits!r}, "
            f"pos_error={self.pos_error!r}, rot_error={self.rot_error!r}, "
            f"force={self.force!r}, onloaded={self.onloaded!r})"
        )


#: LimitFlags of the kernel's limit bits (velocity 1, acceleration 2, position 4).
_LIMIT_FLAGS = tuple(
    LimitFlags(
        bool(b & _kernel.VELOCITY_BIT), bool(b & _kernel.ACCELERATION_BIT),
        bool(b & _kernel.POSITION_BIT),
    )
    for b in range(8)
)  # fmt: skip


def _kernel_tables(cfg: ControllerConfig, lim: JointLimiter, reach: float):
    """The kernel's ``params`` vector and ``limits`` table (see kernel.PARAMS,
    kernel.LIMIT_ROWS) for a controller config, its limiter and the reach radius."""
    values = {
        "kp_pos": cfg.kp_pos, "kp_rot": cfg.kp_rot, "cart_v_max": cfg.cart_v_max,
        "cart_w_max": cfg.cart_w_max, "k_f": cfg.k_f, "v_normal_max": cfg.v_normal_max,
        "lam2": cfg.damping * cfg.damping, "mu2": NULL_DAMPING * NULL_DAMPING, "k_null": cfg.k_null,
        "dt": lim.dt, "reach": reach, "shoulder_x": _SHOULDER[0],
        "shoulder_y": _SHOULDER[1], "shoulder_z": _SHOULDER[2],
    }  # fmt: skip
    params = np.array([values[k] for k in _kernel.PARAMS], dtype=np.float64)
    rows = {
        "vmax": lim._vmax, "inv_vmax": lim._inv_vmax, "step": lim._step,
        "inv_step": lim._inv_step, "q_hi": lim._q_hi, "q_lo": lim._q_lo, "a2": lim._a2,
        "far": lim._far, "near_hi": lim._near_hi, "near_lo": lim._near_lo,
        "null_home": (cfg.k_null * cfg.q_home).tolist(),
    }  # fmt: skip
    limits = np.array([rows[k] for k in _kernel.LIMIT_ROWS], dtype=np.float64)
    return params, limits


def _arr(x, n: int, name: str) -> np.ndarray:
    """``x`` as a contiguous, aligned, writeable float64 array of shape (n,) (n = 0:
    (3,) or (6,), the feed-forward), without a copy when it is one already: the one
    array type the compiled controller is called with (kernel.entry)."""
    if type(x) is np.ndarray and x.dtype is _F64:  # (the usual case: the executor's)
        shape = x.shape
        if (shape == (n,) if n else shape in _FF_SHAPES) and x.flags.carray:
            return x
    a = x if type(x) is np.ndarray and x.dtype == np.float64 else np.asarray(x, dtype=float)
    if n:
        if a.shape != (n,):
            raise ValueError(f"{name}: expected shape ({n},), got {a.shape}")
    elif a.shape not in ((3,), (6,)):
        raise ValueError(f"{name}: expected shape (3,) or (6,), got {a.shape}")
    f = a.flags
    if not (f.c_contiguous and f.aligned and f.writeable):
        a = np.array(a, dtype=np.float64, order="C")
    return a


def _vec(x, n: int, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {a.shape}")
    if not math.hypot(*a.tolist()) < math.inf:
        raise ValueError(f"{name}: expected finite values, got {a.tolist()}")
    return a


def _unit(x, n: int, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {a.shape}")
    norm = math.hypot(*a.tolist())
    if not 1e-9 < norm < math.inf:
        raise ValueError(f"{name}: expected a non-zero finite vector, got {a.tolist()}")
    return a / norm


def _ff(vel_ff) -> list:
    a = np.asarray(vel_ff, dtype=float)
    if a.shape not in ((3,), (6,)):
        raise ValueError(f"vel_ff: expected shape (3,) or (6,), got {a.shape}")
    return a.tolist()


def _vec_f(x, n: int, name: str) -> list:
    """:func:`_vec` as a list of floats (the per-tick path)."""
    a = np.asarray(x, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {a.shape}")
    v = a.tolist()
    if not math.hypot(*v) < math.inf:
        raise ValueError(f"{name}: expected finite values, got {v}")
    return v


def _unit_f(x, n: int, name: str) -> list:
    """:func:`_unit` as a list of floats (the per-tick path)."""
    a = np.asarray(x, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name}: expected shape ({n},), got {a.shape}")
    v = a.tolist()
    norm = math.hypot(*v)
    if not 1e-9 < norm < math.inf:
        raise ValueError(f"{name}: expected a non-zero finite vector, got {v}")
    return [x / norm for x in v]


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
        self._c = world.client
        self._tcp_rot, self._tcp_pos = _panda.tcp_transform(tool, tcp_pos)
        self._reach = _panda.reach_radius(self._tcp_pos)
        self._read_joints = [*robot.arm, robot.flange_joint]
        if robot.spring is not None:
            self._read_joints.append(robot.spring)
        self._spring_state = (0.0, 0.0)  # spring joint (position m, velocity m/s)
        self._arm = list(robot.arm)
        self._dof_zero = [0.0] * robot.n_dof
        self._arm_dof = list(robot.dof_of_arm)
        self._forces = PANDA_TAU_MAX.tolist()
        self._k_null_home = config.k_null * config.q_home
        self._limiter = JointLimiter(config, world.dt)
        fc = config.force_filter_hz
        alpha = 1.0 - math.exp(-2.0 * math.pi * fc * world.dt) if fc > 0 else 1.0
        # the F/T read-out's constants (kernel.SENSOR_CONSTS): sensor frame to TCP frame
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
        self._f_filt = (0.0, 0.0, 0.0)
        self._rivets: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}
        self._grasp: tuple[int, int] | None = None  # (constraint id, body)
        self._tick = 0
        self._dq_cmd = (0.0,) * 7  # previous command, rad/s (a tuple: the kernel's type)
        self._flags = LimitFlags()
        self._state: CellState | None = None
        # the current state as plain floats, for the per-tick controller
        self._q: tuple = ()
        self._pos: tuple = ()
        self._quat: tuple = ()
        # calculateJacobian takes every DOF; the arm's are the first seven for every tool
        self._arm_first = self._arm_dof == list(range(7))
        self._dof_tail = [0.0] * (robot.n_dof - 7)
        self._k_null = config.k_null
        self._k_null_home_f = (config.k_null * config.q_home).tolist()
        self.workpieces: list[int] = []
        # the compiled controller's constant inputs (csa_cli/sim/kernel.py)
        self._k_params, self._k_limits = _kernel_tables(config, self._limiter, self._reach)
        self._k_chain = _kernel.chain_table(_panda._arm_chain(), self._tcp_rot, self._tcp_pos)
        self._ff_none = np.zeros(6)
        # kernel.command and kernel.state, looked up for the cell's argument types at
        # their first call (kernel.entry)
        self._k_command = self._k_state = None
        # the per-tick pybullet calls through its C API where available (capi.CellIO;
        # None: pybullet's Python functions, the same simulation)
        self._io = _capi.CellIO.create(
            self._c, robot.body, self._arm, self._read_joints, robot.spring, self._forces
        )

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
        tcp = spec.tcp_pos if tcp_pos is None else _vec(tcp_pos, 3, "tcp_pos")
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
        if r.spring is not None:  # free slide: the cell applies the spring force
            p.setJointMotorControl2(
                r.body, r.spring, p.VELOCITY_CONTROL, force=0.0, physicsClientId=c
            )
        p.enableJointForceTorqueSensor(r.body, r.flange_joint, True, physicsClientId=c)

    def add_workpiece(self, mesh, pos=None, quat=None) -> int:
        """Add a static concave mesh (path or (vertices, faces)) at a pose; returns body id."""
        pos = np.zeros(3) if pos is None else _vec(pos, 3, "workpiece position")
        quat = np.array([0.0, 0.0, 0.0, 1.0]) if quat is None else _unit(quat, 4, "workpiece quat")
        body = self.world.add_mesh(mesh, pos, quat)
        self.workpieces.append(body)
        return body

    def add_box(self, center, half_extents, quat=(0.0, 0.0, 0.0, 1.0)) -> int:
        """Add a static box (a fixture such as the rivet holder); returns its body id.

        It collides like a work piece (with the tool and with parts).
        """
        from .world import GROUP_WORKPIECE

        c = self._c
        ext = [float(x) for x in _vec(half_extents, 3, "box half extents")]
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=ext, physicsClientId=c)
        vis = -1
        if self.world.gui:
            vis = p.createVisualShape(
                p.GEOM_BOX, halfExtents=ext, rgbaColor=[0.3, 0.3, 0.35, 1.0], physicsClientId=c
            )
        body = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=col,
            baseVisualShapeIndex=vis,
            basePosition=[float(x) for x in _vec(center, 3, "box centre")],
            baseOrientation=[float(x) for x in _unit(quat, 4, "box quat")],
            physicsClientId=c,
        )
        self.world.set_group(body, -1, GROUP_WORKPIECE)
        return body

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

    def _pose_links(self) -> list[int]:
        """The pybullet links of :meth:`link_poses` (all but the last, the TCP frame)."""
        return [k for k in self.robot.arm_links if k >= 0]

    def link_poses(self) -> np.ndarray:
        """World poses of the arm links and the TCP, shape (n, 7) [x y z qx qy qz qw]
        (w >= 0), of the measured joints: the URDF's link frames by the arm's chain
        (kernel.link_poses; pybullet's getLinkStates agree to its single precision,
        ~1e-6, a test checks, at a seventh of the cost)."""
        return _kernel.link_poses(self._q, self._k_chain)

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
        pos = _vec(pos, 3, "rivet position")
        quat = _unit(quat, 4, "rivet quat")
        if not (diameter > 0 and length > 0 and mass > 0):
            raise ValueError("rivet: diameter, length and mass must be > 0")
        body = self.world.add_cylinder(diameter / 2, length, mass, pos, quat)
        self._rivets[body] = (pos, quat, diameter)
        return body

    def body_pose(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """Position (3,) and quaternion (4,) of a body (rivet, work piece)."""
        return self.world.body_pose(body)

    @property
    def grasped(self) -> int | None:
        """Body id of the rivet held by the gripper, or None."""
        return None if self._grasp is None else self._grasp[1]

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
        q = self.config.q_home.copy() if q is None else _vec(q, 7, "q")
        if np.any(q < PANDA_Q_MIN) or np.any(q > PANDA_Q_MAX):
            raise ValueError(f"q: outside the Panda's joint limits: {np.round(q, 4).tolist()}")
        c, r = self._c, self.robot
        if self._grasp is not None:
            p.removeConstraint(self._grasp[0], physicsClientId=c)
            self._grasp = None
        self._set_fingers(self.tool.finger_max)
        for j, qj in zip(r.arm, q, strict=True):
            p.resetJointState(r.body, j, float(qj), 0.0, physicsClientId=c)
        for j in r.fingers:
            p.resetJointState(r.body, j, self.tool.finger_max, 0.0, physicsClientId=c)
        if r.spring is not None:
            p.resetJointState(r.body, r.spring, 0.0, 0.0, physicsClientId=c)
        for body, (pos, quat, _) in self._rivets.items():
            p.resetBasePositionAndOrientation(body, pos.tolist(), quat.tolist(), physicsClientId=c)
            p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=c)
        p.setJointMotorControlArray(
            r.body,
            self._arm,
            p.VELOCITY_CONTROL,
            targetVelocities=[0.0] * 7,
            forces=self._forces,
            physicsClientId=c,
        )
        self._tick = 0
        self._dq_cmd = (0.0,) * 7
        self._flags = LimitFlags()
        self._read()
        return self._state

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
        f = 0.0
        if r.spring is not None:
            x, v = self._spring_state
            f = -self.tool.spring_stiffness * x - self.tool.spring_damping * v
        if self._io is not None:
            self._io.step(f)
        else:
            if r.spring is not None:
                p.setJointMotorControlArray(
                    r.body, [r.spring], p.TORQUE_CONTROL, forces=[f], physicsClientId=self._c
                )
            self.world.step()
        self._tick += 1

    def read(self) -> CellState:
        """Second half of :meth:`step`: read joints, TCP and sensor into a new state."""
        self._read()
        return self._state

    def _read(self) -> None:
        r = self.robot
        if self._io is not None:
            q, dq, taus, spring, pos, quat, vel, wrench, self._f_filt, saturated = self._io.read(
                self._f_filt, self._tick == 0, self._k_sensor, self._k_chain
            )
            if r.spring is not None:
                self._spring_state = spring
            self._store(q, dq, taus, pos, quat, vel, wrench, saturated)
            return
        # (the client positionally: pybullet parses keywords by name, ~0.3 us a call)
        js = p.getJointStates(r.body, self._read_joints, self._c)
        q, dq, _, taus = zip(*js[:7], strict=True)
        if r.spring is not None:
            self._spring_state = js[8][:2]
        # TCP pose and twist from the measured joints, the wrench, the force filter and
        # the torque check (kernel.state); on the first read after a reset the reaction
        # pybullet holds is the old run's: zero instead
        args = (
            q, dq, js[7][2], taus, self._f_filt, self._tick == 0, self._k_sensor, self._k_chain
        )  # fmt: skip
        if self._k_state is not None:
            out = self._k_state(*args)
        else:
            out, self._k_state = _kernel.entry(_kernel.state, args)
        pos, quat, vel, wrench, self._f_filt, saturated = out
        self._store(q, dq, taus, pos, quat, vel, wrench, saturated)

    def _store(self, q, dq, taus, pos, quat, vel, wrench, saturated) -> None:
        """The tick's state from the read-out (tuples of floats)."""
        flags = self._flags
        if saturated:
            flags = LimitFlags(flags.velocity, flags.acceleration, flags.position, True)
        self._q, self._pos, self._quat = q, pos, quat
        # (q, dq, taus: tuples from pybullet; the rest tuples from the kernel)
        self._state = CellState._of_sequences(
            self._tick * self.dt, (q, dq, taus, pos, quat, vel, wrench), flags
        )

    def _jacobian(self, q: np.ndarray) -> np.ndarray:
        """TCP Jacobian (6, 7) of the arm joints at ``q`` (pybullet calculateJacobian at
        the TCP point of the flange link)."""
        return np.array([row[:7] for row in self._jacobian_rows(q.tolist())])

    def _jacobian_rows(self, q) -> tuple:
        """The TCP Jacobian at ``q`` (7 floats) as six rows whose first seven entries
        are the arm joints' columns (the other DOFs' columns, if any, follow)."""
        r = self.robot
        if self._arm_first:  # other DOFs (fingers, spring) do not move the TCP: zeros
            qa = [*q, *self._dof_tail]
        else:
            qa = self._dof_zero.copy()
            for k, d in enumerate(self._arm_dof):
                qa[d] = float(q[k])
        jt, jr = p.calculateJacobian(
            r.body,
            r.flange_joint,
            r.tcp_local,
            qa,
            self._dof_zero,
            self._dof_zero,
            physicsClientId=self._c,
        )
        if self._arm_first:
            return jt + jr
        return tuple([row[d] for d in self._arm_dof] for row in jt + jr)

    def _check_target(self, pos, quat) -> tuple[list, list]:
        pos = _vec_f(pos, 3, "pos")
        quat = _unit_f(quat, 4, "quat")
        sx, sy, sz = _SHOULDER
        dx, dy, dz = pos[0] - sx, pos[1] - sy, pos[2] - sz
        if math.sqrt(dx * dx + dy * dy + dz * dz) > self._reach:
            raise UnreachableError(pos, f"farther than {self._reach:.3f} m from the shoulder")
        return pos, quat

    def _send(self, twist: tuple) -> tuple[list, LimitFlags]:
        """Joint velocities for a TCP twist (6 floats): DLS IK, limits, the motors."""
        cfg, q = self.config, self._q
        rows = self._jacobian_rows(q)
        if self._k_null > 0.0:
            kn = self._k_null
            null = [h - kn * x for h, x in zip(self._k_null_home_f, q, strict=True)]
        else:
            null = None
        dq = list(dls_velocity_f(rows, twist, cfg.damping, null))
        dq, flags = self._limiter.limit(dq, q, self._dq_cmd)
        self._drive(tuple(dq), flags)
        return dq, flags

    def _drive(self, dq: tuple, flags: LimitFlags) -> None:
        """Send a joint-velocity command (7 floats) to the arm's motors; it is the next
        tick's previous command."""
        if self._io is not None:
            self._io.drive(dq)
        else:
            p.setJointMotorControlArray(
                self.robot.body,
                self._arm,
                p.VELOCITY_CONTROL,
                targetVelocities=dq,
                forces=self._forces,
                physicsClientId=self._c,
            )
        self._dq_cmd = dq
        self._flags = flags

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
        """One tick of the controller through the compiled :func:`kernel.command`; the
        inputs' shapes are checked here, their values there."""
        cp = _arr(pos, 3, "pos")
        cq = _arr(quat, 4, "quat")
        cn = _arr(normal, 3, "normal") if hybrid else cp
        if vel_ff is None:
            ff, n_ff = self._ff_none, 0
        else:
            ff = _arr(vel_ff, 0, "vel_ff")
            n_ff = ff.shape[0]
        args = (
            hybrid, cp, cq, cn, f_set, ff, n_ff, self._q, self._pos, self._quat,
            self._f_filt, self._dq_cmd, self._k_params, self._k_limits, self._k_chain,
        )  # fmt: skip
        if self._k_command is not None:
            out = self._k_command(*args)
        else:
            out, self._k_command = _kernel.entry(_kernel.command, args)
        status, dq, bits, pos_err, rot_err, f = out
        if status:
            if status != _kernel.NOT_PD:
                self._reject(status, cp, cq, cn)
            # cannot happen with damping > 0: the interpreted path's least squares
            return self._command_reference(hybrid, cp, cq, cn, f_set, vel_ff)
        flags = _LIMIT_FLAGS[bits]
        self._drive(dq, flags)
        if hybrid:
            return CommandResult(dq, flags, pos_err, rot_err, f, f >= 0.5 * f_set)
        return CommandResult(dq, flags, pos_err, rot_err)

    def _reject(self, status: int, cp, cq, cn) -> None:
        """Raise the error :func:`kernel.command` reported for a target."""
        if status == _kernel.BAD_POS:
            raise ValueError(f"pos: expected finite values, got {cp.tolist()}")
        if status == _kernel.BAD_QUAT:
            raise ValueError(f"quat: expected a non-zero finite vector, got {cq.tolist()}")
        if status == _kernel.BAD_NORMAL:
            raise ValueError(f"normal: expected a non-zero finite vector, got {cn.tolist()}")
        if status == _kernel.UNREACHABLE:
            raise UnreachableError(cp, f"farther than {self._reach:.3f} m from the shoulder")
        raise RuntimeError(f"controller kernel: unknown status {status}")

    def _command_reference(self, hybrid: bool, pos, quat, normal, f_set, vel_ff):
        """The same tick interpreted, from the reference functions of
        :mod:`csa_cli.sim.controller` and pybullet's ``calculateJacobian`` (what
        :func:`kernel.command` computes, up to a few ulp); the fallback when its
        Cholesky factorisation fails, and the tests' reference."""
        pos, quat = self._check_target(pos, quat)
        ff = None if vel_ff is None else _ff(vel_ff)
        mp = self._pos
        if hybrid:
            n = _unit_f(normal, 3, "normal")
            nx, ny, nz = n
            fx, fy, fz = self._f_filt
            f = fx * nx + fy * ny + fz * nz
            twist = hybrid_twist_f(self.config, mp, self._quat, pos, quat, n, f_set, f, ff)
        else:
            twist = pose_twist_f(self.config, mp, self._quat, pos, quat, ff)
        dq, flags = self._send(twist)
        ex, ey, ez = pos[0] - mp[0], pos[1] - mp[1], pos[2] - mp[2]
        if not hybrid:
            return CommandResult(
                np.array(dq), flags, math.sqrt(ex * ex + ey * ey + ez * ez),
                _angle(quat, self._quat),
            )  # fmt: skip
        d = ex * nx + ey * ny + ez * nz
        ex, ey, ez = ex - d * nx, ey - d * ny, ez - d * nz
        return CommandResult(
            np.array(dq),
            flags,
            math.sqrt(ex * ex + ey * ey + ez * ez),
            _angle(quat, self._quat),
            f,
            f >= 0.5 * f_set,
        )

    # -- gripper -----------------------------------------------------------------------
    def _set_fingers(self, target: float) -> None:
        for j in self.robot.fingers:
            p.setJointMotorControl2(
                self.robot.body,
                j,
                p.POSITION_CONTROL,
                targetPosition=target,
                force=20.0,
                maxVelocity=0.2,
                physicsClientId=self._c,
            )

    def gripper(self, close: bool, grasp_tol: float = 0.01) -> int | None:
        """Close (grasp the nearest rivet within ``grasp_tol`` m of the TCP) or open.

        Returns the grasped rivet's body id, or None (opened, or nothing in reach).
        Raises RuntimeError if the tool is not the gripper.
        """
        if not self.robot.fingers:
            raise RuntimeError(f"gripper: the {self.tool.name!r} tool has no fingers")
        c, r = self._c, self.robot
        if not close:
            if self._grasp is not None:
                p.removeConstraint(self._grasp[0], physicsClientId=c)
                self._grasp = None
            self._set_fingers(self.tool.finger_max)
            return None
        if self._grasp is not None:
            return self._grasp[1]
        s = self._state
        best, best_d = None, float(grasp_tol)
        for body, (_, _, diam) in self._rivets.items():
            bpos, _ = self.world.body_pose(body)
            d = float(np.linalg.norm(bpos - s.tcp_pos))
            if d <= best_d:
                best, best_d = (body, diam), d
        if best is None:
            self._set_fingers(0.0)
            return None
        body, diam = best
        hand = r.flange_joint  # the flange link, the hand merged into it (panda.py)
        hs = p.getLinkState(r.body, hand, computeForwardKinematics=1, physicsClientId=c)
        bpos, bquat = p.getBasePositionAndOrientation(body, physicsClientId=c)
        inv_pos, inv_quat = p.invertTransform(hs[0], hs[1])
        rel_pos, rel_quat = p.multiplyTransforms(inv_pos, inv_quat, bpos, bquat)
        cid = p.createConstraint(
            r.body,
            hand,
            body,
            -1,
            p.JOINT_FIXED,
            [0, 0, 0],
            parentFramePosition=rel_pos,
            childFramePosition=[0, 0, 0],
            parentFrameOrientation=rel_quat,
            physicsClientId=c,
        )
        p.changeConstraint(cid, maxForce=100.0, physicsClientId=c)
        self._grasp = (cid, body)
        self._set_fingers(diam / 2)
        return body

    # -- lifetime ----------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect the physics client (a closed cell's calls raise pybullet's error:
        the C path's handle goes with the client)."""
        self._io = None
        self.world.close()

    def __enter__(self) -> Cell:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _angle(a, b) -> float:
    """Angle (rad) between two unit quaternions' rotations (4 floats each)."""
    d = abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3])
    return 2.0 * math.acos(min(d, 1.0))


def ik_solve(
    cell: Cell,
    pos,
    quat,
    q0=None,
    tol_pos: float = 1e-4,
    tol_rot: float = 1e-3,
    max_iter: int = 500,
) -> np.ndarray:
    """Joint configuration (7,) that puts the cell's TCP at a pose; the robot is not moved.

    Damped-least-squares iteration on the numpy kinematics from ``q0`` (default home)
    with a pull toward home, so the answer is the solution near home; every joint stays
    ``2 q_margin`` inside its limits.

    Raises
    ------
    UnreachableError
        If the pose is out of reach or the iteration does not converge to the
        tolerances (m, rad).
    """
    pos, quat = (np.array(x) for x in cell._check_target(pos, quat))
    rot_t, pos_t = cell._tcp_rot, cell._tcp_pos

    def fk(q):
        x, rm = _panda.fk(q, rot_t, pos_t)
        return x, quat_from_matrix(rm)

    def jac(q):
        return _panda.jacobian(q, rot_t, pos_t)

    start = cell.config.q_home if q0 is None else _vec(q0, 7, "q0")
    q, ok, (ep, er) = ik_iterate(fk, jac, pos, quat, start, cell.config, tol_pos, tol_rot, max_iter)
    if not ok:
        raise UnreachableError(
            pos, f"IK did not converge (residual {ep * 1e3:.2f} mm, {np.degrees(er):.2f} deg)"
        )
    return q
