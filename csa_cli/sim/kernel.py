"""The cell's controller, each equation written once, compiled (numba).

One tick of the paper's robot (Sec. V-A), in the order :func:`command` runs it:

1. The target's checks (finite position, unit quaternion and normal, inside the reach
   sphere) and a Cartesian twist at the TCP, world frame, rows [v (m/s); w (rad/s)]
   (:func:`twist_into`):

   * free space: ``v = v_ff + kp_pos (p_cmd - p)``, ``w = w_ff + kp_rot rotvec(R_cmd R^T)``
     (:func:`rotvec_error`);
   * on a surface: the tangent-plane part of the position term, ``(I - n n^T)(...)``,
     plus the feed-forward (its normal component kept: the commanded surface point's
     own motion), plus an admittance velocity along the unit outward normal n,
     ``v_n = -clip(k_f (f_set - f_meas), +-v_n_max) n`` (moving *into* the surface while
     the measured force is below the set-point); the orientation is tracked as in free
     space. ``f_meas`` is the filtered contact force along n, positive when pressing.

   Each of v and w is clipped to its Cartesian limit (:func:`clip3`; on a surface, v
   before the admittance term is added).
2. Joint velocity by damped least squares with a null-space pull toward the home posture
   (:func:`dls_into`): ``dq = J^T (J J^T + lambda^2 I)^-1 x + P z``, ``z = k_null (q_home -
   q)``, with the projector ``P z = z - J^T (J J^T + mu^2 I)^-1 J z``. Its eigenvalues stay
   in [0, 1] for any ``mu > 0``, so a small ``mu`` (``NULL_DAMPING``) is safe at
   singularities; the task's larger ``lambda`` there would leak the null-space motion
   into the task and leave a steady-state pose error. The 6 x 6 systems are solved by
   Cholesky factorisation (:func:`cholesky_solve`); with ``lambda, mu > 0`` they are
   positive definite.
3. Limits (:func:`limit_into`), always, in this order, in the spirit of libfranka's
   ``limitRate`` for joint velocities. The command's state is the previous command
   ``v`` and its change ``c`` from the one before (rad/s per tick: acceleration dt).

   a. Velocity: a uniform scale to the joint velocity limits (keeps the Cartesian
      direction).
   b. Position: per joint ``|dq| <= min(sqrt(2 a d), d / dt)`` toward each position
      limit, d the distance to ``q_min + q_margin + d_jerk`` or ``q_max - q_margin -
      d_jerk`` and ``a`` the braking acceleration; ``d_jerk`` is the distance a joint
      braking at ``a`` needs to bring its deceleration to zero at the jerk bound.
   c. Acceleration: a uniform scale of the change ``dq - v`` to the acceleration step.
   d. Jerk: a uniform scale of the change of that change, ``(dq - v) - c``, to the jerk
      step (the jerk limit times dt^2); then another uniform scale of it, so that the
      torque it takes through the arm's inertia, ``M ((dq - v) - c) / dt``, stays
      within the torque-rate budget on every joint (the table's ``tau_rate_*`` rows,
      ``M / (budget dt^2)``; zero rows scale nothing). Torque rate is a recommended
      condition of the Panda's joint-space interface, which its controller holds by
      adjusting the trajectory: it comes before the hard bounds of step e, which it
      never loosens.
   e. Per joint, hard: the change is kept below what can still be brought to zero, at
      the tracker's step per tick, before the velocity limit is reached
      (:func:`_approach`: ``x (x + s) / (2 s) <= gap`` at the step s), and likewise
      before the desired velocity is reached (the command arrives at it without passing
      it, but for step f: a jerk-limited tracker, where a plain clip of the jerk would
      overshoot and, inside the controller's feedback loop, oscillate). The tracker's
      step (row ``track_step``) is the jerk step; with the ``tau_rate_*`` rows set, the
      smaller of it and the largest step at which this joint's change alone keeps every
      joint's torque rate within the budget, so that a command coming down to a steady
      desired velocity, or one joint to its velocity limit, holds the torque rate as
      step d holds it going up. Where two or more joints are headed for their velocity
      limits (a desired velocity, as steps a and b left it, at least :data:`VLIM_HEADED`
      of the limit), their approaches to the limits are planned at one share of their
      tracker's steps, the largest at which all of them braking together keep every
      joint's torque rate within the budget; where that share has just fallen (a joint
      joining), a change is cut by no more than its own tracker's step a tick (decision
      0035). The tracker never cuts the change by more than its step in a tick: a
      desired velocity that moves toward the command faster than that is passed, and
      reached from the other side. Then within the jerk step of ``c`` and the
      acceleration step (the two always meet for a state the limiter left; otherwise the
      acceleration step wins); then, near a position limit, it is lowered (bisection)
      until a stop at the jerk bound and half the acceleration limit, after this tick
      and one more, fits before ``q_max - q_margin`` (``q_min + q_margin``)
      (:func:`stop_distance`). The jerk and acceleration steps are never exceeded;
      velocity and position stay feasible under them.
   f. The torque rate of the change step e left, across the joints (joints braking
      together add their torques; each tracker's step is its own): where it exceeds the
      budget of step d, the change of the change is scaled back uniformly toward ``c``
      as there, then held within step e's hard bounds (the velocity approach, the jerk
      and acceleration steps, and the stop before a position limit, checked again),
      which it never loosens. Where they hold some joints (a joint whose last change is
      outside its bounds counts as held), those joints' torque is counted as it is and
      the others' change of the change scaled back further, to the largest share of it
      that keeps every joint within the budget, or, where the held joints alone exceed
      it, to the share at which the largest joint's torque rate is least
      (:func:`_free_share`; the stop before a position limit checked again). A velocity
      limit, unlike a desired velocity, is never passed, so the budget can still be
      passed a little on the ticks where a joint joins those headed for their limits, or
      leaves them, mid-approach (step e; about 1.3 times it at most in the kernel test's
      walks). The tracker's bound is not one of the hard bounds: where joints brake
      together to their desired velocities, a command may pass its desired velocity a
      little and come back (up to about 12 % of it in the kernel test's ramps of all
      seven joints), rather than exceed the torque rate.

   Each step reports whether it changed the command (:data:`VELOCITY_BIT`,
   :data:`POSITION_BIT`, :data:`ACCELERATION_BIT`, :data:`JERK_BIT`). The jerk step is
   a fraction of the Panda's jerk limit; in free space the cell lowers it from the
   arm's joint-space inertia so that no change within it changes a joint's torque by
   more than a share of the torque-rate limit (:func:`csa_cli.sim.controller.jerk_steps`),
   on a surface it sets the ``tau_rate_*`` rows instead (unless
   ``ControllerConfig.dtau_scale`` is None). The limits are on the *command*, which
   the controller tracks tick to tick, as on the real robot.

One source: every function here is plain Python over floats and small float64 arrays;
the helpers are marked ``register_jitable`` and the entry points (:func:`command`, and
:data:`dls` and :data:`limit`, the compiled :func:`dls_into` and :func:`limit_into`) are
``numba.njit`` over the very same function objects. So ``command.py_func`` runs the
whole tick interpreted, helpers included; the tests compare the two bit for bit.
Compiled without ``fastmath`` (no reassociation, no fused multiply-add), every operation
rounds as IEEE double arithmetic does in CPython. The compiled code is cached, keyed by
every compiled source (:mod:`csa_cli.accel`), and built once per machine and version.
Without numba (not installed, or ``NUMBA_DISABLE_JIT=1``) the interpreted source runs,
slowly.

Why this module is long: numba compiles one tick's equations together (the helpers are
inlined into :func:`command`), so they live in one module: the twist, the damped least
squares, and the rate limiter with its braking check.

The cell builds the constant inputs once: ``params`` (:data:`PARAMS`), the limit table
(:data:`LIMIT_ROWS`, :func:`csa_cli.sim.controller.controller_tables`), the chain
(:func:`csa_cli.sim.kinematics.chain_table`).
"""

