"""A run's quality scores, fed from the loop: every tick, contact samples, task events,
the end."""

from __future__ import annotations

import functools

import numpy as np

from ..conditions.base import CONTACT_FORCE
from ..core.quality import Context, PathDeviation, Quality
from ..core.scoring import GRID, General, ScoreBatch, footprint_cells, footprint_window
from ..logs.schema import FLAG_NAMES


def compiled_closest(surface):
    """The scorers' closest points, compiled (``accel.spatial.ClosestPoints``), or None
    without a surface."""
    if surface is None:
        return None
    from ..accel.spatial import ClosestPoints

    return ClosestPoints(surface)


@functools.cache
def compiled_footprint_cells():
    """The grid's :func:`~csa_cli.core.scoring.footprint_cells`, compiled
    (:func:`csa_cli.accel.compile_reference`; interpreted without numba), and called
    once on no centres: numba compiles (or loads it from its cache) here, before the
    run's ticks, not at its first batch of samples (a live run's ticks are paced)."""
    from ..accel import compile_reference, register_jitable

    register_jitable(footprint_window)
    fn = compile_reference(footprint_cells)
    none = np.zeros(0)
    fn((np.arange(GRID) + 0.5) / GRID, GRID, 1.0, 1.0, none, none)
    return fn


class Scores:
    """The task's declared measures (``task.quality``), the general ones, and what the
    loop feeds them.

    Parameters
    ----------
    run : RunContext
        Its ``world`` is the drawn variability the measures score against.

    Attributes
    ----------
    quality : Quality
    tool_on : bool
        Whether the surface tool works (a pad is off until ``tool_on``; other tools on).
    """

    def __init__(self, run):
        task = run.task
        measures = task.quality
        surface = run.real_surface  # contacts are scored on the real part (its (u, v))
        deviation = any(m.kind == PathDeviation.kind for m in measures)
        ctx = Context(
            run.world, surface, run.nominal_uv if surface is not None else None,
            run.reference if deviation else None, task.workpiece_position,
            compiled_footprint_cells() if surface is not None else None,
        )  # fmt: skip
        self.quality = Quality(measures, ctx, General(FLAG_NAMES, contact_force=CONTACT_FORCE))
        # surface measures: contact samples scored a batch at a time (ScoreBatch)
        sinks = self.quality.sinks
        self.batch = (
            ScoreBatch(sinks, surface, closest=compiled_closest(surface)) if sinks else None
        )
        self._events = [s for s in self.quality.scorers if s.event is not None]
        self._tracks = [s for s in self.quality.scorers if isinstance(s, PathDeviation)]
        self._general = self.quality.general.tick
        self.tool_on = task.tool != "pad"
        self.tool_position = None

    @property
    def tracks_path(self) -> bool:
        """Whether a measure follows the tool along segments (:meth:`tick`'s segment)."""
        return bool(self._tracks)

    @property
    def samples_contact(self) -> bool:
        """Whether the measures take contact samples (:meth:`add`)."""
        return self.batch is not None

    def tick(self, action, state, force: float, flags: int, segment: int | None = None) -> None:
        """Every tick, after the step: the action, the cell's state, the measured
        normal force (N), the tick's flags (the action's and the loop's) and the segment
        the tool is in (default: the action's)."""
        self._general(action.mode == "surface", action.force_setpoint, force, flags)
        self.tool_position = state.tcp_pos
        if self._tracks:
            seg = action.segment if segment is None else segment
            for s in self._tracks:
                if seg in s.segments:
                    s.add(state.tcp_pos)

    def add(self, position, force: float, contact: bool, uv=None) -> None:
        """A contact sample: the tool point (3,) m, the normal force N, whether it
        touches, and the (u, v) where it was last on the surface (None: its own)."""
        self.batch.add(position, force, contact, self.tool_on, uv)

    def event(self, event: str, cell) -> None:
        """A task event, before the cell carries it out: the measures of the event score
        where it happens (``gripper_open``: where the held part is let go, nothing if
        none is held; other events: the tool point); the tool switched on or off."""
        if event == "tool_on":
            self.tool_on = True
        elif event == "tool_off":
            self.tool_on = False
        scorers = [s for s in self._events if s.event == event]
        if not scorers:
            return
        where = cell.held_position() if event == "gripper_open" else self.tool_position
        if where is not None:
            for s in scorers:
                s.release(where)

    def summary(self, status: str | None) -> dict:
        """The quality block of the summary, for a run that ended with ``status``."""
        if self.batch is not None:
            self.batch.flush()
        return self.quality.summary(status == "completed")
