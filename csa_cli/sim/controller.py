"""The robot's controller as pure functions: IK, hybrid force/position, limits.

Nothing here calls pybullet. This is the reference implementation of the controller:
every tick, :class:`csa_cli.sim.cell.Cell` runs the same arithmetic compiled in one call
(:func:`csa_cli.sim.kernel.command`; tests compare the two), and falls back to these
functions only if a factorisation fails. The public functions take and return numpy
arrays; each has a ``*_f`` twin on plain float sequences (:func:`pose_twist_f`,
:func:`hybrid_twist_f`, :func:`dls_velocity_f`, :meth:`JointLimiter.limit`): on vectors
of 3-7 entries a numpy operation costs 1-10 us, the same arithmetic on floats a
fraction of that. The array functions are thin wrappers of the float ones, so both
compute the same numbers.

One tick (the paper's robot, Sec. V-A):

1. A Cartesian twist at the TCP, world frame, rows [v (m/s); w (rad/s)]:

   * free space (:func:`pose_twist`): ``v = v_ff + kp_pos (p_cmd - p)``,
     ``w = w_ff + kp_rot rotvec(R_cmd R^T)``;
   * on a surface (:func:`hybrid_twist`): the tangent-plane part of the above,
     ``(I - n n^T)(...)``, plus an admittance velocity along the unit outward normal n,
     ``v_n = -clip(k_f (f_set - f_meas), +-v_n_max) n`` (moving *into* the surface while
     the measured force is below the set-point); the orientation is tracked as in free
     space. ``f_meas`` is the contact force along n, positive when pressing.

   The twist is clipped to the Cartesian limits (``cart_v_max``, ``cart_w_max``).
2. Joint velocity by the damped-least-squares pseudoinverse with a null-space pull
   toward the home posture (:func:`dls_velocity`):
   ``dq = J^T (J J^T + lambda^2 I)^-1 (x - J z) + z``, ``z = k_null (q_home - q)``.
3. Limits (:func:`limit_joint_velocity`), always, in this order: a uniform scale to the
   joint velocity limits; a per-joint bound that lets each joint brake to a stop
   before ``q_min + margin`` / ``q_max - margin`` with half its acceleration limit; a
   uniform scale of the change from the previous command to the acceleration limits;
   a final per-joint clip that makes all three bounds hard. Each of these reports
   whether it was active.

The controller tracks its previous *command*, not the measured velocity: the limits
are limits on the command, as on the real robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from operator import gt, lt, mul, sub

import numpy as np

from csa_cli.constants import (
    PANDA_CART_V_MAX,
    PANDA_CART_W_MAX,
    PANDA_DDQ_MAX,
    PANDA_DQ_MAX,
    PANDA_Q_MAX,
    PANDA_Q_MIN,
)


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
    cart_v_max, cart_w_max : float
        m/s and rad/s, clip on the commanded twist (at most the Panda's Cartesian limits).
    q_margin : float
        rad, distance kept from every joint position limit.
    dq_scale : float
        Fraction of the joint velocity limit the command may use.
    ddq_scale : float
        Fraction of the joint acceleration limit the command may use.
    brake_fraction : float
        Fraction of the acceleration limit assumed for braking before a position limit.
    """

    kp_pos: float = 10.0
    kp_rot: float = 10.0
    damping: float = 0.05
    k_null: float = 1.0
    k_f: float = 0.002
    v_normal_max: float = 0.05
    force_filter_hz: float = 30.0
    cart_v_max: float = 0.5 * PANDA_CART_V_MAX
    cart_w_max: float = 0.5 * PANDA_CART_W_MAX
    q_margin: float = 0.01
    dq_scale: float = 0.95
    ddq_scale: float = 0.95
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
        for name in ("dq_scale", "ddq_scale", "brake_fraction"):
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

    @property
    def any(self) -> bool:
        return self.velocity or self.acceleration or self.position or self.torque


