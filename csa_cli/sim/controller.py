"""The robot's controller: its configuration, limit flags and constant tables.

The controller's equations are written once, in :mod:`csa_cli.sim.kernel` (twist,
damped least squares, joint limits; its docstring states them), and run compiled in
one call per tick (:func:`csa_cli.sim.kernel.command`). This module holds what is not
an equation of the tick: :class:`ControllerConfig` (gains, margins), :class:`LimitFlags`,
:class:`UnreachableError`, the kernel's constant tables (:func:`controller_tables`),
and thin array wrappers of single kernel steps (:func:`rotvec_error`,
:func:`dls_velocity`, :class:`JointLimiter`). Nothing here calls pybullet.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from csa_cli.core.constants import (
    PANDA_CART_V_MAX,
    PANDA_CART_W_MAX,
    PANDA_DDDQ_MAX,
    PANDA_DDQ_MAX,
    PANDA_DQ_MAX,
    PANDA_DTAU_MAX,
    PANDA_Q_MAX,
    PANDA_Q_MIN,
)
from csa_cli.sim import kernel as _kernel


class UnreachableError(Exception):
    """A commanded TCP pose cannot be reached (outside the workspace or no IK solution).

    Attributes
    ----------
    pos : array, shape (3,)
        The commanded position, metres.
    reason : str
    """

    def __init__(self, pos, reason: str):
        self.pos = np.asarray(pos, dtype=float)
        self.reason = reason
        super().__init__(f"TCP target {np.round(self.pos, 4).tolist()} unreachable: {reason}")


@dataclass(frozen=True)
class ControllerConfig:
    """Gains and margins of the cell's controller.

    Attributes
    ----------
    kp_pos : float
        1/s, position-error gain.
    kp_rot : float
        1/s, orientation-error gain.
    damping : float
        lambda of the damped least squares (m, rad mixed; 0.05 is mild).
    k_null : float
        1/s, null-space pull toward the home posture.
    k_f : float
        (m/s)/N, admittance gain along the surface normal (paper: about 0.002).
    v_normal_max : float
        m/s, clip on the admittance velocity.
    force_filter_hz : float
        Hz, cut-off of the first-order low-pass on the force the admittance law reads
        (0: unfiltered). Without it the loop closes through the tool's inertia in the
        sensor reading (``m a`` with ``a = k_f df / dt``, gain ``m k_f / dt`` = 0.8 for
        the pad) and through the contact damping, and settles into a period-2 limit
        cycle; a real F/T sensor and the robot's velocity loop filter the same way.
        15 Hz (decision 0031): at 30 Hz the roller's mode on its spring (45 Hz) and the
        tool's inertia passed into the command, where they kept the torque-rate bound
        busy; under a participant's fast divisible input on the layup task (14 cm/s)
        the bound, a rate limit inside the force loop, then grew a 10 Hz oscillation
        (20 +- 27 N). The loop's crossover (k_f times the contact stiffness, 40 /s,
        6.4 Hz) loses 23 degrees of phase to it, against 12 at 30 Hz.
    cart_v_max, cart_w_max : float
        m/s and rad/s, clip on the commanded twist (at most the Panda's Cartesian limits).
    q_margin : float
        rad, distance kept from every joint position limit.
    dq_scale : float
        Fraction of the joint velocity limit the command may use.
    ddq_scale : float
        Fraction of the joint acceleration limit the command may use.
    dddq_scale : float
        Fraction of the joint jerk limit the command may use.
    dtau_scale : float or None
        The fraction of the torque-rate limit (``PANDA_DTAU_MAX``) the command's own
        jerk may cause through the arm's inertia M, read from pybullet's joint-space
        inertia at the measured joints every :data:`csa_cli.sim.cell.INERTIA_PERIOD`
        ticks. In free space the cell lowers the jerk steps so that no change within
        them exceeds it (:func:`jerk_steps`, decision 0025); on a surface (with
        ``tau_rate_surface``) the jerk steps stay the jerk limit's and the limiter
        scales a change whose torque ``M e`` exceeds it (:func:`torque_rate_rows_into`,
        decision 0027). ``None``: the jerk limit alone everywhere, which lets the first
        joints' torque change several times faster than the Panda allows.
    tau_rate_surface : bool
        Hold ``dtau_scale`` on a surface too (default). ``False``: on a surface the jerk
        limit alone, as before decision 0027 (the admittance law's force loop then has
        the arm's whole bandwidth, and the joints' torque changes up to about 13 times
        faster than the Panda's limit).
    brake_fraction : float
        Fraction of the acceleration limit assumed for braking before a position limit.
    """

    kp_pos: float = 10.0
    kp_rot: float = 10.0
    damping: float = 0.05
    k_null: float = 1.0
    k_f: float = 0.002
    v_normal_max: float = 0.05
    force_filter_hz: float = 15.0
    cart_v_max: float = 0.5 * PANDA_CART_V_MAX
    cart_w_max: float = 0.5 * PANDA_CART_W_MAX
    q_margin: float = 0.01
    dq_scale: float = 0.95
    ddq_scale: float = 0.95
    dddq_scale: float = 0.9
    dtau_scale: float | None = 0.9
    tau_rate_surface: bool = True
    brake_fraction: float = 0.5
    q_home: np.ndarray = field(
        default_factory=lambda: np.array(
            [0.0, -np.pi / 4, 0.0, -3.0 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4]
        )
    )

    def __post_init__(self):
        for name in (
            "kp_pos",
            "kp_rot",
            "k_null",
            "k_f",
            "v_normal_max",
            "cart_v_max",
            "cart_w_max",
            "q_margin",
            "force_filter_hz",
        ):
            if not getattr(self, name) >= 0.0:
                raise ValueError(f"{name}: expected >= 0, got {getattr(self, name)}")
        if not self.damping > 0.0:
            raise ValueError(f"damping: expected > 0, got {self.damping}")
        names = ["dq_scale", "ddq_scale", "dddq_scale", "brake_fraction"]
        if self.dtau_scale is not None:
            names.append("dtau_scale")
        for name in names:
            if not 0.0 < getattr(self, name) <= 1.0:
                raise ValueError(f"{name}: expected in (0, 1], got {getattr(self, name)}")
        if self.cart_v_max > PANDA_CART_V_MAX or self.cart_w_max > PANDA_CART_W_MAX:
            raise ValueError("cart_v_max/cart_w_max: must not exceed the Panda's Cartesian limits")


@dataclass(frozen=True)
class LimitFlags:
    """Which limit shaped this tick's command (True: the command was changed by it)."""

    velocity: bool = False
    acceleration: bool = False
    position: bool = False
    torque: bool = False
    jerk: bool = False

    @property
    def any(self) -> bool:
        return self.bound or self.jerk

    @property
    def bound(self) -> bool:
        """A joint's position, velocity or acceleration limit, or a motor's torque
        limit, shaped the command: what the run logs as ``limit_active``. The jerk step
        is left out: it shapes nearly every command that changes (the torque-rate
        bound makes it a few hundred rad/s^3 on the first joints), so it would say
        nothing."""
        return self.velocity or self.acceleration or self.position or self.torque


#: LimitFlags of the kernel's limit bits (velocity 1, acceleration 2, position 4, jerk 8).
LIMIT_FLAGS = tuple(
    LimitFlags(
        bool(b & _kernel.VELOCITY_BIT), bool(b & _kernel.ACCELERATION_BIT),
        bool(b & _kernel.POSITION_BIT), jerk=bool(b & _kernel.JERK_BIT),
    )
    for b in range(16)
)  # fmt: skip


#: mu of the null-space projector of the damped least squares (see csa_cli.sim.kernel).
NULL_DAMPING = 1e-3


def jerk_steps(cfg: ControllerConfig, dt: float, inertia=None) -> np.ndarray:
    """The per-joint bound on the change of the command's change (jerk dt^2), (7,).

    ``dddq_scale PANDA_DDDQ_MAX dt^2``; with ``inertia`` M and ``dtau_scale`` set, also
    so low that the torque the command's jerk takes through that inertia changes by at
    most ``dtau_scale PANDA_DTAU_MAX`` on every joint: a change ``e`` of the
    acceleration (rad/s^2 per tick) with ``|e_j| <= c / M_jj`` changes torque ``i`` by
    at most ``c sum_j |M_ij| / M_jj``; ``c`` is the largest value that keeps every row
    within the budget.

    Parameters
    ----------
    cfg : ControllerConfig
    dt : float
        s, the control period.
    inertia : array, shape (7, 7), optional
        kg m^2, the arm's joint-space inertia matrix (at its configuration), or a bound
        on its absolute values.
    """
    jstep = cfg.dddq_scale * PANDA_DDDQ_MAX * dt * dt
    if inertia is None or cfg.dtau_scale is None:
        return jstep
    w = np.abs(np.asarray(inertia, dtype=np.float64))
    diag = np.diag(w)
    c = cfg.dtau_scale * PANDA_DTAU_MAX * dt / np.max(w @ (1.0 / diag))
    return np.minimum(jstep, c * dt / diag)


def controller_tables(
    cfg: ControllerConfig, dt: float, reach: float, shoulder, inertia=None
) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's constant inputs for a controller configuration.

    Parameters
    ----------
    cfg : ControllerConfig
    dt : float
        s, the control period.
    reach : float
        m, radius of the reach sphere about ``shoulder``.
    shoulder : array, shape (3,)
        m, the shoulder point, world frame.
    inertia : array, shape (7, 7), optional
        kg m^2, a bound on the joint-space inertia (:func:`jerk_steps`).

    Returns
    -------
    params : array, shape (len(kernel.PARAMS),)
        See :data:`csa_cli.sim.kernel.PARAMS`.
    limits : array, shape (len(kernel.LIMIT_ROWS), 7)
        See :data:`csa_cli.sim.kernel.LIMIT_ROWS`: velocity limit ``dq_scale *
        PANDA_DQ_MAX``, step ``ddq_scale * PANDA_DDQ_MAX * dt``, position bounds
        ``q_min + q_margin``, ``q_max - q_margin``, braking ``a2 = 2 brake_fraction
        PANDA_DDQ_MAX``, the distance ``far`` beyond which the braking bound exceeds the
        velocity limit, ``k_null q_home``, the jerk step (:func:`jerk_steps`), the
        distance ``d_jerk`` a joint braking at ``a2 / 2`` needs to bring its
        deceleration to zero at that step (kept off the position bounds), the tracker's
        step ``track_step`` (the jerk step; :func:`torque_rate_rows_into` lowers it) and
        the torque-rate rows (zero).
    """
    sx, sy, sz = (float(x) for x in shoulder)
    values = {
        "kp_pos": cfg.kp_pos, "kp_rot": cfg.kp_rot, "cart_v_max": cfg.cart_v_max,
        "cart_w_max": cfg.cart_w_max, "k_f": cfg.k_f, "v_normal_max": cfg.v_normal_max,
        "lam2": cfg.damping * cfg.damping, "mu2": NULL_DAMPING * NULL_DAMPING,
        "k_null": cfg.k_null, "dt": float(dt), "reach": reach, "shoulder_x": sx,
        "shoulder_y": sy, "shoulder_z": sz,
    }  # fmt: skip
    params = np.array([values[k] for k in _kernel.PARAMS], dtype=np.float64)
    limits = np.empty((len(_kernel.LIMIT_ROWS), 7))
    limit_rows_into(limits, cfg, dt, inertia)
    return params, limits


def limit_rows_into(limits: np.ndarray, cfg: ControllerConfig, dt: float, inertia=None) -> None:
    """Fill the kernel's limit table (see :func:`controller_tables`) in place; with
    ``inertia`` (the joint-space inertia at the arm's configuration, or a bound) the
    jerk steps are the torque-rate-aware ones of :func:`jerk_steps`."""
    vmax = cfg.dq_scale * PANDA_DQ_MAX
    a2 = 2.0 * cfg.brake_fraction * PANDA_DDQ_MAX
    step = cfg.ddq_scale * PANDA_DDQ_MAX * dt
    jstep = jerk_steps(cfg, dt, inertia)
    # the distance a joint braking at a2 / 2 needs to bring its deceleration to zero
    # at the jerk step: (a2 / 2)^3 / jerk^2, kept off the position bound
    d_jerk = (0.5 * a2) ** 3 * dt**4 / jstep**2
    far = np.maximum(vmax**2 / a2, vmax * dt)
    # beyond this distance from a position bound no braking check can bind
    stop = np.array([
        _kernel.stop_distance(v, s / dt, j / dt**2, 0.5 * a)
        for v, s, j, a in zip(vmax, step + 0.0 * vmax, jstep + 0.0 * vmax, a2, strict=True)
    ]) + 3.0 * vmax * dt  # fmt: skip
    reach = np.maximum(far + d_jerk, stop)
    rows = {
        "vmax": vmax,
        "inv_vmax": 1.0 / vmax,
        "step": step,
        "inv_step": 1.0 / step,
        "q_hi": PANDA_Q_MAX - cfg.q_margin,
        "q_lo": PANDA_Q_MIN + cfg.q_margin,
        "a2": a2,
        "far": far,
        "near_hi": PANDA_Q_MAX - cfg.q_margin - reach,
        "near_lo": PANDA_Q_MIN + cfg.q_margin + reach,
        "null_home": cfg.k_null * cfg.q_home,
        "jstep": jstep,
        "inv_jstep": 1.0 / jstep,
        "d_jerk": d_jerk,
        "track_step": jstep,
    }
    for k, name in enumerate(_kernel.LIMIT_ROWS[: _kernel.TAU_RATE]):
        limits[k] = rows[name]
    limits[_kernel.TAU_RATE :] = 0.0


def torque_rate_rows_into(limits: np.ndarray, cfg: ControllerConfig, dt: float, inertia) -> None:
    """Set the limit table's torque-rate rows from the inertia M at the arm's
    configuration (kg m^2, (7, 7)): ``M / (dtau_scale PANDA_DTAU_MAX dt^2)``, so that the
    kernel scales a change ``e`` of the command's change (rad/s per tick, per tick) whose
    torque change ``M e / dt`` would exceed ``dtau_scale PANDA_DTAU_MAX dt`` on some
    joint (:func:`csa_cli.sim.kernel.limit_into`, step 3d). Zero rows (the default of
    :func:`limit_rows_into`) scale nothing. The tracker's step, at which the kernel brings
    a change down before the desired velocity (step 3e), becomes the largest at which
    one joint's change alone keeps every joint within the budget, ``1 / max_k |row_k[j]|``
    for joint j, and at most the table's jerk step."""
    budget = cfg.dtau_scale * PANDA_DTAU_MAX * dt * dt
    rows = np.asarray(inertia, dtype=np.float64) / budget
    limits[_kernel.TAU_RATE :] = rows
    # (fmin: a NaN in the inertia leaves the jerk step, as step 3d ignores a NaN row)
    limits[_kernel.TRACK_STEP] = np.fmin(limits[_kernel.JSTEP], 1.0 / np.abs(rows).max(axis=0))


def rotvec_error(q_cmd, q_meas) -> np.ndarray:
    """Rotation vector (3,) of ``R_cmd R_meas^T`` (world frame), rad, from two [x, y, z,
    w] quaternions (:func:`csa_cli.sim.kernel.rotvec_error`)."""
    return np.array(_kernel.rotvec_error(*np.asarray(q_cmd).tolist(), *np.asarray(q_meas).tolist()))


def _f64(x, shape) -> np.ndarray:
    a = np.ascontiguousarray(x, dtype=np.float64)
    if a.shape != shape:
        raise ValueError(f"expected shape {shape}, got {a.shape}")
    return a


def dls_velocity(
    jac, twist, damping: float, null=None, null_damping: float = NULL_DAMPING
) -> np.ndarray:
    """Damped-least-squares joint velocity (:func:`csa_cli.sim.kernel.dls_into`).

    Parameters
    ----------
    jac : array, shape (6, 7)
        TCP Jacobian, rows [v; w].
    twist : array, shape (6,)
        [v (m/s); w (rad/s)].
    damping : float
        lambda (> 0).
    null : array, shape (7,), optional
        rad/s, a joint velocity projected into the null space (mu = ``null_damping``).

    Returns
    -------
    array, shape (7,)
        rad/s.
    """
    z = np.zeros(7) if null is None else _f64(null, (7,)).copy()
    out = np.empty(7)
    ok = _kernel.dls(
        _f64(jac, (6, 7)), _f64(twist, (6,)), damping * damping, z,
        null_damping * null_damping, null is not None, out,
    )  # fmt: skip
    if not ok:
        raise ValueError("dls_velocity: the system is not positive definite (damping <= 0?)")
    return out


class JointLimiter:
    """The joint limits of :func:`csa_cli.sim.kernel.limit_into` for one configuration,
    with the command's state (the previous command and its change; zero at rest).

    Parameters
    ----------
    cfg : ControllerConfig
        Margins and fractions of the limits.
    dt : float
        Control period, s.
    inertia : array, shape (7, 7), optional
        The joint-space inertia the jerk steps keep the torque rate for
        (:func:`jerk_steps`); without it, the jerk limit alone.
    """

    def __init__(self, cfg: ControllerConfig, dt: float, inertia=None):
        self.dt = float(dt)
        self.table = controller_tables(cfg, dt, 0.0, (0.0, 0.0, 0.0), inertia)[1]
        self.state = np.zeros((2, 7))

    def reset(self, dq=None, ddq=None) -> None:
        """Set the state: the previous command ``dq`` (7,) rad/s (default 0) and its
        acceleration ``ddq`` (7,) rad/s^2 (default 0)."""
        self.state[0] = 0.0 if dq is None else _f64(dq, (7,))
        self.state[1] = 0.0 if ddq is None else _f64(ddq, (7,)) * self.dt

    def __call__(self, dq_des, q, dq_prev=None) -> tuple[np.ndarray, LimitFlags]:
        """Limited command (7,) rad/s and the flags of the limits that shaped it; the
        state moves on to it.

        Parameters
        ----------
        dq_des : array, shape (7,)
            Desired joint velocity, rad/s.
        q : array, shape (7,)
            Measured joint position, rad.
        dq_prev : array, shape (7,), optional
            The previous tick's command, rad/s. If it is not the last one returned, the
            state takes it, with its change from the state's command as the change.
        """
        if dq_prev is not None and not np.array_equal(dq_prev, self.state[0]):
            prev = _f64(dq_prev, (7,))
            self.state[1] = prev - self.state[0]
            self.state[0] = prev
        dq = _f64(dq_des, (7,)).copy()
        bits = _kernel.limit(dq, _f64(q, (7,)), self.state, self.table, self.dt)
        return dq, LIMIT_FLAGS[bits]
