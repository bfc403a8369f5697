"""The executor's tick as module functions on named records (see
:mod:`csa_cli.core.executor` for what a tick does and the class that runs it).

:func:`tick` and :func:`pose` are plain Python over floats and float64 arrays: the
mutable state one record of :data:`STATE`, the settings one of :data:`CONFIG`, a
segment's constants one of :data:`SEGMENT` and two of :data:`~csa_cli.core.dmp.STEP`
(its forward and backward DMP), plus a few constant arrays. The helpers they call
(:mod:`~csa_cli.core.correction`, :mod:`~csa_cli.core.dmp`, :mod:`~csa_cli.core.frames`,
:mod:`~csa_cli.core.surface`) are written the same way, so numba compiles all of them
as they are (:mod:`csa_cli.accel`); run interpreted, they are the reference.
"""

from __future__ import annotations

import math

import numpy as np

from . import dmp as D
from .correction import INPUT_EPS, correction_step, correction_target, rate_from_correction
from .frames import pose_rate, quat_blend, quat_tool_on_surface
from .learned import learned_target
from .scalar import clip
from .surface import patch_closest_point, patch_frame, patch_point

# validation flags, one bit each (the logs name them)
EDGE = 1
FORCE_LIMIT = 2
COLLISION = 4
ONLOADING = 8
REVERSE_LIMIT = 16
IGNORED = 32
ONLOAD_TIMEOUT = 64
FLAG_NAMES = {
    EDGE: "edge_clamped",
    FORCE_LIMIT: "force_limited",
    COLLISION: "collision_limited",
    ONLOADING: "onloading",
    REVERSE_LIMIT: "reverse_limit",
    IGNORED: "input_ignored",
    ONLOAD_TIMEOUT: "onload_timeout",
}

#: Path-time step (s) of the nominal direction table.
DIRECTION_STEP = 0.01


# -- the tick's data: named fields of float64 records ------------------------------------

#: The executor's settings as the tick reads them (one record).
CONFIG = np.dtype([
    ("dt", "f8"),
    ("edge_margin", "f8"),
    ("clearance", "f8"),
    ("onload_fraction", "f8"),
    ("onload_timeout", "f8"),
    ("input_rotation", "f8", (3, 3)),  # device axes -> world
    ("frame_rows", "f8", (3, 3)),  # rows e_u, e_v, n of the surface's frame (Eq. 6)
    ("box_lo", "f8", 3),  # bounding box of the surface's control net, m
    ("box_hi", "f8", 3),
])  # fmt: skip

#: A segment's constants as the tick reads them (one record per segment).
SEGMENT = np.dtype([
    ("free", "?"),
    ("near", "?"),  # a free segment next to a surface segment
    ("motion", "?"),  # a surface segment whose tool heading follows the path
    ("moves", "?"),  # the nominal path has a direction (the direction table is valid)
    ("learned", "?"),  # corrections learned from demonstrations (the mapping table)
    ("scale", "f8", 3),
    ("coeffs", "f8", 6),  # correction.discretise
    ("gamma", "f8"),
    ("force_cap", "f8"),
    ("t_fwd", "f8"),  # path time = t_fwd ln(s) forward, T + t_bwd ln(s) backward
    ("t_bwd", "f8"),
    ("heading", "f8", 3),  # the fixed tool heading on a surface
    ("start_dir", "f8", 2),  # the (u, v) direction of the path from start to goal
])  # fmt: skip

#: The executor's mutable state (one record).
STATE = np.dtype([
    ("t", "f8"),  # executor time, s
    ("s", "f8"),  # phase of the running DMP
    ("x", "f8", 3),  # nominal state
    ("z", "f8", 3),  # scaled velocity of the running DMP
    ("dy", "f8", 3),  # correction (Eq. 4)
    ("dyd", "f8", 3),  # its rate
    ("backward", "?"),  # the backward DMP runs
    ("onload_done", "?"),
    ("onload_t", "f8"),  # s spent on-loading
    ("has_prev", "?"),  # the previous tick's pose (for the velocity feed-forward)
    ("prev_pos", "f8", 3),
    ("prev_quat", "f8", 4),
    ("has_heading", "?"),  # the last moving direction's heading (motion segments)
    ("heading", "f8", 3),
    ("has_seed", "?"),  # the last closest point near the surface (free segments)
    ("seed", "f8", 2),
])  # fmt: skip