from __future__ import annotations

import math

import numpy as np

from csa_cli.accel import compiled, register_jitable
from csa_cli.sim.kinematics import jacobian_into
from csa_cli.sim.readout import POS_AT, Q_AT, QUAT_AT

#: Names of ``params`` entries, in order.
PARAMS = (
    "kp_pos", "kp_rot", "cart_v_max", "cart_w_max", "k_f", "v_normal_max",
    "lam2", "mu2", "k_null", "dt", "reach", "shoulder_x", "shoulder_y", "shoulder_z",
)  # fmt: skip
(KP_POS, KP_ROT, CART_V, CART_W, K_F, VN_MAX, LAM2, MU2, K_NULL, DT, REACH, SX, SY, SZ) = range(
    len(PARAMS)
)
#: Rows of the ``limits`` table (7 columns, one per joint), in order; ``track_step`` is
#: the step at which the command comes down to its desired velocity (step 3e);
#: ``tau_rate_i`` is row i of the inertia over the torque-rate budget (step 3d).
LIMIT_ROWS = (
    "vmax", "inv_vmax", "step", "inv_step", "q_hi", "q_lo", "a2", "far", "near_hi",
    "near_lo", "null_home", "jstep", "inv_jstep", "d_jerk", "track_step",
    *(f"tau_rate_{i}" for i in range(7)),
)  # fmt: skip
(VMAX, INV_VMAX, STEP, INV_STEP, Q_HI, Q_LO, A2, FAR, NEAR_HI, NEAR_LO, NULL_HOME, JSTEP,
 INV_JSTEP, D_JERK, TRACK_STEP) = range(LIMIT_ROWS.index("tau_rate_0"))  # fmt: skip
