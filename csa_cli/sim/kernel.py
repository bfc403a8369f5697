"""The cell's per-tick controller and read-out, compiled (numba).

:func:`state` turns pybullet's joint states into the measured state (TCP pose and
twist by forward kinematics, the F/T wrench, the force filter); :func:`command` goes
from the measured state and the executor's command to the joint velocities sent to the
motors, in one call: the checks of the targets (finite, unit
quaternion and normal, inside the reach sphere), the twist of
:func:`csa_cli.sim.controller.pose_twist` / :func:`~csa_cli.sim.controller.hybrid_twist`,
the TCP Jacobian from the Panda's kinematic chain (:mod:`csa_cli.sim.panda`), the damped
least squares with the null-space pull of
:func:`~csa_cli.sim.controller.dls_velocity` and the limits of
:class:`~csa_cli.sim.controller.JointLimiter`, each written as the same arithmetic in
the same order as those reference functions.

Why compiled: interpreted, this is about 25 us of float arithmetic per 1 ms tick (the
6 x 6 Cholesky factorisations alone 7 us) plus ``calculateJacobian`` (4-5 us); numba
turns it into about 1 us of machine code and a call of about 1 us. The source is plain
Python (``math`` and small numpy arrays, helpers marked ``register_jitable``), so
``command.py_func`` runs the very same source interpreted: the tests compare the two
bit for bit, and the reference functions in :mod:`csa_cli.sim.controller` with
pybullet's Jacobian to 1e-12 rad/s (the Jacobian's sums are ordered differently). Without numba (not
installed, or ``NUMBA_DISABLE_JIT=1``) the interpreted source runs, slowly.

Determinism: compiled without ``fastmath`` (no reassociation, no fused multiply-add),
so every operation rounds as in IEEE double arithmetic, as CPython does; the compiled
code is cached beside this file (``__pycache__``, or numba's user cache when that is
not writable) and built once per machine (a few seconds).

Arguments are plain floats, tuples of floats (pybullet's return values, as the cell
keeps them) and float64 arrays; :class:`csa_cli.sim.cell.Cell` builds the parameter
vector ``params`` (:data:`PARAMS`), the limiter table ``limits`` (:data:`LIMIT_ROWS`)
and the kinematic ``chain`` (:func:`chain_table`) once.
"""

from __future__ import annotations

import math

import numpy as np

# numba is a dependency; the interpreted source is the fallback (and the reference).
# entry: the compiled function called without numba's type dispatch
from csa_cli.accel import entry, njit, register_jitable
from csa_cli.sim import controller as _controller

#: Names of ``params`` entries, in order.
PARAMS = (
    "kp_pos", "kp_rot", "cart_v_max", "cart_w_max", "k_f", "v_normal_max",
    "lam2", "mu2", "k_null", "dt", "reach", "shoulder_x", "shoulder_y", "shoulder_z",
)  # fmt: skip
(KP_POS, KP_ROT, CART_V, CART_W, K_F, VN_MAX, LAM2, MU2, K_NULL, DT, REACH, SX, SY, SZ) = range(
    len(PARAMS)
)
#: Rows of the ``limits`` table (7 columns, one per joint), in order.
LIMIT_ROWS = (
    "vmax", "inv_vmax", "step", "inv_step", "q_hi", "q_lo", "a2", "far", "near_hi",
    "near_lo", "null_home",
)  # fmt: skip
(VMAX, INV_VMAX, STEP, INV_STEP, Q_HI, Q_LO, A2, FAR, NEAR_HI, NEAR_LO, NULL_HOME) = range(
    len(LIMIT_ROWS)
)

#: Status codes of :func:`command` (0: the command was computed).
OK, BAD_POS, BAD_QUAT, BAD_NORMAL, UNREACHABLE, NOT_PD = range(6)
#: Bits of :func:`command`'s limit flags.
VELOCITY_BIT, ACCELERATION_BIT, POSITION_BIT = 1, 2, 4

_ZERO7 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def chain_table(chain, tcp_rot, tcp_pos) -> np.ndarray:
    """The kinematic chain as a (9, 12) array: rows 0-7 the joint origins of
    ``panda_joint1..8`` (rotation row-major, then position; :func:`panda._arm_chain`),
    row 8 the TCP in the flange frame."""
    rows = [np.r_[r.reshape(-1), p] for r, p in chain]
    rows.append(np.r_[np.asarray(tcp_rot, dtype=float).reshape(-1), tcp_pos])
    return np.ascontiguousarray(rows, dtype=np.float64)


