"""The executor's tick compiled: :class:`CompiledExecutor`, a drop-in
:class:`~csa_cli.core.executor.Executor` whose every command is the core one's, bit
for bit.

Why: the core tick is Python floats throughout, about 15-25 us a tick in a run (a
fifth of a recorded run's 1 ms tick budget at 10x real time); compiled, the same
arithmetic takes about 1 us, and the call and the :class:`Command` it returns about 3.

How it stays the core executor's twin:

* :func:`tick` is the core tick's arithmetic (:meth:`Executor.tick`,
  :meth:`Executor._command` and the helpers they call: ``dmp.advance`` and its
  ``_Kernel.set_h``, ``mirror_phase``, ``rate_from_correction``, ``surface.frame_at``,
  ``point_at`` and ``closest_point``), written again as the same operations in the
  same order on float64 arrays (``frames.quat_tuple_from_axes`` and
  ``dmp.step_coeffs``, plain floats already, compiled as they are), and compiled without
  ``fastmath`` (no reassociation, no fused multiply-add), so each rounds as CPython
  rounds it; the ``math`` functions are the same C library's.
* It runs only the steady tick. Anything else, the tick that ends a segment (the
  transition), a tick with segment events to fire, the ticks after the last segment,
  the first projection onto the surface near it (seeded from a table or a KD-tree),
  runs the core code itself: the kernel works on a copy of the state and gives up
  (status ``FALLBACK``) without writing it, the executor's Python fields are set from
  the state array, the core :meth:`Executor.tick` runs, and the array is set from
  the fields again (the values are float64 both ways: nothing is rounded).
* The tests run every bundled task with random corrections, reversals and
  on-loading through both and compare every field of every command with ``==``.

It applies to every bundled model: three variables per segment, bicubic surfaces. A
model it does not apply to (another surface degree or variable count), or a machine
without numba, gets the core executor's code for every tick, through the same class.
"""

from __future__ import annotations

import math

import numpy as np

from ..constants import CLOSEST_POINT_MAX_ITER, CLOSEST_POINT_TOL
from ..core import dmp as D
from ..core.executor import (
    COLLISION,
    DIRECTION_STEP,
    EDGE,
    FORCE_LIMIT,
    IGNORED,
    INPUT_EPS,
    ONLOAD_TIMEOUT,
    ONLOADING,
    REVERSE_LIMIT,
    Executor,
    _make_command,
)
from ..core.frames import quat_tuple_from_axes
from . import entry, njit, register_jitable

# -- the state array (the executor's per-tick state, float64) --------------------------
S, X, Z, DY, DYD = 0, 1, 4, 7, 10
ONLOAD_DONE, ONLOAD_T, BACKWARD, T = 13, 14, 15, 16
PREV, PREV_POS, PREV_QUAT = 17, 18, 21
HEAD, HEAD_V = 25, 26
UV, UV_V = 29, 30
N_STATE = 32

# -- a segment's constants (one float64 array per segment) ------------------------------
FREE, SURF, NEAR, MOTION, SCALE, CORR = 0, 1, 2, 3, 4, 7  # CORR: p00 p01 p10 p11 g0 g1
GAMMA, CAP, FWD_DUR, FWD_S_END, T_FWD, T_BWD, BWD_DUR, BWD_A_S = range(13, 21)
HAS_HEADING, HEADING, START, N_DIR, N_ORI = 21, 22, 25, 27, 28
DMP_F, DMP_B = 29, 40  # a DMP's block (forward, backward), offsets within it:
GOAL, K_S_END, POS_SCALE, ALPHA, BETA, TAU, A_S, MIRROR_S_END, DURATION = 0, 3, 4, 5, 6, 7, 8, 9, 10
N_SEG = 51

# -- the command's arrays (the kernel's ``out``) -------------------------------------------
OUT_POS, OUT_POS_N, OUT_QUAT, OUT_NORMAL, OUT_VEL = 0, 3, 6, 10, 13
N_OUT = 19
_empty = np.empty

# -- the run's constants ---------------------------------------------------------------
DT, MARGIN, CLEAR, CLEAR2, ONLOAD_FRAC, ONLOAD_TO, RIN, FRAME, BOX = 0, 1, 2, 3, 4, 5, 6, 15, 24
N_CONF = 30

#: :func:`tick`'s status: the tick was computed and the state written; or not (the core
#: code runs this tick)
OK, FALLBACK = 0, 1