TAU_RATE = LIMIT_ROWS.index("tau_rate_0")  # (the first of the 7 rows)

#: A joint whose desired velocity is at least this share of its velocity limit is
#: headed for it (step 3e: where two or more are, their approaches share the budget).
VLIM_HEADED = 0.9

#: Status codes of :func:`command` (0: the command was computed).
OK, BAD_POS, BAD_QUAT, BAD_NORMAL, UNREACHABLE, NOT_PD = range(6)
#: Bits of the limit flags (:func:`limit_into`, :func:`command`).
VELOCITY_BIT, ACCELERATION_BIT, POSITION_BIT, JERK_BIT = 1, 2, 4, 8


@register_jitable
def rotvec_error(x1, y1, z1, w1, x2, y2, z2, w2):
    """Rotation vector of ``R_cmd R_meas^T`` (world frame) from two unit quaternions
    [x1, y1, z1, w1] (command) and [x2, y2, z2, w2] (measured).

    Returns
    -------
    tuple of 3 floats
        The shorter of the two equivalent rotations; its norm is the angle error, rad.
    """
    # Hamilton product q_cmd * conj(q_meas)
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


@register_jitable
def clip3(x, y, z, vmax):
    """The vector (x, y, z) scaled down to norm ``vmax`` if longer (3 floats)."""
    n = math.sqrt(x * x + y * y + z * z)
    if n > vmax:
        k = vmax / n
        return x * k, y * k, z * k
    return x, y, z


@register_jitable
def twist_into(out, hybrid, cp, cq, n, force, f_set, ff, n_ff, mp, mq, params):
    """The TCP twist of one tick (step 1 of the module's list) into ``out``.

    Parameters
    ----------
    out : array, shape (6,)
        Filled with [v (m/s); w (rad/s)], world frame.
    hybrid : bool
        Surface contact (admittance along ``n``) or free space.
    cp, cq : array, shapes (3,), (4,)
        Commanded TCP position (m) and unit orientation [x, y, z, w].
    n : array, shape (3,)
        Unit outward surface normal (hybrid only).
    force, f_set : float
        N, the measured (filtered) force along ``n`` and its set-point (hybrid only).
    ff : array, shape (6,)
        Feed-forward twist; its first ``n_ff`` (0, 3 or 6) entries are used.
    mp, mq : array or tuple, shapes (3,), (4,)
        Measured TCP position (m) and orientation.
    params : array
        See :data:`PARAMS`.
    """
    px, py, pz = mp[0], mp[1], mp[2]
    kp = params[KP_POS]
    vx, vy, vz = kp * (cp[0] - px), kp * (cp[1] - py), kp * (cp[2] - pz)
    ex, ey, ez = rotvec_error(cq[0], cq[1], cq[2], cq[3], mq[0], mq[1], mq[2], mq[3])
    kr = params[KP_ROT]
    wx, wy, wz = kr * ex, kr * ey, kr * ez
    nx, ny, nz = n[0], n[1], n[2]
    if hybrid:  # position control only across the normal
        d = vx * nx + vy * ny + vz * nz
        vx, vy, vz = vx - d * nx, vy - d * ny, vz - d * nz
    if n_ff > 0:
        vx, vy, vz = vx + ff[0], vy + ff[1], vz + ff[2]
        if n_ff == 6:
            wx, wy, wz = wx + ff[3], wy + ff[4], wz + ff[5]
    if hybrid:
        vx, vy, vz = clip3(vx, vy, vz, params[CART_V])
        vn = params[K_F] * (f_set - force)
        vn = min(max(vn, -params[VN_MAX]), params[VN_MAX])
        out[0], out[1], out[2] = vx - vn * nx, vy - vn * ny, vz - vn * nz
    else:
        out[0], out[1], out[2] = clip3(vx, vy, vz, params[CART_V])
    out[3], out[4], out[5] = clip3(wx, wy, wz, params[CART_W])


