"""The simulated expert for the two baseline conditions (position input, Sec. V-B).

Both policies follow the task's *intended* path: the nominal path of the model (a
:class:`csa_cli.core.reference.Reference`) plus the corrections that the drawn
variability calls for (a :class:`csa_cli.core.variability.World`), which the person at
the cell can see (:func:`intended_path`):

- a target off its nominal position: aimed at from the moment the path comes within
  ``notice_radius`` of it in the segment before the ones that work at it (a smooth
  blend to that segment's end), held through them and the segment after, blended out
  over the one after that;
- a region that needs another force: that force instead of the nominal wherever the
  tool is within reach of the region (its radius + ``anticipation`` + ``footprint``,
  as the corrective operator sees it);
- a path offset: the segments moved by it, in (u, v) or in space, the segment before
  blended in (a landing on the moved line), the one after held, the next blended out;
- the part's pose off its model: every surface sample moved to the (u, v) of the real
  part's point, the free segments around them as for a path offset.

``ExpertConfig.gain`` scales these corrections (1: exact); with
``ExpertConfig.perception_noise`` the deviations are seen with an error
(:func:`csa_cli.operators.expert.perceived_world`). The expert is a script of steps
(move along the path, wait, press or release buttons) derived from the plan's segments
and events.

Each move (one segment of the path) takes the time a human motor model gives for the
intended path's own geometry (:func:`move_rate`, :mod:`csa_cli.core.motor`): the
steering law over its length where it follows a path within a tube (a surface pass, or
a segment a declared ``path_deviation`` criterion holds to a tube of twice its
``max``), else Fitts' law over its length to a target of the width the task asks there
(twice a ``targets_reached`` tolerance, for the segments of its targets) or the model's
own ``width``; never faster than the model's speed cap. The path's own timing is run
uniformly faster or slower to take that time.

divisible (:class:`DivisibleExpert`)
    Moves the device so that the 4:1 mapping puts the robot on the intended path, each
    move timed by ``divisible_motor`` (teleoperation: slower than the hand). On
    surfaces it pushes the device "into" the surface by the depth that the virtual
    stiffness turns into the intended force (a first-order push, ``push_tau``), and at
    the start of a pass waits until it sees the force build. It closes and opens the
    gripper with buttons bit 2 and runs the polisher with bit 3; before the gripper
    acts it waits to see the tool settle on the pick or insert pose (within
    ``settle_tol``), nudging the device against the error it sees (``visual_gain``).
    It clutches (bit 0) whenever the device would leave ``workspace_use`` of its
    half-range: holds the clutch, moves the device so that the path ahead is centred
    in the workspace, releases. Everything it sees (the tool, the force) reaches it
    ``reaction_delay`` late; it also starts that late.
manual (:class:`ManualExpert`)
    A hand path (world, m) along the intended path, each move timed by
    ``manual_motor`` (the direct hand), with pauses at each grasp, release and
    touch-down.

Both add Gaussian noise from a generator seeded with ``seed``, low-pass filtered
twice at ``noise_hz`` (second order: a hand's jitter has a bounded velocity, and a
first-order filtered white noise would make the velocity feed-forward chatter against
the joint acceleration limits), ``noise`` device units scaled by ``position_noise_m``
metres per unit (default 0.02 x 2.5 mm).

Why this module is long: the two scripted experts of the baseline conditions
share the intended path, the timing of its moves and their script machinery; the
intended path's corrections for each kind of variability are in one function, as the
corrective operator's are.
"""

from __future__ import annotations

import abc
import collections
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..core.divisible import smoothstep as _smoothstep
from ..core.motor import HAND, TELEOPERATION, MotorModel, move_time, peak_speed
from ..devices.base import BUTTON_CLUTCH, BUTTON_GRIPPER, BUTTON_TOOL, ZERO_AXES, InputSample
from .expert import perceived_world