_EYE6 = np.eye(6)
#: mu of the null-space projector in :func:`dls_velocity` (see there).
NULL_DAMPING = 1e-3


def rotvec_error(q_cmd, q_meas) -> np.ndarray:
    """Rotation vector (3,) of ``R_cmd R_meas^T`` (world frame), from [x, y, z, w] quats.

    The shorter of the two equivalent rotations; its norm is the angle error in rad.
    """
    return np.array(_rotvec_error(*q_cmd, *q_meas))


def _rotvec_error(x1, y1, z1, w1, x2, y2, z2, w2) -> tuple[float, float, float]:
    # Hamilton product q_cmd * conj(q_meas), in plain floats (per-tick speed)
    x2, y2, z2 = -x2, -y2, -z2
    w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    x = w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2
    y = w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2
    z = w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return 2.0 * x, 2.0 * y, 2.0 * z
    k = 2.0 * math.atan2(s, w) / s
    return k * x, k * y, k * z


def _floats(x) -> list:
    return x.tolist() if isinstance(x, np.ndarray) else list(x)


def _clip3(x: float, y: float, z: float, vmax: float) -> tuple[float, float, float]:
    n = math.sqrt(x * x + y * y + z * z)
    if n > vmax:
        k = vmax / n
        return x * k, y * k, z * k
    return x, y, z


def pose_twist(cfg: ControllerConfig, pos, quat, pos_cmd, quat_cmd, vel_ff=None) -> np.ndarray:
    """Free-space twist (6,) [v; w] tracking a TCP pose, world frame.

    Parameters
    ----------
    pos, pos_cmd : array, shape (3,)
        Measured and commanded TCP position, metres.
    quat, quat_cmd : array, shape (4,)
        Measured and commanded TCP orientation [x, y, z, w].
    vel_ff : array, shape (3,) or (6,), optional
        Feed-forward [v] or [v; w], world frame.
    """
    ff = None if vel_ff is None else _floats(vel_ff)
    return np.array(
        pose_twist_f(cfg, _floats(pos), _floats(quat), _floats(pos_cmd), _floats(quat_cmd), ff)
    )


def pose_twist_f(cfg: ControllerConfig, pos, quat, pos_cmd, quat_cmd, ff=None) -> tuple:
    """:func:`pose_twist` on plain float sequences; returns a 6-tuple (the cell's tick)."""
    kp = cfg.kp_pos
    px, py, pz = pos
    cx, cy, cz = pos_cmd
    vx, vy, vz = kp * (cx - px), kp * (cy - py), kp * (cz - pz)
    ex, ey, ez = _rotvec_error(*quat_cmd, *quat)
    kr = cfg.kp_rot
    wx, wy, wz = kr * ex, kr * ey, kr * ez
    if ff is not None:
        vx, vy, vz = vx + ff[0], vy + ff[1], vz + ff[2]
        if len(ff) == 6:
            wx, wy, wz = wx + ff[3], wy + ff[4], wz + ff[5]
    return (*_clip3(vx, vy, vz, cfg.cart_v_max), *_clip3(wx, wy, wz, cfg.cart_w_max))


def hybrid_twist(
    cfg: ControllerConfig,
    pos,
    quat,
    pos_cmd,
    quat_cmd,
    normal,
    force_set,
    force_meas,
    vel_ff=None,
) -> np.ndarray:
    """Hybrid twist (6,): admittance along ``normal``, position in its tangent plane.

    Parameters as :func:`pose_twist`, and

    normal : array, shape (3,)
        Unit outward surface normal, world frame.
    force_set, force_meas : float
        N, along the normal, positive when the tool presses on the surface.
    """
    ff = None if vel_ff is None else _floats(vel_ff)
    return np.array(
        hybrid_twist_f(
            cfg,
            _floats(pos),
            _floats(quat),
            _floats(pos_cmd),
            _floats(quat_cmd),
            _floats(normal),
            force_set,
            force_meas,
            ff,
        )  # fmt: skip
    )