# the reference's own helpers, compiled where the kernel calls them
_clip3 = register_jitable(_controller._clip3)
_rotvec_error = register_jitable(_controller._rotvec_error)


@register_jitable
def _joint_origin(r, t, pos, c):
    """One step down the chain: ``pos += R jp`` and ``t = R jr`` for the frame ``R``
    (``r``, 3 x 3) reached so far and a row ``c`` of :func:`chain_table` (the joint's
    origin: rotation row-major, then position)."""
    for a in range(3):
        pos[a] = pos[a] + (r[a, 0] * c[9] + r[a, 1] * c[10] + r[a, 2] * c[11])
    for a in range(3):
        for b in range(3):
            t[a, b] = r[a, 0] * c[b] + r[a, 1] * c[3 + b] + r[a, 2] * c[6 + b]


@register_jitable
def _turn(r, t, qi):
    """``R = t Rz(qi)``: a revolute joint's rotation about its z axis."""
    cq = math.cos(qi)
    sq = math.sin(qi)
    for a in range(3):
        r[a, 0] = t[a, 0] * cq + t[a, 1] * sq
        r[a, 1] = t[a, 1] * cq - t[a, 0] * sq
        r[a, 2] = t[a, 2]


@register_jitable
def kinematics_into(q, chain, jac, rot):
    """Forward kinematics and Jacobian of the TCP at ``q`` (7 floats): fills ``jac``
    (6, 7; rows [v; w], world frame; column i = [z_i x (p_tcp - o_i); z_i] for joint
    i's axis z_i and origin o_i) and ``rot`` (3, 3; columns the TCP axes, world frame);
    returns the TCP position (3 floats, m). The same chain as :func:`panda.fk` and
    :func:`panda.jacobian`."""
    r = np.eye(3)
    t = np.empty((3, 3))
    pos = np.zeros(3)
    axes = np.empty((7, 3))
    origins = np.empty((7, 3))
    for i in range(7):
        _joint_origin(r, t, pos, chain[i])
        for a in range(3):
            axes[i, a] = t[a, 2]
            origins[i, a] = pos[a]
        _turn(r, t, q[i])
    _joint_origin(r, t, pos, chain[7])  # the fixed flange joint: no axis, no rotation
    r[:, :] = t
    _joint_origin(r, rot, pos, chain[8])  # the TCP: R_flange R_tcp, and its position
    for i in range(7):
        zx, zy, zz = axes[i, 0], axes[i, 1], axes[i, 2]
        dx, dy, dz = pos[0] - origins[i, 0], pos[1] - origins[i, 1], pos[2] - origins[i, 2]
        jac[0, i] = zy * dz - zz * dy
        jac[1, i] = zz * dx - zx * dz
        jac[2, i] = zx * dy - zy * dx
        jac[3, i] = zx
        jac[4, i] = zy
        jac[5, i] = zz
    return pos[0], pos[1], pos[2]


@register_jitable
def jacobian_into(q, chain, jac):
    """The TCP Jacobian (6, 7) at ``q`` into ``jac`` (see :func:`kinematics_into`)."""
    kinematics_into(q, chain, jac, np.empty((3, 3)))


@register_jitable
def quat_from_rot(r):
    """Unit quaternion [x, y, z, w] of a rotation matrix (3, 3), w >= 0, as
    :func:`csa_cli.core.frames.quat_from_matrix` computes it (Shepperd's method)."""
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        x, y, z, w = (
            (r[2, 1] - r[1, 2]) / s,
            (r[0, 2] - r[2, 0]) / s,
            (r[1, 0] - r[0, 1]) / s,
            s / 4,
        )
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        x, y, z, w = (
            s / 4,
            (r[0, 1] + r[1, 0]) / s,
            (r[0, 2] + r[2, 0]) / s,
            (r[2, 1] - r[1, 2]) / s,
        )
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        x, y, z, w = (
            (r[0, 1] + r[1, 0]) / s,
            s / 4,
            (r[1, 2] + r[2, 1]) / s,
            (r[0, 2] - r[2, 0]) / s,
        )
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        x, y, z, w = (
            (r[0, 2] + r[2, 0]) / s,
            (r[1, 2] + r[2, 1]) / s,
            s / 4,
            (r[1, 0] - r[0, 1]) / s,
        )
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    return x, y, z, w


