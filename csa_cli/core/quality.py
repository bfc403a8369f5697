"""Task quality as data: declared measures, one class per kind (numpy and scipy only).

A task declares its measures (docs/tasks.md, "Quality measures"); each is a
:class:`Measure` (name, kind, fields, pass criterion) and is scored by the class
:data:`MEASURES` registers under its kind, built from its fields and the run's drawn
:class:`~csa_cli.core.variability.World` (where the targets and regions really are).
Nothing here knows a task by its name. :class:`Quality` builds a task's measures and
the general ones (:class:`~csa_cli.core.scoring.General`) and writes the summary's
quality block.

The surface measures read accumulated fields over a grid of surface cells, shared by
the measures that need the same one (a work field per tool radius, a coverage field per
footprint and force): polishing's ``marked_cleared`` and ``rest_polished`` read one work
field, as one scorer did before (:mod:`csa_cli.core.scoring`: the grid, the fields and
the batches of contact samples that feed them).
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar

import numpy as np

from .scoring import (
    GRID,
    CoverageField,
    Grid,
    PeakField,
    WorkField,
    mean_speeds,
    polyline_distance,
    true_path,
)

#: The keys of the quality block that no measure may take.
RESERVED_KEYS = ("passed", "general")


@dataclass(frozen=True)
class Measure:
    """A declared quality measure (one entry of a task's ``quality`` block).

    Attributes
    ----------
    name : str
        The measure's key in the summary's quality block.
    kind : str
        A key of :data:`MEASURES`.
    fields : dict
        The kind's fields, validated, defaults filled (:attr:`Scorer.FIELDS`).
    criterion : dict or None
        The pass criterion, one entry (``{"min_fraction": 0.95}``, ``{"max": 5.0}``,
        ``{"all": True}``); None: the measure is reported, not passed.
    """

    name: str
    kind: str
    fields: dict = field(default_factory=dict)
    criterion: dict | None = None


@dataclass(frozen=True)
class Field:
    """One field of a measure kind, as the task file gives it (checked at load).

    Attributes
    ----------
    type : str
        ``float``; ``names`` (a list of variability names) / ``name`` (one), of the
        variability kind ``refers``; ``measure`` (the name of a measure of kind
        ``refers``); ``segments`` (segment names, at least one); ``uv_box``
        (``[[u0, v0], [u1, v1]]``); ``widths`` ([2] m, > 0); ``event``; ``key`` (a key
        of the quality block); ``choice`` (one of ``choices``).
    default : object
        None: the field is required.
    lo, hi, lo_open : float
        Bounds of a ``float`` (``lo_open``: lo itself is refused).
    unit : str
    refers : str or None
    choices : tuple of str
    """

    type: str
    default: Any = None
    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    unit: str = ""
    refers: str | None = None
    choices: tuple = ()


class Context:
    """What measures are built from: the drawn world and the model's surface and path.

    Parameters
    ----------
    world : World
        The run's drawn variability (:func:`csa_cli.core.variability.world_of`).
    surface : Surface or None
        The work piece's surface, world coordinates.
    nominal_uv : array, shape (n, 2), optional
        The nominal path's (u, v) on the surface.
    reference : Reference, optional
        The nominal path sampled with zero input (path deviation).
    origin : array, shape (3,), optional
        The work piece's origin, world, m (the part pose turns about it).
    cells : callable, optional
        The grid's :func:`~csa_cli.core.scoring.footprint_cells`, compiled by the caller
        (default: the interpreted one; :class:`~csa_cli.core.scoring.Grid`).
    """

    def __init__(
        self, world, surface=None, nominal_uv=None, reference=None, origin=None, cells=None
    ):
        self.world = world
        self.cells = cells
        self.surface = surface
        self.nominal_uv = np.zeros((0, 2)) if nominal_uv is None else np.asarray(nominal_uv)
        self.reference = reference
        self.origin = np.zeros(3) if origin is None else np.asarray(origin, dtype=float)
        self._shared: dict = {}
        self.built: dict = {}  # measures built so far, by name

    @cached_property
    def grid(self) -> Grid:
        return Grid(*mean_speeds(self.surface), cells=self.cells)

    def shared(self, key: tuple, make):
        """The accumulator of ``key``, made by ``make()`` the first time."""
        if key not in self._shared:
            self._shared[key] = make()
        return self._shared[key]

    @property
    def sinks(self) -> list:
        """The contact accumulators made, in the order they were made."""
        return list(self._shared.values())


# -- the measure kinds --------------------------------------------------------------------

_M = "m"
_TOOL_RADIUS = Field("float", 0.015, 0.0, 0.5, True, _M)


class Scorer(abc.ABC):
    """A measure being scored (base of the kinds).

    Class attributes: ``kind``; ``FIELDS`` (field name -> :class:`Field`);
    ``CRITERIA`` (the pass criteria it takes); ``derived`` (built after the others: it
    reads another measure).
    """

    kind: ClassVar[str]
    FIELDS: ClassVar[dict[str, Field]] = {}
    CRITERIA: ClassVar[tuple[str, ...]] = ("max",)
    derived: ClassVar[bool] = False
    #: the task event whose position it scores (None: none)
    event: str | None = None

    def __init__(self, measure: Measure, ctx: Context):
        self.measure = measure
        self.name = measure.name
        self.f = measure.fields

    @classmethod
    def keys(cls, measure: Measure) -> tuple[str, ...]:
        """The keys it writes into the quality block."""
        return (measure.name,)

    @abc.abstractmethod
    def value(self):
        """The measure's value (its key's), or None (nothing to measure)."""

    def summary(self) -> dict:
        return {self.name: self.value()}

    def passed(self) -> bool | None:
        """Whether the criterion holds (None: the measure has none)."""
        c = self.measure.criterion
        if c is None:
            return None
        (op, limit), = c.items()  # fmt: skip
        v = self.value()
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return False
        return bool(v <= limit) if op == "max" else bool(v >= limit)


class TargetsReached(Scorer):
    """Lateral (world x-y) distance of a released part from its target's true position,
    at each ``event`` in turn (the k-th release against the k-th target)."""

    kind = "targets_reached"
    FIELDS = {
        "targets": Field("names", refers="target_offset"),
        "event": Field("event", "gripper_open"),
        "tolerance": Field("float", 0.001, 0.0, 0.1, True, _M),
        "of_key": Field("key", "of"),
        "list_key": Field("key", "targets"),
        "index_key": Field("key", "target"),
    }
    CRITERIA = ("all",)

    def __init__(self, measure, ctx):
        super().__init__(measure, ctx)
        self.event = self.f["event"]
        self.true = np.array([ctx.world.targets[n].true for n in self.f["targets"]], dtype=float)
        self.tol = float(self.f["tolerance"])
        self.results: list[dict] = []

    @classmethod
    def keys(cls, measure):
        f = measure.fields
        return (measure.name, f["of_key"], f["list_key"])

    def release(self, position) -> None:
        """The event came with the part at ``position`` (world, m)."""
        k = len(self.results)
        if k >= len(self.true):
            return
        p = np.asarray(position, dtype=float)
        lateral = float(np.hypot(*(p[:2] - self.true[k, :2])))
        self.results.append(
            {self.f["index_key"]: k + 1, "lateral_error_mm": lateral * 1e3,
             self.name: lateral <= self.tol}
        )  # fmt: skip

    def value(self) -> int:
        return int(sum(r[self.name] for r in self.results))

    def summary(self):
        return {
            self.name: self.value(),
            self.f["of_key"]: len(self.true),
            self.f["list_key"]: self.results,
        }

    def passed(self):
        if self.measure.criterion is None:
            return None
        n = len(self.true)
        return bool(self.value() == n and len(self.results) == n)


class _WorkFraction(Scorer):
    """Fraction of an area's cells whose work reached ``work``."""

    CRITERIA = ("min_fraction",)

    def __init__(self, measure, ctx):
        super().__init__(measure, ctx)
        r = float(self.f["tool_radius"])
        self.field = ctx.shared(("work", r), lambda: WorkField(ctx.grid, r))
        self.area = np.zeros((GRID, GRID), dtype=bool)

    def value(self) -> float:
        done = self.field.work >= float(self.f["work"])
        return float(done[self.area].mean()) if self.area.any() else 1.0


