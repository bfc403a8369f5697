"""One tick of corrective shared autonomy: nominal + correction (METHOD.md Eq. 1).

The :class:`Executor` is pure and deterministic: math on the learned DMPs
(:mod:`csa_cli.core.dmp`), the surface (:mod:`csa_cli.core.surface`), the correction
layer (:mod:`csa_cli.core.correction`) and the tool's frames
(:mod:`csa_cli.core.frames`). It never knows whether the input came from a file or a
hand, nor whether its command goes to pybullet or to a robot. Each
:meth:`Executor.tick` takes the operator input ``u`` in [-1, 1]^3 (device axes) and,
optionally, the measured normal force, and returns a :class:`Command`. Inputs are
trusted to be what the signatures say (validated where they enter: model and task
files, devices, the run loop).

What a tick does
----------------
1. **Input mapping.** Device axes -> world by the task's static ``input_rotation``.
   In free space the world components drive ``x, y, z``; on a surface the Eq. 6 frame
   (columns e_u, e_v, n) turns them into ``(u, v, force)``, with pushing *into* the
   surface (along -n) raising the force.
2. **Corrections** (Eq. 4, :func:`~csa_cli.core.correction.correction_step`): per
   variable, the critically damped system driven by ``scale * input``; a variable the
   segment does not correct (scale 0 or absent) gets no input, so bumps do nothing
   there.
3. **Execution rate** (Eq. 7, :func:`~csa_cli.core.correction.rate_from_correction`)
   from the correction direction against the forward nominal motion; a negative rate
   runs the segment's backward DMP (switching at the mirrored phase with the same state
   and reversed velocity), which stops at the segment's start (flag ``REVERSE_LIMIT``):
   reversal never leaves the segment.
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

How it is built
---------------
The tick itself is two module functions, :func:`tick` (steps 1-4 and then
:func:`pose`) and :func:`pose` (step 5 and the command's pose), in plain Python over
floats and float64 arrays: the mutable state is one record of the :data:`STATE`
dtype, the per-segment constants records of :data:`SEGMENT` and
:data:`~csa_cli.core.dmp.STEP` and a few arrays (direction table, orientation
waypoints, DMP forcing tables, the surface's patch net). Numba compiles these very
functions (:class:`csa_cli.accel.tick.CompiledExecutor`); interpreted, they are the
reference, and the two runs agree bit for bit. Segment transitions, events and the
first (cold) closest-point seed stay in Python in :class:`Executor`, calling the same
helpers.

Why this module is long: it is the method's execution contract in one place, the
description above, the configuration, the command and its flags, and the executor's
segment transitions, events and copies; the tick's maths is in :mod:`csa_cli.core.tick`.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from . import dmp as D
from .correction import INPUT_EPS
from .plans import (
    SPEED_EPS,
    SegmentPlan,
    direction_table,
    frozen,
    plans_from_model,
    record,
    segment_records,
    surface_frame_rows,
    with_directions,
)
from .surface import Surface, closest_point, closest_point_seed, point_at
from .tick import (
    COLLISION,
    CONFIG,
    DIRECTION_STEP,
    EDGE,
    FLAG_NAMES,
    FORCE_LIMIT,
    IGNORED,
    NEED_SEED,
    ONLOAD_TIMEOUT,
    ONLOADING,
    OUT,
    REVERSE_LIMIT,
    STATE,
    pose,
    tick,
)

__all__ = [
    "COLLISION",
    "DIRECTION_STEP",
    "EDGE",
    "FLAG_NAMES",
    "FORCE_LIMIT",
    "IGNORED",
    "INPUT_EPS",
    "ONLOAD_TIMEOUT",
    "ONLOADING",
    "REVERSE_LIMIT",
    "SPEED_EPS",
    "Command",
    "Executor",
    "ExecutorConfig",
    "SegmentPlan",
    "direction_table",
    "flag_names",
    "plans_from_model",
]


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


class Command(NamedTuple):
    """The executor's output for one tick (an immutable named tuple).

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