@dataclass(frozen=True)
class BaselineExpertConfig:
    """Parameters of the baseline experts beyond :class:`ExpertConfig` (one place).

    Attributes
    ----------
    manual_motor : MotorModel
        manual: the hand's movement times (default :data:`csa_cli.core.motor.HAND`).
    divisible_motor : MotorModel
        divisible: the movement times through the device, in the robot's (task's)
        frame (default :data:`csa_cli.core.motor.TELEOPERATION`). The waits for the tool
        to settle, for the force to build and the clutching come on top.
    workspace_use : float
        divisible: fraction of the device half-range used before clutching.
    clutch_press_s : float
        s the clutch is held still before the device is moved, and after release.
    recentre_speed : float
        m/s of the device while it is re-centred under the clutch.
    settle_tol : float
        m: the tool must be seen this close to the pick / insert pose before the
        gripper acts (or ``settle_timeout`` s pass).
    visual_gain : float
        1/s: while waiting there, the expert nudges the device against the error it
        sees (a delayed integral loop: it takes up noise and clutch slips).
    settle_timeout, onload_timeout : float
        s: give up waiting for the tool to settle / the force to build.
    onload_fraction : float
        A pass starts once the seen force reaches this fraction of the intended force.
    gripper_dwell_s : float
        s of stillness after closing or opening the gripper.
    push_tau : float
        s: time constant of the push into the surface.
    final_dwell_s : float
        s at rest after the last segment.
    position_noise_m : float
        m of position noise per device unit of ``ExpertConfig.noise``.
    manual_pause_s : float
        manual: pause at each grasp, release and touch-down.
    """

    manual_motor: MotorModel = HAND
    divisible_motor: MotorModel = TELEOPERATION
    workspace_use: float = 0.9
    clutch_press_s: float = 0.15
    recentre_speed: float = 0.2
    settle_tol: float = 0.0005
    visual_gain: float = 2.0
    settle_timeout: float = 2.0
    onload_fraction: float = 0.5
    onload_timeout: float = 3.0
    gripper_dwell_s: float = 0.3
    push_tau: float = 0.15
    final_dwell_s: float = 0.2
    position_noise_m: float = 0.0025
    manual_pause_s: float = 0.1


# -- the intended path --------------------------------------------------------------------


@dataclass(frozen=True)
class Intended:
    """The path the expert means to follow, sampled like its :class:`Reference`.

    Attributes
    ----------
    position : array, shape (n, 3)
        Tool point, world, m (on a surface: the surface point).
    normal : array, shape (n, 3)
        Outward surface normal there (zeros in free space).
    force : array, shape (n,)
        Intended normal force, N (0 in free space).
    """

    position: np.ndarray
    normal: np.ndarray
    force: np.ndarray