@register_jitable
def cholesky_solve(a, shift, rhs, out, fac):
    """Solve ``(A + shift I) out = rhs`` for a symmetric 6 x 6 ``A`` by Cholesky.

    Parameters
    ----------
    a : array, shape (6, 6)
        A; only its lower triangle is read.
    shift : float
    rhs, out : array, shape (6,)
    fac : array, shape (6, 7)
        Work space: L (lower triangle) and 1 / L_ii (column 6).

    Returns
    -------
    bool
        False if ``A + shift I`` is not positive definite (``out`` is then garbage).
    """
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
def dls_into(jac, twist, lam2, z, mu2, null, out):
    """Damped-least-squares joint velocity (step 2 of the module's list) into ``out``.

    Parameters
    ----------
    jac : array, shape (6, 7)
        TCP Jacobian, rows [v; w].
    twist : array, shape (6,)
        [v (m/s); w (rad/s)].
    lam2, mu2 : float
        lambda^2 of the task and mu^2 of the null-space projector.
    z : array, shape (7,)
        rad/s, the joint velocity projected into the null space (used if ``null``).
    null : bool
        Add the projected ``z``.
    out : array, shape (7,)
        Filled with the joint velocity, rad/s.

    Returns
    -------
    bool
        False if a system was not positive definite (``out`` is then garbage).
    """
    a = np.empty((6, 6))
    for i in range(6):  # J J^T, lower triangle
        for j in range(i + 1):
            s = jac[i, 0] * jac[j, 0]
            for k in range(1, 7):
                s = s + jac[i, k] * jac[j, k]
            a[i, j] = s
    fac = np.empty((6, 7))
    x = np.empty(6)
    if not cholesky_solve(a, lam2, twist, x, fac):
        return False
    if null:
        c = np.empty(6)
        for i in range(6):
            s = jac[i, 0] * z[0]
            for k in range(1, 7):
                s = s + jac[i, k] * z[k]
            c[i] = s
        w = np.empty(6)
        if not cholesky_solve(a, mu2, c, w, fac):
            return False
        for i in range(6):
            x[i] = x[i] - w[i]
    for k in range(7):
        s = jac[0, k] * x[0]
        for i in range(1, 6):
            s = s + jac[i, k] * x[i]
        out[k] = s + z[k] if null else s
    return True


@register_jitable
def stop_distance(v, a, jerk, brake):
    """Distance (rad) a joint moving at ``v`` (rad/s) with acceleration ``a`` (rad/s^2),
    both positive toward a limit, covers before it stops when it brakes at the jerk
    bound ``jerk`` (rad/s^3) and at most ``brake`` (rad/s^2) deceleration: ``a`` first
    brought to zero, then a symmetric stop (an upper bound of the time-optimal one)."""
    s = 0.0
    if a > 0.0:
        t = a / jerk
        s = v * t + 0.5 * a * t * t - jerk * t * t * t / 6.0
        v = v + 0.5 * a * a / jerk
    if v <= 0.0:
        return s
    if v <= brake * brake / jerk:  # the deceleration never reaches ``brake``
        return s + v * math.sqrt(v / jerk)
    return s + 0.5 * v * (brake / jerk + v / brake)


#: rad/s: how close to the largest change that still stops in time the braking change is
#: found: 1e-9 rad of position a tick, far below the 1e-4 rad to which the stop before a
#: limit's margin is held (a change per tick is at most twice the jerk step, ~1e-2
#: rad/s: ~14 halvings).
BRAKING_RESOLUTION = 1e-6


@register_jitable
def _stops(v, a, room, dt, jerk, brake):
    """Whether a joint at ``v``, ``a`` after this tick stops within ``room`` (rad) of
    where it is now (this tick and one more at ``v`` counted in)."""
    return 2.0 * v * dt + stop_distance(v, a, jerk, brake) <= room


@register_jitable
def _braking_change(p, bottom, top, room, dt, jerk, brake):
    """The largest change in [bottom, top] from the command ``p`` after which the joint
    still stops within ``room``, to :data:`BRAKING_RESOLUTION` (bisection, which keeps
    the end that stops in time), or ``bottom`` if none does."""
    if not _stops(p + bottom, bottom / dt, room, dt, jerk, brake):
        return bottom
    while top - bottom > BRAKING_RESOLUTION:
        mid = 0.5 * (bottom + top)
        if _stops(p + mid, mid / dt, room, dt, jerk, brake):
            bottom = mid
        else:
            top = mid
    return bottom