def hybrid_twist_f(
    cfg: ControllerConfig, pos, quat, pos_cmd, quat_cmd, normal, force_set, force_meas, ff=None
) -> tuple:
    """:func:`hybrid_twist` on plain float sequences; returns a 6-tuple (the cell's tick)."""
    kp = cfg.kp_pos
    px, py, pz = pos
    cx, cy, cz = pos_cmd
    vx, vy, vz = kp * (cx - px), kp * (cy - py), kp * (cz - pz)
    ex, ey, ez = _rotvec_error(*quat_cmd, *quat)
    kr = cfg.kp_rot
    wx, wy, wz = kr * ex, kr * ey, kr * ez
    nx, ny, nz = normal
    # position control only across the normal: drop the error's normal component
    d = vx * nx + vy * ny + vz * nz
    vx, vy, vz = vx - d * nx, vy - d * ny, vz - d * nz
    if ff is not None:
        # the feed-forward keeps its normal component: it is the commanded surface
        # point's own motion (the surface rising or falling under a sliding tool), so
        # the admittance only has to correct the force, not chase the geometry
        vx, vy, vz = vx + ff[0], vy + ff[1], vz + ff[2]
        if len(ff) == 6:
            wx, wy, wz = wx + ff[3], wy + ff[4], wz + ff[5]
    vx, vy, vz = _clip3(vx, vy, vz, cfg.cart_v_max)
    vn = cfg.k_f * (force_set - force_meas)
    vn = min(max(vn, -cfg.v_normal_max), cfg.v_normal_max)
    return (vx - vn * nx, vy - vn * ny, vz - vn * nz, *_clip3(wx, wy, wz, cfg.cart_w_max))


def dls_velocity(
    jac: np.ndarray,
    twist: np.ndarray,
    damping: float,
    null: np.ndarray | None = None,
    null_damping: float = NULL_DAMPING,
) -> np.ndarray:
    """Damped-least-squares joint velocity (7,) for ``twist`` (6,) with Jacobian (6, 7).

    ``null`` (7,), optional: a joint velocity projected into the null space with the
    projector ``I - J^T (J J^T + mu^2 I)^-1 J``, ``mu = null_damping``. Its eigenvalues
    stay in [0, 1] for any ``mu > 0``, so a small ``mu`` is safe at singularities; using
    the task's larger ``damping`` there instead would leak the null-space motion into
    the task and leave a steady-state pose error.
    """
    z = None if null is None else _floats(null)
    return np.array(dls_velocity_f(jac.tolist(), _floats(twist), damping, z, null_damping))


def dls_velocity_f(
    rows, twist, damping: float, null=None, null_damping: float = NULL_DAMPING
) -> tuple:
    """:func:`dls_velocity` on plain floats: ``rows`` are the Jacobian's six rows (the
    first seven entries of each are used), ``twist`` 6 and ``null`` 7 floats; returns
    a 7-tuple.

    The 6 x 6 systems are solved by a Cholesky factorisation unrolled into straight-line
    float code (:func:`_dls_source`): at this size about 3x faster than numpy and
    LAPACK, whose per-call overhead dominates (tests compare it with LAPACK). A system
    that is not positive definite (cannot happen with damping > 0) falls back to
    least squares.
    """
    try:
        if null is None:
            return _dls_kernel(rows, twist, damping * damping)
        return _dls_null_kernel(rows, twist, damping * damping, null, null_damping * null_damping)
    except (ValueError, ZeroDivisionError):  # sqrt of a negative or zero pivot
        return tuple(_dls_lstsq(rows, twist, damping, null, null_damping).tolist())


def _dls_lstsq(rows, twist, damping, null, null_damping) -> np.ndarray:
    jac = np.array([r[:7] for r in rows], dtype=float)
    a = jac @ jac.T
    x = np.linalg.lstsq(a + damping * damping * _EYE6, np.asarray(twist), rcond=None)[0]
    if null is None:
        return jac.T @ x
    z = np.asarray(null, dtype=float)
    xn = np.linalg.lstsq(a + null_damping * null_damping * _EYE6, jac @ z, rcond=None)[0]
    return jac.T @ (x - xn) + z