def intended_path(ref, task, surface, world, gain: float, notice_radius: float,
                  anticipation: float, footprint: float) -> Intended:  # fmt: skip
    """The nominal path plus the corrections the drawn variability (``world``, a
    :class:`csa_cli.core.variability.World`) calls for (see the module docstring).

    Each correction follows the plan's segments around the ones it concerns: blended in
    over the segment before them (for a target, from where the path comes within
    ``notice_radius`` of it), held through them and the segment after, blended out
    over the one after that.
    """
    from ..core.surface import closest_point, point_frame

    n = len(ref.segment)
    offset = np.zeros((n, 3))  # world offset of free samples
    duv = np.zeros((n, 2))  # (u, v) offset of surface samples
    force = ref.force.copy()
    names = list(ref.names)

    def span(i):
        if not 0 <= i < len(names):
            return None
        return int(ref.starts[i]), int(ref.starts[i + 1])

    def ramp(a, b, k0=None):
        k0 = a if k0 is None else k0
        k = np.arange(a, b)
        x = (k - k0) / max(b - 1 - k0, 1)
        return np.array([_smoothstep(v) for v in x])

    def around(segments, start, end, k_notice=None):
        """Free samples: ``start`` (3,) blended in over the segment before
        ``segments`` (from ``k_notice``), held through them (their free samples) and the
        segment after, ``end`` blended out over the one after that."""
        i0, i1 = names.index(segments[0]), names.index(segments[-1])
        sp = span(i0 - 1)
        if sp:
            k0 = sp[0] if k_notice is None else k_notice(*sp)
            offset[sp[0] : sp[1]] += ramp(*sp, k0)[:, None] * start
        for i in range(i0, i1 + 1):
            a, b = span(i)
            free = ~ref.surface[a:b]
            offset[a:b][free] += start if i < i1 else end
        sp = span(i1 + 1)
        if sp:
            offset[sp[0] : sp[1]] += end
        sp = span(i1 + 2)
        if sp:
            offset[sp[0] : sp[1]] += (1.0 - ramp(*sp))[:, None] * end

    for tg in world.targets.values():
        e = gain * (np.asarray(tg.true, dtype=float) - np.asarray(tg.nominal, dtype=float))
        true = np.asarray(tg.true, dtype=float)

        def notice(a, b, true=true):
            d = np.hypot(*(ref.position[a:b, :2] - true[:2]).T)
            near = np.flatnonzero(d < notice_radius)
            return a + int(near[0]) if len(near) else a

        around(tg.segments, e, e, notice)
    if surface is not None:
        for rg in world.regions.values():
            cu, cv = rg.center_uv
            for k in np.flatnonzero(ref.surface):
                u, v = ref.uv[k]
                _, ru, rv, _ = point_frame(surface, float(u), float(v))
                lu, lv = float(np.linalg.norm(ru)), float(np.linalg.norm(rv))
                d = math.hypot((u - cu) * lu, (v - cv) * lv)
                if d <= float(rg.radius_uv) * 0.5 * (lu + lv) + anticipation + footprint:
                    force[k] = ref.force[k] + gain * (rg.force - ref.force[k])

    def moved(k, d_uv):
        uv = ref.uv[k]
        c = np.clip(uv + d_uv, 0.0, 1.0)
        return point_frame(surface, *map(float, c))[0] - point_frame(surface, *map(float, uv))[0]

    for off in world.path_offsets.values():
        segs = [names.index(s) for s in off.segments]
        a, b = span(segs[0])[0], span(segs[-1])[1]
        if off.offset_uv is not None and surface is not None:
            d = gain * np.asarray(off.offset_uv, dtype=float)
            duv[a:b][ref.surface[a:b]] = d
            around(off.segments, moved(a, d), moved(b - 1, d))
        elif off.offset is not None:
            e = gain * np.asarray(off.offset, dtype=float)
            around(off.segments, e, e)
    if world.part_pose is not None and surface is not None:
        rot, trans = world.part_pose.transform(task.workpiece_position)
        groups: list[list[int]] = []  # runs of consecutive surface segments
        for i, mode in enumerate(ref.modes):
            if mode == "surface":
                if groups and groups[-1][-1] == i - 1:
                    groups[-1].append(i)
                else:
                    groups.append([i])
        for g in groups:
            a, b = span(g[0])[0], span(g[-1])[1]
            for k in range(a, b):
                r = point_frame(surface, *map(float, ref.uv[k]))[0]
                u2, v2, _ = closest_point(surface, rot @ r + trans, tuple(ref.uv[k]))
                duv[k] = gain * (np.array([u2, v2]) - ref.uv[k])
            around([names[i] for i in g], moved(a, duv[a]), moved(b - 1, duv[b - 1]))
    pos = ref.position + offset
    normal = np.zeros((n, 3))
    for k in np.flatnonzero(ref.surface):
        u, v = np.clip(ref.uv[k] + duv[k], 0.0, 1.0)
        r, _, _, nk = point_frame(surface, float(u), float(v))
        pos[k], normal[k] = r, nk
    return Intended(pos, normal, force)


# -- how long each move takes ---------------------------------------------------------


def declared_widths(task) -> tuple[dict, dict]:
    """The tolerances a task's declared measures ask of its segments, as widths (m).

    Returns
    -------
    ends : dict
        segment name -> the width of the target its move ends at: twice the tolerance
        of a ``targets_reached`` measure, for every segment of each of its targets.
    tubes : dict
        segment name -> the width of the tube its path is held to: twice the ``max``
        (mm) of a ``path_deviation`` measure's criterion.
    """
    segments_of = {v.name: tuple(v.fields.get("segments", ())) for v in task.variability}
    ends: dict = {}
    tubes: dict = {}
    for m in task.quality:
        if m.kind == "targets_reached":
            w = 2.0 * float(m.fields["tolerance"])
            for target in m.fields["targets"]:
                for seg in segments_of.get(target, ()):
                    ends[seg] = min(ends.get(seg, math.inf), w)
        elif m.kind == "path_deviation" and m.criterion and "max" in m.criterion:
            w = 2.0 * float(m.criterion["max"]) * 1e-3
            for seg in m.fields["segments"]:
                tubes[seg] = min(tubes.get(seg, math.inf), w)
    return ends, tubes


