"""The study's two baseline conditions (Sec. V-B): ``divisible`` and ``manual``.

``csa run MODEL --condition divisible|manual (--trace FILE | --operator expert)`` comes
here through :func:`csa_cli.run.run_task`; the run directory has the corrective run's
layout (``summary.json``, ``input.csv``, ``log.mcap``, ``log.rrd``) and its summary the
same keys. See ``docs/conditions.md``.

divisible (shared control)
    The operator drives the tool *position* with a 3-axis position device at a static
    4:1 robot-to-input scaling, with a clutch (buttons bit 0: while held, device motion
    does not move the robot)::

        x_cmd = x_anchor + scaling * R_in (p - p_anchor)

    ``p`` the device position (m, device frame), ``R_in`` the task's
    ``input.rotation``; the anchors are re-taken at every clutch release. The robot
    sets the tool *orientation*: near the surface (within ``orient_far_m`` of it) from
    the closest surface normal (tool z into the surface, x along the heading of the
    nearest surface segment: its fixed ``heading``, or its direction of motion for
    ``motion`` segments), blended smoothly into the orientation of the nearest sample
    of the nominal path farther away. A commanded point *below* the surface (inside
    the domain) switches to hybrid control: a force set-point from the commanded
    penetration through a virtual stiffness, ``f = min(k_virtual * depth, force_cap)``,
    admittance along the normal, position in the tangent plane (see
    :class:`DivisibleConfig`). Higher button bits trigger the task events: bit 2 held
    = gripper closed, bit 3 held = tool (polisher) on; their edges fire
    ``gripper_close`` / ``gripper_open`` / ``tool_on`` / ``tool_off``.
manual
    No robot: a tracked hand (or hand-held tool) path, positions in the world in
    metres, is replayed at the control rate for the input-time and total-time
    measures. Quality is not scored (see :data:`MANUAL_QUALITY_NOTE`).

Input time (Eq. 9, both conditions): filtered speed of ``hand_position`` (the device
position, or the hand) above v_alpha = 0.01 m/s, computed with
:func:`csa_cli.report.measures.input_time_speed`, the function the report uses.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import run as R
from .core import executor as E
from .core.quality import batched
from .devices.base import BUTTON_CLUTCH, BUTTON_GRIPPER, BUTTON_TOOL
from .errors import CsaError, ExecutionError
from .learn import model_surface
from .report.measures import DEFAULT_FILTER_HZ, DEFAULT_V_ALPHA, DEVICE_RANGE_M

#: Sampling step (s) of the nominal reference path (orientation look-up, the expert).
REF_DT = 0.01
#: The measured tool counts as at the surface (scored) within this distance of it (m).
SCORE_DISTANCE = 0.01
#: Why the manual condition has no quality score.
MANUAL_QUALITY_NOTE = (
    "manual quality is not measured in simulation: a replayed hand path has no contact "
    "force, grasp or release, so polishing work, layup pressure and rivet insertion "
    "cannot be scored from it honestly"
)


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


# -- the nominal reference path ---------------------------------------------------------


@dataclass(frozen=True)
class Reference:
    """The nominal path, sampled every ``dt`` of nominal time (zero input).

    Attributes
    ----------
    dt : float
        s between samples; sample k is at nominal time k dt.
    segment : array of int, shape (n,)
    surface : array of bool, shape (n,)
        Sample of a surface segment.
    position : array, shape (n, 3)
        Tool point, world, m (on a surface: r(u, v)).
    orientation : array, shape (n, 4)
        [x, y, z, w].
    uv : array, shape (n, 2)
        Surface coordinates (NaN in free space).
    force : array, shape (n,)
        Nominal force set-point, N (0 in free space).
    heading : array, shape (n, 3)
        Surface samples: the unit heading the tool x axis follows (zeros in free space).
    force_cap : array, shape (n,)
        N, the sample's segment cap.
    starts : array of int, shape (n_segments + 1,)
        First sample of each segment; the last entry is n.
    names, modes : tuple of str
        Per segment.
    start_events, end_events : tuple of tuples of str
        Per segment.
    """

    dt: float
    segment: np.ndarray
    surface: np.ndarray
    position: np.ndarray
    orientation: np.ndarray
    uv: np.ndarray
    force: np.ndarray
    heading: np.ndarray
    force_cap: np.ndarray
    starts: np.ndarray
    names: tuple
    modes: tuple
    start_events: tuple
    end_events: tuple

    @property
    def duration(self) -> float:
        """Nominal time of the last sample, s."""
        return (len(self.segment) - 1) * self.dt


def nominal_reference(model, surface, dt: float = REF_DT) -> Reference:
    """Roll a model's nominal path out with zero input (see :class:`Reference`)."""
    task = model.task
    plans = E.plans_from_model(model)
    cfg = E.ExecutorConfig(dt=dt, input_rotation=task.input_rotation, edge_margin=task.edge_margin)
    cmds = E.Executor(plans, surface, cfg).run(np.zeros((0, 3)))
    n = len(cmds)
    seg = np.array([c.segment for c in cmds], dtype=np.int64)
    surf = np.array([c.mode == "surface" for c in cmds])
    pos = np.array([c.position for c in cmds], dtype=float)
    quat = np.array([c.orientation for c in cmds], dtype=float)
    uv = np.full((n, 2), np.nan)
    force = np.zeros(n)
    for k in np.flatnonzero(surf):
        uv[k] = cmds[k].commanded[:2]
        force[k] = cmds[k].commanded[2]
    starts = np.searchsorted(seg, np.arange(len(plans) + 1), side="left")
    heading = np.zeros((n, 3))
    cap = np.array([plans[s].force_cap for s in seg], dtype=float)
    for i, p in enumerate(plans):
        a, b = int(starts[i]), int(starts[i + 1])
        if p.mode != "surface" or b <= a:
            continue
        if p.orientation_mode == "motion":
            heading[a:b] = _motion_heading(pos[a:b], dt)
        else:
            heading[a:b] = np.asarray(p.heading, dtype=float)
    return Reference(
        dt=dt, segment=seg, surface=surf, position=pos, orientation=quat, uv=uv,
        force=force, heading=heading, force_cap=cap, starts=starts,
        names=tuple(p.name for p in plans), modes=tuple(p.mode for p in plans),
        start_events=tuple(tuple(p.start_events) for p in plans),
        end_events=tuple(tuple(p.end_events) for p in plans),
    )  # fmt: skip


