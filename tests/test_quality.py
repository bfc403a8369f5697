"""The quality measures (core/quality.py) against hand-computed cases, batched scoring
against sample-by-sample scoring, the general measures, and the quality block's bad
input (files/task_quality.py)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from csa_cli.core import quality as Q
from csa_cli.core import scoring as SC
from csa_cli.core import surface as S
from csa_cli.core.part import real_surface
from csa_cli.core.variability import PartPose, PathOffset, Region, Target, World
from csa_cli.errors import FormatError
from csa_cli.files.task_file import EVENTS
from csa_cli.files.task_quality import check_quality, quality_of_scenario
from csa_cli.logs.schema import FLAG_NAMES

# a flat patch r(u, v) = (0.4 u, 0.2 v, 0): 0.4 m per unit u, 0.2 m per unit v
PLANE = S.Surface(
    (1, 1),
    S.clamped_uniform_knots(2, 1),
    S.clamped_uniform_knots(2, 1),
    np.array([[[0.0, 0.0, 0.0], [0.0, 0.2, 0.0]], [[0.4, 0.0, 0.0], [0.4, 0.2, 0.0]]]),
)
CENTRES = (np.arange(SC.GRID) + 0.5) / SC.GRID


@dataclass(frozen=True)
class Var:
    name: str
    kind: str


MARKED = Region(np.array([0.5, 0.5]), 0.05, 18.0)
WORLD = World({}, {"marked": MARKED}, {})


def build(doc, world=WORLD, surface=PLANE, nominal_uv=None, reference=None, segments=("s",)):
    """The Quality of a quality block (checked as a task file's)."""
    vs = [Var(n, "target_offset") for n in world.targets]
    vs += [Var(n, "region") for n in world.regions]
    measures = check_quality(doc, "t.yaml", "quality", EVENTS, segments, vs)
    ctx = Q.Context(world, surface, nominal_uv, reference)
    return Q.Quality(measures, ctx, SC.General(FLAG_NAMES))


def footprint(grid, u, v, ru, rv) -> np.ndarray:
    """An independent reference of the cells under a footprint: every cell of ``grid``
    whose centre lies in the ellipse of half-axes ru, rv metres around (u, v), the whole
    grid tested, no index ranges (the float operations of footprint_cells per cell)."""
    du = (grid.c[:, None] - u) / (ru / grid.su)
    dv = (grid.c[None, :] - v) / (rv / grid.sv)
    return du * du + dv * dv <= 1.0


def ellipse(u, v, ru, rv) -> np.ndarray:
    """:func:`footprint` on PLANE (0.4 m by 0.2 m)."""
    return footprint(SC.Grid(0.4, 0.2), u, v, ru, rv)


LAYUP = [
    {"name": "coverage", "kind": "coverage", "area_uv": [[0.2, 0.2], [0.8, 0.8]],
     "min_force": 10.0, "footprint": [0.08, 0.004], "pass": {"min_fraction": 0.98}},
    {"name": "largest_gap_mm", "kind": "largest_gap", "of": "coverage", "pass": {"max": 5.0}},
    {"name": "peak_force_n", "kind": "peak_force"},
]  # fmt: skip
POLISH = [
    {"name": "marked_cleared", "kind": "region_work", "region": "marked", "work": 0.3,
     "tool_radius": 0.015, "pass": {"min_fraction": 0.95}},
    {"name": "rest_polished", "kind": "path_work", "work": 0.1, "tool_radius": 0.015,
     "exclude": ["marked"], "pass": {"min_fraction": 0.9}},
    {"name": "peak_force_n", "kind": "peak_force"},
]  # fmt: skip
PATH = np.array([[0.3, 0.5], [0.7, 0.5]])


def layup():
    return build(LAYUP)


def polish():
    return build(POLISH, nominal_uv=PATH)


def feed(q, uv, pos, force, contact):
    """One update_many of every accumulator (as a ScoreBatch does)."""
    for s in q.sinks:
        s.update_many(uv, pos, force, contact)


def one(q, uv, pos, force, contact):
    feed(q, [uv], [pos if pos is not None else (0.0, 0.0, 0.0)], [force], [contact])


def cover(q):
    return q.scorers[0].field.covered


def work(q):
    return q.scorers[0].field.work


def test_the_plane_has_the_metric_the_hand_computations_assume():
    g = layup().scorers[0].grid
    assert g.su == pytest.approx(0.4, rel=1e-12)
    assert g.sv == pytest.approx(0.2, rel=1e-12)


def test_coverage_covers_the_footprint_above_min_force_only():
    q = layup()
    one(q, (0.5, 0.5), None, 20.0, True)
    want = ellipse(0.5, 0.5, 0.04, 0.002)
    assert want.sum() > 50  # a real footprint, not a cell or two
    np.testing.assert_array_equal(cover(q), want)
    one(q, (0.3, 0.3), None, 9.0, True)  # under the minimum force
    one(q, (0.7, 0.3), None, 30.0, False)  # not in contact
    np.testing.assert_array_equal(cover(q), want)
    out = q.summary(completed=True)
    assert out["peak_force_n"] == 30.0  # (the peak of every sample fed)
    assert out["coverage"] == pytest.approx(want[40:160, 40:160].sum() / 120**2)
    assert not out["passed"]


def test_largest_gap_is_the_longest_uncovered_run_along_u_in_mm():
    q = layup()
    covered = cover(q)
    covered[40:160, 40:160] = True  # the whole area (cells 40..159)
    covered[70:82, 100] = False  # 12 cells along u in one column
    covered[90, 50:130] = False  # 1 cell along u in many columns
    out = q.summary(completed=True)
    assert out["largest_gap_mm"] == pytest.approx(12 * 0.4 / SC.GRID * 1e3, rel=1e-12)  # 24 mm
    assert not out["passed"]  # > 5 mm
    covered[70:82, 100] = True
    out = q.summary(completed=True)
    assert out["largest_gap_mm"] == pytest.approx(2.0, rel=1e-12)
    assert out["passed"] and out["coverage"] < 1.0


@pytest.mark.parametrize("along", ["u", "v"])
def test_largest_gap_is_a_cell_by_cell_walk_of_each_column_on_random_cover(along):
    """Against the walk down each of the area's columns (a run of uncovered cells
    grows by one a cell, a covered one ends it), on covers from full to empty; runs
    that end at the area's edge and the grid's count."""
    doc = [dict(LAYUP[0], area_uv=[[0.0, 0.2], [1.0, 0.8]]),
           dict(LAYUP[1], along=along)]  # fmt: skip
    rng = np.random.default_rng(4)
    for p in (0.0, 0.05, 0.5, 0.95, 1.0):
        q = build(doc)
        cov = q.scorers[0]
        cov.field.covered[:] = rng.random(cov.field.covered.shape) >= p
        area, covered, step = cov.area, cov.field.covered, cov.grid.su
        if along == "v":
            area, covered, step = area.T, covered.T, cov.grid.sv
        gap = 0
        for j in range(area.shape[1]):
            run = 0
            for i in range(area.shape[0]):
                run = run + 1 if area[i, j] and not covered[i, j] else 0
                gap = max(gap, run)
        assert q.summary(True)["largest_gap_mm"] == gap * step / SC.GRID * 1e3


def test_work_is_force_times_sliding_distance_under_the_tool():
    q = polish()
    pad = ellipse(0.5, 0.5, 0.015, 0.015)
    one(q, (0.5, 0.5), (0.2, 0.1, 0.0), 10.0, True)  # first contact: nothing slid yet
    assert not work(q).any()
    one(q, (0.5, 0.5), (0.2, 0.101, 0.0), 10.0, True)  # 1 mm slid at 10 N
    np.testing.assert_allclose(work(q)[pad], 10.0 * 0.001, rtol=1e-12)
    assert not work(q)[~pad].any()
    one(q, (0.5, 0.5), (0.2, 0.5, 0.0), 10.0, False)  # lifted: the next contact restarts
    one(q, (0.5, 0.5), (0.2, 0.9, 0.0), 10.0, True)
    np.testing.assert_allclose(work(q)[pad], 0.01, rtol=1e-12)
    one(q, (0.5, 0.5), (0.2, 0.903, 0.0), 5.0, True)  # 3 mm at 5 N more
    np.testing.assert_allclose(work(q)[pad], 0.01 + 0.015, rtol=1e-12)


def test_region_and_path_work_share_one_field_and_split_the_area():
    q = polish()
    region, rest = q.scorers[0], q.scorers[1]
    assert region.field is rest.field and len(q.sinks) == 2  # work + peak
    disc = (CENTRES[:, None] - 0.5) ** 2 + (CENTRES[None, :] - 0.5) ** 2 <= 0.05**2
    np.testing.assert_array_equal(region.area, disc)
    swath = np.zeros_like(disc)
    for u, v in PATH:
        swath |= ellipse(u, v, 0.7 * 0.015, 0.7 * 0.015)
    np.testing.assert_array_equal(rest.area, swath & ~disc)
    w = region.field.work
    w[disc] = 0.3  # the region cleared; the rest at 0.1 on half its cells
    cells = np.flatnonzero(rest.area.ravel())
    w.reshape(-1)[cells[: len(cells) // 2]] = 0.1
    out = q.summary(completed=True)
    assert out["marked_cleared"] == 1.0
    assert out["rest_polished"] == pytest.approx((len(cells) // 2) / len(cells))
    assert not out["passed"]
    w.reshape(-1)[cells] = 0.1
    assert q.summary(completed=True)["passed"]
    assert q.summary(completed=False)["passed"]  # (a cut run is judged by its measures)


def test_a_drawn_region_moves_the_scored_area():
    moved = World({}, {"marked": Region(np.array([0.3, 0.6]), 0.02, 18.0)}, {})
    q = build(POLISH, world=moved, nominal_uv=PATH)
    disc = (CENTRES[:, None] - 0.3) ** 2 + (CENTRES[None, :] - 0.6) ** 2 <= 0.02**2
    np.testing.assert_array_equal(q.scorers[0].area, disc)


def test_nan_forces_neither_set_the_peak_nor_add_work():
    q = polish()
    feed(q, [(0.5, 0.5)] * 3, [(0.2, 0.1, 0), (0.2, 0.11, 0), (0.2, 0.12, 0)],
         [2.0, np.nan, 3.0], [True] * 3)  # fmt: skip
    assert q.summary(True)["peak_force_n"] == 3.0
    assert np.isfinite(work(q)).all() and not work(q).any()  # the NaN broke the slide
    lay = layup()
    one(lay, (0.5, 0.5), None, np.nan, True)
    assert lay.summary(True)["peak_force_n"] == 0.0 and not cover(lay).any()


def test_targets_reached_scores_each_release_against_its_true_target_in_turn():
    world = World(
        {f"hole_{k}": Target(np.zeros(3), np.array(p), ("s",)) for k, p in
         ((1, [0.5, -0.09, 0.26]), (2, [0.5, 0.0, 0.26]))},
        {}, {},
    )  # fmt: skip
    doc = [{"name": "inserted", "kind": "targets_reached", "targets": ["hole_1", "hole_2"],
            "tolerance": 0.001, "list_key": "rivets", "index_key": "hole",
            "pass": {"all": True}}]  # fmt: skip
    q = build(doc, world=world)
    s = q.scorers[0]
    assert s.event == "gripper_open"
    s.release([0.5003, -0.0896, 0.30])  # 0.3 mm, 0.4 mm: 0.5 mm lateral (height ignored)
    out = q.summary(True)
    assert out["inserted"] == 1 and out["of"] == 2 and not out["passed"]
    assert out["rivets"][0]["hole"] == 1
    assert out["rivets"][0]["lateral_error_mm"] == pytest.approx(0.5, rel=1e-9)
    s.release([0.5, 0.0015, 0.26])  # 1.5 mm off the second
    s.release([0.5, 0.0, 0.26])  # a third release: no third target
    out = q.summary(True)
    assert out["inserted"] == 1 and len(out["rivets"]) == 2 and not out["rivets"][1]["inserted"]
    q2 = build(doc, world=world)
    for p in ([0.5, -0.09, 0.2], [0.5002, 0.0, 0.2]):
        q2.scorers[0].release(p)
    assert q2.summary(True)["passed"]


class Ref:
    """A stand-in nominal reference: two segments, a free one and a surface one."""

    def __init__(self):
        u = np.linspace(0.2, 0.8, 61)
        uv = np.column_stack([u, np.full(61, 0.5)])
        free = np.column_stack([np.zeros(21), np.zeros(21), np.linspace(0.3, 0.1, 21)])
        self.names, self.modes = ("down", "pass"), ("free", "surface")
        self.position = np.vstack([free, S.evaluate(PLANE, uv[:, 0], uv[:, 1])])
        self.uv = np.vstack([np.full((21, 2), np.nan), uv])
        self.starts = np.array([0, 21, 82])


def test_path_deviation_is_the_tools_largest_distance_from_the_true_path():
    doc = [{"name": "dev_mm", "kind": "path_deviation", "segments": ["pass"],
            "pass": {"max": 5.0}}]  # fmt: skip
    segs = ("down", "pass")
    q = build(doc, reference=Ref(), segments=segs)
    s = q.scorers[0]
    assert s.segments == {1}
    assert q.summary(True)["dev_mm"] is None and not q.summary(True)["passed"]
    # the nominal pass runs along x at y = 0.1; points 2 mm and 3 mm off it, between samples
    for p in ([0.2003, 0.102, 0.0], [0.25, 0.1, -0.003], [0.3, 0.1, 0.0]):
        s.add(np.array(p))
    assert q.summary(True)["dev_mm"] == pytest.approx(3.0, rel=1e-9)
    assert q.summary(True)["passed"]
    # the true path offset 0.05 in v (10 mm in y): the same points are 8-12 mm off
    world = World({}, {}, {"ply": PathOffset(("pass",), np.array([0.0, 0.05]), None)})
    q = build(doc, world=world, reference=Ref(), segments=segs)
    for p in ([0.2003, 0.102, 0.0], [0.3, 0.1, 0.0]):
        q.scorers[0].add(np.array(p))
    assert q.summary(True)["dev_mm"] == pytest.approx(10.0, rel=1e-9)
    assert not q.summary(True)["passed"]


def test_the_true_path_is_on_the_real_part():
    pose = PartPose(np.array([0.0, 0.0, 0.004]), np.array([0.0, 0.0, 0.1]))
    world = World({}, {}, {"ply": PathOffset(("pass",), np.array([0.1, 0.0]), None)}, pose)
    origin = np.array([0.1, 0.1, 0.0])
    real = real_surface(world, PLANE, origin, np.eye(3))
    ctx = Q.Context(world, real, None, Ref(), origin=origin)
    c, s = np.cos(0.1), np.sin(0.1)

    def posed(p):
        p = p - origin
        return np.column_stack([c * p[:, 0] - s * p[:, 1], s * p[:, 0] + c * p[:, 1], p[:, 2]]) + [
            0.1, 0.1, 0.004]  # fmt: skip

    free, surf = SC.true_path(ctx, [0]), SC.true_path(ctx, [1])
    np.testing.assert_allclose(free, posed(Ref().position[:21]), rtol=0, atol=1e-15)
    uv = Ref().uv[21:] + [0.1, 0.0]  # the ply's offset, on the moved part
    want = posed(S.evaluate(PLANE, uv[:, 0], uv[:, 1]))
    np.testing.assert_allclose(surf, want, rtol=0, atol=1e-15)


def test_polyline_distance_measures_to_the_pieces_not_only_the_vertices():
    path = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0]])
    pts = np.array([[0.5, 0.2, 0.0], [1.3, 0.5, 0.0], [-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    np.testing.assert_allclose(SC.polyline_distance(path, pts), [0.2, 0.3, 1.0, 0.0], atol=1e-15)


def test_general_measures_count_ticks_flags_and_force_tracking():
    g = SC.General(FLAG_NAMES)
    bits = dict(zip(FLAG_NAMES, (1 << i for i in range(len(FLAG_NAMES))), strict=True))
    g.tick(False, 0.0, 0.2, 0)  # free space: not tracked
    g.tick(True, 10.0, 13.0, bits["force_capped"] | bits["limit_active"])
    g.tick(True, 10.0, 6.0, bits["limit_active"])
    g.tick(True, 10.0, 0.1, 0)  # no contact (below 0.5 N)
    g.tick(True, 10.0, np.nan, 0)  # no reading
    out = g.summary(completed=False)
    assert out["completed"] is False
    assert out["peak_force_n"] == 13.0
    assert out["force_tracking_rms_n"] == pytest.approx(np.sqrt((9.0 + 16.0) / 2))
    assert out["limit_active_ticks"] == 2
    assert out["flag_ticks"]["force_capped"] == 1 and out["flag_ticks"]["limit_active"] == 2
    assert sum(out["flag_ticks"].values()) == 3
    assert SC.General(FLAG_NAMES).summary(True)["force_tracking_rms_n"] is None


def test_a_task_without_measures_gets_the_general_ones_and_passes_when_completed():
    q = build([])
    assert q.sinks == []
    assert q.summary(True)["passed"] and not q.summary(False)["passed"]
    assert set(q.summary(True)) == {"passed", "general"}


def test_grid_cells_are_the_footprints_cells_for_any_centre():
    g = layup().scorers[0].grid
    rng = np.random.default_rng(5)
    uv = np.vstack([rng.random((300, 2)), [[0, 0], [1, 1], [0.0, 0.5], [1.2, 0.5], [-0.3, 0.5]]])
    for ru, rv in ((0.04, 0.002), (0.015, 0.015), (1e-4, 1e-4)):
        cells, k = g.cells(uv[:, 0], uv[:, 1], ru, rv)
        for i, (u, v) in enumerate(uv):
            mine = np.sort(cells[k == i])
            np.testing.assert_array_equal(mine, np.flatnonzero(footprint(g, u, v, ru, rv)))


def test_compiled_footprint_cells_are_the_interpreted_ones():
    """The run's compiled footprint_cells (csa_cli.loop.scores) against the same
    function interpreted: the same cells in the same order, centres inside, on the edge
    and outside the domain, footprints from a cell to wider than the grid."""
    from csa_cli.loop.scores import compiled_footprint_cells

    fast = compiled_footprint_cells()
    rng = np.random.default_rng(9)
    u, v = np.vstack([rng.uniform(-0.2, 1.2, (200, 2)), [[0, 0], [1, 1], [0.5, 1.0]]]).T
    c = (np.arange(SC.GRID) + 0.5) / SC.GRID
    for hu, hv in ((0.1, 0.01), (0.0375, 0.075), (0.003, 0.003), (1.5, 0.3)):
        want = SC.footprint_cells(c, SC.GRID, hu, hv, u, v)
        got = fast(c, SC.GRID, hu, hv, u, v)
        assert len(want[0]) > 0
        for a, b in zip(got, want, strict=True):
            np.testing.assert_array_equal(a, b)


def random_samples(n: int, seed: int):
    rng = np.random.default_rng(seed)
    uv = 0.3 + 0.4 * rng.random((n, 2))
    pos = np.cumsum(rng.normal(0.0, 1e-3, (n, 3)), axis=0)
    force = rng.uniform(-2.0, 30.0, n)
    contact = rng.random(n) < 0.8
    return uv, pos, force, contact


def grid_of(q):
    f = q.scorers[0].field
    return f.work if isinstance(f, SC.WorkField) else f.covered


@pytest.mark.parametrize("make", [polish, layup])
def test_batches_score_exactly_as_samples_one_by_one(make):
    uv, pos, force, contact = random_samples(500, 7)
    single, many, batched = make(), make(), make()
    for i in range(len(force)):
        one(single, uv[i], pos[i], force[i], contact[i])
    feed(many, uv, pos, force, contact)
    b = SC.ScoreBatch(batched.sinks, PLANE, size=7)  # batch ends everywhere, uv given
    for i in range(len(force)):
        b.add(tuple(pos[i]), float(force[i]), bool(contact[i]), True, tuple(uv[i]))
    b.flush()
    assert grid_of(single).any()
    for other in (many, batched):
        np.testing.assert_array_equal(grid_of(other), grid_of(single))
    assert many.summary(True) == single.summary(True) == batched.summary(True)


def test_score_batch_finds_the_contacts_surface_coordinates():
    q = layup()
    b = SC.ScoreBatch(q.sinks, PLANE)
    b.add((0.2, 0.1, 0.003), 20.0, True, True)  # 3 mm above r(0.5, 0.5)
    b.add((0.12, 0.16, -0.002), 20.0, True, True)  # r(0.3, 0.8)
    assert not cover(q).any()  # held until the batch is scored
    b.flush()
    want = ellipse(0.5, 0.5, 0.04, 0.002) | ellipse(0.3, 0.8, 0.04, 0.002)
    np.testing.assert_array_equal(cover(q), want)


def test_score_batch_counts_no_contact_while_the_tool_is_off():
    q = polish()
    b = SC.ScoreBatch(q.sinks, PLANE)
    b.add((0.2, 0.1, 0.0), 20.0, True, False, (0.5, 0.5))  # tool switched off
    b.add((0.2, 0.102, 0.0), 20.0, True, False, (0.5, 0.5))
    b.flush()
    assert not work(q).any()
    assert q.summary(True)["peak_force_n"] == 20.0  # (the peak counts every sample)


def test_a_peak_alone_needs_no_surface_coordinates():
    q = build([{"name": "peak", "kind": "peak_force", "pass": {"max": 15.0}}], surface=None)
    b = SC.ScoreBatch(q.sinks, None)
    b.add((0.2, 0.1, 0.0), 12.0, True, True)
    b.flush()
    assert q.summary(True)["peak"] == 12.0 and q.summary(True)["passed"]


def test_a_sample_whose_position_is_not_finite_counts_as_out_of_contact():
    q = layup()
    b = SC.ScoreBatch(q.sinks, PLANE)
    b.add((0.2, 0.1, 0.0), 20.0, True, True)  # r(0.5, 0.5)
    b.add((float("nan"),) * 3, 20.0, True, True)  # no (u, v) to find
    b.flush()
    np.testing.assert_array_equal(cover(q), ellipse(0.5, 0.5, 0.04, 0.002))


def test_a_slide_across_a_batch_end_keeps_its_distance():
    whole, cut = polish(), polish()
    pos = [(0.2, 0.1 + 0.001 * k, 0.0) for k in range(6)]
    for q, size in ((whole, 100), (cut, 3)):  # cut: the 4th sample starts a new batch
        b = SC.ScoreBatch(q.sinks, PLANE, size=size)
        for p in pos:
            b.add(p, 10.0, True, True, (0.5, 0.5))
        b.flush()
    pad = ellipse(0.5, 0.5, 0.015, 0.015)
    np.testing.assert_allclose(work(whole)[pad], 10.0 * 0.005, rtol=1e-12)  # 5 slides of 1 mm
    np.testing.assert_array_equal(work(cut), work(whole))


@pytest.mark.parametrize("make", [polish, layup])
def test_batches_agree_with_the_footprints_sample_by_sample(make):
    """An independent reference: a footprint's slice per sample; the slide by
    np.linalg.norm, so the work agrees to rounding, the cells exactly."""
    uv, pos, force, contact = random_samples(400, 11)
    q = make()
    feed(q, uv, pos, force, contact)
    got, f = grid_of(q), q.scorers[0].field
    want = np.zeros_like(got)
    last = None
    for i in range(len(force)):
        if isinstance(f, SC.WorkField):
            if not contact[i] or force[i] <= 0.0:
                last = None
                continue
            if last is not None:
                ds = float(np.linalg.norm(pos[i] - last))
                if ds > 0.0:
                    want += footprint(f.grid, uv[i, 0], uv[i, 1], f.r, f.r) * (force[i] * ds)
            last = pos[i]
        elif contact[i] and force[i] >= f.min_force:
            want |= footprint(f.grid, uv[i, 0], uv[i, 1], f.ru, f.rv)
    assert want.any()
    np.testing.assert_array_equal(got > 0, want > 0)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0.0)


# -- the csa.task/1 scenarios -------------------------------------------------------------


def test_a_v1_scenario_stands_for_the_study_measures():
    scn = {"marked_region": {"center_uv": [0.5, 0.6], "radius_uv": 0.03},
           "work_to_clear_normal": 0.08, "pad_radius": 0.02}  # fmt: skip
    ms = {m.name: m for m in quality_of_scenario(scn, "t.yaml", EVENTS, ["s"])}
    assert list(ms) == ["marked_cleared", "rest_polished", "peak_force_n"]
    assert ms["marked_cleared"].fields == {"region": "marked", "work": 0.3, "tool_radius": 0.02}
    assert ms["rest_polished"].fields["work"] == 0.08
    assert ms["rest_polished"].criterion == {"min_fraction": 0.9}
    rivets = quality_of_scenario({"holes": [[0, 0, 0]] * 3}, "t.yaml", EVENTS, ["s"])
    assert rivets[0].fields["targets"] == ("hole_1", "hole_2", "hole_3")
    lay = quality_of_scenario({"layup_area_uv": [[0.1, 0.1], [0.9, 0.9]], "roller_width": 0.05},
                              "t.yaml", EVENTS, ["s"])  # fmt: skip
    assert [m.name for m in lay] == ["coverage", "largest_gap_mm", "peak_force_n"]
    assert lay[0].fields["footprint"] == (0.05, 0.004)
    assert quality_of_scenario({}, "t.yaml", EVENTS, ["s"]) == ()


# -- bad input ------------------------------------------------------------------------------

VARS = [Var("hole_1", "target_offset"), Var("marked", "region")]
GOOD = {"name": "m", "kind": "peak_force"}


@pytest.mark.parametrize(
    "doc, field, words",
    [
        ({"quality": 3}, "quality", "expected a list"),
        ([{"name": "m", "kind": "roughness"}], "quality[0].kind", "expected one of"),
        ([{"kind": "peak_force"}], "quality[0].name", "missing"),
        ([{"name": "1m", "kind": "peak_force"}], "quality[0].name", "starting with a letter"),
        ([GOOD, GOOD], "quality[1]", "writes the key 'm'"),
        ([{"name": "passed", "kind": "peak_force"}], "quality[0]", "quality block itself"),
        ([{**GOOD, "size": 3}], "quality[0].size", "unknown"),
        ([{"name": "m", "kind": "region_work", "region": "marked", "work": 0.3,
           "tool_radius": None}], "quality[0].tool_radius", "expected a number"),
        ([{**GOOD, "pass": {"min_fraction": 0.9}}], "quality[0].pass", "expected one criterion"),
        ([{**GOOD, "pass": {"max": "high"}}], "quality[0].pass.max", "expected a number"),
        ([{**GOOD, "pass": {"max": 1, "min": 0}}], "quality[0].pass", "one criterion"),
        ([{"name": "m", "kind": "region_work", "region": "marked"}], "quality[0].work",
         "missing required"),
        ([{"name": "m", "kind": "region_work", "region": "marked", "work": -1}],
         "quality[0].work", "> 0"),
        ([{"name": "m", "kind": "region_work", "region": "hole_1", "work": 0.3}],
         "quality[0].region", "target_offset variability: expected a region"),
        ([{"name": "m", "kind": "region_work", "region": "spot", "work": 0.3}],
         "quality[0].region", "no variability named 'spot'"),
        ([{"name": "m", "kind": "region_work", "region": "marked", "work": 0.3,
           "tool_radius": 2.0}], "quality[0].tool_radius", "<= 0.5"),
        ([{"name": "m", "kind": "targets_reached", "targets": ["marked"]}],
         "quality[0].targets[0]", "expected a target_offset"),
        ([{"name": "m", "kind": "targets_reached", "targets": ["hole_1"], "event": "beep"}],
         "quality[0].event", "expected one of"),
        ([{"name": "m", "kind": "targets_reached", "targets": ["hole_1"],
           "pass": {"all": False}}], "quality[0].pass.all", "expected true"),
        ([{"name": "m", "kind": "targets_reached", "targets": ["hole_1"], "of_key": "general"}],
         "quality[0].of_key", "quality block itself"),
        ([{"name": "c", "kind": "coverage", "area_uv": [[0.1, 0.1], [1.2, 0.9]],
           "footprint": [0.05, 0.004]}], "quality[0].area_uv", "in [0, 1]"),
        ([{"name": "c", "kind": "coverage", "area_uv": [[0.1, 0.1], [0.9, 0.9]],
           "footprint": [0.05]}], "quality[0].footprint", "shape"),
        ([GOOD, {"name": "g", "kind": "largest_gap", "of": "m"}], "quality[1].of",
         "peak_force measure: expected a coverage"),
        ([{"name": "g", "kind": "largest_gap", "of": "cover"}], "quality[0].of",
         "no measure named 'cover'"),
        ([{"name": "d", "kind": "path_deviation", "segments": ["roll_9"]}],
         "quality[0].segments[0]", "expected one of"),
        ([{"name": "d", "kind": "path_deviation", "segments": []}], "quality[0].segments",
         "at least"),
    ],
)  # fmt: skip
def test_bad_quality_blocks_are_refused_naming_the_field(doc, field, words):
    value = doc["quality"] if isinstance(doc, dict) else doc
    with pytest.raises(FormatError) as e:
        check_quality(value, "t.yaml", "quality", EVENTS, ["roll_1"], VARS)
    msg = str(e.value)
    assert msg.startswith(f"t.yaml: {field}: "), msg
    assert words in msg, msg