def move_rate(motor: MotorModel, ref, intended: Intended, i: int, ends: dict,
              tubes: dict) -> float:  # fmt: skip
    """Nominal time per operator time while moving through segment ``i``: the
    segment's nominal duration over the time ``motor`` takes for the intended path's
    samples of it (:func:`csa_cli.core.motor.move_time`; the steering law on a surface
    or in a declared tube, Fitts' law otherwise; ``ends`` and ``tubes`` from
    :func:`declared_widths`). The speed cap reads the segment's own samples: the step
    into the next segment's first sample (where the tool may leave or meet a surface,
    a jump of its standoff) is not a speed of the hand's choosing."""
    a, b = int(ref.starts[i]), min(int(ref.starts[i + 1]), len(ref.segment) - 1)
    if b <= a:
        return 1.0
    name = ref.names[i]
    steer = ref.modes[i] == "surface" or name in tubes
    width = tubes.get(name) if steer else ends.get(name)
    path = intended.position[a : b + 1]
    t = move_time(motor, path, ref.dt, width, steer, peak_speed(path[:-1], ref.dt))
    return (b - a) * ref.dt / max(t, 1e-9)


def _interp(arr: np.ndarray, dt: float, tau: float) -> np.ndarray:
    x = tau / dt
    i = int(x)
    if i >= len(arr) - 1:
        return arr[-1]
    f = x - i
    return arr[i] * (1.0 - f) + arr[i + 1] * f


def _interp3(rows: list, dt: float, tau: float) -> tuple:
    """:func:`_interp` of rows of three floats, on floats (the same bits)."""
    x = tau / dt
    i = int(x)
    if i >= len(rows) - 1:
        return rows[-1]
    f = x - i
    g = 1.0 - f
    (a0, a1, a2), (b0, b1, b2) = rows[i], rows[i + 1]
    return (a0 * g + b0 * f, a1 * g + b1 * f, a2 * g + b2 * f)


_BUTTON_OF_EVENT = {
    "gripper_close": (BUTTON_GRIPPER, 0),
    "gripper_open": (0, BUTTON_GRIPPER),
    "tool_on": (BUTTON_TOOL, 0),
    "tool_off": (0, BUTTON_TOOL),
}


# -- the scripted experts -----------------------------------------------------------------