def link_poses(q, chain):
    """World poses of panda_link1..8 and the TCP at ``q`` (7 floats), shape (9, 7)
    [x y z qx qy qz qw] (w >= 0): the link frames of the URDF, by the chain of
    :func:`kinematics_into` (for the logs' 3-D views, instead of pybullet's
    ``getLinkStates``, which costs ~12 us and gives single-precision poses)."""
    out = np.empty((9, 7))
    r = np.eye(3)
    t = np.empty((3, 3))
    pos = np.zeros(3)
    for i in range(9):
        _joint_origin(r, t, pos, chain[i])
        if i < 7:  # a revolute joint
            _turn(r, t, q[i])
        else:  # the fixed flange joint, then the TCP in the flange frame
            r[:, :] = t
        x, y, z, w = quat_from_rot(r)
        out[i, 0], out[i, 1], out[i, 2] = pos[0], pos[1], pos[2]
        out[i, 3], out[i, 4], out[i, 5], out[i, 6] = x, y, z, w
    return out


@register_jitable
def _cholesky_solve(a, shift, rhs, out, fac):
    """Solve ``(A + shift I) out = rhs`` (6 x 6, A lower triangle in ``a``) by Cholesky,
    in the order of controller._cholesky_solve_lines; ``fac`` (6, 7) holds L (lower)
    and 1 / L_ii (column 6). Returns False if ``A + shift I`` is not positive definite."""
    for i in range(6):
        for j in range(i + 1):
            if i == j:
                s = a[i, i] + shift
                for k in range(j):
                    s = s - fac[i, k] * fac[j, k]
                if not s > 0.0:
                    return False
                fac[i, 6] = 1.0 / math.sqrt(s)
            else:
                s = a[i, j]
                for k in range(j):
                    s = s - fac[i, k] * fac[j, k]
                fac[i, j] = s * fac[j, 6]
    y = np.empty(6)
    for i in range(6):
        s = rhs[i]
        for k in range(i):
            s = s - fac[i, k] * y[k]
        y[i] = s * fac[i, 6]
    for i in range(5, -1, -1):
        s = y[i]
        for k in range(i + 1, 6):
            s = s - fac[k, i] * out[k]
        out[i] = s * fac[i, 6]
    return True


@register_jitable
def _limit(dq, q, prev, lim, dt):
    """controller.JointLimiter.limit on ``dq`` (array of 7, changed in place); returns
    its flag bits."""
    ratio = 0.0
    for i in range(7):
        v = abs(dq[i] * lim[INV_VMAX, i])
        if v > ratio or i == 0:
            ratio = v
    vel = ratio > 1.0
    if vel:
        for i in range(7):
            dq[i] = dq[i] / ratio
    near = False
    for i in range(7):
        if q[i] > lim[NEAR_HI, i] or q[i] < lim[NEAR_LO, i]:
            near = True
    lo = np.full(7, -math.inf)
    hi = np.full(7, math.inf)
    pos = False
    if near:
        for i in range(7):
            d = lim[Q_HI, i] - q[i]
            if d < lim[FAR, i]:
                d = max(d, 0.0)
                hi[i] = min(math.sqrt(lim[A2, i] * d), d / dt)
            d = q[i] - lim[Q_LO, i]
            if d < lim[FAR, i]:
                d = max(d, 0.0)
                lo[i] = -min(math.sqrt(lim[A2, i] * d), d / dt)
        for i in range(7):
            if dq[i] > hi[i]:
                dq[i] = hi[i]
                pos = True
            elif dq[i] < lo[i]:
                dq[i] = lo[i]
                pos = True
    delta = np.empty(7)
    ratio = 0.0
    for i in range(7):
        delta[i] = dq[i] - prev[i]
        v = abs(delta[i] * lim[INV_STEP, i])
        if v > ratio or i == 0:
            ratio = v
    acc = ratio > 1.0
    if acc:
        for i in range(7):
            dq[i] = prev[i] + delta[i] / ratio
    if not (vel or pos or acc):
        return 0
    for i in range(7):  # the hard per-joint box
        step, vmax = lim[STEP, i], lim[VMAX, i]
        h = min(prev[i] + step, vmax, hi[i])
        low = max(prev[i] - step, -vmax, lo[i])
        if low > h:  # braking would need more than the acceleration limit
            v = hi[i] if hi[i] < low else lo[i]
        else:
            v = min(max(dq[i], low), h)
        if v != dq[i]:
            pos = pos or v == hi[i] or v == lo[i]
            acc = True
            dq[i] = v
    return (
        (VELOCITY_BIT if vel else 0)
        | (ACCELERATION_BIT if acc else 0)
        | (POSITION_BIT if pos else 0)
    )