def _motion_heading(pos: np.ndarray, dt: float) -> np.ndarray:
    """Unit direction of motion (m, 3) of a path; at rest, the nearest moving sample's."""
    if len(pos) < 2:
        return np.tile([1.0, 0.0, 0.0], (len(pos), 1))
    vel = np.gradient(pos, dt, axis=0)
    speed = np.linalg.norm(vel, axis=1)
    moving = np.flatnonzero(speed >= E.SPEED_EPS)
    if not len(moving):
        return np.tile([1.0, 0.0, 0.0], (len(pos), 1))
    idx = moving[np.clip(np.searchsorted(moving, np.arange(len(pos))), 0, len(moving) - 1)]
    return vel[idx] / speed[idx, None]


# -- device mapping and force model (pure) -----------------------------------------------


class ClutchMapping:
    """Device position -> commanded robot position with a clutch (relative mapping).

    ``x = x_anchor + scaling * R_in (p - p_anchor)`` while the clutch is released; while
    it is held the robot target stays where it was and the device may be re-centred;
    the anchors are re-taken when it is released (and at the first sample).

    Parameters
    ----------
    x0 : array, shape (3,)
        Robot target at the first sample, world, m.
    rotation : array, shape (3, 3)
        Device axes -> world.
    scaling : float
    """

    def __init__(self, x0, rotation, scaling: float):
        self.x_anchor = np.asarray(x0, dtype=float).copy()
        self.rs = float(scaling) * np.asarray(rotation, dtype=float)
        self.p_anchor: np.ndarray | None = None
        self.x = self.x_anchor.copy()

    def update(self, p, clutch: bool) -> np.ndarray:
        """The commanded robot position (3,) for device position ``p`` (3,), m."""
        p = np.asarray(p, dtype=float)
        if clutch:
            if self.p_anchor is not None:  # just pressed: freeze the target here
                self.x_anchor = self.x.copy()
                self.p_anchor = None
            return self.x
        if self.p_anchor is None:  # first sample or just released: re-anchor
            self.p_anchor = p.copy()
        self.x = self.x_anchor + self.rs @ (p - self.p_anchor)
        return self.x