#: The command's arrays, written by :func:`pose` (one record).
OUT = np.dtype([
    ("position", "f8", 3),
    ("nominal_position", "f8", 3),
    ("orientation", "f8", 4),
    ("normal", "f8", 3),
    ("velocity", "f8", 6),
    ("seed_point", "f8", 3),  # the point to seed a cold closest-point query from
])  # fmt: skip

#: :func:`pose` status: done; or the first closest point of a free segment near the
#: surface needs a seed (``Executor`` looks it up into the state and calls again)
OK, NEED_SEED = 0, 1


def _switch(st, cur, nxt) -> None:
    """Swap between the forward and backward DMP (records ``cur`` -> ``nxt``) at the same
    point of the path: the mirrored phase, the same state, the velocity reversed (as
    ``dmp.start_state(nxt, x, -dmp.velocity(cur, state), dmp.mirror_phase(cur, s))``)."""
    iv = 1.0 / cur["tau"]
    tau = nxt["tau"]
    z = st["z"]
    for j in range(3):
        z[j] = tau * -(iv * z[j])
    st["s"] = D.mirror_of(st["s"], cur["s_end"])
    st["backward"] = not st["backward"]


def _step_dmp(st, p, table, h: float) -> float:
    """Advance the running DMP (record ``p``, forcing ``table``) by ``h``; the new phase."""
    coeffs = D.step_coeffs(h, p["tau"], p["alpha"], p["beta"], p["a_s"])
    return D.advance_on(
        st["s"], st["x"], st["z"], coeffs, p["goal"], table[0], table[1], p["s_end"],
        p["pos_scale"],
    )  # fmt: skip