class _Scripted(abc.ABC):
    """A list of steps run one tick at a time (see the module docstring)."""

    kind = ""

    def __init__(self, task, surface, ref, expert, config: BaselineExpertConfig, dt: float,
                 world=None):  # fmt: skip
        self.task, self.surface, self.ref = task, surface, ref
        self.expert, self.config, self.dt = expert, config, dt
        if world is None:
            from ..core.variability import world_of

            world = world_of(task.variability)
        self.world = perceived_world(world, expert, surface)
        world = self.world
        self._ends, self._tubes = declared_widths(task)
        self.intended = intended_path(
            ref, task, surface, world, expert.gain, expert.notice_radius, expert.anticipation,
            expert.footprint,
        )  # fmt: skip
        self.rng = np.random.default_rng(expert.seed)
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * expert.noise_hz * dt)
        # the per-tick path on Python floats: every operation as numpy's elementwise one
        # (the same bits), without numpy's per-call cost on 3-vectors
        self._pos_rows = [tuple(r) for r in self.intended.position.tolist()]
        self.noise_state = [0.0, 0.0, 0.0]
        self.noise_out = [0.0, 0.0, 0.0]
        self.steps = self._steps()
        self.i = 0
        self.entered = False
        self.elapsed = 0.0
        self.tau = 0.0
        self.buttons = 0
        self.finished = False
        self.samples = 0
        self.duration = None  # the run's time-out: the nominal's

    @property
    @abc.abstractmethod
    def motor(self) -> MotorModel:
        """The motor model that times the moves."""

    @abc.abstractmethod
    def _segment_steps(self, i: int) -> list:
        """The scripted steps of segment ``i`` (each subclass's own policy)."""

    def _steps(self) -> list:
        ref = self.ref
        steps: list = [("wait", self.expert.reaction_delay)]
        for i in range(len(ref.names)):
            steps += self._segment_steps(i)
        steps.append(("wait", self.config.final_dwell_s))
        return steps

    def _move(self, i: int) -> tuple:
        """("move", from tau, to tau, rate): segment ``i`` at :func:`move_rate`."""
        ref = self.ref
        b = min(int(ref.starts[i + 1]), len(ref.segment) - 1)
        rate = move_rate(self.motor, ref, self.intended, i, self._ends, self._tubes)
        return ("move", int(ref.starts[i]) * ref.dt, b * ref.dt, rate)

    def active(self, t: float) -> bool:
        return not self.finished

    def _advance(self) -> None:
        """Run the script for one tick. Button steps take no time, but two that change
        the buttons never fall in one tick (a press and a release at a segment boundary
        would cancel, and the task event between them never fire)."""
        pressed = False
        while self.i < len(self.steps):
            step = self.steps[self.i]
            if step[0] == "buttons":
                new = (self.buttons | step[1]) & ~step[2]
                if new != self.buttons:
                    if pressed:
                        return  # (the next change on the next tick)
                    pressed = True
                self.buttons = new
                self.i += 1
                continue
            if not self.entered:
                self.entered, self.elapsed = True, 0.0
                if step[0] == "move":
                    self.tau = step[1]
            if self._run_step(step):
                self.i += 1
                self.entered = False
            if self.i >= len(self.steps):
                self.finished = True
            return
        self.finished = True

    def _run_step(self, step) -> bool:
        """One tick of a step; True when it is done."""
        self.elapsed += self.dt
        if step[0] == "wait":
            return self.elapsed >= step[1] - 1e-9
        if step[0] == "move":
            self.tau = min(self.tau + step[3] * self.dt, step[2])
            return self.tau >= step[2]
        raise ValueError(step[0])

    def _noise(self) -> tuple:
        """The hand's position noise now, m (3 floats): white noise through two
        first-order low-passes at ``noise_hz``."""
        cfg = self.expert
        if cfg.noise <= 0.0 or self.alpha <= 0.0:
            return (0.0, 0.0, 0.0)
        k, s, a = cfg.noise, math.sqrt(self.alpha), self.alpha
        ns, no = self.noise_state, self.noise_out
        for i, w in enumerate(self.rng.standard_normal(3).tolist()):
            ns[i] += a * (w * k / s - ns[i])
            no[i] += a * (ns[i] - no[i])
        g = self.config.position_noise_m
        return (no[0] * g, no[1] * g, no[2] * g)

    #: Scripted: it follows its plan (the divisible expert also looks at the cell).
    observes = False

    def observe(self, obs) -> None:  # noqa: B027 - scripted: it follows its plan
        pass

    def close(self) -> None:  # noqa: B027 - nothing to release
        pass

    def _counters(self) -> dict:
        return {"samples": self.samples}

    def info(self) -> dict[str, Any]:
        return {
            "kind": "expert",
            "name": f"expert:{self.task.name}:{self.kind}",
            "profile": None,
            "config": {**asdict(self.expert), "baseline": asdict(self.config)},
            "counters": self._counters(),
        }


class ManualExpert(_Scripted):
    """A hand path at human speed (see the module docstring). Positions: world, m."""

    kind = "manual"

    def __init__(self, task, surface, ref, expert, config: BaselineExpertConfig, dt: float,
                 world=None):  # fmt: skip
        super().__init__(task, surface, ref, expert, config, dt, world)

    @property
    def motor(self) -> MotorModel:
        return self.config.manual_motor

    def _segment_steps(self, i: int) -> list:
        ref, pause = self.ref, self.config.manual_pause_s
        out = []
        if ref.modes[i] == "surface" and (i == 0 or ref.modes[i - 1] == "free"):
            out.append(("wait", pause))  # touch down
        out.append(self._move(i))
        if any(e.startswith("gripper") for e in ref.end_events[i]):
            out.append(("wait", pause))  # grasp / release
        return out

    def read(self, t: float) -> InputSample:
        self._advance()
        x0, x1, x2 = _interp3(self._pos_rows, self.ref.dt, self.tau)
        n0, n1, n2 = self._noise()
        self.samples += 1
        return InputSample(t=t, axes=ZERO_AXES, position=(x0 + n0, x1 + n1, x2 + n2), buttons=0,
                              seq=self.samples)  # fmt: skip