# -- surface (surface.frame_at, point_at, closest_point on bicubic patches) -------------
@register_jitable
def _bisect_right(a, x):
    lo = 0
    hi = a.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if x < a[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@register_jitable
def _span(bu, bv, u, v):
    u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
    v = 0.0 if v < 0.0 else (1.0 if v > 1.0 else v)
    last_u = bu.shape[0] - 2
    last_v = bv.shape[0] - 2
    i = _bisect_right(bu, u) - 1
    i = 0 if i < 0 else (last_u if i > last_u else i)
    j = _bisect_right(bv, v) - 1
    j = 0 if j < 0 else (last_v if j > last_v else j)
    lo_u, lo_v = bu[i], bv[j]
    hu, hv = bu[i + 1] - lo_u, bv[j + 1] - lo_v
    return i, j, (u - lo_u) / hu, (v - lo_v) / hv, 1.0 / hu, 1.0 / hv


@register_jitable
def _rows(c, sv):
    t0 = ((c[3] * sv + c[2]) * sv + c[1]) * sv + c[0]
    t1 = ((c[7] * sv + c[6]) * sv + c[5]) * sv + c[4]
    t2 = ((c[11] * sv + c[10]) * sv + c[9]) * sv + c[8]
    t3 = ((c[15] * sv + c[14]) * sv + c[13]) * sv + c[12]
    return t0, t1, t2, t3


@register_jitable
def _cubic_point(c, su, sv):
    t0, t1, t2, t3 = _rows(c, sv)
    return ((t3 * su + t2) * su + t1) * su + t0


@register_jitable
def _cubic_first(c, su, sv, iu, iv):
    t0, t1, t2, t3 = _rows(c, sv)
    w0 = (c[16] * sv + c[20]) * sv + c[1]
    w1 = (c[17] * sv + c[21]) * sv + c[5]
    w2 = (c[18] * sv + c[22]) * sv + c[9]
    w3 = (c[19] * sv + c[23]) * sv + c[13]
    return (
        ((t3 * su + t2) * su + t1) * su + t0,
        ((3.0 * t3 * su + 2.0 * t2) * su + t1) * iu,
        (((w3 * su + w2) * su + w1) * su + w0) * iv,
    )


@register_jitable
def _cubic_second(c, su, sv, iu, iv):
    t0, t1, t2, t3 = _rows(c, sv)
    w0 = (c[16] * sv + c[20]) * sv + c[1]
    w1 = (c[17] * sv + c[21]) * sv + c[5]
    w2 = (c[18] * sv + c[22]) * sv + c[9]
    w3 = (c[19] * sv + c[23]) * sv + c[13]
    x0 = 2.0 * c[16] * sv + c[20]
    x1 = 2.0 * c[17] * sv + c[21]
    x2 = 2.0 * c[18] * sv + c[22]
    x3 = 2.0 * c[19] * sv + c[23]
    return (
        ((t3 * su + t2) * su + t1) * su + t0,
        ((3.0 * t3 * su + 2.0 * t2) * su + t1) * iu,
        (((w3 * su + w2) * su + w1) * su + w0) * iv,
        (6.0 * t3 * su + 2.0 * t2) * (iu * iu),
        ((3.0 * w3 * su + 2.0 * w2) * su + w1) * (iu * iv),
        (((x3 * su + x2) * su + x1) * su + x0) * (iv * iv),
    )


@register_jitable
def _point_at(bu, bv, cubic, u, v):
    i, j, su, sv, _iu, _iv = _span(bu, bv, u, v)
    return (
        _cubic_point(cubic[i, j, 0], su, sv),
        _cubic_point(cubic[i, j, 1], su, sv),
        _cubic_point(cubic[i, j, 2], su, sv),
    )


@register_jitable
def _frame_at(bu, bv, cubic, u, v):
    i, j, su, sv, iu, iv = _span(bu, bv, u, v)
    rx, ax, bx = _cubic_first(cubic[i, j, 0], su, sv, iu, iv)
    ry, ay, by = _cubic_first(cubic[i, j, 1], su, sv, iu, iv)
    rz, az, bz = _cubic_first(cubic[i, j, 2], su, sv, iu, iv)
    nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    k = 1.0 / math.sqrt(nx * nx + ny * ny + nz * nz)
    return (rx, ry, rz), (ax, ay, az), (bx, by, bz), (nx * k, ny * k, nz * k)


@register_jitable
def _closest_point(bu, bv, cubic, px, py, pz, u, v):
    """surface.closest_point from a seed (u, v): (u, v) of the foot."""
    u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
    v = 0.0 if v < 0.0 else (1.0 if v > 1.0 else v)
    for _ in range(CLOSEST_POINT_MAX_ITER):
        i, j, su, sv, iu, iv = _span(bu, bv, u, v)
        rx, ux, vx, uux, uvx, vvx = _cubic_second(cubic[i, j, 0], su, sv, iu, iv)
        ry, uy, vy, uuy, uvy, vvy = _cubic_second(cubic[i, j, 1], su, sv, iu, iv)
        rz, uz, vz, uuz, uvz, vvz = _cubic_second(cubic[i, j, 2], su, sv, iu, iv)
        ex, ey, ez = rx - px, ry - py, rz - pz
        g0 = ex * ux + ey * uy + ez * uz
        g1 = ex * vx + ey * vy + ez * vz
        a00 = ux * ux + uy * uy + uz * uz
        a01 = ux * vx + uy * vy + uz * vz
        a11 = vx * vx + vy * vy + vz * vz
        h00 = a00 + ex * uux + ey * uuy + ez * uuz
        h01 = a01 + ex * uvx + ey * uvy + ez * uvz
        h11 = a11 + ex * vvx + ey * vvy + ez * vvz
        det = h00 * h11 - h01 * h01
        if h00 <= 0.0 or det <= 1e-12 * (a00 * a11):
            h00, h01, h11 = a00, a01, a11
            det = h00 * h11 - h01 * h01
        un = u - (h11 * g0 - h01 * g1) / det
        vn = v - (h00 * g1 - h01 * g0) / det
        un = 0.0 if un < 0.0 else (1.0 if un > 1.0 else un)
        vn = 0.0 if vn < 0.0 else (1.0 if vn > 1.0 else vn)
        du, dv = un - u, vn - v
        u, v = un, vn
        if abs(du) + abs(dv) < CLOSEST_POINT_TOL:
            return u, v
    return u, v


# -- the core's own helpers, compiled where the kernel calls them ------------------------
_quat_from_axes = register_jitable(quat_tuple_from_axes)
_step_coeffs = register_jitable(D.step_coeffs)


@register_jitable
def _set_h(dc, row, h, alpha, beta, tau, a_s):
    """_Kernel.set_h into row ``row`` of the coefficient cache ``dc``."""
    dc[row, 0] = h
    coeffs = _step_coeffs(h, tau, alpha, beta, a_s)
    for j in range(8):
        dc[row, 1 + j] = coeffs[j]


@register_jitable
def _advance(w, g, dc, row, sp, b, h):
    """dmp.advance on the state array ``w`` for the DMP of block ``b`` (table ``g``:
    rows g0 and dg; coefficient cache row ``row`` of ``dc``); returns the new phase."""
    if h != dc[row, 0]:
        _set_h(dc, row, h, sp[b + ALPHA], sp[b + BETA], sp[b + TAU], sp[b + A_S])
    m00, m01, m10, m11 = dc[row, 1], dc[row, 2], dc[row, 3], dc[row, 4]
    n0, n1, eh, ef = dc[row, 5], dc[row, 6], dc[row, 7], dc[row, 8]
    s = w[S]
    s_mid = s * eh
    if s_mid >= sp[b + K_S_END]:
        pos = math.log(s_mid) * sp[b + POS_SCALE]
        i = int(pos)
        fr = pos - i
        i *= 3
        for j in range(3):
            gj = sp[b + GOAL + j]
            e = w[X + j] - gj
            q = s_mid * (g[0, i + j] + fr * g[1, i + j])
            zj = w[Z + j]
            w[X + j] = gj + (m00 * e + m01 * zj + n0 * q)
            w[Z + j] = m10 * e + m11 * zj + n1 * q
    else:
        q = 0.0
        for j in range(3):
            gj = sp[b + GOAL + j]
            e = w[X + j] - gj
            zj = w[Z + j]
            w[X + j] = gj + (m00 * e + m01 * zj + n0 * q)
            w[Z + j] = m10 * e + m11 * zj + n1 * q
    return s * ef


@register_jitable
def _mirror(s_end, s):
    out = s_end / (s_end if s < s_end else s)
    return s_end if out < s_end else (1.0 if out > 1.0 else out)


@register_jitable
def _switch(w, sp):
    """Executor._switch: the other direction's DMP at the same point of the path."""
    backward = w[BACKWARD] != 0.0
    cur = DMP_B if backward else DMP_F
    nxt = DMP_F if backward else DMP_B
    iv = 1.0 / sp[cur + DURATION]
    tau = sp[nxt + DURATION]
    for j in range(3):
        w[Z + j] = tau * -(iv * w[Z + j])
    w[S] = _mirror(sp[cur + MIRROR_S_END], w[S])
    w[BACKWARD] = 0.0 if backward else 1.0


# -- the tick ---------------------------------------------------------------------------
_Z3 = (0.0, 0.0, 0.0)
_Z6 = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


@register_jitable
def _orientation_free(ori, n_ori, path_time):
    j = _bisect_right(ori[:n_ori, 0], path_time) - 1
    last = n_ori - 2
    j = 0 if j < 0 else (last if j > last else j)
    t0 = ori[j, 0]
    s = (path_time - t0) / (ori[j + 1, 0] - t0)
    s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
    p = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
    r = 1.0 - p
    q0 = r * ori[j, 1] + p * ori[j, 5]
    q1 = r * ori[j, 2] + p * ori[j, 6]
    q2 = r * ori[j, 3] + p * ori[j, 7]
    q3 = r * ori[j, 4] + p * ori[j, 8]
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    return q0 / n, q1 / n, q2 / n, q3 / n


def tick(st, sp, dc, dirs, gf, gb, ori, cf, bu, bv, cubic, out, u0, u1, u2, f_meas, has_f, hold):
    """One steady tick of :meth:`Executor.tick` on the state array ``st``.

    Returns ``(status, t, flags, rate, phase, path_time, backward, nominal, correction,
    commanded, same, force, onload_done)`` and writes the command's arrays into ``out``
    (:data:`N_OUT`: position, nominal position, orientation, normal, velocity; ``same``:
    the nominal position is the position); with status ``FALLBACK`` nothing was written
    (and the rest is placeholders): the core code runs this tick.
    """
    w = st.copy()
    dt = cf[DT]
    flags = 0
    u0 = -1.0 if u0 < -1.0 else (1.0 if u0 > 1.0 else u0)
    u1 = -1.0 if u1 < -1.0 else (1.0 if u1 > 1.0 else u1)
    u2 = -1.0 if u2 < -1.0 else (1.0 if u2 > 1.0 else u2)
    w0 = cf[RIN] * u0 + cf[RIN + 1] * u1 + cf[RIN + 2] * u2
    w1 = cf[RIN + 3] * u0 + cf[RIN + 4] * u1 + cf[RIN + 5] * u2
    w2 = cf[RIN + 6] * u0 + cf[RIN + 7] * u1 + cf[RIN + 8] * u2
    free = sp[FREE] != 0.0
    if free:
        c0, c1, c2 = w0, w1, w2
    else:
        c0 = cf[FRAME] * w0 + cf[FRAME + 1] * w1 + cf[FRAME + 2] * w2
        c1 = cf[FRAME + 3] * w0 + cf[FRAME + 4] * w1 + cf[FRAME + 5] * w2
        c2 = -(cf[FRAME + 6] * w0 + cf[FRAME + 7] * w1 + cf[FRAME + 8] * w2)

    s0, s1, s2 = sp[SCALE], sp[SCALE + 1], sp[SCALE + 2]
    if s0 > 0.0:
        t0 = s0 * (-1.0 if c0 < -1.0 else (1.0 if c0 > 1.0 else c0))
    else:
        t0 = 0.0
        if abs(c0) > INPUT_EPS:
            flags |= IGNORED
    if s1 > 0.0:
        t1 = s1 * (-1.0 if c1 < -1.0 else (1.0 if c1 > 1.0 else c1))
    else:
        t1 = 0.0
        if abs(c1) > INPUT_EPS:
            flags |= IGNORED
    if s2 > 0.0:
        t2 = s2 * (-1.0 if c2 < -1.0 else (1.0 if c2 > 1.0 else c2))
    else:
        t2 = 0.0
        if abs(c2) > INPUT_EPS:
            flags |= IGNORED
    p00, p01, p10, p11 = sp[CORR], sp[CORR + 1], sp[CORR + 2], sp[CORR + 3]
    g0, g1 = sp[CORR + 4], sp[CORR + 5]
    y0, y1, y2 = w[DY], w[DY + 1], w[DY + 2]
    v0, v1, v2 = w[DYD], w[DYD + 1], w[DYD + 2]
    d0 = p00 * y0 + p01 * v0 + g0 * t0
    d1 = p00 * y1 + p01 * v1 + g0 * t1
    d2 = p00 * y2 + p01 * v2 + g0 * t2
    w[DYD] = p10 * y0 + p11 * v0 + g1 * t0
    w[DYD + 1] = p10 * y1 + p11 * v1 + g1 * t1
    w[DYD + 2] = p10 * y2 + p11 * v2 + g1 * t2
    if s0 > 0.0:
        d0 = s0 if d0 > s0 else (-s0 if d0 < -s0 else d0)
    if s1 > 0.0:
        d1 = s1 if d1 > s1 else (-s1 if d1 < -s1 else d1)
    if s2 > 0.0:
        d2 = s2 if d2 > s2 else (-s2 if d2 < -s2 else d2)
    w[DY] = d0
    w[DY + 1] = d1
    w[DY + 2] = d2

    if w[BACKWARD] != 0.0:
        path_time = sp[FWD_DUR] + sp[T_BWD] * math.log(w[S])
    else:
        path_time = sp[T_FWD] * math.log(w[S])
    n_dir = int(sp[N_DIR])
    k = int(path_time / DIRECTION_STEP + 0.5)
    k = 0 if k < 0 else (n_dir - 1 if k >= n_dir else k)
    rate = 1.0
    if dirs[k, 0] != 0.0:
        if dirs[k, 4] != 0.0:
            w[HEAD] = 1.0
            w[HEAD_V] = dirs[k, 5]
            w[HEAD_V + 1] = dirs[k, 6]
            w[HEAD_V + 2] = dirs[k, 7]
        gamma = sp[GAMMA]
        if gamma > 0.0:
            f0 = d0 / s0 if s0 > 0.0 else 0.0
            f1 = d1 / s1 if s1 > 0.0 else 0.0
            f2 = d2 / s2 if s2 > 0.0 else 0.0
            nrm = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
            if nrm > 1.0:
                f0, f1, f2 = f0 / nrm, f1 / nrm, f2 / nrm
            dot = dirs[k, 1] * f0 + dirs[k, 2] * f1 + dirs[k, 3] * f2
            if not dot >= 0.0:  # (rate_from_correction)
                rate = 1.0 + gamma * dot

    if w[ONLOAD_DONE] == 0.0:
        f_set = w[X + 2] + d2
        if not has_f or f_meas >= cf[ONLOAD_FRAC] * f_set:
            w[ONLOAD_DONE] = 1.0
        elif w[ONLOAD_T] >= cf[ONLOAD_TO]:
            w[ONLOAD_DONE] = 1.0
            flags |= ONLOAD_TIMEOUT
        else:
            w[ONLOAD_T] += dt
            flags |= ONLOADING
            rate = 0.0
    if hold:
        rate = 0.0

    if rate < 0.0:
        if w[BACKWARD] == 0.0:
            _switch(w, sp)
    elif rate > 0.0 and w[BACKWARD] != 0.0:
        _switch(w, sp)
    if rate != 0.0:
        if w[BACKWARD] != 0.0:
            bd = sp[BWD_DUR]
            left = bd - (-bd * math.log(w[S])) / sp[BWD_A_S]
            if left <= 0.0:
                flags |= REVERSE_LIMIT
                rate = 0.0
            else:
                if -rate * dt > left:
                    rate = -left / dt
                    flags |= REVERSE_LIMIT
                h = dt * -rate
                if h > 0.0:
                    w[S] = _advance(w, gb, dc, 1, sp, DMP_B, h)
        else:
            h = dt * rate
            if h > 0.0:
                w[S] = _advance(w, gf, dc, 0, sp, DMP_F, h)
            if w[S] <= sp[FWD_S_END]:  # the segment ends: a transition, the core's
                return _fallback()
    w[T] += dt

    # -- Executor._command --
    x0, x1, x2 = w[X], w[X + 1], w[X + 2]
    nominal = (x0, x1, x2)
    backward = w[BACKWARD] != 0.0
    if backward:
        path_time = sp[FWD_DUR] + sp[T_BWD] * math.log(w[S])
        phase = _mirror(sp[DMP_B + MIRROR_S_END], w[S])
    else:
        path_time = sp[T_FWD] * math.log(w[S])
        phase = w[S]
    same = False
    normal = _Z3
    if free:
        pos = (x0 + d0, x1 + d1, x2 + d2)
        if sp[NEAR] != 0.0:
            px, py, pz = pos
            gx = cf[BOX] - px if px < cf[BOX] else (px - cf[BOX + 3] if px > cf[BOX + 3] else 0.0)
            gy = (
                cf[BOX + 1] - py if py < cf[BOX + 1]
                else (py - cf[BOX + 4] if py > cf[BOX + 4] else 0.0)
            )  # fmt: skip
            gz = (
                cf[BOX + 2] - pz if pz < cf[BOX + 2]
                else (pz - cf[BOX + 5] if pz > cf[BOX + 5] else 0.0)
            )  # fmt: skip
            if gx * gx + gy * gy + gz * gz <= cf[CLEAR2]:  # (Executor._diminish)
                if w[UV] == 0.0:  # a cold projection: seeded by the core's look-ups
                    return _fallback()
                u, v = _closest_point(bu, bv, cubic, px, py, pz, w[UV_V], w[UV_V + 1])
                w[UV_V] = u
                w[UV_V + 1] = v
                if 0.0 < u < 1.0 and 0.0 < v < 1.0:
                    r, _ru, _rv, n = _frame_at(bu, bv, cubic, u, v)
                    n0, n1, n2 = n
                    d_c = (px - r[0]) * n0 + (py - r[1]) * n1 + (pz - r[2]) * n2
                    d_n = (x0 - r[0]) * n0 + (x1 - r[1]) * n1 + (x2 - r[2]) * n2
                    c = cf[CLEAR]
                    d_min = c if c < d_n else d_n
                    if d_c < d_min:
                        kk = d_min - d_c
                        pos = (px + kk * n0, py + kk * n1, pz + kk * n2)
                        flags |= COLLISION
        commanded = pos
        quat = _orientation_free(ori, int(sp[N_ORI]), path_time)
        force = 0.0
        pos_n = nominal
    else:
        m = cf[MARGIN]
        cu = x0 + d0
        cv = x1 + d1
        lo_u = m if m < x0 else x0
        hi_u = 1.0 - m if 1.0 - m > x0 else x0
        lo_v = m if m < x1 else x1
        hi_v = 1.0 - m if 1.0 - m > x1 else x1
        if cu < lo_u or cu > hi_u or cv < lo_v or cv > hi_v:
            flags |= EDGE
            cu = lo_u if cu < lo_u else (hi_u if cu > hi_u else cu)
            cv = lo_v if cv < lo_v else (hi_v if cv > hi_v else cv)
        force = x2 + d2
        cap = sp[CAP]
        if force < 0.0 or force > cap:
            flags |= FORCE_LIMIT
            force = 0.0 if force < 0.0 else cap
        pos, ru, rv, normal = _frame_at(bu, bv, cubic, cu, cv)
        if cu == x0 and cv == x1:
            pos_n = pos
            same = True
        else:
            pos_n = _point_at(bu, bv, cubic, x0, x1)
        commanded = (cu, cv, force)
        # (Executor._orientation_surface)
        if sp[MOTION] != 0.0:
            if w[HEAD] != 0.0:
                h0, h1, h2 = w[HEAD_V], w[HEAD_V + 1], w[HEAD_V + 2]
            else:
                e0, e1 = sp[START], sp[START + 1]
                h0 = ru[0] * e0 + rv[0] * e1
                h1 = ru[1] * e0 + rv[1] * e1
                h2 = ru[2] * e0 + rv[2] * e1
        else:
            h0, h1, h2 = sp[HEADING], sp[HEADING + 1], sp[HEADING + 2]
        n0, n1, n2 = normal
        hn = h0 * n0 + h1 * n1 + h2 * n2
        a0, a1, a2 = h0 - hn * n0, h1 - hn * n1, h2 - hn * n2
        norm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        if norm < 1e-9:
            b0, b1, b2 = (0.0, 1.0, 0.0) if abs(n1) < 0.9 else (1.0, 0.0, 0.0)
            an = b0 * n0 + b1 * n1 + b2 * n2
            a0, a1, a2 = b0 - an * n0, b1 - an * n1, b2 - an * n2
            norm = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        quat = _quat_from_axes((a0 / norm, a1 / norm, a2 / norm), (-n0, -n1, -n2))
    has_vel = w[PREV] != 0.0
    vel = _Z6
    if has_vel:
        qx0, qy0, qz0, qw0 = w[PREV_QUAT], w[PREV_QUAT + 1], w[PREV_QUAT + 2], w[PREV_QUAT + 3]
        qx1, qy1, qz1, qw1 = quat
        if qx0 * qx1 + qy0 * qy1 + qz0 * qz1 + qw0 * qw1 < 0.0:
            qx1, qy1, qz1, qw1 = -qx1, -qy1, -qz1, -qw1
        vel = (
            (pos[0] - w[PREV_POS]) / dt,
            (pos[1] - w[PREV_POS + 1]) / dt,
            (pos[2] - w[PREV_POS + 2]) / dt,
            2.0 * (qw0 * qx1 - qx0 * qw1 - (qy1 * qz0 - qz1 * qy0)) / dt,
            2.0 * (qw0 * qy1 - qy0 * qw1 - (qz1 * qx0 - qx1 * qz0)) / dt,
            2.0 * (qw0 * qz1 - qz0 * qw1 - (qx1 * qy0 - qy1 * qx0)) / dt,
        )
    w[PREV] = 1.0
    for j in range(3):
        w[PREV_POS + j] = pos[j]
        out[OUT_POS + j] = pos[j]
        out[OUT_POS_N + j] = pos_n[j]
        out[OUT_NORMAL + j] = normal[j]
    for j in range(4):
        w[PREV_QUAT + j] = quat[j]
        out[OUT_QUAT + j] = quat[j]
    for j in range(6):
        out[OUT_VEL + j] = vel[j]
    st[:] = w
    return (
        OK, w[T], flags, rate, phase, path_time, backward, nominal, (d0, d1, d2), commanded,
        same, force, w[ONLOAD_DONE] != 0.0,
    )  # fmt: skip


@register_jitable
def _fallback():
    return FALLBACK, 0.0, 0, 0.0, 0.0, 0.0, False, _Z3, _Z3, _Z3, False, 0.0, False


if njit is not None:
    tick = njit(cache=True, nogil=True, error_model="numpy")(tick)


def _f64(x) -> np.ndarray:
    """A writeable, C-contiguous float64 copy (the kernel's one array type per rank)."""
    return np.array(x, dtype=np.float64, order="C")


def _dmp_block(sp: np.ndarray, b: int, dmp: D.DMP):
    """Fill a DMP's block of a segment's constants; returns its forcing table (2, n)."""
    k = D._kernel(dmp)
    sp[b + GOAL : b + GOAL + 3] = k.goal
    sp[b + K_S_END] = k.s_end
    sp[b + POS_SCALE] = k.pos_scale
    sp[b + ALPHA], sp[b + BETA], sp[b + TAU], sp[b + A_S] = k.alpha, k.beta, k.tau, k.a_s
    sp[b + MIRROR_S_END] = math.exp(-dmp.a_s)
    sp[b + DURATION] = dmp.duration
    return _f64([np.frombuffer(k.g0, dtype=np.float64), np.frombuffer(k.dg, dtype=np.float64)])


class CompiledExecutor(Executor):
    """:class:`~csa_cli.core.executor.Executor` with its steady tick compiled
    (:func:`tick`): the same commands, bit for bit (see the module docstring).

    Parameters are the core executor's. ``compiled`` tells whether the kernel runs
    (False: numba missing, or a model the kernel does not cover: every tick is the
    core's).
    """

    def __init__(self, plans, surface, config):
        self._st = None
        super().__init__(plans, surface, config)
        self.compiled = njit is not None and self._covered()
        if not self.compiled:
            return
        cfg = self.config
        cf = np.zeros(N_CONF)
        cf[DT], cf[MARGIN], cf[CLEAR] = self._dt, cfg.edge_margin, cfg.clearance
        cf[CLEAR2] = cfg.clearance**2
        cf[ONLOAD_FRAC], cf[ONLOAD_TO] = cfg.onload_fraction, cfg.onload_timeout
        cf[RIN : RIN + 9] = [c for row in self._rin for c in row]
        if surface is not None:
            cf[FRAME : FRAME + 9] = [c for row in self._frame_t for c in row]
            cf[BOX : BOX + 6] = self._box[0] + self._box[1]
            c = surface._cache
            bu, bv = _f64(c["span"][0]), _f64(c["span"][1])
            cubic = _f64(c["cubic"])  # (n_su, n_sv, 3, 24)
        else:
            bu = bv = _f64([0.0, 1.0])
            cubic = np.zeros((1, 1, 3, 24))
        self._st = np.zeros(N_STATE)
        # per segment, the kernel's arguments before the tick's own
        self._args = [(self._st, *self._segment_tables(seg), cf, bu, bv, cubic)
                      for seg in self._segs]  # fmt: skip
        self._fn = None  # the compiled tick, looked up on the first call (entry)
        self._push()

    def _covered(self) -> bool:
        if self.surface is not None and self.surface._cache["cubic"] is None:
            return False
        return all(p.forward.n_vars == 3 and p.backward.n_vars == 3 for p in self.plans)

    def _segment_tables(self, seg) -> tuple:
        sp = np.zeros(N_SEG)
        sp[FREE], sp[SURF], sp[NEAR], sp[MOTION] = seg.free, seg.surface, seg.near, seg.motion
        sp[SCALE : SCALE + 3] = seg.scale
        sp[CORR : CORR + 6] = seg.coeffs
        sp[GAMMA], sp[CAP] = seg.gamma, seg.force_cap
        sp[FWD_DUR], sp[FWD_S_END], sp[T_FWD] = seg.fwd_duration, seg.fwd_s_end, seg.t_fwd
        sp[T_BWD], sp[BWD_DUR], sp[BWD_A_S] = seg.t_bwd, seg.bwd_duration, seg.bwd_a_s
        if seg.heading is not None:
            sp[HAS_HEADING] = 1.0
            sp[HEADING : HEADING + 3] = seg.heading
        if seg.start_dir is not None:
            sp[START : START + 2] = seg.start_dir
        dirs = np.zeros((len(seg.directions), 8))
        for k, d in enumerate(seg.directions):
            if d is not None:
                dirs[k, 0] = 1.0
                dirs[k, 1:4] = d
                if seg.headings is not None:
                    dirs[k, 4] = 1.0
                    dirs[k, 5:8] = seg.headings[k]
        sp[N_DIR] = len(seg.directions)
        ori = np.zeros((2, 9))
        if seg.orient_t is not None:
            ori = np.zeros((len(seg.orient_t), 9))
            ori[:, 0] = seg.orient_t
            for j, (a, b) in enumerate(seg.orient_q):
                ori[j, 1:5] = a
                ori[j, 5:9] = b
            sp[N_ORI] = len(seg.orient_t)
        gf = _dmp_block(sp, DMP_F, seg.fwd)
        gb = _dmp_block(sp, DMP_B, seg.bwd)
        dc = np.full((2, 9), np.nan)  # the coefficient caches (h != nan: set on first use)
        return sp, dc, dirs, gf, gb, ori

    # -- the state, between the array and the core's Python fields ----------------------
    def _push(self) -> None:
        """The core's Python fields -> the state array."""
        st = self._st
        if st is None:
            return
        st[S] = self._s
        st[X : X + 3] = self._x
        st[Z : Z + 3] = self._z
        st[DY : DY + 3] = self.dy
        st[DYD : DYD + 3] = self.dyd
        st[ONLOAD_DONE], st[ONLOAD_T] = self.onload_done, self.onload_t
        st[BACKWARD], st[T] = self.backward, self.t
        st[PREV] = self._prev_pos is not None
        if self._prev_pos is not None:
            st[PREV_POS : PREV_POS + 3] = self._prev_pos
        if self._prev_quat is not None:
            st[PREV_QUAT : PREV_QUAT + 4] = self._prev_quat
        st[HEAD] = self.heading_cache is not None
        if self.heading_cache is not None:
            st[HEAD_V : HEAD_V + 3] = self.heading_cache
        st[UV] = self.uv_seed is not None
        if self.uv_seed is not None:
            st[UV_V : UV_V + 2] = self.uv_seed

    def _pull(self) -> None:
        """The state array -> the core's Python fields (floats, lists, tuples, None)."""
        if self._st is None:
            return
        st = self._st.tolist()
        self._s = st[S]
        self._x, self._z = st[X : X + 3], st[Z : Z + 3]
        self.dy, self.dyd = st[DY : DY + 3], st[DYD : DYD + 3]
        self.onload_done, self.onload_t = st[ONLOAD_DONE] != 0.0, st[ONLOAD_T]
        self.backward, self.t = st[BACKWARD] != 0.0, st[T]
        self._prev_pos = tuple(st[PREV_POS : PREV_POS + 3]) if st[PREV] else None
        if st[PREV]:
            self._prev_quat = tuple(st[PREV_QUAT : PREV_QUAT + 4])
        self.heading_cache = tuple(st[HEAD_V : HEAD_V + 3]) if st[HEAD] else None
        self.uv_seed = (st[UV_V], st[UV_V + 1]) if st[UV] else None

    def reset(self) -> None:
        super().reset()
        self._push()

    @property
    def state(self) -> D.DMPState:
        self._pull()
        return super().state

    # -- the tick -------------------------------------------------------------------------
    def tick(self, u=(0.0, 0.0, 0.0), force_measured: float | None = None, hold: bool = False):
        if self._st is None or self._pending_events or self.done:
            return self._core_tick(u, force_measured, hold)
        # the command's arrays: views of one new array per tick (one allocation, not five)
        buf = _empty(N_OUT)
        f = 0.0 if force_measured is None else float(force_measured)
        fn = self._fn
        if fn is None:
            args = (*self._args[self.k], buf, float(u[0]), float(u[1]), float(u[2]), f,
                    force_measured is not None, bool(hold))  # fmt: skip
            out, self._fn = entry(tick, args)
        else:
            out = fn(*self._args[self.k], buf, float(u[0]), float(u[1]), float(u[2]), f,
                     force_measured is not None, bool(hold))  # fmt: skip
        (status, t, flags, rate, phase, path_time, backward, nominal, correction, commanded,
         same, force, onload_done) = out  # fmt: skip
        if status != OK:
            return self._core_tick(u, force_measured, hold)
        self.t = t
        self.onload_done = onload_done
        position = buf[0:3]
        return _make_command(
            t, self.k, self.plan.mode, phase, path_time, -1 if backward else 1, rate,
            nominal, correction, commanded, position, position if same else buf[3:6],
            buf[6:10], buf[10:13] if self._seg.surface else None, force, buf[13:19], flags,
            (), False,
        )  # fmt: skip

    def _core_tick(self, u, force_measured, hold):
        """This tick by the core code, on the state the kernel keeps."""
        self._pull()
        cmd = Executor.tick(self, u, force_measured, hold)
        self._push()
        return cmd


__all__ = ["CompiledExecutor", "tick"]
