"""What the surface measures accumulate, and the batches that feed them (numpy and
scipy only).

A grid of surface cells over (u, v) (:data:`GRID` cells per unit) and the cells under
a batch of footprints (:func:`footprint_cells`: plain Python on floats and arrays, which
a run compiles as it is with numba, :mod:`csa_cli.loop.scores`), the fields the
measures of :mod:`csa_cli.core.quality` read from it (:class:`WorkField`: work, force x
sliding distance, per cell under a tool; :class:`CoverageField`: cells covered by a
footprint pressed hard enough; :class:`PeakField`: the largest force), and
:class:`ScoreBatch`, which gives them a run's contact samples a batch at a time: the
samples' surface coordinates are found and scored once per :data:`SCORE_BATCH`
samples, in numpy; a batch gives the same result, to the bit, as its samples one by one.
Also the geometry of path deviation (:func:`true_path`, :func:`polyline_distance`)
and the general measures every scored run gets, tick by tick (:class:`General`).
"""

from __future__ import annotations

import math

import numpy as np

from .surface import closest_points

#: Cells per unit of surface parameter (grid of the surface measures).
GRID = 200
#: Contact samples a ScoreBatch holds before it scores them (~1 s of a run at 250 Hz).
SCORE_BATCH = 256


def footprint_window(n: int, hu: float, hv: float, u: float, v: float):
    """The rows [i0, i1) and columns [j0, j1) of an ``n`` x ``n`` grid of cells over
    [0, 1]^2 that an ellipse of half-axes (hu, hv) (parameter units) around (u, v) can
    touch (empty where i0 >= i1 or j0 >= j1)."""
    # int() of a float truncates toward zero
    i0, i1 = max(int((u - hu) * n), 0), min(int((u + hu) * n) + 1, n)
    j0, j1 = max(int((v - hv) * n), 0), min(int((v + hv) * n) + 1, n)
    return i0, i1, j0, j1


def footprint_cells(c, n: int, hu: float, hv: float, u, v):
    """The cells within the ellipse of half-axes (hu, hv) (parameter units) around each
    centre ``(u[k], v[k])``: a cell is in when its centre ``(c[i], c[j])`` has
    ``((c[i] - u) / hu)^2 + ((c[j] - v) / hv)^2 <= 1``.

    Plain Python on floats and float64 arrays, written so that numba compiles it as it
    is (:func:`csa_cli.loop.scores.compiled_footprint_cells`; ``footprint_window`` must
    be registered for it).

    Parameters
    ----------
    c : array, shape (n,)
        The cells' centres along u and along v, parameter units.
    n : int
    hu, hv : float
    u, v : array, shape (m,)

    Returns
    -------
    cells : array of int64, shape (p,)
        The flat indices ``i * n + j``, in the order of k, then row by row.
    owner : array of int64, shape (p,)
        Each cell's k.
    """
    size = 0
    for k in range(len(u)):
        i0, i1, j0, j1 = footprint_window(n, hu, hv, u[k], v[k])
        if i1 > i0 and j1 > j0:
            size += (i1 - i0) * (j1 - j0)
    cells = np.empty(size, dtype=np.int64)
    owner = np.empty(size, dtype=np.int64)
    dv2 = np.empty(n)  # ((c[j] - v) / hv)^2 of a centre's columns
    m = 0
    for k in range(len(u)):
        uk, vk = u[k], v[k]
        i0, i1, j0, j1 = footprint_window(n, hu, hv, uk, vk)
        for j in range(j0, j1):
            dv = (c[j] - vk) / hv
            dv2[j] = dv * dv
        for i in range(i0, i1):
            du = (c[i] - uk) / hu
            du2 = du * du
            for j in range(j0, j1):
                if du2 + dv2[j] <= 1.0:
                    cells[m] = i * n + j
                    owner[m] = k
                    m += 1
    return cells[:m], owner[:m]


