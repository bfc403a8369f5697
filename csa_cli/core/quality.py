"""Task quality scores of the three study tasks (numpy only; fed by a run's ticks).

Each scorer is fed what the robot did (tool position, surface coordinates of the
contact, measured normal force, events) and returns a dict of measures with a boolean
``passed`` at the end. They read the scenario (the world's truth, e.g. where the holes
really are), never the executor. The surface scorers (polishing, layup) take their
contact samples in batches (``update_many``; ``update`` is a batch of one, with the
same result to the bit): a run's loop hands them to a :class:`ScoreBatch`, which finds
the samples' surface coordinates and scores them once per SCORE_BATCH samples, in
numpy, instead of a few dozen small numpy calls every sample.

- rivets: per rivet, the lateral (horizontal) error between the held rivet and its
  true hole when the gripper opens at the end of an insert segment; inserted when it
  is within ``insert_tolerance``. Passed: every rivet inserted.
- polishing: removal is accumulated work, force x sliding distance, spread over the
  pad's footprint on a grid of surface cells; a cell is polished once its work reaches
  ``work_to_clear_normal`` (``work_to_clear_marked`` inside the marked region).
  Measures: fraction of the marked region cleared, fraction of the rest of the polished
  area (the core of the nominal path's swath, ``SWATH_CORE`` of the pad radius)
  polished, peak force. Passed: >= 95 % cleared,
  >= 90 % polished.
- layup: coverage of the layup area by the roller at sufficient pressure (normal force
  >= ``min_pressure`` newtons), on a grid of surface cells; the largest gap is the
  longest uncovered run across the passes (along u), in metres. Passed: >= 98 % covered
  and no gap wider than 5 mm.
"""

from __future__ import annotations

import numpy as np

from .surface import closest_points

#: Cells per unit of surface parameter (grid for polishing and layup scores).
GRID = 200
#: Largest allowed uncovered gap in the layup (m).
MAX_GAP = 0.005
#: Polishing: the scored area is the nominal path's swath within this fraction of the
#: pad radius of the path (the swath's rim gets little work from a single pass).
SWATH_CORE = 0.7
#: Contact samples a ScoreBatch holds before it scores them (~1 s of a run at 250 Hz).
SCORE_BATCH = 256


class RivetScore:
    """Lateral error of each rivet at release against its true hole."""

    def __init__(self, scenario: dict):
        holes = np.asarray(scenario["holes"], dtype=float)
        errors = np.asarray(scenario.get("hole_errors", np.zeros_like(holes)), dtype=float)
        self.true_holes = holes + errors
        self.tol = float(scenario.get("insert_tolerance", 0.001))
        self.results: list[dict] = []

    def release(self, rivet_position) -> None:
        """The gripper opened at the end of an insert segment, holding a rivet at
        ``rivet_position`` (world, m)."""
        k = len(self.results)
        if k >= len(self.true_holes):
            return
        p = np.asarray(rivet_position, dtype=float)
        lateral = float(np.hypot(*(p[:2] - self.true_holes[k, :2])))
        self.results.append(
            {"hole": k + 1, "lateral_error_mm": lateral * 1e3, "inserted": lateral <= self.tol}
        )

    def summary(self) -> dict:
        n = len(self.true_holes)
        inserted = sum(r["inserted"] for r in self.results)
        return {
            "rivets": self.results,
            "inserted": int(inserted),
            "of": n,
            "passed": bool(inserted == n and len(self.results) == n),
        }


