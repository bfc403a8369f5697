"""The simulated operator of the corrective condition, for any task.

It watches what a person at the cell can see (the running segment of the plan, where
the tool is, the measured contact force) and knows how the real cell differs from the
model: the task's drawn variability (:class:`csa_cli.core.variability.World`). It never
reads the executor's internals. From the difference between what the nominal behaviour
will do and the real world it forms the correction it wants, in the segment's own
correction variables, and moves the device through the task's input mapping (Eq. 1:
``input.rotation``, the surface frame of Eq. 6, the segment's scales) to hold it:

- **a target off its nominal position** (``target_offset``): in the segments that work
  at the target, hold the offset as the correction; in the segment before them, from
  the moment the tool comes within ``notice_radius`` of the true target (a prior
  correction);
- **a region that needs another force** (``region``): on a surface, while the tool is
  within the region (seen ``anticipation`` ahead, plus the tool's ``footprint``), push
  for the region's force instead of the nominal; where the segment allows reversing
  (gamma > 1) and the operator saw the region's force missed over part of it (it
  reacted late), it pushes against the motion to run back over the region and redo it
  (a posterior correction, Sec. IV-D), then goes on;
- **a path offset** (``path_offset``): in the offset segments and the one before them,
  hold the offset ((u, v) on a surface, or metres in free space);
- **the part's pose off its model** (``part_pose``): on a surface, hold the (u, v)
  correction that puts the tool on the real part's point of the nominal path; in the
  free segment before a surface segment, the world displacement of the contact point.

Several at once add up. Like a person it reacts late, imprecisely and with its own
gain: the intended input goes through a reaction delay (a delay line), is scaled by
``gain``, gets low-pass filtered Gaussian noise from a seeded generator, and is clipped
to [-1, 1]. Every parameter is in :class:`ExpertConfig`.
"""

from __future__ import annotations

import collections
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..devices.base import InputSample, InputSource
from .surface_watch import RegionWatch, combine, compiled_surface_under, plan_tangent

#: Ticks of input noise drawn from the generator at a time.
NOISE_BLOCK = 1024


@dataclass(frozen=True)
class ExpertConfig:
    """Parameters of the simulated expert (the one documented place for them).

    Attributes
    ----------
    reaction_delay : float
        s between seeing and acting (a delay line on the intended input).
    gain : float
        Multiplies the intended input (1: exact; < 1 under-corrects).
    noise : float
        Standard deviation of the input noise (device units), low-pass filtered.
    noise_hz : float
        Cut-off of the noise filter (hand tremor and drift).
    seed : int
        Seed of the noise generator (same seed, same trace).
    notice_radius : float
        m: a target's offset is noticed within this distance of the true target.
    anticipation : float
        m: a region is seen this far before the tool reaches it.
    marked_force : float
        N: the force pressed over a region that declares none (csa.task/1 files).
    footprint : float
        m: how far around its centre the tool works (a region counts as reached this
        much earlier).
    redo_fraction : float
        Below this fraction of a region's passage pressed for it (over halfway from the
        nominal force to the region's), the operator runs back over the region to redo
        it, where the segment allows reversing (gamma > 1); 0 never redoes.
    redo_time : float
        s: the longest it runs back for one redo.
    redo_rate : float
        The execution rate it slows the task to while it redoes a region.
    perception_noise : float
        m: standard deviation of the operator's error in perceiving each declared
        deviation (targets' true positions, path offsets, regions' centres, the part
        pose's translation; :func:`csa_cli.core.variability.perceived`), drawn once per
        run from :func:`perception_rng` of ``seed`` (a stream apart from the input
        noise's: 0 leaves every trace as it was).
    """

    reaction_delay: float = 0.25
    gain: float = 1.0
    noise: float = 0.02
    noise_hz: float = 2.0
    seed: int = 0
    notice_radius: float = 0.06
    anticipation: float = 0.04
    marked_force: float = 18.0
    footprint: float = 0.015
    redo_fraction: float = 0.3
    redo_time: float = 3.0
    redo_rate: float = 0.3
    perception_noise: float = 0.0


#: The perception stream's tag: :func:`perception_rng` seeds with (seed, 0, tag), apart
#: from the input noise's ``default_rng(seed)`` and the variability draw's (seed, trial).
PERCEPTION_STREAM = 0x70657263


def perception_rng(seed: int) -> np.random.Generator:
    """The generator an operator of ``ExpertConfig.seed`` perceives the world with."""
    return np.random.default_rng([int(seed), 0, PERCEPTION_STREAM])