class RegionWork(_WorkFraction):
    """Work reached in a region variability's (drawn) disc."""

    kind = "region_work"
    FIELDS = {
        "region": Field("name", refers="region"),
        "work": Field("float", None, 0.0, math.inf, True, "N m"),
        "tool_radius": _TOOL_RADIUS,
    }

    def __init__(self, measure, ctx):
        super().__init__(measure, ctx)
        reg = ctx.world.regions[self.f["region"]]
        self.area = ctx.grid.disc(reg.center_uv, float(reg.radius_uv))


#: A path swath subsampled to at most about this many footprints.
_SWATH_SAMPLES = 4000


class PathWork(_WorkFraction):
    """Work reached in the core of the nominal path's swath (``core`` x the tool radius
    of the path; its rim gets little work from one pass), the ``exclude`` regions left
    out."""

    kind = "path_work"
    FIELDS = {
        "work": Field("float", None, 0.0, math.inf, True, "N m"),
        "tool_radius": _TOOL_RADIUS,
        "core": Field("float", 0.7, 0.0, 1.0, True),
        "exclude": Field("names", (), refers="region"),
    }

    def __init__(self, measure, ctx):
        super().__init__(measure, ctx)
        g = ctx.grid
        area = np.zeros((GRID, GRID), dtype=bool)
        core = float(self.f["core"]) * self.field.r
        nominal = ctx.nominal_uv
        swath = nominal[:: max(1, len(nominal) // _SWATH_SAMPLES)]
        cells, _ = g.cells(swath[:, 0], swath[:, 1], core, core)
        area.reshape(-1)[cells] = True
        for name in self.f["exclude"]:
            reg = ctx.world.regions[name]
            area &= ~g.disc(reg.center_uv, float(reg.radius_uv))
        self.area = area


class Coverage(Scorer):
    """Fraction of ``area_uv`` covered by the footprint at ``min_force`` or more."""

    kind = "coverage"
    FIELDS = {
        "area_uv": Field("uv_box"),
        "min_force": Field("float", 10.0, 0.0, math.inf, False, "N"),
        "footprint": Field("widths", unit=_M),
    }
    CRITERIA = ("min_fraction",)

    def __init__(self, measure, ctx):
        super().__init__(measure, ctx)
        g = ctx.grid
        wu, wv = self.f["footprint"]
        ru, rv, fmin = wu / 2, wv / 2, float(self.f["min_force"])
        self.field = ctx.shared(("cover", ru, rv, fmin), lambda: CoverageField(g, ru, rv, fmin))
        (u0, v0), (u1, v1) = self.f["area_uv"]
        c = g.c
        self.area = (
            (c[:, None] >= u0) & (c[:, None] <= u1) & (c[None, :] >= v0) & (c[None, :] <= v1)
        )
        self.grid = g

    def value(self) -> float:
        return float((self.field.covered & self.area).sum() / self.area.sum())


class LargestGap(Scorer):
    """The longest run of uncovered cells of a coverage measure's area along ``along``
    (``u``: across passes that run along v), in mm."""

    kind = "largest_gap"
    FIELDS = {
        "of": Field("measure", refers="coverage"),
        "along": Field("choice", "u", choices=("u", "v")),
    }
    derived = True

    def __init__(self, measure, ctx):
        super().__init__(measure, ctx)
        self.cover = ctx.built[self.f["of"]]

    def value(self) -> float:
        cov = self.cover
        area, covered, step = cov.area, cov.field.covered, cov.grid.su
        if self.f["along"] == "v":
            area, covered, step = area.T, covered.T, cov.grid.sv
        js = np.flatnonzero(area.any(axis=0))
        # each column of the area, uncovered cells True, between two False: a run of
        # True starts where a column steps up and ends where it steps down
        runs = np.pad((area[:, js] & ~covered[:, js]).T, ((0, 0), (1, 1))).ravel()
        step_at = np.diff(runs.astype(np.int8))
        lengths = np.flatnonzero(step_at == -1) - np.flatnonzero(step_at == 1)
        gap = int(lengths.max()) if len(lengths) else 0
        return gap * step / GRID * 1e3


class PeakForce(Scorer):
    """The largest normal force (N) of the contact samples the surface measures take."""

    kind = "peak_force"

    def __init__(self, measure, ctx):
        super().__init__(measure, ctx)
        self.field = ctx.shared(("peak",), PeakField)

    def value(self) -> float:
        return self.field.peak


class PathDeviation(Scorer):
    """The largest distance (mm) of the tool from the true path of ``segments``: the
    nominal path moved by the segments' path offsets and the part's pose."""

    kind = "path_deviation"
    FIELDS = {"segments": Field("segments")}

    def __init__(self, measure, ctx):
        super().__init__(measure, ctx)
        ref = ctx.reference
        index = {n: k for k, n in enumerate(ref.names)}
        self.segments = frozenset(index[s] for s in self.f["segments"])
        self.path = true_path(ctx, [index[s] for s in self.f["segments"]])
        self.points: list = []

    def add(self, position) -> None:
        """A tool position (3,) m during one of the segments."""
        self.points.append(position)

    def value(self) -> float | None:
        if not self.points:
            return None
        p = np.asarray(self.points, dtype=float).reshape(-1, 3)
        return float(polyline_distance(self.path, p).max() * 1e3)


#: The measure kinds, by the name a task file gives them.
MEASURES: dict[str, type[Scorer]] = {
    c.kind: c
    for c in (
        TargetsReached,
        RegionWork,
        PathWork,
        Coverage,
        LargestGap,
        PeakForce,
        PathDeviation,
    )  # fmt: skip
}


# -- a task's quality ------------------------------------------------------------------


class Quality:
    """A task's measures built for one run, and its general measures.

    Parameters
    ----------
    measures : sequence of Measure
        The task's declared measures (``Task.quality``).
    ctx : Context
    general : csa_cli.core.scoring.General

    Attributes
    ----------
    scorers : list of Scorer
        In the order declared.
    sinks : list
        The contact accumulators (``update_many``) the surface measures read.
    """

    def __init__(self, measures, ctx: Context, general):
        for m in sorted(measures, key=lambda m: MEASURES[m.kind].derived):
            ctx.built[m.name] = MEASURES[m.kind](m, ctx)
        self.scorers = [ctx.built[m.name] for m in measures]
        self.sinks = ctx.sinks
        self.general = general

    def summary(self, completed: bool) -> dict:
        """The quality block: each measure's keys, ``passed`` (every measure with a
        criterion passed; for a task with none, whether the run completed),
        ``general``."""
        out: dict = {}
        verdicts = []
        for s in self.scorers:
            out.update(s.summary())
            verdicts.append(s.passed())
        judged = [v for v in verdicts if v is not None]
        out["passed"] = all(judged) if judged else bool(completed)
        out["general"] = self.general.summary(completed)
        return out


__all__ = [
    "MEASURES",
    "RESERVED_KEYS",
    "Context",
    "Coverage",
    "Field",
    "LargestGap",
    "Measure",
    "PathDeviation",
    "PathWork",
    "PeakForce",
    "Quality",
    "RegionWork",
    "Scorer",
    "TargetsReached",
]