class Grid:
    """A grid of surface cells over (u, v), with the metric size of a parameter step.

    Parameters
    ----------
    speed_u, speed_v : float
        Metres per unit u and v.
    cells : callable, optional
        :func:`footprint_cells`, or the same function compiled (the caller's: core
        compiles nothing); default: the interpreted one.
    """

    def __init__(self, speed_u: float, speed_v: float, cells=None):
        self.n = GRID
        self.c = (np.arange(GRID) + 0.5) / GRID
        self.su, self.sv = float(speed_u), float(speed_v)  # metres per unit u, v
        self._cells = footprint_cells if cells is None else cells

    def cells(self, u, v, ru: float, rv: float) -> tuple[np.ndarray, np.ndarray]:
        """:func:`footprint_cells` of ellipses of half-axes (ru, rv) metres around the
        centres ``(u[k], v[k])``: the flat indices (``i * n + j``) of the cells within
        each, and each cell's ``k``, in the order of k, then row by row."""
        u = np.ascontiguousarray(u, dtype=float).reshape(-1)
        v = np.ascontiguousarray(v, dtype=float).reshape(-1)
        return self._cells(self.c, self.n, ru / self.su, rv / self.sv, u, v)

    def disc(self, center_uv, radius_uv: float) -> np.ndarray:
        """Cells whose centre is within ``radius_uv`` of ``center_uv`` in (u, v)."""
        cu, cv = center_uv
        c = self.c
        return (c[:, None] - cu) ** 2 + (c[None, :] - cv) ** 2 <= radius_uv * radius_uv


def mean_speeds(surface) -> tuple[float, float]:
    """Mean metres per unit u and per unit v over the surface (7 x 7 samples)."""
    from .surface import derivatives

    g = np.linspace(0.05, 0.95, 7)
    uu, vv = np.meshgrid(g, g, indexing="ij")
    d = derivatives(surface, uu.ravel(), vv.ravel(), order=1)
    return (
        float(np.linalg.norm(d[:, 1, 0], axis=1).mean()),
        float(np.linalg.norm(d[:, 0, 1], axis=1).mean()),
    )


class WorkField:
    """Accumulated work (force x sliding distance) per surface cell, under a tool of
    radius ``radius`` m."""

    needs_uv = True

    def __init__(self, grid: Grid, radius: float):
        self.grid, self.r = grid, float(radius)
        self.work = np.zeros((GRID, GRID))
        self._last = None

    def update_many(self, uv, position, force, in_contact) -> None:
        """Samples in order: uv (n, 2), position (n, 3) m, force (n,) N, in_contact (n,).
        Work at a sample is force x the distance slid since the sample before, when both
        are in contact with a positive force; it goes to the cells under the tool."""
        uv, p, f, on = _samples(uv, position, force, in_contact)
        if not len(f):
            return
        on &= f > 0.0
        prev = np.empty_like(p)
        prev[1:] = p[:-1]
        prev[0] = self._last if self._last is not None else p[0]
        had = np.empty_like(on)
        had[1:] = on[:-1]
        had[0] = self._last is not None
        self._last = p[-1].copy() if on[-1] else None
        d = p - prev
        ds = np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2])
        go = np.flatnonzero(on & had & (ds > 0.0))
        if not len(go):
            return
        cells, k = self.grid.cells(uv[go, 0], uv[go, 1], self.r, self.r)
        # in sample order, one addition per cell and sample: as a sample at a time
        np.add.at(self.work.reshape(-1), cells, (f[go] * ds[go])[k])


class CoverageField:
    """Surface cells covered by an elliptic footprint (half-axes ``ru`` along u, ``rv``
    along v, m) pressed with at least ``min_force`` N."""

    needs_uv = True

    def __init__(self, grid: Grid, ru: float, rv: float, min_force: float):
        self.grid, self.ru, self.rv, self.min_force = grid, float(ru), float(rv), float(min_force)
        self.covered = np.zeros((GRID, GRID), dtype=bool)

    def update_many(self, uv, position, force, in_contact) -> None:
        """Samples: uv (n, 2), force (n,) N, in_contact (n,); ``position`` unused."""
        uv, _p, f, on = _samples(uv, None, force, in_contact)
        go = np.flatnonzero(on & (f >= self.min_force))
        cells, _k = self.grid.cells(uv[go, 0], uv[go, 1], self.ru, self.rv)
        self.covered.reshape(-1)[cells] = True