@register_jitable
def _fail(status):
    return status, _ZERO7, 0, 0.0, 0.0, 0.0


def command(hybrid, cp, cq, cn, f_set, ff, n_ff, q, mp, mq, f_filt, prev, params, lim, chain):
    """One tick of the cell's controller.

    Parameters
    ----------
    hybrid : bool
        Surface contact (admittance along ``cn``) or free space.
    cp, cq, cn : array, shapes (3,), (4,), (3,)
        Commanded TCP position (m), orientation [x, y, z, w] (normalised here) and, if
        ``hybrid``, outward surface normal (normalised here); world frame.
    f_set : float
        N, normal-force set-point (hybrid).
    ff : array, shape (6,)
        Feed-forward twist; its first ``n_ff`` (0, 3 or 6) entries are used.
    q, mp, mq, f_filt, prev : tuples of 7, 3, 4, 3, 7 floats
        Measured joint angles, TCP position and orientation, filtered contact force
        (world), previous joint-velocity command.
    params, lim, chain : arrays
        See :data:`PARAMS`, :data:`LIMIT_ROWS`, :func:`chain_table`.

    Returns
    -------
    status : int
        :data:`OK`, or what was wrong (then nothing else is meaningful).
    dq : tuple of 7 floats
        Joint velocity command, rad/s, after the limits.
    flags : int
        Bits of the limits that shaped it.
    pos_error, rot_error : float
        m (hybrid: tangent-plane part) and rad between command and measurement.
    force : float
        N, filtered contact force along the normal (NaN in free space).
    """
    # -- the targets: finite, unit, within reach (Cell._check_target)
    cx, cy, cz = cp[0], cp[1], cp[2]
    if not (math.isfinite(cx) and math.isfinite(cy) and math.isfinite(cz)):
        return _fail(BAD_POS)
    qx, qy, qz, qw = cq[0], cq[1], cq[2], cq[3]
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if not (1e-9 < norm < math.inf):
        return _fail(BAD_QUAT)
    qx, qy, qz, qw = qx / norm, qy / norm, qz / norm, qw / norm
    dx, dy, dz = cx - params[SX], cy - params[SY], cz - params[SZ]
    if math.sqrt(dx * dx + dy * dy + dz * dz) > params[REACH]:
        return _fail(UNREACHABLE)
    nx = ny = nz = 0.0
    if hybrid:
        nx, ny, nz = cn[0], cn[1], cn[2]
        norm = math.sqrt(nx * nx + ny * ny + nz * nz)
        if not (1e-9 < norm < math.inf):
            return _fail(BAD_NORMAL)
        nx, ny, nz = nx / norm, ny / norm, nz / norm
    # -- the twist (controller.pose_twist_f / hybrid_twist_f)
    px, py, pz = mp[0], mp[1], mp[2]
    kp = params[KP_POS]
    vx, vy, vz = kp * (cx - px), kp * (cy - py), kp * (cz - pz)
    ex, ey, ez = _rotvec_error(qx, qy, qz, qw, mq[0], mq[1], mq[2], mq[3])
    kr = params[KP_ROT]
    wx, wy, wz = kr * ex, kr * ey, kr * ez
    force = math.nan
    if hybrid:
        d = vx * nx + vy * ny + vz * nz
        vx, vy, vz = vx - d * nx, vy - d * ny, vz - d * nz
    if n_ff > 0:
        vx, vy, vz = vx + ff[0], vy + ff[1], vz + ff[2]
        if n_ff == 6:
            wx, wy, wz = wx + ff[3], wy + ff[4], wz + ff[5]
    twist = np.empty(6)
    if hybrid:
        vx, vy, vz = _clip3(vx, vy, vz, params[CART_V])
        force = f_filt[0] * nx + f_filt[1] * ny + f_filt[2] * nz
        vn = params[K_F] * (f_set - force)
        vn = min(max(vn, -params[VN_MAX]), params[VN_MAX])
        twist[0], twist[1], twist[2] = vx - vn * nx, vy - vn * ny, vz - vn * nz
    else:
        twist[0], twist[1], twist[2] = _clip3(vx, vy, vz, params[CART_V])
    twist[3], twist[4], twist[5] = _clip3(wx, wy, wz, params[CART_W])
    # -- joint velocities: DLS with the null-space pull (controller.dls_velocity_f)
    jac = np.empty((6, 7))
    jacobian_into(q, chain, jac)
    a = np.empty((6, 6))
    for i in range(6):  # J J^T, lower triangle
        for j in range(i + 1):
            s = jac[i, 0] * jac[j, 0]
            for k in range(1, 7):
                s = s + jac[i, k] * jac[j, k]
            a[i, j] = s
    fac = np.empty((6, 7))
    x = np.empty(6)
    if not _cholesky_solve(a, params[LAM2], twist, x, fac):
        return _fail(NOT_PD)
    kn = params[K_NULL]
    z = np.zeros(7)
    if kn > 0.0:
        for k in range(7):
            z[k] = lim[NULL_HOME, k] - kn * q[k]
        c = np.empty(6)
        for i in range(6):
            s = jac[i, 0] * z[0]
            for k in range(1, 7):
                s = s + jac[i, k] * z[k]
            c[i] = s
        w = np.empty(6)
        if not _cholesky_solve(a, params[MU2], c, w, fac):
            return _fail(NOT_PD)
        for i in range(6):
            x[i] = x[i] - w[i]
    dq = np.empty(7)
    for k in range(7):
        s = jac[0, k] * x[0]
        for i in range(1, 6):
            s = s + jac[i, k] * x[i]
        dq[k] = s + z[k] if kn > 0.0 else s
    # -- limits (controller.JointLimiter.limit)
    bits = _limit(dq, q, prev, lim, params[DT])
    # -- what was sent and why
    ex, ey, ez = cx - px, cy - py, cz - pz
    if hybrid:
        d = ex * nx + ey * ny + ez * nz
        ex, ey, ez = ex - d * nx, ey - d * ny, ez - d * nz
    pos_error = math.sqrt(ex * ex + ey * ey + ez * ez)
    dot = abs(qx * mq[0] + qy * mq[1] + qz * mq[2] + qw * mq[3])
    rot_error = 2.0 * math.acos(min(dot, 1.0))
    out = (dq[0], dq[1], dq[2], dq[3], dq[4], dq[5], dq[6])
    return OK, out, bits, pos_error, rot_error, force