def perceived_world(world, config: ExpertConfig, surface):
    """The world as an operator of ``config`` perceives it (``world`` itself when its
    ``perception_noise`` is 0): :func:`csa_cli.core.variability.perceived`."""
    from ..core.variability import perceived

    return perceived(world, config.perception_noise, perception_rng(config.seed), surface)


@dataclass(frozen=True)
class Observation:
    """What the operator sees at one tick (no executor internals)."""

    t: float
    segment: str
    mode: str
    tool_position: np.ndarray
    force: float


class ExpertOperator(InputSource):
    """The simulated operator (see the module docstring).

    Parameters
    ----------
    task : Task
        The task (segments, their modes and correction scales, the input rotation).
    surface : Surface or None
        The work piece's (model) surface in the world.
    config : ExpertConfig
    dt : float
        Control tick, s.
    world : World, optional
        How the real cell differs from the model; default: the task's variability drawn
        for trial 1 with seed 0.
    """

    observes = True

    def __init__(self, task, surface, config: ExpertConfig, dt: float = 1e-3, world=None):
        if world is None:
            from ..core.variability import world_of

            world = world_of(task.variability)
        self.task = task
        self.surface = surface
        self.true_world = world
        self.world = world = perceived_world(world, config, surface)
        self.config = config
        self.dt = dt
        self.rin = np.asarray(task.input_rotation, dtype=float)
        self.names = [s.name for s in task.segments]
        self.segments = {s.name: s for s in task.segments}
        self.scales = {s.name: s.corrections.scale for s in task.segments}
        self.rng = np.random.default_rng(config.seed)
        n_delay = max(0, int(round(config.reaction_delay / dt)))
        self.delay = collections.deque([(0.0, 0.0, 0.0)] * n_delay)
        self.noise_state = (0.0, 0.0, 0.0)
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * config.noise_hz * dt)
        # a first-order low-pass keeps alpha / (2 - alpha) of white noise's variance
        self.noise_gain = math.sqrt((2.0 - self.alpha) / self.alpha) if self.alpha > 0 else 0.0
        self.obs: Observation | None = None
        self.intent = (0.0, 0.0, 0.0)
        self._w: list = []  # standard normal draws of the noise generator, not yet used
        self._w_next = 0
        self.samples = 0
        self._uv = None  # the last closest point on the surface (a seed)
        self._uv_heading = None  # the tool's direction of motion in (u, v)
        self._real = None  # (R, t): a point x of the model part is at R x + t really
        if world.part_pose is not None and surface is not None:
            self._real = world.part_pose.transform(task.workpiece_position)
        self._regions = {name: RegionWatch() for name in world.regions}
        #: a surface segment's largest nominal force, N (what a region's force replaces)
        self._nominal_force = {s.name: float(np.max(s.values[:, 2])) for s in task.segments
                               if s.mode == "surface"}  # fmt: skip
        # what a tick looks up, once: the segment before each one, R_in^T's rows, the
        # surface's u and v directions, as floats (numpy's per-call cost on 3-vectors
        # would dominate a tick)
        self._prev = {n: (self.names[i - 1] if i > 0 else None) for i, n in enumerate(self.names)}
        self._rin_t = tuple(tuple(row) for row in self.rin.T.tolist())
        if surface is not None:
            self._eu = tuple(surface.frame[:, 0].tolist())
            self._ev = tuple(surface.frame[:, 1].tolist())
        self._held: dict = {}  # a correction that depends on the segment only, by key
        # the surface under the tool: only what regions and the part's pose need
        self._needs_frame = surface is not None and bool(world.regions or self._real)
        from ..accel.spatial import closest_point

        self._closest_point = closest_point
        self._under = compiled_surface_under() if self._needs_frame else None

    # -- the policy ------------------------------------------------------------------
    # (on Python floats and 3-tuples: numpy's per-call cost on 3-vectors would dominate
    # a tick; the same operations in the same order as on arrays, so the same bits)
    def observe(self, obs: Observation) -> None:
        """Look at the cell (once per tick, before :meth:`read`)."""
        self.obs = obs
        frame = None
        if self._needs_frame and obs.mode == "surface":
            frame = self._surface_frame(obs)
        parts = []
        for name, tg in self.world.targets.items():
            parts.append(self._target(obs, name, tg))
        for name, rg in self.world.regions.items():
            parts.append(self._region(obs, rg, self._regions[name], frame))
        for name, off in self.world.path_offsets.items():
            parts.append(self._path_offset(obs, name, off))
        if self._real is not None:
            parts.append(self._part_pose(obs, frame))
        parts = [p for p in parts if p is not None]
        if len(parts) == 1:
            self.intent = parts[0]
        else:  # (summed from zeros, as numpy's sum(parts, zeros(3)) did)
            i0 = i1 = i2 = 0.0
            for a, b, c in parts:
                i0, i1, i2 = i0 + a, i1 + b, i2 + c
            self.intent = (i0, i1, i2)

    def _device(self, w0: float, w1: float, w2: float) -> tuple[float, float, float]:
        """Device axes that map to the world direction ``w`` (R_in^T w)."""
        (a0, a1, a2), (b0, b1, b2), (c0, c1, c2) = self._rin_t
        return (a0 * w0 + a1 * w1 + a2 * w2, b0 * w0 + b1 * w1 + b2 * w2,
                c0 * w0 + c1 * w1 + c2 * w2)  # fmt: skip

    def _free(self, seg: str, world_offset) -> tuple[float, float, float]:
        """Device axes holding ``world_offset`` (m) as a free segment's correction."""
        scale = self.scales[seg]
        want = [float(world_offset[i]) / scale[v] if scale.get(v, 0.0) > 0 else 0.0
                for i, v in enumerate("xyz")]  # fmt: skip
        return self._device(*want)

    def _uv_device(self, seg: str, du: float, dv: float) -> tuple[float, float, float]:
        """Device axes holding a (u, v) correction on a surface segment ``seg``, or in
        the free segment before it (the same device direction: the landing moves)."""
        scale = self.scales[seg]
        comp = []
        for d, var in ((du, "u"), (dv, "v")):
            s = scale.get(var, 0.0)
            comp.append(d / s if s > 0 else 0.0)
        return self._device(*combine(comp[0], self._eu, comp[1], self._ev))

    def _surface_frame(self, obs):
        """(u, v, r, r_u, r_v, n) of the model surface under the tool (the core's
        closest point and frame, compiled:
        :func:`~csa_cli.operators.surface_watch.surface_under`); r, r_u, r_v and n
        3-tuples."""
        p = obs.tool_position
        px, py, pz = float(p[0]), float(p[1]), float(p[2])
        if self._uv is None:
            from ..core.surface import closest_point_seed

            u0, v0 = closest_point_seed(self.surface, (px, py, pz))
        else:
            u0, v0 = self._uv
        frame = self._under(*self.surface.patches, px, py, pz, float(u0), float(v0))
        u, v = frame[0], frame[1]
        if self._uv is not None:  # the direction of motion in (u, v), where it moves
            du, dv = u - self._uv[0], v - self._uv[1]
            step = math.hypot(du, dv)
            if step > 1e-6:
                self._uv_heading = (du / step, dv / step)
        self._uv = (u, v)
        return frame

    def _target(self, obs, name, tg):
        seg = obs.segment
        before = self._prev[tg.segments[0]]
        if seg not in tg.segments and seg != before:
            return None
        if self.segments[seg].mode != "free":
            return None
        if seg == before:
            true, p = tg.true, obs.tool_position
            near = float(np.hypot(float(p[0]) - float(true[0]), float(p[1]) - float(true[1])))
            if near >= self.config.notice_radius:
                return None
        return self._hold(("target", name, seg), lambda: self._free(seg, _error(tg)))

    def _hold(self, key, make):
        """The correction of ``key`` (one that depends on the segment only), made once."""
        held = self._held.get(key)
        if held is None:
            held = self._held[key] = make()
        return held

    def _region(self, obs, rg, watch, frame):
        if frame is None:  # (off the surface: a redo ends with the segment)
            if watch.state != "watch":
                watch.state = "done"
            watch.was_inside = False
            return None
        u, v, _r, ru, rv, n = frame
        cu, cv = float(rg.center_uv[0]), float(rg.center_uv[1])
        lu, lv = math.hypot(*ru), math.hypot(*rv)  # metres per unit u, v here
        # distance to the region in metres (mean parameter speed), minus anticipation
        d = math.hypot((u - cu) * lu, (v - cv) * lv)
        r_m = float(rg.radius_uv) * 0.5 * (lu + lv)
        reach = r_m + self.config.anticipation + self.config.footprint
        seg = self.segments[obs.segment]
        scale = self.scales[obs.segment].get("force", 0.0)
        nominal = self._nominal_force[obs.segment]
        push = min((rg.force - nominal) / scale, 1.0) if scale > 0.0 else 0.0
        # pressed for the region when over halfway from the nominal force to its own
        heading = self._uv_heading if seg.corrections.gamma > 1.0 else None
        state = watch.step(obs, d <= r_m, 0.5 * (nominal + rg.force), heading, self.config,
                           self.dt)  # fmt: skip
        if state in ("back_in", "back_out", "slow"):
            return self._redo(state, seg, push, n, watch)
        if d > reach or scale <= 0.0:
            return None
        return self._device(-push * n[0], -push * n[1], -push * n[2])  # into the surface

    def _redo(self, state, seg, push, n, watch):
        """The redo's input: against the planned motion where the tool is, in (u, v)
        (where the execution rate of Eq. 7 reads it; the plan's direction, not the
        tool's, which turns round while it runs back), fully to run back, partly to go
        forward at ``redo_rate`` pressing the force."""
        fu, fv = plan_tangent(seg, *self._uv)
        b0, b1, b2 = combine(fu, self._eu, fv, self._ev)
        back = (-b0, -b1, -b2)
        if state != "slow":
            return self._device(*back)
        # Eq. 7: rate = 1 + gamma (v_n . f_d); pushing back by m gives 1 - gamma m
        m = min(max((1.0 - self.config.redo_rate) / seg.corrections.gamma, 0.0), 1.0)
        return self._device(*(m * b - push * c for b, c in zip(back, n, strict=True)))

    def _path_offset(self, obs, name, off):
        seg = obs.segment
        if seg not in off.segments and seg != self._prev[off.segments[0]]:
            return None
        if off.offset_uv is not None:
            if self.surface is None:
                return None
            du, dv = (float(x) for x in off.offset_uv)
            return self._hold(("offset", name), lambda: self._uv_device(off.segments[0], du, dv))
        if self.segments[seg].mode != "free":
            return None
        return self._hold(("offset", name, seg), lambda: self._free(seg, off.offset))

    def _part_pose(self, obs, frame):
        """Hold the tool on the real part: the (u, v) of the model that the real part's
        point under the nominal path lies at; before a contact, its world move."""
        from ..core.surface import point_at

        rot, trans = self._real
        seg = obs.segment
        if frame is not None:
            u, v = frame[0], frame[1]
            real = rot @ np.array(frame[2]) + trans  # (frame[2]: r(u, v), as point_at)
            u2, v2, _ = self._closest_point(self.surface, real, (u, v))
            return self._uv_device(seg, u2 - u, v2 - v)
        i = self.names.index(seg)
        nxt = self.task.segments[i + 1] if i + 1 < len(self.task.segments) else None
        if nxt is None or nxt.mode != "surface" or self.segments[seg].mode != "free":
            return None

        def move():
            u0, v0 = float(nxt.values[0, 0]), float(nxt.values[0, 1])
            p = np.asarray(point_at(self.surface, u0, v0), dtype=float)
            return self._free(seg, rot @ p + trans - p)

        return self._hold(("pose", seg), move)

    # -- InputSource -------------------------------------------------------------------
    def read(self, t_run: float) -> InputSample:
        cfg = self.config
        g = cfg.gain
        i0, i1, i2 = self.intent
        self.delay.append((g * i0, g * i1, g * i2))
        o0, o1, o2 = self.delay.popleft()
        if cfg.noise > 0.0:
            # white noise scaled so that the filtered noise has std `noise`
            k, a = cfg.noise * self.noise_gain, self.alpha
            w0, w1, w2 = self._white()
            n0, n1, n2 = self.noise_state
            n0, n1, n2 = n0 + a * (w0 * k - n0), n1 + a * (w1 * k - n1), n2 + a * (w2 * k - n2)
            self.noise_state = (n0, n1, n2)
            if o0 or o1 or o2:  # (noise only on a hand that is moving the device)
                o0, o1, o2 = o0 + n0, o1 + n1, o2 + n2
        axes = (min(max(o0, -1.0), 1.0), min(max(o1, -1.0), 1.0), min(max(o2, -1.0), 1.0))
        self.samples += 1
        return InputSample(t_run, axes, 0, self.samples, False, 0.0)

    def _white(self) -> tuple[float, float, float]:
        """The next three standard normal draws of the noise generator: drawn
        :data:`NOISE_BLOCK` ticks at a time (a generator's draws in one call are those
        of the calls it replaces, in order)."""
        k = self._w_next
        if k >= len(self._w):
            self._w, k = self.rng.standard_normal(3 * NOISE_BLOCK).tolist(), 0
        self._w_next = k + 3
        w = self._w
        return w[k], w[k + 1], w[k + 2]

    def close(self) -> None:
        pass

    def info(self) -> dict[str, Any]:
        return {
            "kind": "expert",
            "name": f"expert:{self.task.name}",
            "world": self.true_world.drawn,
            "profile": None,
            "config": asdict(self.config),
            "counters": {"samples": self.samples},
        }


def _error(tg) -> np.ndarray:
    """A target's offset from its nominal position (3,), m."""
    return np.asarray(tg.true, dtype=float) - np.asarray(tg.nominal, dtype=float)