def _cholesky_solve_lines(shift: str, rhs: list[str], out: str, tag: str, n: int = 6) -> list:
    """Lines solving ``(A + shift I) out = rhs`` for A given as locals ``a{i}{j}``
    (i >= j): ``A + shift I = L L^T`` column by column, then ``L y = rhs`` forward and
    ``L^T out = y`` backward; ``d{tag}{i} = 1 / L_ii``."""
    lines = []
    for i in range(n):
        for j in range(i + 1):
            terms = "".join(f" - l{tag}{i}{k} * l{tag}{j}{k}" for k in range(j))
            if i == j:
                lines.append(f"d{tag}{i} = 1.0 / sqrt(a{i}{i} + {shift}{terms})")
            else:
                lines.append(f"l{tag}{i}{j} = (a{i}{j}{terms}) * d{tag}{j}")
    for i in range(n):
        terms = "".join(f" - l{tag}{i}{k} * y{tag}{k}" for k in range(i))
        lines.append(f"y{tag}{i} = ({rhs[i]}{terms}) * d{tag}{i}")
    for i in reversed(range(n)):
        terms = "".join(f" - l{tag}{k}{i} * {out}{k}" for k in range(i + 1, n))
        lines.append(f"{out}{i} = (y{tag}{i}{terms}) * d{tag}{i}")
    return lines


def _dls_source(null: bool, m: int = 6, n: int = 7) -> str:
    """Source of the unrolled DLS kernel: ``x = (J J^T + lam2 I)^-1 t``, with ``null``
    also ``w = (J J^T + mu2 I)^-1 J z``; returns ``J^T (x - w) + z`` (or ``J^T x``)."""
    args = "rows, t, lam2, z, mu2" if null else "rows, t, lam2"
    body = [", ".join(f"j{i}_{k}" for k in range(n)) + f" = rows[{i}][:{n}]" for i in range(m)]
    body.append(", ".join(f"t{i}" for i in range(m)) + " = t")
    for i in range(m):  # A = J J^T, lower triangle
        for j in range(i + 1):
            body.append(f"a{i}{j} = " + " + ".join(f"j{i}_{k} * j{j}_{k}" for k in range(n)))
    body += _cholesky_solve_lines("lam2", [f"t{i}" for i in range(m)], "x", "p", m)
    if null:
        body.append(", ".join(f"z{k}" for k in range(n)) + " = z")
        for i in range(m):  # c = J z
            body.append(f"c{i} = " + " + ".join(f"j{i}_{k} * z{k}" for k in range(n)))
        body += _cholesky_solve_lines("mu2", [f"c{i}" for i in range(m)], "w", "q", m)
        body += [f"x{i} = x{i} - w{i}" for i in range(m)]
    out = []
    for k in range(n):  # J^T x (+ z)
        e = " + ".join(f"j{i}_{k} * x{i}" for i in range(m))
        out.append(f"{e} + z{k}" if null else e)
    body.append("return (" + ", ".join(out) + ")")
    return f"def kernel({args}):\n" + "".join(f"    {line}\n" for line in body)


def _compile_kernel(source: str):
    namespace = {"sqrt": math.sqrt}
    exec(compile(source, "<csa_cli.sim.controller DLS kernel>", "exec"), namespace)  # noqa: S102
    return namespace["kernel"]


_dls_kernel = _compile_kernel(_dls_source(null=False))
_dls_null_kernel = _compile_kernel(_dls_source(null=True))


