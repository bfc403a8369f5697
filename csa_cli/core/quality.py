"""Task quality scores of the three study tasks (numpy only; fed by a run's ticks).

Each scorer is updated once per control tick with what the robot did (tool position,
surface coordinates of the contact, measured normal force, events) and returns a dict
of measures with a boolean ``passed`` at the end. They read the scenario (the world's
truth, e.g. where the holes really are), never the executor.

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

#: Cells per unit of surface parameter (grid for polishing and layup scores).
GRID = 200
#: Largest allowed uncovered gap in the layup (m).
MAX_GAP = 0.005
#: Polishing: the scored area is the nominal path's swath within this fraction of the
#: pad radius of the path (the swath's rim gets little work from a single pass).
SWATH_CORE = 0.7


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

    def update(self, uv, position, force: float, in_contact: bool) -> None:
        """One tick: contact (u, v), tool position (m), measured normal force (N)."""
        self.peak = max(self.peak, force)
        p = np.asarray(position, dtype=float)
        if not in_contact or force <= 0.0:
            self._last = None
            return
        if self._last is not None:
            ds = float(np.linalg.norm(p - self._last))
            fp = self.grid.footprint(uv[0], uv[1], self.r, self.r)
            if fp and ds > 0.0:
                i0, i1, j0, j1, m = fp
                self.work[i0:i1, j0:j1] += m * (force * ds)
        self._last = p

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

    def update(self, uv, force: float, in_contact: bool) -> None:
        """One tick: contact (u, v) and measured normal force (N). The roller's axis is
        across the passes (along u): its footprint is width x 4 mm."""
        self.peak = max(self.peak, force)
        if not in_contact or force < self.min_force:
            return
        fp = self.grid.footprint(uv[0], uv[1], self.width / 2, 0.002)
        if fp:
            i0, i1, j0, j1, m = fp
            self.covered[i0:i1, j0:j1] |= m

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


def scorer_for(task_name: str, scenario: dict, surface, nominal_uv=None):
    """The scorer of a bundled study task, or None for other tasks."""
    if task_name == "rivets" and "holes" in scenario:
        return RivetScore(scenario)
    if task_name == "polishing" and "marked_region" in scenario:
        return PolishScore(scenario, surface, nominal_uv)
    if task_name == "layup" and "layup_area_uv" in scenario:
        return LayupScore(scenario, surface)
    return None


__all__ = ["LayupScore", "PolishScore", "RivetScore", "scorer_for"]