def force_setpoint(depth: float, k_virtual: float, cap: float) -> tuple[float, bool]:
    """Normal-force set-point (N) of a commanded penetration ``depth`` (m) and whether
    the cap clipped it: ``min(k_virtual * max(depth, 0), cap)``."""
    f = k_virtual * max(float(depth), 0.0)
    if f > cap:
        return float(cap), True
    return f, False


def _smoothstep(x: float) -> float:
    x = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
    return x * x * x * (10.0 + x * (-15.0 + 6.0 * x))


def _nlerp(q0: np.ndarray, q1: np.ndarray, w: float) -> np.ndarray:
    """Normalised linear interpolation of two unit quaternions (arrays (4,)), the
    shorter way; on Python floats (numpy's calls on 4-vectors cost ~5 us a tick)."""
    if w <= 0.0:
        return q0
    if w >= 1.0:
        return q1
    a0, a1, a2, a3 = q0.tolist()
    b0, b1, b2, b3 = q1.tolist()
    if a0 * b0 + a1 * b1 + a2 * b2 + a3 * b3 < 0.0:
        b0, b1, b2, b3 = -b0, -b1, -b2, -b3
    v = 1.0 - w
    c0, c1, c2, c3 = v * a0 + w * b0, v * a1 + w * b1, v * a2 + w * b2, v * a3 + w * b3
    k = math.sqrt(c0 * c0 + c1 * c1 + c2 * c2 + c3 * c3)
    return np.array([c0 / k, c1 / k, c2 / k, c3 / k])


def surface_orientation(normal, heading) -> np.ndarray:
    """Tool quaternion with z into the surface (-normal), x along ``heading`` projected
    into the tangent plane (any tangent if the heading is along the normal). On Python
    floats: numpy's calls on 3-vectors cost the divisible loop ~30 us a tick."""
    from .core.frames import quat_tuple_from_axes

    n0, n1, n2 = (float(c) for c in normal)
    h0, h1, h2 = (float(c) for c in heading)
    d = h0 * n0 + h1 * n1 + h2 * n2
    x0, x1, x2 = h0 - d * n0, h1 - d * n1, h2 - d * n2
    nrm = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if nrm < 1e-9:
        a0, a1, a2 = (0.0, 1.0, 0.0) if abs(n1) < 0.9 else (1.0, 0.0, 0.0)
        d = a0 * n0 + a1 * n1 + a2 * n2
        x0, x1, x2 = a0 - d * n0, a1 - d * n1, a2 - d * n2
        nrm = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    return np.array(quat_tuple_from_axes((x0 / nrm, x1 / nrm, x2 / nrm), (-n0, -n1, -n2)))