def tick(state, conf, seg, fwd, fwd_table, bwd, bwd_table, directions, headings, mapping,
         orient_t, orient_q, breaks_u, breaks_v, coeffs, out, u0, u1, u2, force, has_force,
         hold):  # fmt: skip
    """One tick: input, corrections, execution rate, nominal; then :func:`pose`.

    Parameters
    ----------
    state : array of one STATE record
        Updated in place.
    conf : array of one CONFIG record
    seg : array of one SEGMENT record
    fwd, bwd : arrays of one dmp.STEP record
        The segment's forward and backward DMP.
    fwd_table, bwd_table : arrays, shape (2, n)
        Their forcing tables (:func:`~csa_cli.core.dmp.forcing_table`).
    directions, headings : arrays, shape (n_k, 3)
        The nominal direction table (:func:`direction_table`; valid when
        ``seg.moves``) and, on a motion segment, the world heading of each row.
    mapping : array, shape (n_m, 3, 3)
        A learned segment's input mapping per phase sample
        (:func:`~csa_cli.core.learned.mapping_table`; read when ``seg.learned``).
    orient_t, orient_q : arrays, shapes (n_o,) and (n_o - 1, 2, 4)
        A free segment's orientation waypoints (:func:`~csa_cli.core.frames.quat_blend`).
    breaks_u, breaks_v, coeffs : arrays
        The surface's patch net (:attr:`~csa_cli.core.surface.Surface.patches`).
    out : array of one OUT record
        The command's arrays, written.
    u0, u1, u2 : float
        Operator input, device axes.
    force : float
        Measured normal force, N (read when ``has_force``).
    has_force, hold : bool

    Returns
    -------
    rate : float
    finished : bool
        The forward DMP reached the segment's end this tick.
    pose : tuple
        :func:`pose`'s result.
    """
    st = state[0]
    cf = conf[0]
    sg = seg[0]
    fw = fwd[0]
    bw = bwd[0]
    dt = cf["dt"]
    flags = 0
    # input: clip, device axes -> world -> the segment's correction frame
    u0 = clip(u0, -1.0, 1.0)
    u1 = clip(u1, -1.0, 1.0)
    u2 = clip(u2, -1.0, 1.0)
    r = cf["input_rotation"]
    w0 = r[0, 0] * u0 + r[0, 1] * u1 + r[0, 2] * u2
    w1 = r[1, 0] * u0 + r[1, 1] * u1 + r[1, 2] * u2
    w2 = r[2, 0] * u0 + r[2, 1] * u1 + r[2, 2] * u2
    if sg["free"]:
        c0, c1, c2 = w0, w1, w2
    else:
        f = cf["frame_rows"]
        c0 = f[0, 0] * w0 + f[0, 1] * w1 + f[0, 2] * w2
        c1 = f[1, 0] * w0 + f[1, 1] * w1 + f[1, 2] * w2
        c2 = -(f[2, 0] * w0 + f[2, 1] * w1 + f[2, 2] * w2)  # into the surface = more force

    # corrections, Eq. 4: target = scale * input where correctable
    scale = sg["scale"]
    if sg["learned"]:  # Eq. 1 with the phase's learned basis (core.learned)
        if st["backward"]:
            frac = 1.0 + sg["t_bwd"] * math.log(st["s"]) / fw["tau"]
        else:
            frac = sg["t_fwd"] * math.log(st["s"]) / fw["tau"]
        t0, t1, t2 = learned_target(mapping, frac, c0, c1, c2, scale)
        if (
            (not scale[0] > 0.0 and abs(c0) > INPUT_EPS)
            or (not scale[1] > 0.0 and abs(c1) > INPUT_EPS)
            or (not scale[2] > 0.0 and abs(c2) > INPUT_EPS)
        ):
            flags |= IGNORED
    else:
        t0, ig0 = correction_target(scale[0], c0)
        t1, ig1 = correction_target(scale[1], c1)
        t2, ig2 = correction_target(scale[2], c2)
        if ig0 or ig1 or ig2:
            flags |= IGNORED
    dy = st["dy"]
    correction_step(sg["coeffs"], dy, st["dyd"], (t0, t1, t2))
    for j in range(3):  # rounding guard: |dy| <= the largest scale it was driven by
        if scale[j] > 0.0:
            dy[j] = clip(dy[j], -scale[j], scale[j])
    d0, d1, d2 = dy[0], dy[1], dy[2]

    # execution rate, Eq. 7, against the forward direction of the nominal path here;
    # path time: seconds of nominal time from the segment's start (dmp.time_of_phase)
    if st["backward"]:
        path_time = fw["tau"] + sg["t_bwd"] * math.log(st["s"])
    else:
        path_time = sg["t_fwd"] * math.log(st["s"])
    n_k = len(directions)
    k = int(path_time / DIRECTION_STEP + 0.5)
    k = 0 if k < 0 else (n_k - 1 if k >= n_k else k)
    rate = 1.0
    if sg["moves"]:
        if sg["motion"]:  # the heading follows the path
            st["has_heading"] = True
            h = st["heading"]
            for j in range(3):
                h[j] = headings[k, j]
        gamma = sg["gamma"]
        if gamma > 0.0:
            f0 = d0 / scale[0] if scale[0] > 0.0 else 0.0
            f1 = d1 / scale[1] if scale[1] > 0.0 else 0.0
            f2 = d2 / scale[2] if scale[2] > 0.0 else 0.0
            nrm = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
            if nrm > 1.0:
                f0, f1, f2 = f0 / nrm, f1 / nrm, f2 / nrm
            rate = rate_from_correction(directions[k], (f0, f1, f2), gamma)

    # force on-loading: hold the phase until contact force builds
    if not st["onload_done"]:
        f_set = st["x"][2] + d2
        if not has_force or force >= cf["onload_fraction"] * f_set:
            st["onload_done"] = True
        elif st["onload_t"] >= cf["onload_timeout"]:
            st["onload_done"] = True
            flags |= ONLOAD_TIMEOUT
        else:
            st["onload_t"] += dt
            flags |= ONLOADING
            rate = 0.0
    if hold:
        rate = 0.0

    # advance the nominal
    if rate < 0.0:
        if not st["backward"]:
            _switch(st, fw, bw)
    elif rate > 0.0 and st["backward"]:
        _switch(st, bw, fw)
    finished = False
    if rate != 0.0:
        if st["backward"]:
            # time to the segment's start (dmp.time_of_phase)
            left = bw["tau"] - (-bw["tau"] * math.log(st["s"])) / bw["a_s"]
            if left <= 0.0:  # back at the segment's start: stop there
                flags |= REVERSE_LIMIT
                rate = 0.0
            else:
                if -rate * dt > left:  # land exactly on the start
                    rate = -left / dt
                    flags |= REVERSE_LIMIT
                h = dt * -rate
                if h > 0.0:  # (as dmp.step: a step that underflows to 0 is no step)
                    st["s"] = _step_dmp(st, bw, bwd_table, h)
        else:
            h = dt * rate
            if h > 0.0:
                st["s"] = _step_dmp(st, fw, fwd_table, h)
            finished = st["s"] <= fw["s_end"]
    st["t"] += dt
    res = pose(state, conf, seg, fwd, fwd_table, bwd, bwd_table, directions, headings, mapping,
               orient_t, orient_q, breaks_u, breaks_v, coeffs, out, flags)  # fmt: skip
    return rate, finished, res


