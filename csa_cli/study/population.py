"""Simulated participants: a population of human operators, drawn per participant.

A study declares, for each parameter of :data:`FIELDS`, a fixed value or a distribution
(``{normal: {mean, sd}, within: [lo, hi]}`` or ``{uniform: {low, high}}``, as a task's
variability). Each participant draws their own values once (:func:`draw_participant`,
one random stream per parameter, seeded by the study's seed, the participant and the
parameter's name), and practice changes them from run to run (:func:`practised`: the
power law of practice). :func:`operator_configs` turns a participant at a given practice
into the simulated operators' configurations. docs/study.md gives the defaults' sources.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

import numpy as np

from ..core.variability import Distribution, FieldSpec
from .design import seed_of

#: The population's parameters: name -> (bounds and unit, default, what it means).
FIELDS: dict[str, tuple[FieldSpec, object, str]] = {
    "reaction_time": (
        FieldSpec((), 0.0, 10.0, "s"),
        Distribution("normal", {"mean": 0.25, "sd": 0.05}, (0.15, 0.45)),
        "delay between seeing and acting",
    ),
    "perception_noise": (
        FieldSpec((), 0.0, 0.05, "m"),
        Distribution("normal", {"mean": 0.0003, "sd": 0.0001}, (0.0001, 0.0006)),
        "s.d. of the error in judging each deviation of the real cell from the model",
    ),
    "motor_noise": (
        FieldSpec((), 0.0, 1.0, "device units"),
        Distribution("normal", {"mean": 0.03, "sd": 0.01}, (0.01, 0.06)),
        "s.d. of the hand's jitter on the input device (its axes span [-1, 1])",
    ),
    "correction_gain": (
        FieldSpec((), 0.0, 3.0),
        Distribution("normal", {"mean": 1.0, "sd": 0.04}, (0.9, 1.1)),
        "how much of a needed correction is made (< 1 under-corrects, > 1 over-corrects)",
    ),
    "speed": (
        FieldSpec((), 0.05, 20.0),
        Distribution("normal", {"mean": 1.0, "sd": 0.2}, (0.6, 1.5)),
        "movement speed relative to the motor model's (its times divided by this)",
    ),
    "learning": (
        FieldSpec((), 0.0, 1.0),
        Distribution("normal", {"mean": 0.2, "sd": 0.1}, (0.0, 0.5)),
        "exponent of the power law of practice over runs in one condition",
    ),
}
#: s: practice never takes a reaction time below this.
MIN_LEARNED_REACTION_S = 0.1


@dataclass(frozen=True)
class Human:
    """One simulated participant's parameters (see :data:`FIELDS` for units)."""

    reaction_time: float
    perception_noise: float
    motor_noise: float
    correction_gain: float
    speed: float
    learning: float

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def draw_participant(population: dict, seed: int, participant: str) -> Human:
    """A participant's parameters: each parameter of ``population`` (name -> float or
    :class:`Distribution`; the defaults of :data:`FIELDS` for any not given) drawn from
    its own stream, seeded by ``(seed, participant, name)``."""
    values = {}
    for name, (_, default, _) in FIELDS.items():
        spec = population.get(name, default)
        if isinstance(spec, Distribution):
            rng = np.random.default_rng(seed_of(seed, "population", participant, name))
            values[name] = float(spec.sample(rng))
        else:
            values[name] = float(spec)
    return Human(**values)


def practised(h: Human, practice: int) -> Human:
    """``h`` at their ``practice``-th run in a condition (1: the first): reaction time,
    noises and movement times scale by ``practice ** -learning`` (the power law of
    practice), the reaction time never below :data:`MIN_LEARNED_REACTION_S`."""
    f = float(practice) ** -h.learning
    rt = h.reaction_time if h.reaction_time <= MIN_LEARNED_REACTION_S else max(
        h.reaction_time * f, MIN_LEARNED_REACTION_S
    )  # fmt: skip
    return replace(
        h, reaction_time=rt, perception_noise=h.perception_noise * f,
        motor_noise=h.motor_noise * f, speed=h.speed / f,
    )  # fmt: skip


def operator_configs(h: Human, seed: int):
    """The simulated operators' configurations for a participant (already
    :func:`practised`): the corrective expert's :class:`ExpertConfig` and the baseline
    experts' :class:`BaselineExpertConfig` (their motor models sped up by ``speed``).

    Returns
    -------
    (ExpertConfig, BaselineExpertConfig)
    """
    from ..operators.baseline import BaselineExpertConfig
    from ..operators.expert import ExpertConfig

    expert = ExpertConfig(
        reaction_delay=h.reaction_time, gain=h.correction_gain, noise=h.motor_noise,
        seed=seed, perception_noise=h.perception_noise,
    )  # fmt: skip
    base = BaselineExpertConfig()
    baseline = replace(
        base, manual_motor=faster(base.manual_motor, h.speed),
        divisible_motor=faster(base.divisible_motor, h.speed),
    )  # fmt: skip
    return expert, baseline


def faster(motor, speed: float):
    """A :class:`~csa_cli.core.motor.MotorModel` whose every movement time is divided by
    ``speed`` (intercepts and slopes of both laws) and whose speed cap is multiplied by
    it: a participant who moves ``speed`` times as fast as the model's person."""
    k = float(speed)
    return replace(
        motor, fitts_a=motor.fitts_a / k, fitts_b=motor.fitts_b / k,
        steer_a=motor.steer_a / k, steer_b=motor.steer_b / k, max_speed=motor.max_speed * k,
    )  # fmt: skip


def check_human(h: Human) -> None:
    """Every value within its field's bounds (a drawn value always is: the study file's
    distributions are checked against them)."""
    for name, (spec, _, _) in FIELDS.items():
        x = getattr(h, name)
        if not (spec.lo <= x <= spec.hi) or not math.isfinite(x):
            raise ValueError(f"{name} = {x} outside [{spec.lo}, {spec.hi}]")