class _Probe:
    """Closest surface point of a world point, seeded by the last answer; skipped for
    points farther than ``reach`` from the control net's bounding box."""

    def __init__(self, surface, reach: float):
        from .accel.spatial import SurfaceProbe
        from .core.surface import closest_point, point_frame

        self._closest_point, self._point_frame = closest_point, point_frame
        self.surface = surface
        pts = surface.control_points.reshape(-1, 3)
        self.lo, self.hi = pts.min(axis=0).tolist(), pts.max(axis=0).tolist()
        self.reach = reach
        self.seed = None
        # from a seed, the compiled twin of closest_point and point_frame (none: the
        # surface is not a bicubic net, or numba is missing)
        compiled = SurfaceProbe(surface)
        self._compiled = compiled if compiled.available else None

    def __call__(self, p):
        """(u, v, r, n, signed distance along n) or None (far, or off the domain)."""
        px, py, pz = float(p[0]), float(p[1]), float(p[2])
        (lx, ly, lz), (hx, hy, hz) = self.lo, self.hi
        gx = max(lx - px, px - hx, 0.0)
        gy = max(ly - py, py - hy, 0.0)
        gz = max(lz - pz, pz - hz, 0.0)
        if gx * gx + gy * gy + gz * gz > self.reach * self.reach:
            self.seed = None
            return None
        if self.seed is not None and self._compiled is not None:
            u, v, r, n, dist = self._compiled(px, py, pz, *self.seed)
            self.seed = (u, v)
            if not (0.0 < u < 1.0 and 0.0 < v < 1.0):
                return None
            return u, v, np.array(r), np.array(n), dist
        u, v, _ = self._closest_point(self.surface, (px, py, pz), self.seed)
        self.seed = (u, v)
        if not (0.0 < u < 1.0 and 0.0 < v < 1.0):
            return None
        r, _, _, n = self._point_frame(self.surface, u, v)
        return u, v, r, n, (px - r[0]) * n[0] + (py - r[1]) * n[1] + (pz - r[2]) * n[2]


class _Nearest:
    """Nearest sample of the nominal reference (all samples; surface samples)."""

    def __init__(self, ref: Reference):
        from .accel.spatial import NearestSample

        # (scipy's cKDTree.query costs ~50 us a call in the loop, its set-up; the
        # compiled grid ~4 us: two or three queries a tick)
        self.ref = ref
        self.tree = NearestSample(ref.position)
        self.surf_idx = np.flatnonzero(ref.surface)
        self.surf_tree = NearestSample(ref.position[self.surf_idx]) if len(self.surf_idx) else None

    def sample(self, p) -> int:
        return self.tree(p)

    def surface_sample(self, p) -> int:
        return int(self.surf_idx[self.surf_tree(p)])


# -- position input ------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class PositionSample:
    """One reading of a position input: ``position`` (3,) m, ``buttons`` bitmask."""

    t: float
    position: tuple
    buttons: int = 0
    seq: int = -1


class PositionTraceSource:
    """Replay the positions (px, py, pz) and buttons of a ``csa.trace/1`` file.

    Zero-order hold (the last row at or before the tick; the first row before it); the
    input ends after the last row, and so does the run.

    Raises
    ------
    CsaError
        The file has no position columns.
    """

    def __init__(self, path, condition: str, strict: bool = False):
        from .devices.trace import read_trace

        tr = read_trace(path, strict)
        if tr.positions is None:
            what = {"divisible": "device position in the device frame"}.get(
                condition, "hand position in the world"
            )
            if str(path).endswith(".mcap"):  # a run's log: its ticks' hand_position
                has = "this log has no hand or device position on every tick (hand_position)"
            else:
                has = "this trace has axes only (ax, ay, az)"
            raise CsaError(
                str(path),
                f"the {condition} condition needs a position trace: columns px, py, pz "
                f"({what}, m); {has}",
            )
        self.trace = tr
        self._t = tr.t.tolist()
        self._pos = [tuple(r) for r in tr.positions.tolist()]
        self._btn = tr.buttons.tolist()
        self.t_end = float(tr.t[-1])
        self.duration = self.t_end
        self._reads = 0

    def active(self, t: float) -> bool:
        return t <= self.t_end

    def read(self, t: float) -> PositionSample:
        from .devices.trace import hold_index

        self._reads += 1
        i = max(hold_index(self._t, t), 0)
        return PositionSample(t=self._t[i], position=self._pos[i], buttons=self._btn[i], seq=i)

    def observe(self, obs) -> None:
        pass

    def close(self) -> None:
        pass

    def info(self) -> dict[str, Any]:
        return {
            "kind": "trace",
            "name": self.trace.source,
            "profile": None,
            "trace_kind": self.trace.kind,
            "rows": len(self.trace),
            "duration_s": self.t_end,
            "counters": {"reads": self._reads},
        }


# -- the run ---------------------------------------------------------------------------------


