"""The divisible condition (Sec. V-B): the operator drives the tool position, the robot
sets its orientation.

The operator moves a 3-axis position device at a static 4:1 robot-to-input scaling,
with a clutch (buttons bit 0: while held, device motion does not move the robot)::

    x_cmd = x_anchor + scaling * R_in (p - p_anchor)

``p`` the device position (m, device frame), ``R_in`` the task's ``input.rotation``;
the anchors are re-taken at every clutch release (:class:`~csa_cli.core.divisible.ClutchMapping`).
The robot sets the tool orientation: near the surface (within ``orient_far_m``) from the
closest surface normal (tool z into the surface, x along the heading of the nearest
surface sample of the nominal path), blended smoothly into the orientation of the
nearest nominal sample farther away. A commanded point *below* the surface switches to
hybrid control with a force set-point from the commanded penetration through a virtual
stiffness (:func:`~csa_cli.core.divisible.force_setpoint`). Button bit 2 held = gripper
closed, bit 3 held = tool on: their edges fire the task events.

Input time (Eq. 9): the filtered speed of the device position above v_alpha.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from ..core.divisible import ClutchMapping, force_setpoint, nlerp, smoothstep, surface_orientation
from ..core.executor import FORCE_LIMIT
from ..core.metrics import DEFAULT_FILTER_HZ, DEFAULT_V_ALPHA, DEVICE_RANGE_M
from ..devices.base import BUTTON_CLUTCH, BUTTON_GRIPPER, BUTTON_TOOL
from .base import CONTACT_FORCE, MAX_TIME_FACTOR, NAN3, Action, Condition

#: The measured tool counts as at the surface (scored) within this distance of it (m).
SCORE_DISTANCE = 0.01
#: Samples of the nominal path (10 ms each) behind and ahead of the tool's last nearest
#: sample within which its next one is searched (Divisible.tool_segment).
TRACK_WINDOW = (100, 400)


@dataclass(frozen=True)
class DivisibleConfig:
    """How the divisible condition maps the device to the robot (written into every log).

    Attributes
    ----------
    format : str
        Version of this block.
    scaling : float
        Robot displacement per device displacement (paper: 4:1).
    device_range_m : float
        Device half-range per axis, m (Force Dimension Omega 3: about 75 mm).
    k_virtual : float
        N/m: force set-point per metre of commanded penetration below the surface.
        The tools' own compliance (2e4 N/m) would turn 0.25 mm of hand jitter at 4:1
        into 5 N; the virtual stiffness makes 1 mm of device travel 4 N.
    orient_near_m, orient_far_m : float
        m above the surface: the surface-normal orientation is used fully below
        ``orient_near_m``, the nominal path's beyond ``orient_far_m``, blended between
        (smoothstep, normalised linear quaternion interpolation).
    ff_filter_hz : float
        Cut-off of the first-order low-pass on the velocity feed-forward (the commanded
        point's change per tick), so a coarsely sampled trace does not kick the robot.
    """

    format: str = "csa.divisible/1"
    scaling: float = 4.0
    device_range_m: float = DEVICE_RANGE_M
    k_virtual: float = 1000.0
    orient_near_m: float = 0.005
    orient_far_m: float = 0.03
    ff_filter_hz: float = 20.0


class SurfaceProbe:
    """Closest surface point of a world point, seeded by the last answer; skipped for
    points farther than ``reach`` from the control net's bounding box (the surface lies
    in its net's convex hull)."""

    def __init__(self, surface, reach: float):
        from ..accel.spatial import probe
        from ..core.surface import closest_point, point_frame

        self._closest_point, self._point_frame = closest_point, point_frame
        self._probe, self._net = probe, surface.patches
        self.surface = surface
        pts = surface.control_points.reshape(-1, 3)
        self.lo, self.hi = pts.min(axis=0).tolist(), pts.max(axis=0).tolist()
        self.reach = reach
        self.seed = None

    def __call__(self, p):
        """(u, v, r (3 floats), n (3 floats), signed distance along n) of ``p`` (3
        floats), or None (far, or off the domain)."""
        px, py, pz = float(p[0]), float(p[1]), float(p[2])
        (lx, ly, lz), (hx, hy, hz) = self.lo, self.hi
        gx = max(lx - px, px - hx, 0.0)
        gy = max(ly - py, py - hy, 0.0)
        gz = max(lz - pz, pz - hz, 0.0)
        if gx * gx + gy * gy + gz * gz > self.reach * self.reach:
            self.seed = None
            return None
        if self.seed is not None:
            u, v, r, n, dist = self._probe(*self._net, px, py, pz, *self.seed)
            self.seed = (u, v)
            if not (0.0 < u < 1.0 and 0.0 < v < 1.0):
                return None
            return u, v, r, n, dist
        u, v, _ = self._closest_point(self.surface, (px, py, pz), self.seed)
        self.seed = (u, v)
        if not (0.0 < u < 1.0 and 0.0 < v < 1.0):
            return None
        r, _, _, n = self._point_frame(self.surface, u, v)
        r, n = tuple(r.tolist()), tuple(n.tolist())
        return u, v, r, n, (px - r[0]) * n[0] + (py - r[1]) * n[1] + (pz - r[2]) * n[2]


class NearestSample:
    """Nearest sample of the nominal reference path (all samples; surface samples)."""

    def __init__(self, ref):
        from ..accel.spatial import NearestSample as Grid

        self.tree = Grid(ref.position)
        surf_idx = np.flatnonzero(ref.surface)
        self.surf_tree = Grid(ref.position[surf_idx]) if len(surf_idx) else None
        self._surf_idx = surf_idx.tolist()
        #: index (int) of the sample nearest to ``p`` (3 floats)
        self.sample = self.tree

    def surface_sample(self, p) -> int:
        """Index (int) of the surface sample nearest to ``p`` (3 floats)."""
        return self._surf_idx[self.surf_tree(p)]


class PositionInputTime:
    """The baseline conditions' input time (Eq. 9), from the positions they were given."""

    def __init__(self):
        self.t: list[float] = []
        self.position: list[tuple] = []

    def add(self, t: float, position) -> None:
        self.t.append(t)
        self.position.append(position)

    def fields(self, what: str) -> dict:
        from ..core.metrics import input_time_speed

        value = None
        if self.t:
            value = input_time_speed(
                np.asarray(self.t), np.asarray(self.position, dtype=float),
                DEFAULT_V_ALPHA, DEFAULT_FILTER_HZ,
            )  # fmt: skip
        return {
            "input_time_s": value,
            "input_threshold": DEFAULT_V_ALPHA,
            "input_criterion": f"|v| > {DEFAULT_V_ALPHA:g} m/s ({what}, "
            f"{DEFAULT_FILTER_HZ:g} Hz low-pass)",
        }


class PositionCondition(Condition):
    """What the two baseline conditions share: a position input that ends the run when
    it ends, the nominal reference path, the input time from the positions."""

    input_kind = "positions"
    #: What the position input is: the input criterion's, the input trace's comment and
    #: the help of a trace without positions.
    position_frame = ""
    position_comment = ""
    position_help = ""

    def __init__(self, run):
        super().__init__(run)
        self.ref = run.reference
        self.nearest = NearestSample(self.ref)
        self.inputs = PositionInputTime()
        self.source = None

    def begin(self, cell, scores, source) -> None:
        self.source = source

    def start_pose(self):
        return self.ref.position[0].copy(), self.ref.orientation[0].copy()

    def nominal_duration(self) -> float:
        return self.ref.duration

    def expected_duration(self, source) -> float:
        return self.time_limit(source) - 10.0

    def time_limit(self, source) -> float:
        d = getattr(source, "duration", None)
        return (d if d is not None else MAX_TIME_FACTOR * self.ref.duration) + 10.0

    def done(self, t):
        return None if self.source.active(t) else "completed"

    def unreachable(self, t, action, reason) -> str:
        return f"t = {t:.3f} s: the commanded tool point is unreachable ({reason})"

    def input_time(self, out) -> dict:
        return self.inputs.fields(self.position_frame)


class Divisible(PositionCondition):
    """Divisible shared control (see the module docstring)."""

    name = "divisible"
    position_frame = "hand_position"
    position_comment = "device, m"
    position_help = "device position in the device frame"

    def __init__(self, run):
        super().__init__(run)
        self.cfg = dc = DivisibleConfig()
        ref, surface = self.ref, run.surface
        self.has_surface = bool(ref.surface.any())
        self.mapping = ClutchMapping(ref.position[0].copy(), run.task.input_rotation, dc.scaling)
        self.probe = SurfaceProbe(surface, dc.orient_far_m) if self.has_surface else None
        self.tool_probe = SurfaceProbe(surface, SCORE_DISTANCE) if self.has_surface else None
        self.last_normal = np.array([0.0, 0.0, 1.0])
        if self.has_surface:
            from ..core.surface import point_frame

            k = int(np.flatnonzero(ref.surface)[0])
            self.last_normal = point_frame(surface, float(ref.uv[k, 0]), float(ref.uv[k, 1]))[3]
        dt = run.dt
        self.a_ff = (
            1.0 - math.exp(-2.0 * math.pi * dc.ff_filter_hz * dt) if dc.ff_filter_hz > 0 else 1.0
        )
        self.v_ff = (0.0, 0.0, 0.0)
        self.prev_target = self.prev_mode = None
        # the reference's per-sample values the tick looks up, as Python values
        self._orientation = ref.orientation.tolist()
        self._heading = ref.heading.tolist()
        self._force_cap = ref.force_cap.tolist()
        self._segment = ref.segment.tolist()
        self._position = ref.position.tolist()
        self._ref_position = np.ascontiguousarray(ref.position, dtype=np.float64)
        from ..accel.spatial import nearest_in_window

        self._nearest_in_window = nearest_in_window
        self.buttons_prev = 0
        self.force = 0.0
        self.uv_last = (0.5, 0.5)
        self.hit_tool = None
        self._tool_k = 0

    def config(self) -> dict:
        return {
            "divisible": asdict(self.cfg),
            "device": {"range_m": self.cfg.device_range_m,
                       "frame": "device (input.rotation maps it to the world)"},
            "buttons": {"clutch": BUTTON_CLUTCH, "gripper": BUTTON_GRIPPER, "tool": BUTTON_TOOL},
            "input_measure": {"v_alpha": DEFAULT_V_ALPHA, "filter_hz": DEFAULT_FILTER_HZ,
                              "position": "hand_position"},
        }  # fmt: skip

    def simulated_operator(self):
        from ..operators.baseline import DivisibleExpert

        r = self.run
        return DivisibleExpert(r.task, r.surface, self.ref, r.opts.expert, r.opts.baseline,
                               self.cfg, r.dt, r.world)  # fmt: skip

    def observation(self, t, state, force):
        from ..operators.expert import Observation

        seg = int(self.ref.segment[self.nearest.sample(state.tcp_pos)])
        mode = "free" if self.prev_mode is None else self.prev_mode
        return Observation(t, self.ref.names[seg], mode, state.tcp_pos, force)

    def step(self, t, sample, hold):
        dc = self.cfg
        p_dev = sample.position
        self.inputs.add(t, p_dev)
        buttons = sample.buttons
        x_cmd = self.mapping.update(p_dev, bool(buttons & BUTTON_CLUTCH))
        changed = buttons ^ self.buttons_prev  # task events from the button edges
        events = []
        if changed & BUTTON_GRIPPER:
            events.append("gripper_close" if buttons & BUTTON_GRIPPER else "gripper_open")
        if changed & BUTTON_TOOL:
            events.append("tool_on" if buttons & BUTTON_TOOL else "tool_off")
        self.buttons_prev = buttons
        # orientation and mode from the commanded point's closest surface point
        i_cmd = self.nearest.sample(x_cmd)
        quat = self._orientation[i_cmd]
        hit = self.probe(x_cmd) if self.probe is not None else None
        mode, f_set, flags = "free", 0.0, 0
        target, normal = x_cmd, None
        if hit is not None:
            _, _, r, n, dist = hit
            j = self.nearest.surface_sample(r)
            w = smoothstep((dc.orient_far_m - dist) / (dc.orient_far_m - dc.orient_near_m))
            quat = nlerp(quat, surface_orientation(n, self._heading[j]), w)
            if dist < 0.0:
                mode, normal, target = "surface", n, r
                f_set, capped = force_setpoint(-dist, dc.k_virtual, self._force_cap[j])
                if capped:
                    flags |= FORCE_LIMIT
        if self.prev_target is None or mode != self.prev_mode:
            v = (0.0, 0.0, 0.0)  # no feed-forward across a change of mode
        else:  # the first-order low-pass of the commanded point's velocity
            a, dt = self.a_ff, self.run.dt
            (v0, v1, v2), (x0, x1, x2), (p0, p1, p2) = self.v_ff, target, self.prev_target
            v = (
                v0 + a * ((x0 - p0) / dt - v0),
                v1 + a * ((x1 - p1) / dt - v1),
                v2 + a * ((x2 - p2) / dt - v2),
            )
        self.v_ff = v
        self.prev_target, self.prev_mode = target, mode
        return Action(
            mode, np.array(target), np.array(quat), None if normal is None else np.array(normal),
            f_set, np.array(v), tuple(events), flags, self._segment[i_cmd],
            {"i": i_cmd, "x": x_cmd, "p": p_dev},
        )  # fmt: skip

    def tool_segment(self, action, state) -> int:
        # the operator, not a plan, moves the tool: its segment is that of its nearest
        # sample of the nominal path, searched near the last one (TRACK_WINDOW), so that
        # a path that passes close to another part of itself is not taken for it
        lo = max(self._tool_k - TRACK_WINDOW[0], 0)
        hi = min(self._tool_k + TRACK_WINDOW[1], len(self._segment))
        x, y, z = state.tcp_pos.tolist()
        self._tool_k = int(self._nearest_in_window(self._ref_position, x, y, z, lo, hi))
        return self._segment[self._tool_k]

    def measured_force(self, action, state) -> float:
        hit = self.hit_tool = (
            self.tool_probe(state.tcp_pos) if self.tool_probe is not None else None
        )
        if hit is not None:
            self.last_normal = hit[3]
        elif action.normal is not None:
            self.last_normal = action.normal
        self.force = state.normal_force(self.last_normal)
        return self.force

    def score(self, k, action, state, force, scores) -> None:
        if not scores.samples_contact:
            return
        hit = self.hit_tool
        near = hit is not None and abs(hit[4]) < SCORE_DISTANCE
        if near:
            self.uv_last = hit[:2]
        contact = near and force > CONTACT_FORCE
        scores.add(state.tcp_pos, force if near else 0.0, contact, self.uv_last)

    def log_row(self, act, sample) -> tuple:
        i, x_cmd, p_dev = act.extra["i"], act.extra["x"], act.extra["p"]
        nominal = self._position[i]
        r = self.cfg.device_range_m
        d0, d1, d2 = p_dev
        device = (  # (NaN stays NaN)
            min(max(d0 / r, -1.0), 1.0),
            min(max(d1 / r, -1.0), 1.0),
            min(max(d2 / r, -1.0), 1.0),
        )
        return (
            act.segment, self.ref.names[act.segment], act.mode, math.nan, 0, math.nan,
            device, sample.buttons, False, NAN3, ("x", "y", "z"), nominal, x_cmd,
            act.position.tolist(), nominal, act.force_setpoint, p_dev,
        )  # fmt: skip