class PeakField:
    """The largest force of the contact samples (in contact or not; NaN ignored)."""

    needs_uv = False

    def __init__(self):
        self.peak = 0.0

    def update_many(self, uv, position, force, in_contact) -> None:
        f = np.asarray(force, dtype=float).reshape(-1)
        finite = f[~np.isnan(f)]
        if len(finite):
            self.peak = max(self.peak, float(finite.max()))


def _samples(uv, position, force, in_contact):
    f = np.asarray(force, dtype=float).reshape(-1)
    n = len(f)
    uv = np.asarray(uv, dtype=float).reshape(n, 2)
    on = np.array(in_contact, dtype=bool).reshape(n)
    p = None if position is None else np.asarray(position, dtype=float).reshape(n, 3)
    return uv, p, f, on


class ScoreBatch:
    """Feeds contact accumulators their samples a batch at a time.

    ``add`` keeps one sample (tool position, measured normal force, in contact, tool
    on, and the contact's (u, v) if the caller knows it); every ``size`` samples, and
    in :meth:`flush`, the batch is scored: the (u, v) not given are found by
    :func:`~csa_cli.core.surface.closest_points` (vectorised Newton from the surface's
    sample grid), or by ``closest`` when given (a function of the points (m, 3) giving
    their (u, v) (m, 2), such as the run's compiled ``accel.spatial.ClosestPoints``),
    and each sink's ``update_many`` takes them all. The scores depend on the samples
    only, not on where the batches end, except for the closest points' last bits, which
    the fixed batch size keeps deterministic. A sample whose position is not finite, or
    taken with the tool off, counts as out of contact. An interrupt (Ctrl-C) while a
    batch is scored loses that batch's samples (up to ``size``, ~1 s of a run).
    """

    def __init__(self, sinks, surface, size: int = SCORE_BATCH, closest=None):
        self.sinks = list(sinks)
        self.surface = surface
        self.size = int(size)
        self.closest = closest
        self.needs_uv = any(s.needs_uv for s in self.sinks)
        self._rows: list = []

    def add(self, position, force: float, contact: bool, tool_on: bool, uv=None) -> None:
        """One sample; ``position`` 3 floats (m), ``uv`` 2 floats or None (found)."""
        rows = self._rows
        rows.append((position, force, contact and tool_on, uv))
        if len(rows) >= self.size:
            self.flush()

    def flush(self) -> None:
        """Score the samples held."""
        rows, self._rows = self._rows, []
        if not rows:
            return
        position, force, contact, known = zip(*rows, strict=True)
        pos = np.array(position, dtype=float).reshape(-1, 3)
        force = np.array(force, dtype=float)
        # a tool position that is not finite (a simulation that blew up) touches nothing
        contact = np.array(contact, dtype=bool) & np.isfinite(pos).all(axis=1)
        uv = np.full((len(rows), 2), np.nan)
        given = [i for i, x in enumerate(known) if x is not None]
        if given:
            uv[given] = [known[i] for i in given]
        # only samples that can count need their (u, v)
        need = np.flatnonzero(np.isnan(uv[:, 0]) & contact) if self.needs_uv else ()
        if len(need):
            if self.closest is not None:
                uv[need] = self.closest(pos[need])
            else:
                uv[need], _dist = closest_points(self.surface, pos[need])
        for s in self.sinks:
            s.update_many(uv, pos, force, contact)