class BaselineRun:
    """The divisible or manual condition (see the module docstring)."""

    def __init__(self, model, out: Path, opts):
        self.model = model
        self.out = out
        self.opts = opts
        self.progress_line = None  # a run.Progress, once a loop shows one
        self.task = model.task
        self.dt = 1.0 / self.task.control_rate
        self.surface = model_surface(model)
        self.divisible = DivisibleConfig()
        self.ref = nominal_reference(model, self.surface)
        self.nearest = _Nearest(self.ref)
        self.has_surface = bool(self.ref.surface.any())
        from .operators.baseline import BaselineExpertConfig

        self.expert_config = BaselineExpertConfig()
        self.until = getattr(opts, "until", None)
        self.log_writer = None  # a log writer process started beforehand (run_task)
        self.log_background = True  # the logs written by a writer process (logs_inline)

    # -- set-up ----------------------------------------------------------------------
    def config(self) -> dict:
        """The run's full configuration (written into every log)."""
        o = self.opts
        div = o.condition == "divisible"
        return {
            **R.base_config(self.model, self.out, o),
            "operator": {"kind": o.operator or "trace", "trace": o.trace,
                         "expert": asdict(o.expert) if o.operator == "expert" else None,
                         "baseline_expert": asdict(self.expert_config)
                         if o.operator == "expert" else None},
            "divisible": asdict(self.divisible) if div else None,
            "device": {"range_m": self.divisible.device_range_m,
                       "frame": "device (input.rotation maps it to the world)" if div
                       else "world (hand)"},
            "buttons": {"clutch": BUTTON_CLUTCH, "gripper": BUTTON_GRIPPER, "tool": BUTTON_TOOL}
            if div else None,
            "input_measure": {"v_alpha": DEFAULT_V_ALPHA, "filter_hz": DEFAULT_FILTER_HZ,
                              "position": "hand_position"},
            **R.tail_config(o),
        }  # fmt: skip

    def _source(self):
        o = self.opts
        if o.operator == "expert":
            from .operators import baseline as B

            if o.condition == "divisible":
                return B.DivisibleExpert(
                    self.task, self.surface, self.ref, o.expert, self.expert_config,
                    self.divisible, self.dt,
                )  # fmt: skip
            return B.ManualExpert(
                self.task, self.surface, self.ref, o.expert, self.expert_config, self.dt
            )
        src = PositionTraceSource(o.trace, o.condition, strict=o.strict)
        R.warn_if_logged_elsewhere(src.trace, self.model, o.condition)
        return src

    def _scene(self, cell):
        return R.build_scene(self.model, self.surface, cell)

    def _scorer(self):
        from .core.quality import scorer_for

        scn = self.task.scenario
        uv = None
        if self.task.name == "polishing" and "marked_region" in scn:  # the one that uses it
            uv = R._nominal_uv(E.plans_from_model(self.model))
        return scorer_for(self.task.name, scn, self.surface, uv)

    # -- the loop --------------------------------------------------------------------
    def execute(self) -> dict:
        from .devices.trace import TraceWriter

        cfg = self.config()
        source = self._source()
        R.drop_stale_logs(self.out, self.opts.formats)  # (the input is good: the run starts)
        divisible = self.opts.condition == "divisible"
        cell = self.cell = None
        logger = None
        self.scorer = None
        self.t_list: list[float] = []
        self.hand_list: list[tuple] = []
        writer = None
        outcome = self.outcome = R.Outcome()
        t_wall = time.perf_counter()
        try:
            with outcome:
                writer = TraceWriter(
                    self.out / "input.csv", axes=False, positions=True, buttons=True,
                    comments={"source": source.info()["name"], "task": self.task.name,
                              "condition": self.opts.condition,
                              "positions": "device, m" if divisible else "hand, world, m"},
                )  # fmt: skip
                if divisible:
                    cell = self.cell = R.build_cell(self.model, self.opts.gui, self.dt)
                if self.opts.formats:
                    from .logs.logger import RunLogger

                    logger = RunLogger(
                        self.out, cfg, self._scene(cell), self.opts.formats,
                        rerun_live=self.opts.rerun, background=self.log_background,
                        process=self.log_writer,
                    )  # fmt: skip
                    logger.wait_ready()  # the writer has opened the logs: the loop starts
                t_wall = time.perf_counter()  # the loop's wall time from here (as run.py)
                loop = self._divisible if divisible else self._manual
                outcome.status = loop(source, writer, logger, t_wall)
        finally:
            wall = time.perf_counter() - t_wall
            if writer is not None:
                R.close_input_record(writer, outcome)
            summary = self._summary(outcome.status, outcome.error, wall, cfg, source)
            if self.progress_line is not None:
                self.progress_line.finish(summary["total_time_s"], wall)
            R.write_record(self.out, summary, logger, (cell, source))
        outcome.reraise(summary)
        return summary

    def _stop(self, t: float, source, t_max: float) -> str | None:
        # --until first: replaying the log of a run cut at --until T with --until T, its
        # trace ends at T too, and the replay is cut there, as the run was
        if self.until is not None and t >= self.until:
            return "cut"
        if not source.active(t):
            return "completed"
        if t > t_max:
            return "timeout"
        return None

    def _t_max(self, source) -> float:
        d = getattr(source, "duration", None)
        return (d if d is not None else R.MAX_TIME_FACTOR * self.ref.duration) + 10.0

    def _manual(self, source, writer, logger, t_wall) -> str:
        """Replay the hand path: no robot, the hand is the tool."""
        dt = self.dt
        t_max = self._t_max(source)
        nan3, nan7 = np.full(3, np.nan), np.full(7, np.nan)
        k = 0
        progress = self.progress_line = R.Progress(t_max - 10.0) if self.opts.progress else None
        self.outcome.stop_at_tick()  # Ctrl-C: the loop stops between two ticks
        while True:
            if self.outcome.interrupt_requested:
                raise KeyboardInterrupt
            t = k * dt
            stop = self._stop(t, source, t_max)
            if stop is not None:
                return stop
            s = source.read(t)
            writer.write(t, buttons=s.buttons, positions=s.position)
            hand = np.asarray(s.position, dtype=float)
            self.t_list.append(t)
            self.hand_list.append(s.position)
            if logger is not None:
                i = self.nearest.sample(hand)
                seg = int(self.ref.segment[i])
                logger.tick(
                    t, segment=seg, segment_name=self.ref.names[seg], mode="free",
                    phase=math.nan, direction=0, rate=math.nan, input=(0.0, 0.0, 0.0),
                    buttons=s.buttons, input_stale=False, correction=nan3, nominal=nan3,
                    commanded=nan3, tool_position=hand, tool_orientation=np.full(4, np.nan),
                    commanded_position=nan3, nominal_position=self.ref.position[i], q=nan7,
                    dq=nan7, tau=nan7, wrench=np.full(6, np.nan), force_measured=math.nan,
                    force_setpoint=math.nan, flags=0, hand_position=hand,
                    correction_variables=("x", "y", "z"),
                )  # fmt: skip
            k += 1
            if progress is not None and t >= progress.next:
                progress.show(t, time.perf_counter() - t_wall)

    def _divisible(self, source, writer, logger, t_wall) -> str:
        """Divisible shared control in the pybullet cell."""
        from .logs.schema import FLAG_BITS
        from .logs.schema import POSE_RATE_HZ as pose_rate
        from .operators.expert import Observation
        from .sim import UnreachableError, ik_solve

        cell, ref, dc, dt = self.cell, self.ref, self.divisible, self.dt
        x0, q_start = ref.position[0].copy(), ref.orientation[0].copy()
        try:
            q0 = ik_solve(cell, x0, q_start)
        except UnreachableError as exc:
            raise ExecutionError(
                str(self.model.path), f"the task's first pose is unreachable ({exc})"
            ) from None
        cell.reset(q0)
        scorer = self._scorer()
        # surface scores: contact samples scored a batch at a time (ScoreBatch)
        scoring = batched(scorer, self.surface, R._compiled_closest(self.surface))
        self.scorer = scoring if scoring is not None else scorer
        score_add = scoring.add if scoring is not None else None
        mapping = ClutchMapping(x0, self.task.input_rotation, dc.scaling)
        probe = _Probe(self.surface, dc.orient_far_m) if self.has_surface else None
        tool_probe = _Probe(self.surface, SCORE_DISTANCE) if self.has_surface else None
        last_normal = np.array([0.0, 0.0, 1.0])
        if self.has_surface:
            last_normal = _first_surface_normal(ref, self.surface)
        tool_on = self.task.tool != "pad"
        buttons_prev = 0
        f_meas = 0.0
        t_max = self._t_max(source)
        a_ff = 1.0 - math.exp(-2.0 * math.pi * dc.ff_filter_hz * dt) if dc.ff_filter_hz > 0 else 1.0
        v_ff = np.zeros(3)
        prev_target = None
        prev_mode = None
        state = cell.measure()
        last_pose_k = None
        nan3 = np.full(3, np.nan)
        uv_last = (0.5, 0.5)
        k = 0
        progress = self.progress_line = R.Progress(t_max - 10.0) if self.opts.progress else None
        self.outcome.stop_at_tick()  # Ctrl-C: the loop stops between two ticks
        while True:
            if self.outcome.interrupt_requested:
                raise KeyboardInterrupt
            t = k * dt
            stop = self._stop(t, source, t_max)
            if stop is not None:
                return stop
            i_near = self.nearest.sample(state.tcp_pos)
            seg = int(ref.segment[i_near])
            source.observe(Observation(t, ref.names[seg], "free" if prev_mode is None
                                       else prev_mode, state.tcp_pos, f_meas))  # fmt: skip
            s = source.read(t)
            writer.write(t, buttons=s.buttons, positions=s.position)
            p_dev = np.asarray(s.position, dtype=float)
            self.t_list.append(t)
            self.hand_list.append(s.position)
            x_cmd = mapping.update(p_dev, bool(s.buttons & BUTTON_CLUTCH))
            # task events from the button edges
            changed = s.buttons ^ buttons_prev
            events = []
            if changed & BUTTON_GRIPPER:
                events.append("gripper_close" if s.buttons & BUTTON_GRIPPER else "gripper_open")
            if changed & BUTTON_TOOL:
                events.append("tool_on" if s.buttons & BUTTON_TOOL else "tool_off")
            buttons_prev = s.buttons
            for ev in events:
                # the gripper button makes events with any tool: only a gripper acts on them
                if cell.robot.fingers or not ev.startswith("gripper_"):
                    tool_on = R.apply_task_event(cell, scorer, ev, tool_on)
                if logger is not None:
                    logger.event(t, "task_event", {"event": ev, "buttons": s.buttons})
            # orientation and mode from the commanded point's closest surface point
            i_cmd = self.nearest.sample(x_cmd)
            quat = ref.orientation[i_cmd]
            hit = probe(x_cmd) if probe is not None else None
            mode, f_set, flags = "free", 0.0, 0
            target, normal = x_cmd, None
            if hit is not None:
                _, _, r, n, dist = hit
                j = self.nearest.surface_sample(r)
                w = _smoothstep((dc.orient_far_m - dist) / (dc.orient_far_m - dc.orient_near_m))
                quat = _nlerp(quat, surface_orientation(n, ref.heading[j]), w)
                if dist < 0.0:
                    mode, normal, target = "surface", n, r
                    f_set, capped = force_setpoint(-dist, dc.k_virtual, float(ref.force_cap[j]))
                    if capped:
                        flags |= FLAG_BITS["force_capped"]
            if prev_target is None or mode != prev_mode:
                v_ff = np.zeros(3)  # no feed-forward across a change of mode
            else:
                v_ff = v_ff + a_ff * ((target - prev_target) / dt - v_ff)
            prev_target, prev_mode = target, mode
            try:
                if mode == "surface":
                    res = cell.command_hybrid(target, quat, normal, f_set, v_ff)
                else:
                    res = cell.command_pose(target, quat, v_ff)
            except UnreachableError as exc:
                raise ExecutionError(
                    str(self.opts.trace or self.model.path),
                    f"t = {t:.3f} s: the commanded tool point is unreachable "
                    f"({exc.reason if hasattr(exc, 'reason') else exc})",
                ) from None
            state = cell.step()
            hit_tool = tool_probe(state.tcp_pos) if tool_probe is not None else None
            if hit_tool is not None:
                last_normal = hit_tool[3]
            elif normal is not None:
                last_normal = normal
            f_meas = state.normal_force(last_normal)
            if res.limits.any:
                flags |= R.LIMIT_ACTIVE
            if score_add is not None:
                near = hit_tool is not None and abs(hit_tool[4]) < SCORE_DISTANCE
                if near:
                    uv_last = hit_tool[:2]
                contact = near and f_meas > R.CONTACT_FORCE
                score_add(state.sequences[3], f_meas if near else 0.0, contact, tool_on, uv_last)
            if logger is not None:
                pose_k = math.floor(t * pose_rate + 1e-9)
                links = None
                if pose_k != last_pose_k:
                    links, last_pose_k = cell.link_poses(), pose_k
                seg_c = int(ref.segment[i_cmd])
                logger.tick(
                    t, links=links, segment=seg_c, segment_name=ref.names[seg_c], mode=mode,
                    phase=math.nan, direction=0, rate=math.nan,
                    input=np.clip(p_dev / dc.device_range_m, -1.0, 1.0), buttons=s.buttons,
                    input_stale=False, correction=nan3, nominal=ref.position[i_cmd],
                    commanded=x_cmd, correction_variables=("x", "y", "z"),
                    tool_position=state.tcp_pos, tool_orientation=state.tcp_quat,
                    commanded_position=target, nominal_position=ref.position[i_cmd],
                    q=state.q, dq=state.dq, tau=state.tau, wrench=state.wrench_world,
                    force_measured=f_meas, force_setpoint=f_set, flags=flags,
                    hand_position=p_dev,
                )  # fmt: skip
            k += 1
            if progress is not None and t >= progress.next:
                progress.show(t, time.perf_counter() - t_wall)

    def _summary(self, status, error, wall, cfg, source) -> dict:
        from .report.measures import input_time_speed

        n = len(self.t_list)
        total = n * self.dt
        input_time = None
        if n:
            input_time = input_time_speed(
                np.asarray(self.t_list), np.asarray(self.hand_list, dtype=float),
                DEFAULT_V_ALPHA, DEFAULT_FILTER_HZ,
            )  # fmt: skip
        manual = self.opts.condition == "manual"
        scorer = getattr(self, "scorer", None)
        quality = scorer.summary() if scorer is not None else None
        note = MANUAL_QUALITY_NOTE if manual else (
            None if quality is not None else "no scorer for this task")  # fmt: skip
        trace = self.out / "input.csv"
        return {
            "format": "csa.summary/1",
            "status": status,
            "error": error,
            "task": self.task.name,
            "condition": self.opts.condition,
            "total_time_s": total,
            "input_time_s": input_time,
            "input_threshold": DEFAULT_V_ALPHA,
            "input_criterion": f"|v| > {DEFAULT_V_ALPHA:g} m/s (hand_position, "
            f"{DEFAULT_FILTER_HZ:g} Hz low-pass)",
            "quality": quality,
            "quality_note": note,
            "passed": None if quality is None else bool(quality["passed"]),
            "ticks": n,
            "wall_time_s": wall,
            "real_time_factor": total / wall if wall > 0 else math.inf,
            "input_sha256": R._input_sha256(trace) if trace.exists() else None,
            "source": source.info(),
            "versions": cfg["versions"],
            "config": cfg,
        }


def _first_surface_normal(ref: Reference, surface) -> np.ndarray:
    from .core.surface import point_frame

    k = int(np.flatnonzero(ref.surface)[0])
    return point_frame(surface, float(ref.uv[k, 0]), float(ref.uv[k, 1]))[3]


__all__ = [
    "BUTTON_GRIPPER",
    "BUTTON_TOOL",
    "BaselineRun",
    "ClutchMapping",
    "DivisibleConfig",
    "PositionTraceSource",
    "Reference",
    "force_setpoint",
    "nominal_reference",
    "surface_orientation",
]
