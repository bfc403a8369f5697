"""The simulated expert operator: an input source that knows the scenario's errors.

It watches what a person at the cell can see (the running segment of the plan, where
the tool is, the measured contact force) and knows the study scenario's injected
errors (where the holes really are, where the marked region is, which pass is
misaligned). It never reads the executor's internals. Like a person it reacts late,
imprecisely and with its own gain; every parameter is in :class:`ExpertConfig`.

Policies (corrective condition, device axes mapped to the world by the task's
``input.rotation``):

- rivets: from the moment the rivet comes within ``notice_radius`` of its hole during
  the transfer, hold the device so that the correction equals the hole's registration
  error; release after the insert.
- polishing: while the pad is over the marked region (seen ``anticipation`` metres
  ahead), push into the surface for ``marked_force`` newtons instead of the nominal.
- layup: on the misaligned pass, hold the correction that moves the roller back onto
  its line, starting in the approach before it (a prior correction: the landing point
  moves too), released at the end of the pass.

The output goes through a reaction delay (a delay line), is scaled by ``gain``, gets
low-pass filtered Gaussian noise from a seeded generator, and is clipped to [-1, 1].
"""

from __future__ import annotations

import collections
import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..devices.base import InputSample, InputSource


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
        m: rivets: the registration error is noticed within this distance of the hole.
    anticipation : float
        m: polishing: the marked region is seen this far before the pad reaches it.
    marked_force : float
        N: polishing: the force the expert applies over the marked region.
    """

    reaction_delay: float = 0.25
    gain: float = 1.0
    noise: float = 0.02
    noise_hz: float = 2.0
    seed: int = 0
    notice_radius: float = 0.06
    anticipation: float = 0.04
    marked_force: float = 18.0


@dataclass(frozen=True)
class Observation:
    """What the operator sees at one tick (no executor internals)."""

    t: float
    segment: str
    mode: str
    tool_position: np.ndarray
    force: float


class ExpertOperator(InputSource):
    """Expert input for a bundled study task (see the module docstring).

    Parameters
    ----------
    task : Task
        The task (segment names, corrections' scales, input rotation, scenario).
    surface : Surface or None
        The work piece's surface in the world.
    config : ExpertConfig
    dt : float
        Control tick, s.
    """

    def __init__(self, task, surface, config: ExpertConfig, dt: float = 1e-3):
        self.task = task
        self.surface = surface
        self.config = config
        self.dt = dt
        self.scn = task.scenario
        self.rin = np.asarray(task.input_rotation, dtype=float)
        self.scales = {s.name: s.corrections.scale for s in task.segments}
        self.modes = {s.name: s.mode for s in task.segments}
        self.rng = np.random.default_rng(config.seed)
        n_delay = max(0, int(round(config.reaction_delay / dt)))
        self.delay = collections.deque([np.zeros(3)] * n_delay)
        self.noise_state = np.zeros(3)
        self.alpha = 1.0 - math.exp(-2.0 * math.pi * config.noise_hz * dt)
        # a first-order low-pass keeps alpha / (2 - alpha) of white noise's variance
        self.noise_gain = math.sqrt((2.0 - self.alpha) / self.alpha) if self.alpha > 0 else 0.0
        self.obs: Observation | None = None
        self.intent = np.zeros(3)
        self.samples = 0
        self._rivet_k = None

    # -- the policy ------------------------------------------------------------------
    def observe(self, obs: Observation) -> None:
        """Look at the cell (once per tick, before :meth:`read`)."""
        self.obs = obs
        name = self.task.name
        if name == "rivets":
            self.intent = self._rivets(obs)
        elif name == "polishing":
            self.intent = self._polishing(obs)
        elif name == "layup":
            self.intent = self._layup(obs)
        else:
            self.intent = np.zeros(3)

    def _device(self, world: np.ndarray) -> np.ndarray:
        """Device axes that map to the world direction ``world`` (R_in^T w)."""
        return self.rin.T @ world

    def _rivets(self, obs: Observation) -> np.ndarray:
        seg = obs.segment
        if not (seg.startswith("transfer_") or seg.startswith("insert_")):
            return np.zeros(3)
        k = int(seg.rsplit("_", 1)[1]) - 1
        holes = np.asarray(self.scn["holes"], dtype=float)
        err = np.asarray(self.scn.get("hole_errors", np.zeros_like(holes)), dtype=float)[k]
        true = holes[k] + err
        near = float(np.hypot(*(obs.tool_position[:2] - true[:2]))) < self.config.notice_radius
        if seg.startswith("transfer_") and not near:
            return np.zeros(3)
        scale = self.scales[seg]
        want = np.array(
            [err[i] / scale[v] if scale.get(v, 0.0) > 0 else 0.0 for i, v in enumerate("xyz")]
        )
        return self._device(want)

    def _polishing(self, obs: Observation) -> np.ndarray:
        if obs.mode != "surface" or self.surface is None:
            return np.zeros(3)
        from ..core.surface import closest_point, point_frame

        mark = self.scn["marked_region"]
        u, v, _ = closest_point(self.surface, obs.tool_position, getattr(self, "_uv", None))
        self._uv = (u, v)
        cu, cv = mark["center_uv"]
        r_uv = float(mark["radius_uv"])
        _, ru, rv, n = point_frame(self.surface, u, v)
        # distance to the region in metres (mean parameter speed), minus anticipation
        d = math.hypot((u - cu) * np.linalg.norm(ru), (v - cv) * np.linalg.norm(rv))
        reach = r_uv * 0.5 * (np.linalg.norm(ru) + np.linalg.norm(rv))
        reach += self.config.anticipation + float(self.scn.get("pad_radius", 0.015))
        if d > reach:
            return np.zeros(3)
        seg = self.task.segments[[s.name for s in self.task.segments].index(obs.segment)]
        nominal = float(np.max(seg.values[:, 2]))
        scale = self.scales[obs.segment].get("force", 0.0)
        if scale <= 0.0:
            return np.zeros(3)
        push = min((self.config.marked_force - nominal) / scale, 1.0)
        return self._device(-push * n)  # into the surface

    def _layup(self, obs: Observation) -> np.ndarray:
        target = self.scn.get("misaligned_segment")
        if target is None or self.surface is None:
            return np.zeros(3)
        k = target.rsplit("_", 1)[1]
        if obs.segment not in (f"approach_{k}", target):
            return np.zeros(3)
        du, dv = self.scn.get("misalignment_uv", [0.0, 0.0])
        scale = self.scales[target]
        eu, ev = self.surface.frame[:, 0], self.surface.frame[:, 1]
        comp = []
        for d, var in ((du, "u"), (dv, "v")):
            s = scale.get(var, 0.0)
            comp.append(-d / s if s > 0 else 0.0)
        return self._device(comp[0] * eu + comp[1] * ev)

    # -- InputSource -------------------------------------------------------------------
    def read(self, t_run: float) -> InputSample:
        cfg = self.config
        self.delay.append(cfg.gain * self.intent)
        out = self.delay.popleft()
        if cfg.noise > 0.0:
            # white noise scaled so that the filtered noise has std `noise`
            white = self.rng.standard_normal(3) * cfg.noise * self.noise_gain
            self.noise_state += self.alpha * (white - self.noise_state)
            out = out + (self.noise_state if np.any(out) else 0.0 * self.noise_state)
        axes = tuple(float(min(max(c, -1.0), 1.0)) for c in out)
        self.samples += 1
        return InputSample(t=t_run, axes=axes, buttons=0, seq=self.samples, stale=False, age=0.0)

    def close(self) -> None:
        pass

    def info(self) -> dict[str, Any]:
        return {
            "kind": "expert",
            "name": f"expert:{self.task.name}",
            "profile": None,
            "config": asdict(self.config),
            "counters": {"samples": self.samples},
        }