@register_jitable
def _stop_in_room(p, d, bottom, top, i, q, lim, dt):
    """Joint ``i``'s change ``d`` held to one after which a braking at the jerk step
    still stops in time (:func:`_stops`) before its upper position limit, lowered
    toward ``bottom`` (:func:`_braking_change`), or else before its lower one, raised
    toward ``top``; and which side it held: 1 the upper, -1 the lower, 0 neither."""
    jerk_max, brake = lim[JSTEP, i] / (dt * dt), 0.5 * lim[A2, i]
    room_hi, room_lo = lim[Q_HI, i] - q[i], q[i] - lim[Q_LO, i]
    if not _stops(p + d, d / dt, room_hi, dt, jerk_max, brake):
        return _braking_change(p, bottom, d, room_hi, dt, jerk_max, brake), 1
    if not _stops(-(p + d), -d / dt, room_lo, dt, jerk_max, brake):
        return -_braking_change(-p, -top, -d, room_lo, dt, jerk_max, brake), -1
    return d, 0


@register_jitable
def _approach(js, gap):
    """The largest change per tick ``c`` (rad/s) toward a bound ``gap`` away (rad/s)
    that the jerk step ``js`` can bring to zero before reaching it: the changes ``c, c -
    js, c - 2 js, ...`` while positive sum to at most ``gap``, so that following it lowers
    it by exactly ``js`` per tick; ``gap`` itself when negative (beyond the bound).

    With ``n`` such steps after the first (``n js <= c < (n + 1) js``) the sum is ``(n +
    1) c - js n (n + 1) / 2``; the continuous ``c (c + js) / (2 js)`` is below it by up
    to ``js / 8`` and gives ``n``, the exact sum then ``c``."""
    if gap < 0.0:
        return gap
    n = math.floor(0.5 * (math.sqrt(js * js + 8.0 * js * gap) - js) / js)
    c = gap / (n + 1) + 0.5 * js * n
    if c < n * js:  # (the continuous estimate's n one too many)
        n = n - 1
        c = gap / (n + 1) + 0.5 * js * n
    return c


@register_jitable
def _torque_ratio(lim, change, prev):
    """The torque rate of the command's ``change`` (rad/s per tick) against the last one
    (``prev[1]``) through the torque-rate rows, as a multiple of the budget: the largest
    ``|sum_j row_i[j] (change[j] - prev[1, j])|`` over the joints i (0 with zero rows)."""
    ratio = 0.0
    for i in range(7):
        s = 0.0
        for j in range(7):
            s += lim[TAU_RATE + i, j] * (change[j] - prev[1, j])
        v = abs(s)
        if v > ratio:
            ratio = v
    return ratio


@register_jitable
def _free_share(lim, change, prev, free):
    """The share s in [0, 1] of the ``free`` joints' change of the change (``change -
    prev[1]``) that keeps the torque rate through the torque-rate rows within the budget
    on every joint, the other joints' counted as they are: the largest such s, or, where
    none does (the others' alone exceed it), the s at which the largest joint's torque
    rate is least (ternary search: it is convex in s)."""
    a = np.zeros(7)  # per joint i: the held joints' torque rate, and the free ones'
    b = np.zeros(7)
    for i in range(7):
        for j in range(7):
            e = lim[TAU_RATE + i, j] * (change[j] - prev[1, j])
            if free[j]:
                b[i] += e
            else:
                a[i] += e
    lo, hi = 0.0, 1.0
    for i in range(7):
        if b[i] > 0.0:
            lo, hi = max(lo, (-1.0 - a[i]) / b[i]), min(hi, (1.0 - a[i]) / b[i])
        elif b[i] < 0.0:
            lo, hi = max(lo, (1.0 - a[i]) / b[i]), min(hi, (-1.0 - a[i]) / b[i])
        elif abs(a[i]) > 1.0:
            lo, hi = 1.0, 0.0
    if lo <= hi:
        return hi
    x0, x1 = 0.0, 1.0
    for _ in range(60):
        m1, m2 = x0 + (x1 - x0) / 3.0, x1 - (x1 - x0) / 3.0
        w1, w2 = 0.0, 0.0
        for i in range(7):
            w1, w2 = max(w1, abs(a[i] + m1 * b[i])), max(w2, abs(a[i] + m2 * b[i]))
        if w1 <= w2:
            x1 = m2
        else:
            x0 = m1
    return 0.5 * (x0 + x1)