#: Names of ``consts`` entries of :func:`state`, in order (the rotation from the
#: sensor's frame to the TCP frame, row-major; the tool's centre of mass and the TCP in
#: the TCP frame, from the flange origin; the tool's weight along z, the force filter's
#: alpha, the torque-saturation levels; the point the sensor's torque is about, in the
#: TCP frame from the flange origin).
SENSOR_CONSTS = (
    *(f"sensor_to_tcp{i}" for i in range(9)), "com_x", "com_y", "com_z", "ofs_x", "ofs_y",
    "ofs_z", "weight_z", "alpha", *(f"tau_sat{i}" for i in range(7)), "react_x",
    "react_y", "react_z",
)  # fmt: skip
_ALPHA = 16
_TAU_SAT = 17
_REACT = 24


def state(q, dq, react, taus, f_filt, first, consts, chain):
    """The measured state of one tick from pybullet's joint states: the TCP pose and
    twist (forward kinematics of the measured joints, as the Panda's own ``O_T_EE``),
    the F/T read-out (external wrench on the tool, filtered force) and the torque check.

    Parameters
    ----------
    q, dq, taus : tuples of 7 floats
        Arm joint angles (rad), velocities (rad/s), motor torques (N m).
    react : tuple of 6 floats
        Reaction wrench of link 7 on the flange subtree (pybullet's joint sensor) in the
        flange link's centre-of-mass frame, about its centre of mass (``react_*``;
        pybullet's frame of a link).
    f_filt : tuple of 3 floats
        The force filter's previous output.
    first : bool
        No step since the reset: the reaction pybullet holds is the old run's (the
        wrench reads zero, the filter restarts).
    consts : array
        See :data:`SENSOR_CONSTS`.
    chain : array
        See :func:`chain_table`.

    Returns
    -------
    tcp_pos, tcp_quat, tcp_vel : tuples of 3, 4, 6 floats
        TCP position (m), orientation [x, y, z, w] (w >= 0), twist [v; w] (J dq).
    wrench : tuple of 6 floats
        External wrench on the tool [F (N); torque about the TCP (N m)], world axes,
        weight compensated (statics: reaction + weight + external = 0).
    f_filt : tuple of 3 floats
        The low-passed force (the wrench's force when ``alpha`` is 1 or on ``first``).
    saturated : bool
        A motor torque reached its saturation level.
    """
    jac = np.empty((6, 7))
    m3 = np.empty((3, 3))
    px, py, pz = kinematics_into(q, chain, jac, m3)
    qx, qy, qz, qw = quat_from_rot(m3)
    v = np.empty(6)
    for i in range(6):
        s = jac[i, 0] * dq[0]
        for k in range(1, 7):
            s = s + jac[i, k] * dq[k]
        v[i] = s
    vel = (v[0], v[1], v[2], v[3], v[4], v[5])
    saturated = False
    for i in range(7):
        if abs(taus[i]) >= consts[_TAU_SAT + i]:
            saturated = True
    if first:
        zero = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        return (px, py, pz), (qx, qy, qz, qw), vel, zero, (0.0, 0.0, 0.0), saturated
    m = (m3[0, 0], m3[0, 1], m3[0, 2], m3[1, 0], m3[1, 1], m3[1, 2], m3[2, 0], m3[2, 1], m3[2, 2])
    t = consts
    fx, fy, fz, mx, my, mz = react[0], react[1], react[2], react[3], react[4], react[5]
    # the reaction's frame (the flange link's centre-of-mass frame, where pybullet
    # reports it) -> TCP frame: sensor_to_tcp = R_tcp^T R_com (cell._k_sensor)
    ax = t[0] * fx + t[1] * fy + t[2] * fz
    ay = t[3] * fx + t[4] * fy + t[5] * fz
    az = t[6] * fx + t[7] * fy + t[8] * fz
    rx, ry, rz = t[_REACT], t[_REACT + 1], t[_REACT + 2]
    # the torque about the flange origin: about the sensor's point, plus r x F
    bx = t[0] * mx + t[1] * my + t[2] * mz + (ry * az - rz * ay)
    by = t[3] * mx + t[4] * my + t[5] * mz + (rz * ax - rx * az)
    bz = t[6] * mx + t[7] * my + t[8] * mz + (rx * ay - ry * ax)
    wz = t[15]  # weight = (0, 0, wz)
    f0 = -(m[0] * ax + m[1] * ay + m[2] * az)
    f1 = -(m[3] * ax + m[4] * ay + m[5] * az)
    f2 = -(m[6] * ax + m[7] * ay + m[8] * az) - wz
    cx, cy, cz = t[9], t[10], t[11]  # flange->COM, TCP frame
    ox, oy, oz = t[12], t[13], t[14]  # flange->TCP, TCP frame
    c0 = m[0] * cx + m[1] * cy + m[2] * cz
    c1 = m[3] * cx + m[4] * cy + m[5] * cz
    o0 = m[0] * ox + m[1] * oy + m[2] * oz
    o1 = m[3] * ox + m[4] * oy + m[5] * oz
    o2 = m[6] * ox + m[7] * oy + m[8] * oz
    # torque about the flange origin minus COM x weight, then moved to the TCP
    t0 = -(m[0] * bx + m[1] * by + m[2] * bz) - c1 * wz - (o1 * f2 - o2 * f1)
    t1 = -(m[3] * bx + m[4] * by + m[5] * bz) + c0 * wz - (o2 * f0 - o0 * f2)
    t2 = -(m[6] * bx + m[7] * by + m[8] * bz) - (o0 * f1 - o1 * f0)
    a = consts[_ALPHA]
    if a < 1.0:
        gx, gy, gz = f_filt[0], f_filt[1], f_filt[2]
        filt = (gx + a * (f0 - gx), gy + a * (f1 - gy), gz + a * (f2 - gz))
    else:
        filt = (f0, f1, f2)
    wrench = (f0, f1, f2, t0, t1, t2)
    return (px, py, pz), (qx, qy, qz, qw), vel, wrench, filt, saturated


if njit is not None:
    command = njit(cache=True, nogil=True, error_model="numpy")(command)
    state = njit(cache=True, nogil=True, error_model="numpy")(state)
    link_poses = njit(cache=True, nogil=True, error_model="numpy")(link_poses)


__all__ = [
    "LIMIT_ROWS", "PARAMS", "SENSOR_CONSTS", "chain_table", "command", "entry",
    "jacobian_into", "kinematics_into", "link_poses", "quat_from_rot", "state",
]  # fmt: skip
