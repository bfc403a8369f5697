"""The manual condition (Sec. V-B): no robot; a tracked hand (or hand-held tool) path.

The hand's positions (world, m) are replayed at the control rate for the input-time and
total-time measures; the loop's cell is a :class:`~csa_cli.loop.cell.TrackedHand`.
Quality is not scored (:data:`QUALITY_NOTE`).
"""

from __future__ import annotations

import math

import numpy as np

from .base import NAN3, Action
from .divisible import PositionCondition

#: Why the manual condition has no quality score.
QUALITY_NOTE = (
    "manual quality is not measured in simulation: a replayed hand path has no contact "
    "force, grasp or release, so polishing work, layup pressure and rivet insertion "
    "cannot be scored from it honestly"
)
_NO_ORIENTATION = np.full(4, math.nan)
_ZERO3 = np.zeros(3)


class Manual(PositionCondition):
    """The hand is the tool (see the module docstring)."""

    name = "manual"
    uses_robot = False
    quality_note = QUALITY_NOTE
    position_frame = "hand_position"
    position_comment = "hand, world, m"
    position_help = "hand position in the world"

    def config(self) -> dict:
        from ..core.metrics import DEFAULT_FILTER_HZ, DEFAULT_V_ALPHA

        return {
            "device": {"range_m": None, "frame": "world (hand)"},
            "input_measure": {"v_alpha": DEFAULT_V_ALPHA, "filter_hz": DEFAULT_FILTER_HZ,
                              "position": "hand_position"},
        }  # fmt: skip

    def simulated_operator(self):
        from ..operators.baseline import ManualExpert

        r = self.run
        return ManualExpert(r.task, r.surface, self.ref, r.opts.expert, r.opts.baseline, r.dt,
                            r.world)  # fmt: skip

    def step(self, t, sample, hold):
        self.inputs.add(t, sample.position)
        hand = np.asarray(sample.position, dtype=float)
        i = self.nearest.sample(hand)
        seg = int(self.ref.segment[i])
        return Action("free", hand, _NO_ORIENTATION, None, 0.0, _ZERO3, (), 0, seg, {"i": i})

    def measured_force(self, action, state) -> float:
        return math.nan

    def log_row(self, act, sample) -> tuple:
        return (
            act.segment, self.ref.names[act.segment], "free", math.nan, 0, math.nan,
            (0.0, 0.0, 0.0), sample.buttons, False, NAN3, ("x", "y", "z"), NAN3, NAN3, NAN3,
            self.ref.position[act.extra["i"]], math.nan, act.position,
        )  # fmt: skip