@register_jitable
def limit_into(dq, q, prev, lim, dt):
    """The joint limits (step 3 of the module's list) applied to ``dq`` in place.

    Parameters
    ----------
    dq : array, shape (7,)
        rad/s, the desired joint velocity; on return the limited command.
    q : array or tuple, shape (7,)
        rad, the measured joint angles.
    prev : array, shape (2, 7)
        The command's state: row 0 the previous tick's command (rad/s), row 1 its
        change from the command before (rad/s per tick). Updated in place to this
        tick's command and its change.
    lim : array, shape (len(LIMIT_ROWS), 7)
        See :data:`LIMIT_ROWS`.
    dt : float
        s, the control period.

    Returns
    -------
    int
        The bits (:data:`VELOCITY_BIT`, ...) of the limits that changed ``dq``.
    """
    ratio = 0.0
    for i in range(7):
        v = abs(dq[i] * lim[INV_VMAX, i])
        if v > ratio or i == 0:
            ratio = v
    vel = ratio > 1.0
    if vel:
        for i in range(7):
            dq[i] = dq[i] / ratio
    near = False  # beyond NEAR_* the position bound exceeds the velocity limit
    for i in range(7):
        if q[i] > lim[NEAR_HI, i] or q[i] < lim[NEAR_LO, i]:
            near = True
    lo = np.full(7, -math.inf)
    hi = np.full(7, math.inf)
    pos = False
    if near:
        for i in range(7):
            d = lim[Q_HI, i] - lim[D_JERK, i] - q[i]
            if d < lim[FAR, i]:
                d = max(d, 0.0)
                hi[i] = min(math.sqrt(lim[A2, i] * d), d / dt)
            d = q[i] - lim[Q_LO, i] - lim[D_JERK, i]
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
    delta = np.empty(7)  # the change of the command, rad/s per tick
    ratio = 0.0
    for i in range(7):
        delta[i] = dq[i] - prev[0, i]
        v = abs(delta[i] * lim[INV_STEP, i])
        if v > ratio or i == 0:
            ratio = v
    acc = ratio > 1.0
    if acc:
        for i in range(7):
            delta[i] = delta[i] / ratio
    ratio = 0.0  # the change of that change (jerk dt^2), against the jerk step
    for i in range(7):
        v = abs((delta[i] - prev[1, i]) * lim[INV_JSTEP, i])
        if v > ratio or i == 0:
            ratio = v
    jerk = ratio > 1.0
    if jerk:
        for i in range(7):
            delta[i] = prev[1, i] + (delta[i] - prev[1, i]) / ratio
    # the torque the change of the acceleration takes through the arm's inertia, against
    # the torque-rate budget (rows TAU_RATE ...: M / (budget dt^2), zero where unknown)
    ratio = _torque_ratio(lim, delta, prev)
    if ratio > 1.0:
        jerk = True
        for i in range(7):
            delta[i] = prev[1, i] + (delta[i] - prev[1, i]) / ratio
    scaled = acc or jerk
    # the joints headed for their velocity limits (a desired velocity, as steps a and b
    # left it, at VLIM_HEADED of the limit or more): where two or more are, each one's
    # approach to its limit is planned at one share of its tracker's step, at which all
    # of them braking together keep every joint's torque rate within the budget
    headed = np.zeros(7, dtype=np.bool_)
    n_headed = 0
    for i in range(7):
        if abs(dq[i]) * lim[INV_VMAX, i] >= VLIM_HEADED:
            headed[i] = True
            n_headed += 1
    vshare = 1.0
    if n_headed >= 2:
        worst = 0.0
        for i in range(7):
            s = 0.0
            for j in range(7):
                if headed[j]:
                    s += abs(lim[TAU_RATE + i, j]) * lim[TRACK_STEP, j]
            if s > worst:
                worst = s
        if worst > 1.0:
            vshare = 1.0 / worst
    fin = np.empty(7)  # the change each joint's bounds leave, and the hard ones of them
    hard_lo = np.empty(7)
    hard_hi = np.empty(7)
    for i in range(7):  # the per-joint bounds on the change
        p, pd, step, js = prev[0, i], prev[1, i], lim[STEP, i], lim[JSTEP, i]
        # the velocity bound approached so that the change can be brought down to zero
        # at the tracker's step (at most the jerk step) per tick before it is reached
        # (libfranka's limitRate does the same with a linear bound at the jerk limit)
        down = lim[TRACK_STEP, i]
        hv = _approach(down, lim[VMAX, i] - p)
        lv = -_approach(down, lim[VMAX, i] + p)
        if vshare < 1.0 and headed[i]:  # (planned at the share, but a change never cut
            # by more than the tracker's step a tick: where the share has fallen, the
            # joint brakes at its own step for the rest of that approach)
            hv = max(_approach(down * vshare, lim[VMAX, i] - p), min(hv, pd - down))
            lv = min(-_approach(down * vshare, lim[VMAX, i] + p), max(lv, pd + down))
        # and the desired velocity likewise, at the tracker's step (at most the jerk step),
        # so that the command reaches it without passing it (a jerk-limited tracker, not
        # a jerk clip that overshoots); but never cutting the change by more than that
        # step in a tick (a desired velocity that jumps toward the command is passed)
        ht, lt = math.inf, -math.inf
        if dq[i] > p:
            ht = max(_approach(down, dq[i] - p), pd - down)
        elif dq[i] < p:
            lt = min(-_approach(down, p - dq[i]), pd + down)
        h = min(step, hv, ht)
        low = max(-step, lv, lt)
        d = min(max(delta[i], low), h) if low <= h else h
        # then the jerk and the acceleration steps, hard (the two boxes meet for any
        # state the limiter left; for another, the acceleration step wins)
        top = min(pd + js, step)
        bottom = max(pd - js, -step)
        if bottom > top:
            top = bottom = step if pd > 0.0 else -step
        d = min(max(d, bottom), top)
        hard_hi[i] = max(min(top, hv), bottom)
        hard_lo[i] = min(max(bottom, lv), top)
        braking = False
        if near:  # and a change from which a braking at the jerk step stops in time
            d, side = _stop_in_room(p, d, bottom, top, i, q, lim, dt)
            braking = side != 0
            if side > 0:
                hard_hi[i] = d
            elif side < 0:
                hard_lo[i] = d
        if d != delta[i]:
            if braking:
                pos = True
            elif (d == hv and hv < step) or (d == lv and lv > -step):
                vel = True
            elif d == ht or d == lt or d == pd + js or d == pd - js:
                jerk = True
            elif d == step or d == -step:
                acc = True
            else:
                pos = True
        fin[i] = d
    # f. the torque rate of the change the bounds left (joints braking together add
    # their torques): scaled back toward the last change as in step d, within the hard
    # bounds of step e, which it never loosens (the stop before a position limit is
    # checked again where the scaling moved a joint's change toward that limit)
    ratio = _torque_ratio(lim, fin, prev)
    if ratio > 1.0:
        jerk = True
        free = np.zeros(7, dtype=np.bool_)  # the joints no hard bound held
        for i in range(7):
            scaled_i = prev[1, i] + (fin[i] - prev[1, i]) / ratio
            d = min(max(scaled_i, hard_lo[i]), hard_hi[i])
            if near and d != fin[i]:  # (step e's change stops in time: search back to it)
                d, side = _stop_in_room(prev[0, i], d, fin[i], fin[i], i, q, lim, dt)
                if side != 0:
                    pos = True
            free[i] = d == scaled_i and hard_lo[i] <= prev[1, i] <= hard_hi[i]
            fin[i] = d
        # where a hard bound held some joints (the approach to the velocity limit, say),
        # their torque is counted as it is and the others' change scaled back further
        if _torque_ratio(lim, fin, prev) > 1.0:
            share = _free_share(lim, fin, prev, free)
            for i in range(7):
                if free[i]:
                    d = prev[1, i] + share * (fin[i] - prev[1, i])
                    if near and d != fin[i]:
                        d, side = _stop_in_room(prev[0, i], d, fin[i], fin[i], i, q, lim, dt)
                        if side != 0:
                            pos = True
                    fin[i] = d
    for i in range(7):
        p = prev[0, i]
        if fin[i] != delta[i] or scaled:
            dq[i] = p + fin[i]
        prev[1, i] = dq[i] - p
        prev[0, i] = dq[i]
    return (
        (VELOCITY_BIT if vel else 0)
        | (ACCELERATION_BIT if acc else 0)
        | (POSITION_BIT if pos else 0)
        | (JERK_BIT if jerk else 0)
    )