class JointLimiter:
    """Shapes desired joint velocities (7,) so no Panda limit can be crossed.

    Parameters
    ----------
    cfg : ControllerConfig
        Margins and fractions of the limits.
    dt : float
        Control period, s.

    Notes
    -----
    Per call, in order: (1) a uniform scale to ``dq_scale * PANDA_DQ_MAX`` (keeps the
    Cartesian direction); (2) per joint, ``|dq| <= min(sqrt(2 a d), d / dt)`` toward
    each position limit, d the distance to ``q_min + q_margin`` or ``q_max - q_margin``
    and ``a = brake_fraction * PANDA_DDQ_MAX``; (3) a uniform scale of the change from
    the previous command to ``ddq_scale * PANDA_DDQ_MAX * dt`` (keeps its direction);
    (4) a per-joint clip that makes the three bounds hard. Following the bound of (2)
    while running into it needs at most ``2 a dt`` of deceleration per tick (also
    where its two branches meet), so with ``brake_fraction <= 0.5`` (2) and (3) never
    conflict; should they (a measured state off the prediction), position wins.

    Plain floats over the seven joints: at this size several times faster than numpy,
    and this runs every tick.
    """

    def __init__(self, cfg: ControllerConfig, dt: float):
        self.dt = float(dt)
        self._vmax = (cfg.dq_scale * PANDA_DQ_MAX).tolist()
        self._inv_vmax = (1.0 / (cfg.dq_scale * PANDA_DQ_MAX)).tolist()
        self._step = (cfg.ddq_scale * PANDA_DDQ_MAX * dt).tolist()
        self._inv_step = (1.0 / (cfg.ddq_scale * PANDA_DDQ_MAX * dt)).tolist()
        self._q_hi = (PANDA_Q_MAX - cfg.q_margin).tolist()
        self._q_lo = (PANDA_Q_MIN + cfg.q_margin).tolist()
        a2 = 2.0 * cfg.brake_fraction * PANDA_DDQ_MAX
        self._a2 = a2.tolist()
        # beyond this distance from a limit the bound of step (2) exceeds the velocity limit
        vmax = cfg.dq_scale * PANDA_DQ_MAX
        far = np.maximum(vmax**2 / a2, vmax * dt)
        self._far = far.tolist()
        self._near_hi = (PANDA_Q_MAX - cfg.q_margin - far).tolist()
        self._near_lo = (PANDA_Q_MIN + cfg.q_margin + far).tolist()

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position-limit velocity bounds (lo, hi), each (7,) rad/s, at ``q``."""
        lo, hi = self._bounds(q.tolist())
        return np.array(lo), np.array(hi)

    def _bounds(self, qs: list) -> tuple[list, list]:
        if not (any(map(gt, qs, self._near_hi)) or any(map(lt, qs, self._near_lo))):
            return _NO_BOUND_LO, _NO_BOUND_HI  # every joint far from its limits
        dt, inf = self.dt, math.inf
        lo, hi = [-inf] * 7, [inf] * 7
        for i in range(7):
            d = self._q_hi[i] - qs[i]
            if d < self._far[i]:
                d = max(d, 0.0)
                hi[i] = min(math.sqrt(self._a2[i] * d), d / dt)
            d = qs[i] - self._q_lo[i]
            if d < self._far[i]:
                d = max(d, 0.0)
                lo[i] = -min(math.sqrt(self._a2[i] * d), d / dt)
        return lo, hi

    def __call__(
        self, dq_des: np.ndarray, q: np.ndarray, dq_prev: np.ndarray
    ) -> tuple[np.ndarray, LimitFlags]:
        """Limited command (7,) rad/s and the flags of the limits that shaped it.

        Parameters
        ----------
        dq_des : array, shape (7,)
            Desired joint velocity, rad/s.
        q : array, shape (7,)
            Measured joint position, rad.
        dq_prev : array, shape (7,)
            Previous tick's command, rad/s.
        """
        dq, flags = self.limit(dq_des.tolist(), q.tolist(), dq_prev.tolist())
        return np.array(dq), flags

    def limit(self, dq: list, q, prev) -> tuple[list, LimitFlags]:
        """:meth:`__call__` on plain floats: ``dq`` (a list of 7, changed in place and
        returned), ``q`` and ``prev`` sequences of 7."""
        # 1. velocity
        ratio = max(map(abs, map(mul, dq, self._inv_vmax)))
        vel_active = ratio > 1.0
        if vel_active:
            dq = [v / ratio for v in dq]
        # 2. position
        v_lo, v_hi = self._bounds(q)
        pos_active = False
        if v_hi is not _NO_BOUND_HI:
            for i in range(7):
                if dq[i] > v_hi[i]:
                    dq[i], pos_active = v_hi[i], True
                elif dq[i] < v_lo[i]:
                    dq[i], pos_active = v_lo[i], True
        # 3. acceleration
        delta = list(map(sub, dq, prev))
        ratio = max(map(abs, map(mul, delta, self._inv_step)))
        acc_active = ratio > 1.0
        if acc_active:
            dq = [w + d / ratio for w, d in zip(prev, delta, strict=True)]
        if not (vel_active or pos_active or acc_active):
            return dq, _NO_LIMITS  # untouched: inside every bound already
        # 4. hard per-joint box (changes only rounding, or position over acceleration)
        for i in range(7):
            step, vmax = self._step[i], self._vmax[i]
            hi = min(prev[i] + step, vmax, v_hi[i])
            lo = max(prev[i] - step, -vmax, v_lo[i])
            if lo > hi:  # braking would need more than the acceleration limit
                v = v_hi[i] if v_hi[i] < lo else v_lo[i]
            else:
                v = min(max(dq[i], lo), hi)
            if v != dq[i]:
                pos_active = pos_active or v == v_hi[i] or v == v_lo[i]
                acc_active = True
                dq[i] = v
        return dq, LimitFlags(vel_active, acc_active, pos_active)


_NO_BOUND_LO = [-math.inf] * 7
_NO_BOUND_HI = [math.inf] * 7
_NO_LIMITS = LimitFlags()


def limit_joint_velocity(
    cfg: ControllerConfig, dq_des: np.ndarray, q: np.ndarray, dq_prev: np.ndarray, dt: float
) -> tuple[np.ndarray, LimitFlags]:
    """One-off :class:`JointLimiter` call (the cell keeps one limiter instead)."""
    return JointLimiter(cfg, dt)(dq_des, q, dq_prev)


def ik_iterate(
    fk,
    jac_fn,
    pos_cmd,
    quat_cmd,
    q0,
    cfg: ControllerConfig,
    tol_pos=1e-4,
    tol_rot=1e-3,
    max_iter=500,
    quat_from_rot=None,
):
    """Kinematic IK by damped least squares, joint limits respected; no dynamics.

    Parameters
    ----------
    fk : callable q -> (pos (3,), quat (4,))
    jac_fn : callable q -> (6, 7)
    pos_cmd, quat_cmd : arrays (3,), (4,)
    q0 : array, shape (7,)
        Start configuration.

    Returns
    -------
    q : array, shape (7,)
    converged : bool
    err : tuple (position error m, angle error rad)
    """
    lo = PANDA_Q_MIN + 2.0 * cfg.q_margin
    hi = PANDA_Q_MAX - 2.0 * cfg.q_margin
    q = np.clip(np.asarray(q0, dtype=float), lo, hi)
    ep = er = np.inf
    for _ in range(max_iter):
        pos, quat = fk(q)
        e = np.concatenate((pos_cmd - pos, rotvec_error(quat_cmd, quat)))
        ep, er = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
        if ep < tol_pos and er < tol_rot:
            return q, True, (ep, er)
        # step-size limit keeps the linearisation valid far from the target
        e = np.array((*_clip3(*e[:3].tolist(), 0.05), *_clip3(*e[3:].tolist(), 0.2)))
        jac = jac_fn(q)
        dq = dls_velocity(jac, e, 0.02, 0.05 * (cfg.q_home - q))
        q = np.clip(q + dq, lo, hi)
    return q, False, (ep, er)