def true_path(ctx, segments) -> np.ndarray:
    """The true path of the given segments (indices into ``ctx.reference``), shape
    (n, 3), m: on a surface segment, the nominal (u, v) plus the segment's (u, v) path
    offsets, on the real part's surface (``ctx.surface``); in free space, the nominal
    positions moved with the part (its pose about ``ctx.origin``); metric path offsets
    added to both."""
    from .surface import evaluate

    ref, world = ctx.reference, ctx.world
    pose = None if world.part_pose is None else world.part_pose.transform(ctx.origin)
    parts = []
    for k in segments:
        sl = slice(int(ref.starts[k]), int(ref.starts[k + 1]))
        offsets = [o for o in world.path_offsets.values() if ref.names[k] in o.segments]
        if ref.modes[k] == "surface":
            uv = ref.uv[sl] + sum((o.offset_uv for o in offsets if o.offset_uv is not None),
                                  np.zeros(2))  # fmt: skip
            p = evaluate(ctx.surface, uv[:, 0], uv[:, 1])
        else:
            p = ref.position[sl] if pose is None else ref.position[sl] @ pose[0].T + pose[1]
        parts.append(p + sum((o.offset for o in offsets if o.offset is not None), np.zeros(3)))
    return np.concatenate(parts)


def polyline_distance(path: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance (m) of each point (m, 3) from the polyline ``path`` (n, 3): to the
    pieces either side of its nearest vertex."""
    from scipy.spatial import cKDTree

    if len(path) == 1:
        return np.linalg.norm(points - path[0], axis=1)
    _, k = cKDTree(path).query(points)
    best = np.full(len(points), np.inf)
    for a in (np.maximum(k - 1, 0), np.minimum(k, len(path) - 2)):
        p0, d = path[a], path[a + 1] - path[a]
        dd = np.einsum("ij,ij->i", d, d)
        s = np.clip(np.einsum("ij,ij->i", points - p0, d) / np.where(dd > 0, dd, 1.0), 0, 1)
        best = np.minimum(best, np.linalg.norm(points - (p0 + s[:, None] * d), axis=1))
    return best


class General:
    """The measures every scored run gets, fed every tick.

    Parameters
    ----------
    flag_names : sequence of str
        The per-tick flag bits' names, bit 0 first.
    limit_flag : str
        The flag of a joint limit that shaped the command.
    contact_force : float
        N: a surface tick counts as in contact above it.
    """

    def __init__(self, flag_names, limit_flag: str = "limit_active", contact_force: float = 0.5):
        self.names = tuple(flag_names)
        self.limit = self.names.index(limit_flag)
        self.contact = float(contact_force)
        self.by_flags: dict[int, int] = {}  # ticks per non-zero flags word
        self.peak = 0.0
        self.sq, self.n = 0.0, 0

    def tick(self, surface: bool, setpoint: float, force: float, flags: int) -> None:
        """One tick: whether it is on the surface, the force set-point and the measured
        normal force (N), the tick's flags."""
        if force > self.peak:  # (NaN: not)
            self.peak = force
        if surface and force > self.contact:
            e = force - setpoint
            self.sq += e * e
            self.n += 1
        if flags:  # (counted per flags word; split into bits by counts())
            by = self.by_flags
            by[flags] = by.get(flags, 0) + 1

    @property
    def counts(self) -> list[int]:
        """Ticks with each flag bit set, bit 0 first."""
        out = [0] * len(self.names)
        for flags, n in self.by_flags.items():
            for i in range(len(out)):
                if flags >> i & 1:
                    out[i] += n
        return out

    def summary(self, completed: bool) -> dict:
        counts = self.counts
        return {
            "completed": bool(completed),
            "peak_force_n": float(self.peak),
            "force_tracking_rms_n": math.sqrt(self.sq / self.n) if self.n else None,
            "limit_active_ticks": counts[self.limit],
            "flag_ticks": dict(zip(self.names, counts, strict=True)),
        }


__all__ = [
    "GRID",
    "SCORE_BATCH",
    "CoverageField",
    "General",
    "Grid",
    "PeakField",
    "ScoreBatch",
    "WorkField",
    "footprint_cells",
    "footprint_window",
    "mean_speeds",
    "polyline_distance",
    "true_path",
]
