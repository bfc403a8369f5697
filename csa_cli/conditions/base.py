"""What a condition is: the strategy the run loop asks, once a tick, for the robot's
command.

A condition turns the operator's input sample into what the robot cell is told to do:
the corrective condition through the executor (Eq. 1: nominal + correction), the
divisible condition through a clutched position mapping, the manual condition by
passing the tracked hand through. The loop (:mod:`csa_cli.loop.loop`) does the rest the
same way for all of them: reading the input, recording it, carrying out task events,
the cell, the scores and the logs. A new condition is one new module with a subclass of
:class:`Condition`, made known with :func:`csa_cli.conditions.register`
(docs/conditions.md, "Writing a condition").

The contract, per tick ``t`` (s from the run's start)::

    obs = condition.observation(t, state, force)   # what a simulated operator sees
    sample = source.read(t)                       # the loop
    action = condition.step(t, sample, hold)      # -> an Action (or the executor's Command)
    ... events, cell.command(action), cell.step() ...
    force = condition.measured_force(action, state)
    condition.score(k, action, state, force, scores)
    row = condition.log_row(action, sample)       # later, a batch at a time

An action is any object with the attributes of :class:`Action` that the loop and the
cell read: ``mode`` ("free" or "surface"), ``position`` (3,) m, ``orientation`` (4,)
xyzw, ``normal`` (3,) or None, ``force_setpoint`` N, ``velocity`` (3,) m/s feed-forward,
``events`` (tuple of str), ``flags`` (int), ``segment`` (int). The executor's
:class:`~csa_cli.core.executor.Command` is one.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

#: The log's per-tick fields a condition fills (:meth:`Condition.log_row`, in order);
#: the loop adds the cell's measured fields (:data:`csa_cli.loop.loop.CELL_FIELDS`).
CONDITION_FIELDS = (
    "segment", "segment_name", "mode", "phase", "direction", "rate", "input", "buttons",
    "input_stale", "correction", "correction_variables", "nominal", "commanded",
    "commanded_position", "nominal_position", "force_setpoint", "hand_position",
)  # fmt: skip
FREE_VARIABLES = ("x", "y", "z")
SURFACE_VARIABLES = ("u", "v", "force")
NAN3 = (math.nan, math.nan, math.nan)
#: Normal force above which the tool counts as in contact (N).
CONTACT_FORCE = 0.5
#: Safety stop: a run may take at most this many times its nominal duration (+ 10 s).
MAX_TIME_FACTOR = 4.0


@dataclass(frozen=True, slots=True)
class Action:
    """What a baseline condition tells the cell at one tick (see the module docstring).

    Attributes
    ----------
    mode : str
        ``free`` (pose control) or ``surface`` (hybrid: force along ``normal``).
    position : array, shape (3,)
        Commanded tool point, world, m.
    orientation : array, shape (4,)
        Commanded tool orientation, quaternion xyzw.
    normal : array, shape (3,) or None
        Surface normal at the contact (surface mode).
    force_setpoint : float
        N along -normal (surface mode; 0 in free space).
    velocity : array, shape (3,)
        Velocity feed-forward, m/s.
    events : tuple of str
        Task events to carry out this tick (``gripper_close``, ``tool_on``, ...).
    flags : int
        Validation flags (bits of :data:`csa_cli.logs.schema.FLAG_BITS`).
    segment : int
        The task segment the action belongs to (for the logs).
    extra : dict
        The condition's own log values (see its :meth:`Condition.log_row`).
    """

    mode: str
    position: np.ndarray
    orientation: np.ndarray
    normal: np.ndarray | None
    force_setpoint: float
    velocity: np.ndarray
    events: tuple = ()
    flags: int = 0
    segment: int = 0
    extra: dict = field(default_factory=dict)


class Condition(abc.ABC):
    """One experimental condition (see the module docstring).

    Parameters
    ----------
    run : csa_cli.loop.context.RunContext
        The model, task, surface, control period and options of the run.

    Class attributes
    ----------------
    name : str
        The condition's name (``csa run --condition NAME``).
    input_kind : str
        What its input must carry: ``axes`` (device axes in [-1, 1]) or ``positions``
        (a device or hand position, m).
    uses_robot : bool
        False: no robot is simulated (the loop gets a tracked hand as its cell).
    live : bool
        Whether a live device may drive it (paced to wall-clock time).
    quality_note : str or None
        Why the condition is not scored (None: it is).
    """

    name: ClassVar[str]
    input_kind: ClassVar[str] = "axes"
    uses_robot: ClassVar[bool] = True
    live: ClassVar[bool] = False
    #: Why the condition has no quality score (None: it is scored).
    quality_note: ClassVar[str | None] = None

    def __init__(self, run):
        self.run = run

    # -- set-up ----------------------------------------------------------------------
    def config(self) -> dict[str, Any]:
        """The condition's own configuration block (written into every log)."""
        return {}

    @abc.abstractmethod
    def start_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """The tool's pose at the start, ``(position (3,), quaternion xyzw (4,))``."""

    def simulated_operator(self):
        """The simulated operator of this condition (an input source), or None."""
        return None

    def begin(self, cell, scores, source) -> None:  # noqa: B027 - most need nothing
        """Called once the cell is at the start pose, before the first tick."""

    # -- each tick ---------------------------------------------------------------------
    def observation(self, t: float, state, force: float):
        """What a simulated operator sees at ``t`` (an ``Observation``) or None."""
        return None

    @abc.abstractmethod
    def step(self, t: float, sample, hold: bool):
        """The action at ``t`` for input ``sample`` (``hold``: a live device's dead-man
        or watchdog pause)."""

    @abc.abstractmethod
    def measured_force(self, action, state) -> float:
        """The normal force measured after the step (N), along the condition's normal."""

    def tool_segment(self, action, state) -> int:
        """The segment the tool is in after the step (what the path measures score it
        against): the action's, where the plan runs in step with the tool."""
        return action.segment

    def score(self, k: int, action, state, force: float, scores) -> None:  # noqa: B027
        """Feed the tick's contact to ``scores`` (a :class:`csa_cli.loop.scores.Scores`)."""

    @abc.abstractmethod
    def done(self, t: float) -> str | None:
        """None while the run goes on; else the status it ends with (``completed``)."""

    @abc.abstractmethod
    def log_row(self, action, sample) -> tuple:
        """The tick's values of :data:`CONDITION_FIELDS`, in order."""

    # -- the end -----------------------------------------------------------------------
    @abc.abstractmethod
    def input_time(self, out) -> dict[str, Any]:
        """The summary's input-time fields (``input_time_s``, ``input_threshold``, and
        ``input_criterion`` where it says how), from the run's recorded input."""

    def nominal_duration(self) -> float:
        """Nominal duration of the task, s (the time-out and the progress line)."""
        return self.run.nominal_duration

    def expected_duration(self, source) -> float:
        """How long the run should take, s (the progress line's total)."""
        return self.nominal_duration()

    def time_limit(self, source) -> float:
        """Run time after which the run ends ``timeout``, s."""
        return MAX_TIME_FACTOR * self.nominal_duration() + 10.0

    def unreachable(self, t: float, action, reason: str) -> str:
        """The message of a run stopped because the cell could not reach ``action``."""
        name = self.run.plans[action.segment].name
        return f"segment {name} at t = {t:.3f} s: unreachable ({reason})"