def _keep_clear(st, cf, breaks_u, breaks_v, coeffs, nominal, pos):
    """Limit a free-space correction that would bring the tool into the surface.

    Returns ``(status, pos, limited)``; status ``NEED_SEED`` (and nothing changed) when
    the point is near the surface and no closest point has been found since the
    segment began.
    """
    px, py, pz = pos
    lo = cf["box_lo"]
    hi = cf["box_hi"]
    gx = lo[0] - px if px < lo[0] else (px - hi[0] if px > hi[0] else 0.0)
    gy = lo[1] - py if py < lo[1] else (py - hi[1] if py > hi[1] else 0.0)
    gz = lo[2] - pz if pz < lo[2] else (pz - hi[2] if pz > hi[2] else 0.0)
    clearance = cf["clearance"]
    # the surface lies inside the convex hull of its control net: a point farther than
    # the clearance from the net's bounding box cannot touch it
    if gx * gx + gy * gy + gz * gz > clearance * clearance:
        return OK, pos, False
    if not st["has_seed"]:
        return NEED_SEED, pos, False
    seed = st["seed"]
    u, v, _ = patch_closest_point(breaks_u, breaks_v, coeffs, px, py, pz, seed[0], seed[1])
    seed[0] = u
    seed[1] = v
    if not (0.0 < u < 1.0 and 0.0 < v < 1.0):
        return OK, pos, False
    r, _ru, _rv, n = patch_frame(breaks_u, breaks_v, coeffs, u, v)
    n0, n1, n2 = n
    d_c = (px - r[0]) * n0 + (py - r[1]) * n1 + (pz - r[2]) * n2
    d_n = (nominal[0] - r[0]) * n0 + (nominal[1] - r[1]) * n1 + (nominal[2] - r[2]) * n2
    d_min = clearance if clearance < d_n else d_n
    if d_c >= d_min:
        return OK, pos, False
    k = d_min - d_c
    return OK, (float(px + k * n0), float(py + k * n1), float(pz + k * n2)), True


