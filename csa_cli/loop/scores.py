"""A run's quality scores, fed from the loop: contact samples, task events, the end."""

from __future__ import annotations

from ..core.quality import batched, scorer_for


def compiled_closest(surface):
    """The scorers' closest points, compiled (``accel.spatial.ClosestPoints``), or None
    (no surface, not a patch net, no numba: the core's are used)."""
    if surface is None:
        return None
    from ..accel.spatial import ClosestPoints

    closest = ClosestPoints(surface)
    return closest if closest.available else None


class Scores:
    """The task's scorer and what the loop feeds it.

    Parameters
    ----------
    run : RunContext

    Attributes
    ----------
    tool_on : bool
        Whether the surface tool works (a pad is off until ``tool_on``; other tools on).
    """

    def __init__(self, run):
        task = run.task
        surface = run.real_surface  # contacts are scored on the real part (its (u, v))
        self.scorer = scorer_for(task.name, task.scenario, surface, run.nominal_uv)
        # surface scores: contact samples scored a batch at a time (ScoreBatch)
        self.batch = batched(self.scorer, surface, compiled_closest(surface))
        self.tool_on = task.tool != "pad"

    @property
    def samples_contact(self) -> bool:
        """Whether the scorer takes contact samples (:meth:`add`)."""
        return self.batch is not None

    def add(self, position, force: float, contact: bool, uv=None) -> None:
        """A contact sample: the tool point (3,) m, the normal force N, whether it
        touches, and the (u, v) where it was last on the surface (None: its own)."""
        self.batch.add(position, force, contact, self.tool_on, uv)

    def event(self, event: str, cell) -> None:
        """A task event, before the cell carries it out: a part about to be let go is
        scored where it lies; the tool switched on or off."""
        if event == "tool_on":
            self.tool_on = True
        elif event == "tool_off":
            self.tool_on = False
        elif event == "gripper_open" and hasattr(self.scorer, "release"):
            held = cell.held_position()
            if held is not None:
                self.scorer.release(held)

    def summary(self) -> dict | None:
        """The quality block of the summary (None: the task has no scorer)."""
        s = self.batch if self.batch is not None else self.scorer
        return None if s is None else s.summary()
