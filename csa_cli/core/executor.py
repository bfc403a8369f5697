"""One tick of corrective shared autonomy: nominal + correction (METHOD.md Eq. 1).

The :class:`Executor` is pure and deterministic: math on the learned DMPs
(:mod:`csa_cli.core.dmp`), the surface (:mod:`csa_cli.core.surface`) and the
correction layer (:mod:`csa_cli.core.correction`). It never knows whether the input
came from a file or a hand, nor whether its command goes to pybullet or to a robot.
Each :meth:`Executor.tick` takes the operator input ``u`` in [-1, 1]^3 (device axes)
and, optionally, the measured normal force, and returns a :class:`Command`.

The tick runs at 1 kHz inside the simulation loop, so it works on Python floats and
tuples throughout (a numpy call on a 3-vector costs as much as a few dozen float
operations): the DMP state, the corrections, the surface queries
(:func:`~csa_cli.core.surface.frame_at`) and the orientation math; numpy arrays are
made only for the :class:`Command` it returns. Per-segment constants are prepared
once, when the executor is built. Inputs are trusted to be what the signatures say
(validated where they enter: model and task files, devices, the run loop).

What a tick does
----------------
1. **Input mapping.** Device axes -> world by the task's static ``input_rotation``.
   In free space the world components drive ``x, y, z``; on a surface the Eq. 6 frame
   (columns e_u, e_v, n) turns them into ``(u, v, force)``, with pushing *into* the
   surface (along -n) raising the force.
2. **Corrections** (Eq. 4): per variable, the critically damped system driven by
   ``scale * input``; a variable the segment does not correct (scale 0 or absent) gets
   no input, so bumps do nothing there.
3. **Execution rate** (Eq. 7) from the correction direction against the forward
   nominal motion; a negative rate runs the segment's backward DMP (switching at the
   mirrored phase with the same state and reversed velocity), which stops at the
   segment's start (flag ``REVERSE_LIMIT``): reversal never leaves the segment.
4. **Nominal** state: the DMP advanced by ``|rate| dt``; at the start of a surface
   segment the phase is held until the measured force reaches half the set-point
   (force on-loading, flag ``ONLOADING``) when a force is given.
5. **Commanded** state ``x = x_n + dy`` with validation, each change flagged:
   (u, v) kept ``edge_margin`` inside the domain (``EDGE``), the force in
   [0, force_cap] (``FORCE_LIMIT``), and in free segments next to a surface segment,
   corrections that would bring the tool closer to the surface than both the nominal
   and ``clearance`` are diminished along the normal (``COLLISION``); input on a
   variable whose scale is zero is reported (``IGNORED``).

Transitions (Sec. IV-E)
-----------------------
At a segment's end, for each variable of the next segment:

- **same variable, next scale > 0**: the correction state (dy, dy') carries on, so a
  held correction stays held (the next segment starts at the corrected state); any
  part beyond the next scale is moved into the DMP's start instead;
- **same variable, next scale 0** (a calibrated phase): the whole correction moves
  into the next DMP's start state, which the DMP's own dynamics bring back to the
  nominal path: no jump, and no correction at all in the calibrated phase;
- **free -> surface**: the (u, v) of the corrected contact point (closest point on the
  surface) becomes the surface DMP's start; the force starts at its nominal;
- **surface -> free**: the free DMP starts displaced by the move of the final
  corrected surface point r(u + du, v + dv) from the nominal one r(u, v);
- variables that are not continued (force <-> position) are not carried.

The residual of the previous DMP at its end (within the learning tolerance) is also
moved into the next start, so the nominal is continuous across boundaries.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from . import dmp as D
from .correction import discretise, rate_from_correction
from .frames import quat_tuple_from_axes
from .records import fast_constructor
from .surface import Surface, closest_point, frame_at, point_at, point_frame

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

#: Below this nominal speed (m/s; on a surface, of the surface point) the direction of
#: motion is taken from the last faster tick: at rest, and in the first ticks of a
#: segment where a learned DMP may creep either way, the direction is not defined.
SPEED_EPS = 1e-3
#: Input magnitudes below this count as no input (for the IGNORED flag).
INPUT_EPS = 1e-9


def flag_names(flags: int) -> list[str]:
    """Names of the bits set in ``flags``."""
    return [name for bit, name in FLAG_NAMES.items() if flags & bit]


@dataclass(frozen=True)
class ExecutorConfig:
    """Settings of the executor that are not in the model.

    Attributes
    ----------
    dt : float
        Control tick, s.
    input_rotation : array, shape (3, 3)
        Device axes -> world.
    edge_margin : float
        (u, v) margin kept from the domain edges by corrections.
    clearance : float
        m: free-space corrections near a surface may not bring the tool closer than
        min(nominal distance, clearance).
    onload_fraction : float
        Surface segments hold their phase until the measured force reaches this
        fraction of the set-point.
    onload_timeout : float
        s: after this the phase advances anyway (flag ONLOAD_TIMEOUT).
    """

    dt: float = 1e-3
    input_rotation: np.ndarray = None  # type: ignore[assignment]
    edge_margin: float = 0.02
    clearance: float = 0.002
    onload_fraction: float = 0.5
    onload_timeout: float = 3.0

    def __post_init__(self):
        r = np.eye(3) if self.input_rotation is None else np.asarray(self.input_rotation)
        object.__setattr__(self, "input_rotation", np.array(r, dtype=float))


@dataclass(frozen=True)
class SegmentPlan:
    """What the executor needs of one segment (built from a model segment).

    Attributes
    ----------
    name, mode : str
    forward, backward : DMP
    scale : tuple of 3 floats
        Correction at full input per variable (0: not correctable).
    stiffness : float
        k_c of the correction dynamics, 1/s^2.
    gamma : float
    force_cap : float
    orient_t, orient_q : arrays or None
        Free space orientation waypoints.
    orientation_mode : str or None
        "fixed" or "motion" on a surface.
    heading : array, shape (3,) or None
    start_events, end_events : tuple of str
    """

    name: str
    mode: str
    forward: D.DMP
    backward: D.DMP
    scale: tuple
    stiffness: float
    gamma: float
    force_cap: float
    orient_t: np.ndarray | None
    orient_q: np.ndarray | None
    orientation_mode: str | None
    heading: np.ndarray | None
    start_events: tuple
    end_events: tuple
    near_surface: bool = False
    heading_list: list | None = None
    #: Unit forward direction of the nominal path per DIRECTION_STEP of path time, in
    #: the correction frame (see :func:`direction_table`); rows are lists of 3 floats.
    directions: list | None = None

    def __post_init__(self):
        if self.heading is not None and self.heading_list is None:
            object.__setattr__(self, "heading_list", [float(c) for c in self.heading])


@dataclass(frozen=True, slots=True)
class Command:
    """The executor's output for one tick.

    Attributes
    ----------
    t : float
        Executor time, s (ticks * dt).
    segment : int
    mode : str
    phase : float
        Forward phase s in (0, 1] (mirrored while running backward).
    path_time : float
        Position along the segment's nominal path in seconds of nominal time.
    direction : int
        +1 forward, -1 backward.
    rate : float
        Execution rate in [-1, 1].
    nominal, correction, commanded : tuple of 3 floats
        In the segment's variables (x, y, z m; or u, v, force).
    position : array, shape (3,)
        Commanded tool-centre point, world, m (on a surface: r(u, v)).
    nominal_position : array, shape (3,)
    orientation : array, shape (4,)
        Commanded tool orientation [x, y, z, w].
    normal : array, shape (3,) or None
        Surface normal at the commanded (u, v) (surface mode).
    force_setpoint : float
        N (0 in free space).
    velocity : array, shape (6,)
        Feed-forward twist [v (m/s); w (rad/s)], world frame: the commanded pose's
        change over the last tick (zero on the first tick and across a mode change).
    flags : int
        Validation bits (see FLAG_NAMES).
    events : tuple of str
        Segment-boundary events fired this tick (gripper_close, tool_on, ...).
    done : bool
    """

    t: float
    segment: int
    mode: str
    phase: float
    path_time: float
    direction: int
    rate: float
    nominal: tuple
    correction: tuple
    commanded: tuple
    position: np.ndarray
    nominal_position: np.ndarray
    orientation: np.ndarray
    normal: np.ndarray | None
    force_setpoint: float
    velocity: np.ndarray
    flags: int
    events: tuple
    done: bool


# Command(...) without the frozen dataclass __init__ (fast_constructor); a test pins the
# twin's fields.
_CommandFields, _make_command = fast_constructor(Command)


#: Path-time step (s) of the nominal direction table.
DIRECTION_STEP = 0.01


def direction_table(plan: SegmentPlan, surface: Surface | None, frame_rows) -> list:
    """Forward direction of the nominal path along the segment, in the correction frame.

    The forward DMP is rolled out from its own start at ``DIRECTION_STEP``; each
    sample's velocity (free: world; surface: the world velocity of the surface point,
    in e_u, e_v components) is normalised. Where the path is (nearly) at rest, below
    ``SPEED_EPS``, the nearest moving sample's direction is used; a segment that never
    moves has no direction (rows of None), and the rate heuristic then leaves the rate
    at 1. Eq. 7 compares the operator's push with *this* direction: the way the task
    moves at this point of its path, not the DMP's transient back towards its path
    after a transition moved its start.
    """
    dmp = plan.forward
    n = int(math.ceil(dmp.duration / DIRECTION_STEP)) + 1
    _, x, xd = D.rollout(dmp, dmp.duration / (n - 1), n_steps=n)
    rows: list = []
    for k in range(n):
        if plan.mode == "free":
            v = xd[k].tolist()
        else:
            _, ru, rv, _ = point_frame(surface, float(x[k, 0]), float(x[k, 1]))
            w = ru * float(xd[k, 0]) + rv * float(xd[k, 1])
            eu, ev, _ = frame_rows
            v = [float(w @ eu), float(w @ ev), 0.0]
        speed = math.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
        rows.append([c / speed for c in v] if speed >= SPEED_EPS else None)
    moving = [k for k, r in enumerate(rows) if r is not None]
    if not moving:
        return rows
    filled, j = [], 0
    for k in range(n):  # nearest moving sample (ties: the earlier one)
        while j + 1 < len(moving) and abs(moving[j + 1] - k) < abs(moving[j] - k):
            j += 1
        filled.append(rows[moving[j]])
    return filled


def plans_from_model(model) -> list[SegmentPlan]:
    """Segment plans from a loaded :class:`~csa_cli.files.model_file.Model`."""
    plans = []
    segs = model.segments
    for i, seg in enumerate(segs):
        spec = seg.spec
        corr = spec.corrections
        scale = tuple(float(corr.scale.get(v, 0.0)) for v in spec.variables)
        stiffness = corr.stiffness if corr.stiffness is not None else 2.0 * seg.forward.alpha
        near = spec.mode == "free" and (
            (i > 0 and segs[i - 1].mode == "surface")
            or (i + 1 < len(segs) and segs[i + 1].mode == "surface")
        )
        plans.append(
            SegmentPlan(
                name=spec.name,
                mode=spec.mode,
                forward=D.prepare(seg.forward),
                backward=D.prepare(seg.backward),
                scale=scale,
                stiffness=float(stiffness),
                gamma=corr.gamma,
                force_cap=spec.force_cap,
                orient_t=seg.orient_t,
                orient_q=seg.orient_q,
                orientation_mode=spec.orientation_mode,
                heading=spec.heading,
                start_events=spec.start_events,
                end_events=spec.end_events,
                near_surface=near,
            )
        )
    return plans


class _Segment:
    """Per-segment constants of the tick in plain Python values, built once per plan.

    The tick reads these instead of the plan's arrays: 3-vector and quaternion math on
    Python floats costs a tenth of the same math on numpy arrays.
    """

    __slots__ = (
        "plan",
        "free",
        "surface",
        "near",
        "motion",
        "scale",
        "coeffs",
        "gamma",
        "force_cap",
        "fwd",
        "bwd",
        "fwd_duration",
        "fwd_s_end",
        "t_fwd",
        "t_bwd",
        "bwd_duration",
        "bwd_a_s",
        "directions",
        "headings",
        "orient_t",
        "orient_q",
        "heading",
        "start_dir",
    )

    def __init__(self, plan: SegmentPlan, coeffs: tuple, frame_rows):
        f, b = plan.forward, plan.backward
        self.plan = plan
        self.free = plan.mode == "free"
        self.surface = plan.mode == "surface"
        self.near = plan.near_surface
        self.motion = plan.orientation_mode == "motion"
        self.scale = tuple(float(c) for c in plan.scale)
        self.coeffs = coeffs
        self.gamma = float(plan.gamma)
        self.force_cap = float(plan.force_cap)
        self.fwd, self.bwd = f, b
        self.fwd_duration = f.duration
        self.fwd_s_end = f.s_end
        # path time: forward t = t_fwd ln(s); backward t = T + t_bwd ln(s)
        self.t_fwd = -f.duration / f.a_s
        self.t_bwd = b.duration / b.a_s
        self.bwd_duration, self.bwd_a_s = b.duration, b.a_s
        self.directions = plan.directions
        # motion-aligned tool on a surface: the heading (world) of each direction row
        self.headings = None
        if self.surface and self.motion:
            eu, ev, _ = frame_rows
            self.headings = [
                None if d is None
                else (d[0] * eu[0] + d[1] * ev[0], d[0] * eu[1] + d[1] * ev[1],
                      d[0] * eu[2] + d[1] * ev[2])
                for d in plan.directions
            ]  # fmt: skip
        self.orient_t = self.orient_q = None
        if plan.orient_t is not None:
            self.orient_t = [float(t) for t in plan.orient_t]
            qs = [tuple(float(c) for c in q) for q in plan.orient_q]
            pairs = []
            for q0, q1 in zip(qs[:-1], qs[1:], strict=True):
                if q0[0] * q1[0] + q0[1] * q1[1] + q0[2] * q1[2] + q0[3] * q1[3] < 0.0:
                    q1 = (-q1[0], -q1[1], -q1[2], -q1[3])  # the shorter way round
                pairs.append((q0, q1))
            self.orient_q = pairs
        self.heading = None if plan.heading_list is None else tuple(plan.heading_list)
        g = (f.goal - f.x0).tolist()
        self.start_dir = (g[0], g[1]) if len(g) >= 2 else None


class Executor:
    """Runs a sequence of segment plans tick by tick (see the module docstring).

    Parameters
    ----------
    plans : list of SegmentPlan
    surface : Surface or None
        The work piece's surface in world coordinates (required for surface segments).
    config : ExecutorConfig

    Notes
    -----
    The tick works on Python floats and tuples (the DMP state, the corrections, the
    previous pose) and builds numpy arrays only for the :class:`Command` it returns;
    per-segment constants are prepared here, once (:class:`_Segment`).
    """

    def __init__(self, plans, surface: Surface | None, config: ExecutorConfig):
        if any(p.mode == "surface" for p in plans) and surface is None:
            raise ValueError("surface segments need a surface")
        self.plans = list(plans)
        self.surface = surface
        self.config = config
        self._dt = float(config.dt)
        self._rin = tuple(tuple(map(float, row)) for row in config.input_rotation)
        self._frame_t = None
        if surface is not None:
            f = np.asarray(surface.frame, dtype=float)
            self._frame_t = [list(map(float, f[:, k])) for k in range(3)]  # rows e_u e_v n
            # the surface lies inside the convex hull of its control net, so a point
            # farther than the clearance from the net's bounding box cannot touch it
            pts = surface.control_points.reshape(-1, 3)
            self._box = (pts.min(axis=0).tolist(), pts.max(axis=0).tolist())
        frame_rows = self._frame_t
        self.plans = [
            p if p.directions is not None
            else dataclasses.replace(p, directions=direction_table(p, surface, frame_rows))
            for p in self.plans
        ]  # fmt: skip
        self._coeffs = {}
        self._segs = [_Segment(p, self._coeff(p.stiffness), frame_rows) for p in self.plans]
        self.reset()

    # -- state ---------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the start of the first segment, no correction."""
        self.t = 0.0
        self.k = 0
        self.done = False
        self.dy = [0.0, 0.0, 0.0]
        self.dyd = [0.0, 0.0, 0.0]
        self._prev_pos = None
        self._prev_quat = None
        self._prev_mode = None
        self._pending_events: list[str] = []
        self._start_segment(0, None)

    @property
    def state(self) -> D.DMPState:
        """The nominal DMP's current state (a copy; the tick keeps it as Python floats)."""
        return D.DMPState(self._s, np.array(self._x), np.array(self._z))

    def _coeff(self, stiffness: float):
        c = self._coeffs.get(stiffness)
        if c is None:
            c = self._coeffs[stiffness] = discretise(stiffness, self.config.dt)
        return c

    def _start_segment(self, k: int, start_x) -> None:
        plan = self.plans[k]
        self.k = k
        self.plan = plan
        self._seg = self._segs[k]
        self.backward = False
        x0 = plan.forward.x0 if start_x is None else np.asarray(start_x, dtype=float)
        st = D.start_state(plan.forward, x0)  # validates the start
        self._s, self._x, self._z = float(st.s), st.x.tolist(), st.z.tolist()
        self.onload_done = plan.mode != "surface"
        self.onload_t = 0.0
        self.uv_seed = None
        self.heading_cache = None
        self._pending_events.extend(plan.start_events)
        if self._prev_mode is not None and self._prev_mode != plan.mode:
            self._prev_pos = None  # no velocity feed-forward across a mode change
        self._prev_mode = plan.mode

    # -- helpers -------------------------------------------------------------------
    def _switch(self) -> None:
        """Swap between the forward and backward DMP at the same point of the path."""
        seg = self._seg
        cur = seg.bwd if self.backward else seg.fwd
        nxt = seg.fwd if self.backward else seg.bwd
        # D.velocity, D.mirror_phase and D.start_state on floats: the same arithmetic
        iv = 1.0 / cur.duration
        tau = nxt.duration
        self._z = [tau * -(iv * z) for z in self._z]
        self._s = D.mirror_phase(cur, self._s)
        self.backward = not self.backward

    def _orientation_free(self, path_time: float) -> tuple:
        seg = self._seg
        tw = seg.orient_t
        j = bisect.bisect_right(tw, path_time) - 1
        last = len(tw) - 2
        j = 0 if j < 0 else (last if j > last else j)
        s = (path_time - tw[j]) / (tw[j + 1] - tw[j])
        s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
        p = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
        (a0, a1, a2, a3), (b0, b1, b2, b3) = seg.orient_q[j]
        r = 1.0 - p
        q0, q1, q2, q3 = r * a0 + p * b0, r * a1 + p * b1, r * a2 + p * b2, r * a3 + p * b3
        n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        return q0 / n, q1 / n, q2 / n, q3 / n

    # -- the tick --------------------------------------------------------------------
    def tick(
        self, u=(0.0, 0.0, 0.0), force_measured: float | None = None, hold: bool = False
    ) -> Command:
        """Advance one control tick.

        Parameters
        ----------
        u : sequence of 3 floats
            Operator input (device axes), each in [-1, 1] (clipped).
        force_measured : float, optional
            Measured normal force, N (pressing > 0); enables force on-loading.
        hold : bool
            Pause the phase this tick (rate 0; e.g. a released dead-man switch); the
            corrections still evolve (towards zero when the input is zero).

        Returns
        -------
        Command
        """
        pending = self._pending_events
        if pending:
            self._pending_events = []
            events = tuple(pending)
        else:
            events = ()
        if self.done:
            return self._hold(events)
        dt = self._dt
        seg = self._seg
        flags = 0
        # input: clip, device axes -> world -> the segment's correction frame
        u0, u1, u2 = float(u[0]), float(u[1]), float(u[2])
        u0 = -1.0 if u0 < -1.0 else (1.0 if u0 > 1.0 else u0)
        u1 = -1.0 if u1 < -1.0 else (1.0 if u1 > 1.0 else u1)
        u2 = -1.0 if u2 < -1.0 else (1.0 if u2 > 1.0 else u2)
        r0, r1, r2 = self._rin
        w0 = r0[0] * u0 + r0[1] * u1 + r0[2] * u2
        w1 = r1[0] * u0 + r1[1] * u1 + r1[2] * u2
        w2 = r2[0] * u0 + r2[1] * u1 + r2[2] * u2
        if seg.free:
            c0, c1, c2 = w0, w1, w2
        else:
            eu, ev, n = self._frame_t
            c0 = eu[0] * w0 + eu[1] * w1 + eu[2] * w2
            c1 = ev[0] * w0 + ev[1] * w1 + ev[2] * w2
            c2 = -(n[0] * w0 + n[1] * w1 + n[2] * w2)  # into the surface = more force

        # corrections, Eq. 4: target = scale * input where correctable
        s0, s1, s2 = seg.scale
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
        # (correction_step, inlined: this runs every tick)
        p00, p01, p10, p11, g0, g1 = seg.coeffs
        dy = self.dy
        dyd = self.dyd
        y0, y1, y2 = dy
        v0, v1, v2 = dyd
        d0 = p00 * y0 + p01 * v0 + g0 * t0
        d1 = p00 * y1 + p01 * v1 + g0 * t1
        d2 = p00 * y2 + p01 * v2 + g0 * t2
        dyd[0] = p10 * y0 + p11 * v0 + g1 * t0
        dyd[1] = p10 * y1 + p11 * v1 + g1 * t1
        dyd[2] = p10 * y2 + p11 * v2 + g1 * t2
        # rounding guard: |dy| <= the largest scale it was driven by
        if s0 > 0.0:
            d0 = s0 if d0 > s0 else (-s0 if d0 < -s0 else d0)
        if s1 > 0.0:
            d1 = s1 if d1 > s1 else (-s1 if d1 < -s1 else d1)
        if s2 > 0.0:
            d2 = s2 if d2 > s2 else (-s2 if d2 < -s2 else d2)
        dy[0] = d0
        dy[1] = d1
        dy[2] = d2

        # execution rate, Eq. 7, against the forward direction of the nominal path here;
        # path time: seconds of nominal time from the segment's start (D.time_of_phase)
        if self.backward:
            path_time = seg.fwd_duration + seg.t_bwd * math.log(self._s)
        else:
            path_time = seg.t_fwd * math.log(self._s)
        table = seg.directions
        k = int(path_time / DIRECTION_STEP + 0.5)
        k = 0 if k < 0 else (len(table) - 1 if k >= len(table) else k)
        direction = table[k]
        rate = 1.0
        if direction is not None:
            if seg.headings is not None:  # the heading follows the path
                self.heading_cache = seg.headings[k]
            gamma = seg.gamma
            if gamma > 0.0:
                f0 = d0 / s0 if s0 > 0.0 else 0.0
                f1 = d1 / s1 if s1 > 0.0 else 0.0
                f2 = d2 / s2 if s2 > 0.0 else 0.0
                nrm = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
                if nrm > 1.0:
                    f0, f1, f2 = f0 / nrm, f1 / nrm, f2 / nrm
                rate = rate_from_correction(direction, (f0, f1, f2), gamma)

        # force on-loading: hold the phase until contact force builds
        if not self.onload_done:
            f_set = self._x[2] + d2
            if force_measured is None or force_measured >= self.config.onload_fraction * f_set:
                self.onload_done = True
            elif self.onload_t >= self.config.onload_timeout:
                self.onload_done = True
                flags |= ONLOAD_TIMEOUT
            else:
                self.onload_t += dt
                flags |= ONLOADING
                rate = 0.0

        if hold:
            rate = 0.0

        # advance the nominal
        finished = False
        if rate < 0.0:
            if not self.backward:
                self._switch()
        elif rate > 0.0 and self.backward:
            self._switch()
        if rate != 0.0:
            if self.backward:
                # time to the segment's start (D.time_of_phase, inlined)
                left = seg.bwd_duration - (-seg.bwd_duration * math.log(self._s)) / seg.bwd_a_s
                if left <= 0.0:  # back at the segment's start: stop there
                    flags |= REVERSE_LIMIT
                    rate = 0.0
                else:
                    if -rate * dt > left:  # land exactly on the start
                        rate = -left / dt
                        flags |= REVERSE_LIMIT
                    h = dt * -rate
                    if h > 0.0:  # (as D.step: a step that underflows to 0 is no step)
                        self._s = D.advance(seg.bwd, self._s, self._x, self._z, h)
            else:
                h = dt * rate
                if h > 0.0:
                    self._s = D.advance(seg.fwd, self._s, self._x, self._z, h)
                finished = self._s <= seg.fwd_s_end
        self.t += dt
        cmd = self._command(rate, flags, events)
        if finished:
            # end events of this segment and start events of the next fire this tick
            self._finish_segment()
            cmd = dataclasses.replace(
                cmd, events=cmd.events + tuple(self._pending_events), done=self.done
            )
            self._pending_events = []
        return cmd

    def _command(self, rate: float, flags: int, events: tuple) -> Command:
        seg, cfg = self._seg, self.config
        x0, x1, x2 = self._x
        d0, d1, d2 = self.dy
        nominal = (x0, x1, x2)
        backward = self.backward
        if backward:  # path time as in tick; the phase as the forward DMP's
            path_time = seg.fwd_duration + seg.t_bwd * math.log(self._s)
            phase = D.mirror_phase(seg.bwd, self._s)
        else:
            path_time = seg.t_fwd * math.log(self._s)
            phase = self._s
        if seg.free:
            pos = (x0 + d0, x1 + d1, x2 + d2)
            if seg.near:
                pos, hit = self._diminish(nominal, pos)
                if hit:
                    flags |= COLLISION
            commanded = pos
            quat = self._orientation_free(path_time)
            force = 0.0
            pos_n = nominal
            normal = None
        else:
            m = cfg.edge_margin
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
            cap = seg.force_cap
            if force < 0.0 or force > cap:
                flags |= FORCE_LIMIT
                force = 0.0 if force < 0.0 else cap
            pos, ru, rv, n = frame_at(self.surface, cu, cv)
            if cu == x0 and cv == x1:
                pos_n = pos
            else:
                pos_n = point_at(self.surface, x0, x1)
            commanded = (cu, cv, force)
            quat = self._orientation_surface(n, ru, rv)
            normal = np.array(n)
        dt = cfg.dt
        prev = self._prev_pos
        if prev is None:
            vel = np.zeros(6)
        else:
            # angular velocity (small angle): q1 * conj(q0) takes q0 to q1, world frame
            x0, y0, z0, w0 = self._prev_quat
            x1, y1, z1, w1 = quat
            if x0 * x1 + y0 * y1 + z0 * z1 + w0 * w1 < 0.0:
                x1, y1, z1, w1 = -x1, -y1, -z1, -w1
            vel = np.array((
                (pos[0] - prev[0]) / dt,
                (pos[1] - prev[1]) / dt,
                (pos[2] - prev[2]) / dt,
                2.0 * (w0 * x1 - x0 * w1 - (y1 * z0 - z1 * y0)) / dt,
                2.0 * (w0 * y1 - y0 * w1 - (z1 * x0 - x1 * z0)) / dt,
                2.0 * (w0 * z1 - z0 * w1 - (x1 * y0 - y1 * x0)) / dt,
            ))  # fmt: skip
        self._prev_pos = pos
        self._prev_quat = quat
        position = np.array(pos)
        return _make_command(
            self.t,
            self.k,
            seg.plan.mode,
            phase,
            path_time,
            -1 if backward else 1,
            rate,
            nominal,
            (d0, d1, d2),
            commanded,
            position,
            position if pos_n is pos else np.array(pos_n),
            np.array(quat),
            normal,
            force,
            vel,
            flags,
            events,
            self.done,
        )

    def _orientation_surface(self, n, ru, rv) -> tuple:
        """Tool z into the surface (-n), x along the heading in the tangent plane."""
        seg = self._seg
        if seg.motion:
            h = self.heading_cache  # the last moving direction's (set by the tick)
            if h is None:  # not moved yet: along the path's start direction
                g0, g1 = seg.start_dir
                h = (ru[0] * g0 + rv[0] * g1, ru[1] * g0 + rv[1] * g1, ru[2] * g0 + rv[2] * g1)
        else:
            h = seg.heading
        n0, n1, n2 = n
        hn = h[0] * n0 + h[1] * n1 + h[2] * n2
        x0, x1, x2 = h[0] - hn * n0, h[1] - hn * n1, h[2] - hn * n2
        norm = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        if norm < 1e-9:  # heading along the normal: any tangent will do
            a0, a1, a2 = (0.0, 1.0, 0.0) if abs(n1) < 0.9 else (1.0, 0.0, 0.0)
            an = a0 * n0 + a1 * n1 + a2 * n2
            x0, x1, x2 = a0 - an * n0, a1 - an * n1, a2 - an * n2
            norm = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
        return quat_tuple_from_axes((x0 / norm, x1 / norm, x2 / norm), (-n0, -n1, -n2))

    def _diminish(self, pos_n: tuple, pos: tuple):
        """Limit a free-space correction that would bring the tool into the surface."""
        (lx, ly, lz), (hx, hy, hz) = self._box
        px, py, pz = pos
        gx = lx - px if px < lx else (px - hx if px > hx else 0.0)
        gy = ly - py if py < ly else (py - hy if py > hy else 0.0)
        gz = lz - pz if pz < lz else (pz - hz if pz > hz else 0.0)
        if (
            gx * gx + gy * gy + gz * gz > self.config.clearance**2
        ):  # out of reach of the surface: nothing to do
            return pos, False
        surf = self.surface
        u, v, _ = closest_point(surf, pos, self.uv_seed)
        self.uv_seed = (u, v)
        if not (0.0 < u < 1.0 and 0.0 < v < 1.0):
            return pos, False
        r, _, _, n = frame_at(surf, u, v)
        n0, n1, n2 = n
        d_c = (pos[0] - r[0]) * n0 + (pos[1] - r[1]) * n1 + (pos[2] - r[2]) * n2
        d_n = (pos_n[0] - r[0]) * n0 + (pos_n[1] - r[1]) * n1 + (pos_n[2] - r[2]) * n2
        d_min = min(d_n, self.config.clearance)
        if d_c >= d_min:
            return pos, False
        k = d_min - d_c
        return (pos[0] + k * n0, pos[1] + k * n1, pos[2] + k * n2), True

    # -- transitions -----------------------------------------------------------------
    def _finish_segment(self) -> None:
        plan = self.plan
        self._pending_events.extend(plan.end_events)
        if self.k + 1 >= len(self.plans):
            self.done = True
            return
        nxt = self.plans[self.k + 1]
        x_end = np.array(self._x)
        dy = list(self.dy)
        dyd = list(self.dyd)
        surf = self.surface
        if plan.mode == nxt.mode:
            # the DMP's residual at its end goes into the next start (nominal continuity)
            start = nxt.forward.x0 + (x_end - plan.forward.goal)
            new_dy, new_dyd = [0.0] * 3, [0.0] * 3
            for k in range(3):
                s = nxt.scale[k]
                if s > 0.0:
                    keep = min(max(dy[k], -s), s)
                    new_dy[k], new_dyd[k] = keep, dyd[k]
                    start[k] += dy[k] - keep
                else:
                    start[k] += dy[k]  # calibrated phase: the DMP brings it back
            if nxt.mode == "surface":
                start[:2] = np.clip(start[:2], 0.0, 1.0)
            self.dy, self.dyd = new_dy, new_dyd
        elif plan.mode == "free":  # free -> surface
            corrected = x_end + np.array(dy)
            u, v, _ = closest_point(surf, corrected)
            start = nxt.forward.x0.copy()
            start[0], start[1] = u, v
            self.dy, self.dyd = [0.0] * 3, [0.0] * 3
        else:  # surface -> free
            m = self.config.edge_margin
            cu = min(max(x_end[0] + dy[0], min(m, x_end[0])), max(1.0 - m, x_end[0]))
            cv = min(max(x_end[1] + dy[1], min(m, x_end[1])), max(1.0 - m, x_end[1]))
            moved = np.subtract(point_at(surf, cu, cv), point_at(surf, x_end[0], x_end[1]))
            start = nxt.forward.x0 + moved
            self.dy, self.dyd = [0.0] * 3, [0.0] * 3
        self._start_segment(self.k + 1, start)

    def _hold(self, events) -> Command:
        """After the last segment: repeat the final command."""
        return self._command(0.0, 0, events)

    # -- convenience -------------------------------------------------------------------
    def run(self, inputs, forces=None, max_ticks: int | None = None) -> list[Command]:
        """Tick through an input sequence (offline use and tests).

        Parameters
        ----------
        inputs : callable or array
            ``inputs(k)`` -> 3 floats for tick k, or an array (n, 3) (zeros after it).
        forces : callable, optional
            ``forces(command)`` -> measured force for the next tick.
        max_ticks : int, optional
            Stop after this many ticks (default: until done).
        """
        out: list[Command] = []
        arr = None if callable(inputs) else np.asarray(inputs, dtype=float)
        k = 0
        f_meas = None
        while not self.done and (max_ticks is None or k < max_ticks):
            if arr is not None:
                u = arr[k] if k < len(arr) else (0.0, 0.0, 0.0)
            else:
                u = inputs(k)
            cmd = self.tick(u, f_meas)
            if forces is not None:
                f_meas = forces(cmd)
            out.append(cmd)
            k += 1
        return out