@register_jitable
def _unit_into(out, v, k):
    """``out = v[:k] / |v[:k]|``; False if the norm is zero or not finite."""
    s = 0.0
    for i in range(k):
        s = s + v[i] * v[i]
    norm = math.sqrt(s)
    if not (1e-9 < norm < math.inf):
        return False
    for i in range(k):
        out[i] = v[i] / norm
    return True


def command(hybrid, cp, cq, cn, f_set, ff, n_ff, meas, f_filt, prev, params, lim, chain, dq):
    """One tick of the cell's controller: checks, twist, DLS, limits.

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
    meas : array, shape (readout.N_VALUES,)
        The measured state (:func:`csa_cli.sim.readout.state`): joint angles (rad), TCP
        position (m) and orientation are read from it.
    f_filt : tuple of 3 floats
        N, the filtered contact force, world frame.
    prev : array, shape (2, 7)
        The command's state (:func:`limit_into`): the previous tick's command (rad/s)
        and its change (rad/s per tick); updated in place when the status is OK.
    params, lim, chain : array
        See :data:`PARAMS`, :data:`LIMIT_ROWS`,
        :func:`csa_cli.sim.kinematics.chain_table`.
    dq : array, shape (7,)
        Filled with the joint velocity command, rad/s, after the limits.

    Returns
    -------
    status : int
        :data:`OK`, or what was wrong (then nothing else is meaningful).
    flags : int
        Bits of the limits that shaped it.
    pos_error, rot_error : float
        m (hybrid: tangent-plane part) and rad between command and measurement.
    force : float
        N, filtered contact force along the normal (NaN in free space).
    """
    q = meas[Q_AT : Q_AT + 7]
    mp = meas[POS_AT : POS_AT + 3]
    mq = meas[QUAT_AT : QUAT_AT + 4]
    if not (math.isfinite(cp[0]) and math.isfinite(cp[1]) and math.isfinite(cp[2])):
        return BAD_POS, 0, 0.0, 0.0, 0.0
    unit_q = np.empty(4)
    if not _unit_into(unit_q, cq, 4):
        return BAD_QUAT, 0, 0.0, 0.0, 0.0
    dx, dy, dz = cp[0] - params[SX], cp[1] - params[SY], cp[2] - params[SZ]
    if math.sqrt(dx * dx + dy * dy + dz * dz) > params[REACH]:
        return UNREACHABLE, 0, 0.0, 0.0, 0.0
    n = np.zeros(3)
    force = math.nan
    if hybrid:
        if not _unit_into(n, cn, 3):
            return BAD_NORMAL, 0, 0.0, 0.0, 0.0
        force = f_filt[0] * n[0] + f_filt[1] * n[1] + f_filt[2] * n[2]
    twist = np.empty(6)
    twist_into(twist, hybrid, cp, unit_q, n, force, f_set, ff, n_ff, mp, mq, params)
    jac = np.empty((6, 7))
    jacobian_into(q, chain, jac)
    kn = params[K_NULL]
    z = np.zeros(7)
    if kn > 0.0:
        for k in range(7):
            z[k] = lim[NULL_HOME, k] - kn * q[k]
    if not dls_into(jac, twist, params[LAM2], z, params[MU2], kn > 0.0, dq):
        return NOT_PD, 0, 0.0, 0.0, 0.0
    bits = limit_into(dq, q, prev, lim, params[DT])
    # what was sent and why
    ex, ey, ez = cp[0] - mp[0], cp[1] - mp[1], cp[2] - mp[2]
    if hybrid:
        d = ex * n[0] + ey * n[1] + ez * n[2]
        ex, ey, ez = ex - d * n[0], ey - d * n[1], ez - d * n[2]
    pos_error = math.sqrt(ex * ex + ey * ey + ez * ez)
    dot = abs(unit_q[0] * mq[0] + unit_q[1] * mq[1] + unit_q[2] * mq[2] + unit_q[3] * mq[3])
    rot_error = 2.0 * math.acos(min(dot, 1.0))
    return OK, bits, pos_error, rot_error, force


# the entry points: numba.njit over the very functions above (``.py_func`` runs them
# interpreted); dls and limit are dls_into and limit_into compiled, for callers outside
# the tick (the IK iteration, the JointLimiter)
command = compiled(command, error_model="numpy")
dls = compiled(dls_into, error_model="numpy")
limit = compiled(limit_into, error_model="numpy")


__all__ = [
    "LIMIT_ROWS", "PARAMS", "cholesky_solve", "clip3",
    "command", "dls", "dls_into", "limit", "limit_into", "rotvec_error",
    "twist_into",
]  # fmt: skip