class DivisibleExpert(_Scripted):
    """Device positions (device frame, m) and buttons for divisible control.

    Parameters
    ----------
    task, surface, ref
        The task, its surface in the world, the nominal :class:`Reference`.
    expert : ExpertConfig
    config : BaselineExpertConfig
    mapping : DivisibleConfig
        The device-to-robot mapping the operator has learned (scaling, range,
        virtual stiffness).
    dt : float
    """

    kind = "divisible"

    @property
    def motor(self) -> MotorModel:
        return self.config.divisible_motor

    def __init__(self, task, surface, ref, expert, config, mapping, dt: float, world=None):
        self.mapping = mapping
        super().__init__(task, surface, ref, expert, config, dt, world)
        self.rt = np.asarray(task.input_rotation, dtype=float).T / mapping.scaling
        self.push_ref = self.intended.normal * (self.intended.force / mapping.k_virtual)[:, None]
        self.limit = config.workspace_use * mapping.device_range_m
        self.push = (0.0, 0.0, 0.0)  # (floats: see _pos_rows)
        self.a_push = 1.0 - math.exp(-dt / config.push_tau) if config.push_tau > 0 else 1.0
        self.c = -self.rt @ self.intended.position[0]  # device at its centre at the start
        n_delay = max(0, int(round(expert.reaction_delay / dt)))
        self.seen = collections.deque(maxlen=n_delay + 1)
        self.clutch = None
        self.just_clutched = False
        self.clutches = 0
        self.timeouts = 0
        self._push_rows = [tuple(r) for r in self.push_ref.tolist()]  # (see _pos_rows)

    def _segment_steps(self, i: int) -> list:
        ref = self.ref
        out = []
        for ev in ref.start_events[i]:
            if ev in _BUTTON_OF_EVENT:
                out.append(("buttons", *_BUTTON_OF_EVENT[ev]))
        if ref.modes[i] == "surface" and (i == 0 or ref.modes[i - 1] == "free"):
            out.append(("onload",))
        out.append(self._move(i))
        for ev in ref.end_events[i]:
            if ev.startswith("gripper"):
                out += [("settle",), ("buttons", *_BUTTON_OF_EVENT[ev]),
                        ("wait", self.config.gripper_dwell_s)]  # fmt: skip
            elif ev in _BUTTON_OF_EVENT:
                out.append(("buttons", *_BUTTON_OF_EVENT[ev]))
        return out

    observes = True

    def observe(self, obs) -> None:
        """Look at the cell (once per tick, before :meth:`read`); seen with the delay."""
        self.seen.append(obs)

    def _seen(self):
        return self.seen[0] if len(self.seen) == self.seen.maxlen else None

    def _target(self, tau: float) -> tuple:
        """The robot point meant now (noise-free, 3 floats): the path minus the push."""
        x0, x1, x2 = _interp3(self._pos_rows, self.ref.dt, tau)
        p0, p1, p2 = self.push
        return (x0 - p0, x1 - p1, x2 - p2)

    def _device(self, x) -> tuple:
        """The device point (3 floats) that maps to the robot point ``x`` (3 floats): the
        matrix product numpy's (its BLAS rounds its own way), the sum elementwise."""
        m0, m1, m2 = (self.rt @ np.array(x)).tolist()
        c0, c1, c2 = self.c.tolist()
        return (c0 + m0, c1 + m1, c2 + m2)

    def _run_step(self, step) -> bool:
        cfg = self.config
        if step[0] == "onload":
            self.elapsed += self.dt
            obs = self._seen()
            f_want = float(_interp(self.intended.force, self.ref.dt, self.tau))
            if obs is not None and obs.force >= cfg.onload_fraction * f_want:
                return True
            if self.elapsed >= cfg.onload_timeout:
                self.timeouts += 1
                return True
            return False
        if step[0] == "settle":
            self.elapsed += self.dt
            obs = self._seen()
            x = self._target(self.tau)
            if obs is not None:
                err = np.asarray(obs.tool_position, dtype=float) - x
                if float(np.linalg.norm(err)) < cfg.settle_tol:
                    return True
                self.c = self.c - (cfg.visual_gain * self.dt) * (self.rt @ err)
            if self.elapsed >= cfg.settle_timeout:
                self.timeouts += 1
                return True
            return False
        if step[0] == "move":
            if self.clutch is not None:
                self._clutch_tick()
                return False
            tau_next = min(self.tau + step[3] * self.dt, step[2])
            p_next = self._device(self._target(tau_next))
            if not self.just_clutched and max(abs(v) for v in p_next) > self.limit:
                self._start_clutch()
                self._clutch_tick()
                return False
            self.just_clutched = False
            self.elapsed += self.dt
            self.tau = tau_next
            return self.tau >= step[2]
        return super()._run_step(step)

    # -- clutching -------------------------------------------------------------------
    def _start_clutch(self) -> None:
        """Hold the clutch and plan the device's move that centres the path ahead."""
        ref = self.ref
        k = min(int(self.tau / ref.dt), len(ref.segment) - 1)
        ahead = (self.intended.position[k:] - self.push_ref[k:]) @ self.rt.T  # device frame
        hi = np.maximum.accumulate(ahead, axis=0)
        lo = np.minimum.accumulate(ahead, axis=0)
        fits = np.all(hi - lo <= 2.0 * self.limit * 0.95, axis=1)
        m = int(np.argmin(fits)) if not fits.all() else len(fits)
        m = max(m, 1)
        c_new = -0.5 * (hi[m - 1] + lo[m - 1])
        x = self._target(self.tau)
        p_from, p_to = np.array(self._device(x)), c_new + self.rt @ np.array(x)
        dist = float(np.linalg.norm(p_to - p_from))
        self.clutch = {
            "elapsed": 0.0, "from": p_from, "to": p_to, "c": c_new,
            "move": max(0.3, dist / self.config.recentre_speed),
        }  # fmt: skip
        self.clutches += 1

    def _clutch_tick(self) -> None:
        c, press = self.clutch, self.config.clutch_press_s
        c["elapsed"] += self.dt
        e = c["elapsed"]
        if e >= press + c["move"]:
            self.c = c["c"]  # released: the device is where the centred path starts
            self.buttons &= ~BUTTON_CLUTCH
            if e >= 2.0 * press + c["move"] - 1e-9:
                self.clutch = None
                self.just_clutched = True
        else:
            self.buttons |= BUTTON_CLUTCH

    def _clutch_device(self) -> np.ndarray | None:
        c = self.clutch
        if c is None or c["elapsed"] >= self.config.clutch_press_s + c["move"]:
            return None
        s = (c["elapsed"] - self.config.clutch_press_s) / c["move"]
        return c["from"] + (c["to"] - c["from"]) * _smoothstep(s)

    # -- InputSource-like --------------------------------------------------------------
    def read(self, t: float) -> InputSample:
        self._advance()
        r0, r1, r2 = _interp3(self._push_rows, self.ref.dt, self.tau)
        p0, p1, p2 = self.push
        a = self.a_push
        self.push = (p0 + a * (r0 - p0), p1 + a * (r1 - p1), p2 + a * (r2 - p2))
        p = self._clutch_device()
        p = self._device(self._target(self.tau)) if p is None else p.tolist()
        n0, n1, n2 = self._noise()
        self.samples += 1
        return InputSample(
            t=t, axes=ZERO_AXES, position=(p[0] + n0, p[1] + n1, p[2] + n2), buttons=self.buttons,
            seq=self.samples,
        )  # fmt: skip

    def _counters(self) -> dict:
        return {"samples": self.samples, "clutches": self.clutches, "timeouts": self.timeouts}


__all__ = [
    "BaselineExpertConfig",
    "DivisibleExpert",
    "Intended",
    "ManualExpert",
    "declared_widths",
    "intended_path",
    "move_rate",
]