def pose(state, conf, seg, fwd, fwd_table, bwd, bwd_table, directions, headings, mapping,
         orient_t, orient_q, breaks_u, breaks_v, coeffs, out, flags):  # fmt: skip
    """The commanded state and pose of the current state, validated (step 5), and the
    feed-forward velocity; the arguments are :func:`tick`'s (``flags``: the tick's so far).

    Returns
    -------
    status : int
        ``OK``, or ``NEED_SEED`` (nothing written: set ``state.seed`` and call again).
    flags : int
    phase, path_time : float
    nominal, correction, commanded : tuples of 3 floats
    force : float
        The force set-point, N (0 in free space).
    same : bool
        The nominal position is the commanded one.

    ``out`` receives position, nominal position, orientation, normal (surface
    segments) and velocity.
    """
    st = state[0]
    cf = conf[0]
    sg = seg[0]
    # (float(): a no-op compiled; interpreted, Python floats rather than numpy scalars)
    x = st["x"]
    dy = st["dy"]
    x0, x1, x2 = float(x[0]), float(x[1]), float(x[2])
    d0, d1, d2 = float(dy[0]), float(dy[1]), float(dy[2])
    nominal = (x0, x1, x2)
    s = float(st["s"])
    if st["backward"]:  # path time as in tick; the phase as the forward DMP's
        path_time = float(fwd[0]["tau"]) + float(sg["t_bwd"]) * math.log(s)
        phase = D.mirror_of(s, float(bwd[0]["s_end"]))
    else:
        path_time = float(sg["t_fwd"]) * math.log(s)
        phase = s
    same = False
    normal = (0.0, 0.0, 0.0)
    if sg["free"]:
        pos = (x0 + d0, x1 + d1, x2 + d2)
        if sg["near"]:
            status, pos, limited = _keep_clear(st, cf, breaks_u, breaks_v, coeffs, nominal, pos)
            if status != OK:
                o = out[0]["seed_point"]
                o[0], o[1], o[2] = pos
                return status, flags, phase, path_time, nominal, (d0, d1, d2), pos, 0.0, same
            if limited:
                flags |= COLLISION
        commanded = pos
        quat = quat_blend(orient_t, orient_q, path_time)
        force = 0.0
        pos_n = nominal
    else:
        m = float(cf["edge_margin"])
        cu = x0 + d0
        cv = x1 + d1
        lo_u = m if m < x0 else x0
        hi_u = 1.0 - m if 1.0 - m > x0 else x0
        lo_v = m if m < x1 else x1
        hi_v = 1.0 - m if 1.0 - m > x1 else x1
        if cu < lo_u or cu > hi_u or cv < lo_v or cv > hi_v:
            flags |= EDGE
            cu = clip(cu, lo_u, hi_u)
            cv = clip(cv, lo_v, hi_v)
        force = x2 + d2
        cap = float(sg["force_cap"])
        if force < 0.0 or force > cap:
            flags |= FORCE_LIMIT
            force = 0.0 if force < 0.0 else cap
        pos, ru, rv, normal = patch_frame(breaks_u, breaks_v, coeffs, cu, cv)
        if cu == x0 and cv == x1:
            pos_n = pos
            same = True
        else:
            pos_n = patch_point(breaks_u, breaks_v, coeffs, x0, x1)
        commanded = (cu, cv, force)
        # tool z into the surface (-n), x along the heading in the tangent plane
        if sg["motion"]:
            if st["has_heading"]:  # the last moving direction's (set by the tick)
                hd = st["heading"]
                h0, h1, h2 = hd[0], hd[1], hd[2]
            else:  # not moved yet: along the path's start direction
                g0, g1 = sg["start_dir"][0], sg["start_dir"][1]
                h0 = ru[0] * g0 + rv[0] * g1
                h1 = ru[1] * g0 + rv[1] * g1
                h2 = ru[2] * g0 + rv[2] * g1
        else:
            hd = sg["heading"]
            h0, h1, h2 = hd[0], hd[1], hd[2]
        quat = quat_tool_on_surface(h0, h1, h2, normal[0], normal[1], normal[2])
    o = out[0]
    vel = o["velocity"]
    if st["has_prev"]:
        v = pose_rate(st["prev_pos"], st["prev_quat"], pos, quat, cf["dt"])
        for j in range(6):
            vel[j] = v[j]
    else:
        for j in range(6):
            vel[j] = 0.0
    st["has_prev"] = True
    prev_pos = st["prev_pos"]
    prev_quat = st["prev_quat"]
    position = o["position"]
    nominal_position = o["nominal_position"]
    orientation = o["orientation"]
    out_normal = o["normal"]
    for j in range(3):
        prev_pos[j] = pos[j]
        position[j] = pos[j]
        nominal_position[j] = pos_n[j]
        out_normal[j] = normal[j]
    for j in range(4):
        prev_quat[j] = quat[j]
        orientation[j] = quat[j]
    return OK, flags, phase, path_time, nominal, (d0, d1, d2), commanded, force, same
