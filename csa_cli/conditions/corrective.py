"""The corrective condition (Eq. 1): the nominal task plus the operator's corrections.

Each tick the executor (:mod:`csa_cli.core.executor`) advances the learned DMPs by the
execution rate, adds the corrections driven by the device axes and validates the
result; its :class:`~csa_cli.core.executor.Command` is the action the cell gets.
"""

from __future__ import annotations

from dataclasses import asdict

import numpy as np

from .base import (
    CONTACT_FORCE,
    FREE_VARIABLES,
    NAN3,
    SURFACE_VARIABLES,
    Condition,
)

#: Surface scorers sample the contact every this many ticks (250 Hz at 1 kHz: the tool
#: moves ~0.3 mm between samples, against a 15-25 mm footprint).
SCORE_EVERY = 4


def make_executor(run):
    """The run's executor, its steady tick compiled (the same commands, bit for bit),
    prepared (:meth:`~csa_cli.core.executor.Executor.prepare`)."""
    from ..accel.tick import CompiledExecutor

    ex = CompiledExecutor(run.plans, run.surface, run.executor_config())
    ex.prepare()
    return ex


def _seq(x):
    """A command's vector as the logs pack it fastest (a list of floats)."""
    return x.tolist() if hasattr(x, "tolist") else x


class Corrective(Condition):
    """Nominal + correction (see the module docstring)."""

    name = "corrective"
    input_kind = "axes"
    live = True

    def __init__(self, run):
        super().__init__(run)
        self.executor = make_executor(run)
        self._names = [p.name for p in self.executor.plans]
        self.last_normal = self._first_normal()
        self.force = 0.0

    def config(self) -> dict:
        cfg = self.executor.config
        return {"executor": {k: (v.tolist() if isinstance(v, np.ndarray) else v)
                             for k, v in asdict(cfg).items()}}  # fmt: skip

    def _first_normal(self) -> np.ndarray:
        surface = self.run.surface
        if surface is not None:
            from ..core.surface import point_frame

            for p in self.executor.plans:
                if p.mode == "surface":
                    u, v = float(p.forward.x0[0]), float(p.forward.x0[1])
                    return point_frame(surface, u, v)[3]
        return np.array([0.0, 0.0, 1.0])

    def start_pose(self):
        ex = self.executor
        cmd = ex.tick((0.0, 0.0, 0.0))  # the first command of a fresh executor
        ex.reset()
        return cmd.position, cmd.orientation

    def simulated_operator(self):
        from ..operators.expert import ExpertOperator

        r = self.run
        return ExpertOperator(r.task, r.surface, r.opts.expert, r.dt, r.world)

    def observation(self, t, state, force):
        from ..operators.expert import Observation

        plan = self.executor.plan
        return Observation(t, plan.name, plan.mode, state.tcp_pos, force)

    def step(self, t, sample, hold):
        return self.executor.tick(sample.axes, self.force, hold)

    def measured_force(self, action, state) -> float:
        if action.mode == "surface":
            self.last_normal = action.normal
        self.force = state.normal_force(self.last_normal)
        return self.force

    def score(self, k, action, state, force, scores) -> None:
        if action.mode == "surface" and k % SCORE_EVERY == 0 and scores.samples_contact:
            scores.add(state.tcp_pos, force, force > CONTACT_FORCE)

    def done(self, t):
        return "completed" if self.executor.done else None

    def log_row(self, cmd, sample) -> tuple:
        return (
            cmd.segment, self._names[cmd.segment], cmd.mode, cmd.phase, cmd.direction,
            cmd.rate, sample.axes, sample.buttons, sample.stale, _seq(cmd.correction),
            FREE_VARIABLES if cmd.mode == "free" else SURFACE_VARIABLES, _seq(cmd.nominal),
            _seq(cmd.commanded), cmd.position.tolist(), cmd.nominal_position.tolist(),
            cmd.force_setpoint, NAN3,
        )  # fmt: skip

    def input_time(self, out) -> dict:
        from ..core.metrics import DEFAULT_THRESHOLD_D

        trace = out / "input.csv"
        value = None
        if trace.exists():
            from ..devices.trace import read_trace

            tr = read_trace(trace)
            if len(tr):
                # Eq. 8: ticks with the device displaced beyond d, times the period
                active = np.linalg.norm(np.asarray(tr.axes, dtype=float), axis=1)
                value = float((active > DEFAULT_THRESHOLD_D).sum() * self.run.dt)
        return {
            "input_time_s": value,
            "input_threshold": DEFAULT_THRESHOLD_D,
            "input_criterion": f"|device displacement| > {DEFAULT_THRESHOLD_D:g} (axes)",
        }