class Executor:
    """Runs a sequence of segment plans tick by tick (see the module docstring).

    Parameters
    ----------
    plans : list of SegmentPlan
        Three variables each (x, y, z in free space; u, v, force on a surface).
    surface : Surface or None
        The work piece's surface in world coordinates (required for surface segments).
    config : ExecutorConfig

    Notes
    -----
    :meth:`tick` calls the module functions :func:`tick` and :func:`pose` on the
    executor's records; :class:`csa_cli.accel.tick.CompiledExecutor` is this class calling
    the same functions compiled.
    """

    #: the tick's functions (compiled ones in csa_cli.accel.tick.CompiledExecutor)
    _tick = staticmethod(tick)
    _pose = staticmethod(pose)

    def __init__(self, plans, surface: Surface | None, config: ExecutorConfig):
        if any(p.mode == "surface" for p in plans) and surface is None:
            raise ValueError("surface segments need a surface")
        self.surface = surface
        self.config = config
        self._conf = conf = record(CONFIG)
        c = conf[0]
        c["dt"], c["edge_margin"], c["clearance"] = config.dt, config.edge_margin, config.clearance
        c["onload_fraction"], c["onload_timeout"] = config.onload_fraction, config.onload_timeout
        c["input_rotation"] = config.input_rotation
        frame_rows = surface_frame_rows(surface)  # rows e_u e_v n
        if surface is not None:
            c["frame_rows"] = frame_rows
            pts = surface.control_points.reshape(-1, 3)
            c["box_lo"], c["box_hi"] = pts.min(axis=0), pts.max(axis=0)
            net = surface.patches
        else:  # (no surface segment reads it)
            net = (frozen([0.0, 1.0]), frozen([0.0, 1.0]), frozen(np.zeros((1, 1, 3, 1, 1))))
        conf.setflags(write=False)
        self.plans = with_directions(plans, surface)
        self._state = record(STATE)
        self._out = record(OUT)
        self._bind_views()
        self._args = [
            (self._state, conf, *segment_records(p, float(config.dt), frame_rows), *net, self._out)
            for p in self.plans
        ]
        self.reset()

    def _bind_views(self) -> None:
        """Views of the fields the command reads (a record's fields are slow to read one
        by one from Python)."""
        self._state_fields = (self._state["t"], self._state["backward"])
        self._out_fields = tuple(
            self._out[name][0]
            for name in ("position", "nominal_position", "orientation", "normal", "velocity")
        )

    def __deepcopy__(self, memo) -> Executor:
        """A copy that runs on by itself from the same state: ticked alike, the copy and
        the original give the same commands bit for bit. The read-only constant arrays
        of the tick are shared, not copied (so the compiled tick takes the copy's as it
        takes the original's); numpy copies the command's field views as arrays of
        their own, so they are bound to the copy's records again."""
        for args in self._args:
            for a in args:
                if isinstance(a, np.ndarray) and not a.flags.writeable:
                    memo[id(a)] = a
        new = object.__new__(type(self))
        memo[id(self)] = new
        new.__dict__.update(copy.deepcopy(self.__dict__, memo))
        new._bind_views()
        return new

    def prepare(self) -> None:
        """Make ready, before the first tick, what a tick would otherwise make the first
        time it needs it, in the middle of a segment: the surface's seed table for a
        segment's first closest-point query (:func:`~csa_cli.core.surface.closest_point_seed`)
        and, compiled, the pose function that query calls (numba loads or compiles it on
        its first call). A live run then pays for neither between two ticks. The
        executor's own state is left as it is: the pose runs on copies of the records it
        may write (every writeable array of its arguments)."""
        if self.surface is not None:
            closest_point_seed(self.surface, self.surface.control_points[0, 0])
        args = [a.copy() if isinstance(a, np.ndarray) and a.flags.writeable else a
                for a in self._seg_args]  # fmt: skip
        self._pose(*args, 0)

    # -- state ---------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the start of the first segment, no correction."""
        self._state[0] = 0
        self.k = 0
        self.done = False
        self._prev_mode = None
        self._pending_events: list[str] = []
        self._start_segment(0, None)

    @property
    def t(self) -> float:
        """Executor time, s (ticks * dt)."""
        return float(self._state[0]["t"])

    @property
    def onload_done(self) -> bool:
        """The current surface segment's force on-loading is over (always, in free space)."""
        return bool(self._state[0]["onload_done"])

    @property
    def backward(self) -> bool:
        """The segment's backward DMP runs."""
        return bool(self._state[0]["backward"])

    @property
    def state(self) -> D.DMPState:
        """The nominal DMP's current state (a copy)."""
        st = self._state[0]
        return D.DMPState(float(st["s"]), st["x"].copy(), st["z"].copy())

    def _start_segment(self, k: int, start_x) -> None:
        plan = self.plans[k]
        self.k = k
        self.plan = plan
        self._seg_args = self._args[k]
        x0 = plan.forward.x0 if start_x is None else np.asarray(start_x, dtype=float)
        start = D.start_state(plan.forward, x0)  # validates the start
        st = self._state[0]
        st["s"], st["x"], st["z"] = start.s, start.x, start.z
        st["backward"] = False
        st["onload_done"] = plan.mode != "surface"
        st["onload_t"] = 0.0
        st["has_seed"] = False
        st["has_heading"] = False
        self._pending_events.extend(plan.start_events)
        if self._prev_mode is not None and self._prev_mode != plan.mode:
            st["has_prev"] = False  # no velocity feed-forward across a mode change
        self._prev_mode = plan.mode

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
        f = 0.0 if force_measured is None else float(force_measured)
        rate, finished, res = self._tick(
            *self._seg_args, float(u[0]), float(u[1]), float(u[2]), f,
            force_measured is not None, bool(hold),
        )  # fmt: skip
        if res[0] == NEED_SEED:
            res = self._seeded_pose(res[1])
        cmd = self._command(rate, res, events)
        if finished:
            # end events of this segment and start events of the next fire this tick
            self._finish_segment()
            cmd = cmd._replace(events=cmd.events + tuple(self._pending_events), done=self.done)
            self._pending_events = []
        return cmd

    def _seeded_pose(self, flags: int) -> tuple:
        """:func:`pose` again, after the first closest-point query of the segment was
        seeded (:func:`~csa_cli.core.surface.closest_point_seed`)."""
        st = self._state[0]
        st["seed"] = closest_point_seed(self.surface, self._out[0]["seed_point"])
        st["has_seed"] = True
        return self._pose(*self._seg_args, flags)

    def _hold(self, events) -> Command:
        """After the last segment: repeat the final command."""
        res = self._pose(*self._seg_args, 0)
        if res[0] == NEED_SEED:
            res = self._seeded_pose(res[1])
        return self._command(0.0, res, events)

    def _command(self, rate: float, res: tuple, events: tuple) -> Command:
        _, flags, phase, path_time, nominal, correction, commanded, force, same = res
        position, nominal_position, orientation, normal, velocity = self._out_fields
        position = position.copy()
        t, backward = self._state_fields
        return Command(
            float(t[0]),
            self.k,
            self.plan.mode,
            phase,
            path_time,
            -1 if backward[0] else 1,
            float(rate),
            nominal,
            correction,
            commanded,
            position,
            position if same else nominal_position.copy(),
            orientation.copy(),
            normal.copy() if self.plan.mode == "surface" else None,
            force,
            velocity.copy(),
            flags,
            events,
            self.done,
        )

    # -- transitions -----------------------------------------------------------------
    def _finish_segment(self) -> None:
        plan = self.plan
        self._pending_events.extend(plan.end_events)
        if self.k + 1 >= len(self.plans):
            self.done = True
            return
        nxt = self.plans[self.k + 1]
        st = self._state[0]
        x_end = np.array(st["x"])
        dy = st["dy"].tolist()
        dyd = st["dyd"].tolist()
        surf = self.surface
        new_dy, new_dyd = [0.0] * 3, [0.0] * 3
        if plan.mode == nxt.mode:
            # the DMP's residual at its end goes into the next start (nominal continuity)
            start = nxt.forward.x0 + (x_end - plan.forward.goal)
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
        elif plan.mode == "free":  # free -> surface
            corrected = x_end + np.array(dy)
            u, v, _ = closest_point(surf, corrected)
            start = nxt.forward.x0.copy()
            start[0], start[1] = u, v
        else:  # surface -> free
            m = self.config.edge_margin
            cu = min(max(x_end[0] + dy[0], min(m, x_end[0])), max(1.0 - m, x_end[0]))
            cv = min(max(x_end[1] + dy[1], min(m, x_end[1])), max(1.0 - m, x_end[1]))
            moved = np.subtract(point_at(surf, cu, cv), point_at(surf, x_end[0], x_end[1]))
            start = nxt.forward.x0 + moved
        st["dy"], st["dyd"] = new_dy, new_dyd
        self._start_segment(self.k + 1, start)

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