class _Grid:
    """A grid of surface cells over (u, v), with the metric size of a parameter step."""

    def __init__(self, speed_u: float, speed_v: float):
        self.n = GRID
        self.c = (np.arange(GRID) + 0.5) / GRID
        self.su, self.sv = float(speed_u), float(speed_v)  # metres per unit u, v

    def footprint(self, u: float, v: float, ru: float, rv: float):
        """Index ranges and mask of the cells within an ellipse of half-axes
        (ru, rv) metres around (u, v)."""
        hu, hv = ru / self.su, rv / self.sv
        i0, i1 = max(int((u - hu) * self.n), 0), min(int((u + hu) * self.n) + 1, self.n)
        j0, j1 = max(int((v - hv) * self.n), 0), min(int((v + hv) * self.n) + 1, self.n)
        if i0 >= i1 or j0 >= j1:
            return None
        du = (self.c[i0:i1, None] - u) / hu
        dv = (self.c[None, j0:j1] - v) / hv
        return i0, i1, j0, j1, du * du + dv * dv <= 1.0

    def cells(self, u, v, ru: float, rv: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`footprint` of many centres at once: the flat indices (``i * n + j``)
        of the cells within the ellipse around each ``(u[k], v[k])``, and each cell's
        ``k``, in the order of k, then of the footprint's mask (row by row). Same cells
        as footprint, the same float operations on each."""
        u = np.asarray(u, dtype=float).reshape(-1)
        v = np.asarray(v, dtype=float).reshape(-1)
        n = self.n
        hu, hv = ru / self.su, rv / self.sv
        # int() of a float truncates toward zero, as astype(int64) does
        i0 = np.maximum(((u - hu) * n).astype(np.int64), 0)
        i1 = np.minimum(((u + hu) * n).astype(np.int64) + 1, n)
        j0 = np.maximum(((v - hv) * n).astype(np.int64), 0)
        j1 = np.minimum(((v + hv) * n).astype(np.int64) + 1, n)
        if not len(u):
            e = np.zeros(0, dtype=np.int64)
            return e, e.copy()
        wi = max(int((i1 - i0).max()), 0)
        wj = max(int((j1 - j0).max()), 0)
        ii = i0[:, None] + np.arange(wi)  # (k, wi): the window of each centre
        jj = j0[:, None] + np.arange(wj)
        du = (self.c[np.minimum(ii, n - 1)] - u[:, None]) / hu
        dv = (self.c[np.minimum(jj, n - 1)] - v[:, None]) / hv
        inside = (du * du)[:, :, None] + (dv * dv)[:, None, :] <= 1.0
        inside &= (ii < i1[:, None])[:, :, None] & (jj < j1[:, None])[:, None, :]
        k, a, b = np.nonzero(inside)
        return ii[k, a] * n + jj[k, b], k


def _mean_speeds(surface) -> tuple[float, float]:
    from .surface import derivatives

    g = np.linspace(0.05, 0.95, 7)
    uu, vv = np.meshgrid(g, g, indexing="ij")
    d = derivatives(surface, uu.ravel(), vv.ravel(), order=1)
    return (
        float(np.linalg.norm(d[:, 1, 0], axis=1).mean()),
        float(np.linalg.norm(d[:, 0, 1], axis=1).mean()),
    )


class PolishScore:
    """Accumulated work (force x sliding distance) per surface cell."""

    def __init__(self, scenario: dict, surface, nominal_uv: np.ndarray):
        self.grid = _Grid(*_mean_speeds(surface))
        self.r = float(scenario.get("pad_radius", 0.015))
        mark = scenario["marked_region"]
        cu, cv = mark["center_uv"]
        rad = float(mark["radius_uv"])
        c = self.grid.c
        self.marked = (c[:, None] - cu) ** 2 + (c[None, :] - cv) ** 2 <= rad * rad
        self.w_normal = float(scenario.get("work_to_clear_normal", 0.1))
        self.w_marked = float(scenario.get("work_to_clear_marked", 0.3))
        self.work = np.zeros((GRID, GRID))
        # the polished area: the core of the nominal path's swath (a cell at the swath's
        # edge is under the pad only briefly, however hard it presses)
        area = np.zeros((GRID, GRID), dtype=bool)
        core = SWATH_CORE * self.r
        for u, v in nominal_uv[:: max(1, len(nominal_uv) // 4000)]:
            fp = self.grid.footprint(u, v, core, core)
            if fp:
                i0, i1, j0, j1, m = fp
                area[i0:i1, j0:j1] |= m
        self.rest = area & ~self.marked
        self.peak = 0.0
        self._last = None

    #: the pad polishes only while switched on (the task's tool_on / tool_off events)
    uses_tool = True

    def update(self, uv, position, force: float, in_contact: bool) -> None:
        """One sample: contact (u, v), tool position (m), measured normal force (N)."""
        self.update_many([uv], [position], [force], [in_contact])

    def update_many(self, uv, position, force, in_contact) -> None:
        """Samples in order: uv (n, 2), position (n, 3) m, force (n,) N, in_contact (n,).
        Work at a sample is force x the distance slid since the sample before, when both
        are in contact with a positive force; it goes to the cells under the pad."""
        uv, p, f, on = _samples(uv, position, force, in_contact)
        if not len(f):
            return
        self.peak = _peak(self.peak, f)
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

    def summary(self) -> dict:
        cleared = self.work >= self.w_marked
        polished = self.work >= self.w_normal
        fm = float(cleared[self.marked].mean()) if self.marked.any() else 1.0
        fr = float(polished[self.rest].mean()) if self.rest.any() else 1.0
        return {
            "marked_cleared": fm,
            "rest_polished": fr,
            "peak_force_n": self.peak,
            "passed": bool(fm >= 0.95 and fr >= 0.90),
        }


class LayupScore:
    """Roller coverage of the layup area at sufficient pressure."""

    def __init__(self, scenario: dict, surface):
        self.grid = _Grid(*_mean_speeds(surface))
        (u0, v0), (u1, v1) = scenario["layup_area_uv"]
        c = self.grid.c
        self.area = (
            (c[:, None] >= u0) & (c[:, None] <= u1) & (c[None, :] >= v0) & (c[None, :] <= v1)
        )
        self.width = float(scenario.get("roller_width", 0.08))
        self.min_force = float(scenario.get("min_pressure", 10.0))
        self.covered = np.zeros((GRID, GRID), dtype=bool)
        self.peak = 0.0

    #: the roller covers whether or not a tool_on event came (it has no switch)
    uses_tool = False

    def update(self, uv, force: float, in_contact: bool) -> None:
        """One sample: contact (u, v) and measured normal force (N). The roller's axis
        is across the passes (along u): its footprint is width x 4 mm."""
        self.update_many([uv], None, [force], [in_contact])

    def update_many(self, uv, position, force, in_contact) -> None:
        """Samples: uv (n, 2), force (n,) N, in_contact (n,); ``position`` is not used
        (the signature is PolishScore's)."""
        uv, _p, f, on = _samples(uv, None, force, in_contact)
        if not len(f):
            return
        self.peak = _peak(self.peak, f)
        go = np.flatnonzero(on & (f >= self.min_force))
        cells, _k = self.grid.cells(uv[go, 0], uv[go, 1], self.width / 2, 0.002)
        self.covered.reshape(-1)[cells] = True

    def summary(self) -> dict:
        cov = self.covered & self.area
        frac = float(cov.sum() / self.area.sum())
        gap = 0
        for j in np.flatnonzero(self.area.any(axis=0)):
            col = self.area[:, j] & ~self.covered[:, j]
            run = best = 0
            for x in col:
                run = run + 1 if x else 0
                best = max(best, run)
            gap = max(gap, best)
        gap_m = gap * self.grid.su / GRID
        return {
            "coverage": frac,
            "largest_gap_mm": gap_m * 1e3,
            "peak_force_n": self.peak,
            "passed": bool(frac >= 0.98 and gap_m <= MAX_GAP),
        }


def _samples(uv, position, force, in_contact):
    f = np.asarray(force, dtype=float).reshape(-1)
    n = len(f)
    uv = np.asarray(uv, dtype=float).reshape(n, 2)
    on = np.array(in_contact, dtype=bool).reshape(n)
    p = None if position is None else np.asarray(position, dtype=float).reshape(n, 3)
    return uv, p, f, on


def _peak(peak: float, force: np.ndarray) -> float:
    """The running peak force (NaN readings ignored, as max(peak, nan) keeps peak)."""
    finite = force[~np.isnan(force)]
    return max(peak, float(finite.max())) if len(finite) else peak


class ScoreBatch:
    """Feeds a polishing or layup scorer its contact samples a batch at a time.

    ``add`` keeps one sample (tool position, measured normal force, in contact, tool
    on, and the contact's (u, v) if the caller knows it); every ``size`` samples, and
    in :meth:`flush` / :meth:`summary`, the batch is scored: the (u, v) not given are
    found by :func:`~csa_cli.core.surface.closest_points` (vectorised Newton from the
    surface's sample grid) and the scorer's ``update_many`` takes them all; or by
    ``closest`` when given: a function of the points (m, 3) giving their (u, v) (m, 2),
    such as the run's compiled ``accel.spatial.ClosestPoints``. The scores depend on the
    samples only, not on where the batches end, except for the closest points' last
    bits, which the fixed batch size keeps deterministic. A sample whose
    position is not finite counts as out of contact. An interrupt (Ctrl-C) while a
    batch is scored loses that batch's samples (up to ``size``, ~1 s of a run).
    """

    def __init__(self, scorer, surface, size: int = SCORE_BATCH, closest=None):
        self.scorer = scorer
        self.surface = surface
        self.size = int(size)
        self.closest = closest
        self._rows: list = []

    def add(self, position, force: float, contact: bool, tool_on: bool, uv=None) -> None:
        """One sample; ``position`` 3 floats (m), ``uv`` 2 floats or None (found)."""
        rows = self._rows
        rows.append((position, force, contact and (tool_on or not self.scorer.uses_tool), uv))
        if len(rows) >= self.size:
            self.flush()

    def flush(self) -> None:
        """Score the samples held."""
        rows, self._rows = self._rows, []
        if not rows:
            return
        pos = np.array([r[0] for r in rows], dtype=float).reshape(-1, 3)
        force = np.array([r[1] for r in rows], dtype=float)
        # a tool position that is not finite (a simulation that blew up) touches nothing
        contact = np.array([r[2] for r in rows], dtype=bool) & np.isfinite(pos).all(axis=1)
        uv = np.full((len(rows), 2), np.nan)
        given = [i for i, r in enumerate(rows) if r[3] is not None]
        if given:
            uv[given] = [rows[i][3] for i in given]
        # only samples that can count need their (u, v)
        need = np.flatnonzero(np.isnan(uv[:, 0]) & contact)
        if len(need):
            if self.closest is not None:
                uv[need] = self.closest(pos[need])
            else:
                uv[need], _dist = closest_points(self.surface, pos[need])
        self.scorer.update_many(uv, pos, force, contact)

    def summary(self) -> dict:
        """The scorer's summary, after scoring what is held."""
        self.flush()
        return self.scorer.summary()


def batched(scorer, surface, closest=None) -> ScoreBatch | None:
    """The :class:`ScoreBatch` a run's loop feeds a surface scorer (polishing, layup)
    through (its closest points by ``closest`` if given), or None for the others
    (rivets: scored at release; no scorer)."""
    if not hasattr(scorer, "update_many"):
        return None
    return ScoreBatch(scorer, surface, closest=closest)


def scorer_for(task_name: str, scenario: dict, surface, nominal_uv=None):
    """The scorer of a bundled study task, or None for other tasks."""
    if task_name == "rivets" and "holes" in scenario:
        return RivetScore(scenario)
    if task_name == "polishing" and "marked_region" in scenario:
        return PolishScore(scenario, surface, nominal_uv)
    if task_name == "layup" and "layup_area_uv" in scenario:
        return LayupScore(scenario, surface)
    return None


__all__ = ["LayupScore", "PolishScore", "RivetScore", "ScoreBatch", "batched", "scorer_for"]
