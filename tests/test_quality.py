"""The task quality scorers (core/quality.py) against hand-computed cells, and batched
scoring against sample-by-sample scoring."""

from __future__ import annotations

import numpy as np
import pytest

from csa_cli.core import quality as Q
from csa_cli.core import surface as S

# a flat patch r(u, v) = (0.4 u, 0.2 v, 0): 0.4 m per unit u, 0.2 m per unit v
PLANE = S.Surface(
    (1, 1),
    S.clamped_uniform_knots(2, 1),
    S.clamped_uniform_knots(2, 1),
    np.array([[[0.0, 0.0, 0.0], [0.0, 0.2, 0.0]], [[0.4, 0.0, 0.0], [0.4, 0.2, 0.0]]]),
)
CENTRES = (np.arange(Q.GRID) + 0.5) / Q.GRID


def ellipse(u, v, ru, rv) -> np.ndarray:
    """Every cell of the grid whose centre lies in the ellipse of half-axes ru, rv metres
    around (u, v) on PLANE: the whole grid tested, no index ranges."""
    hu, hv = ru / 0.4, rv / 0.2
    du = (CENTRES[:, None] - u) / hu
    dv = (CENTRES[None, :] - v) / hv
    return du * du + dv * dv <= 1.0


def layup(**scenario) -> Q.LayupScore:
    return Q.LayupScore({"layup_area_uv": [[0.2, 0.2], [0.8, 0.8]], **scenario}, PLANE)


def polish() -> Q.PolishScore:
    scn = {"marked_region": {"center_uv": [0.5, 0.5], "radius_uv": 0.05}, "pad_radius": 0.015}
    return Q.PolishScore(scn, PLANE, np.array([[0.3, 0.5], [0.7, 0.5]]))


def test_the_plane_has_the_metric_the_hand_computations_assume():
    s = layup()
    assert s.grid.su == pytest.approx(0.4, rel=1e-12)
    assert s.grid.sv == pytest.approx(0.2, rel=1e-12)


def test_layup_covers_the_rollers_footprint_above_min_pressure_only():
    s = layup(min_pressure=10.0, roller_width=0.08)
    s.update((0.5, 0.5), 20.0, True)
    want = ellipse(0.5, 0.5, 0.04, 0.002)
    assert want.sum() > 50  # a real footprint, not a cell or two
    np.testing.assert_array_equal(s.covered, want)
    s.update((0.3, 0.3), 9.0, True)  # under the minimum pressure
    s.update((0.7, 0.3), 30.0, False)  # not in contact
    np.testing.assert_array_equal(s.covered, want)
    assert s.peak == 30.0
    out = s.summary()
    assert out["coverage"] == pytest.approx(want[40:160, 40:160].sum() / 120**2)
    assert not out["passed"]


def test_polishing_work_is_force_times_sliding_distance_under_the_pad():
    s = polish()
    pad = ellipse(0.5, 0.5, 0.015, 0.015)
    s.update((0.5, 0.5), (0.2, 0.1, 0.0), 10.0, True)  # first contact: nothing slid yet
    assert not s.work.any()
    s.update((0.5, 0.5), (0.2, 0.101, 0.0), 10.0, True)  # 1 mm slid at 10 N
    np.testing.assert_allclose(s.work[pad], 10.0 * 0.001, rtol=1e-12)
    assert not s.work[~pad].any()
    s.update((0.5, 0.5), (0.2, 0.5, 0.0), 10.0, False)  # lifted: the next contact restarts
    s.update((0.5, 0.5), (0.2, 0.9, 0.0), 10.0, True)
    np.testing.assert_allclose(s.work[pad], 0.01, rtol=1e-12)
    s.update((0.5, 0.5), (0.2, 0.903, 0.0), 5.0, True)  # 3 mm at 5 N more
    np.testing.assert_allclose(s.work[pad], 0.01 + 0.015, rtol=1e-12)
    assert s.peak == 10.0


def test_nan_forces_neither_set_the_peak_nor_add_work():
    s = polish()
    s.update_many([(0.5, 0.5)] * 3, [(0.2, 0.1, 0), (0.2, 0.11, 0), (0.2, 0.12, 0)],
                  [2.0, np.nan, 3.0], [True] * 3)  # fmt: skip
    assert s.peak == 3.0
    assert np.isfinite(s.work).all() and not s.work.any()  # the NaN broke the slide
    lay = layup()
    lay.update((0.5, 0.5), np.nan, True)
    assert lay.peak == 0.0 and not lay.covered.any()


def test_grid_cells_are_the_footprints_cells_for_any_centre():
    g = layup().grid
    rng = np.random.default_rng(5)
    uv = np.vstack([rng.random((300, 2)), [[0, 0], [1, 1], [0.0, 0.5], [1.2, 0.5], [-0.3, 0.5]]])
    for ru, rv in ((0.04, 0.002), (0.015, 0.015), (1e-4, 1e-4)):
        cells, k = g.cells(uv[:, 0], uv[:, 1], ru, rv)
        for i, (u, v) in enumerate(uv):
            fp = g.footprint(u, v, ru, rv)
            mine = np.sort(cells[k == i])
            if fp is None:
                assert len(mine) == 0
                continue
            i0, i1, j0, j1, m = fp
            a, b = np.nonzero(m)
            np.testing.assert_array_equal(mine, (a + i0) * g.n + (b + j0))


def random_samples(n: int, seed: int):
    rng = np.random.default_rng(seed)
    uv = 0.3 + 0.4 * rng.random((n, 2))
    pos = np.cumsum(rng.normal(0.0, 1e-3, (n, 3)), axis=0)
    force = rng.uniform(-2.0, 30.0, n)
    contact = rng.random(n) < 0.8
    return uv, pos, force, contact


@pytest.mark.parametrize("make", [polish, layup])
def test_batches_score_exactly_as_samples_one_by_one(make):
    uv, pos, force, contact = random_samples(500, 7)
    one, many, batched = make(), make(), make()
    for i in range(len(force)):
        if isinstance(one, Q.PolishScore):
            one.update(uv[i], pos[i], force[i], contact[i])
        else:
            one.update(uv[i], force[i], contact[i])
    many.update_many(uv, pos, force, contact)
    b = Q.ScoreBatch(batched, PLANE, size=7)  # batch ends everywhere, uv given
    for i in range(len(force)):
        b.add(tuple(pos[i]), float(force[i]), bool(contact[i]), True, tuple(uv[i]))
    out = b.summary()
    grid = "work" if isinstance(one, Q.PolishScore) else "covered"
    assert getattr(one, grid).any()
    for other in (many, batched):
        np.testing.assert_array_equal(getattr(other, grid), getattr(one, grid))
        assert other.peak == one.peak
    assert out == one.summary()


def test_score_batch_finds_the_contacts_surface_coordinates():
    s = layup()
    b = Q.ScoreBatch(s, PLANE)
    b.add((0.2, 0.1, 0.003), 20.0, True, True)  # 3 mm above r(0.5, 0.5)
    b.add((0.12, 0.16, -0.002), 20.0, True, True)  # r(0.3, 0.8)
    assert not s.covered.any()  # held until the batch is scored
    b.flush()
    want = ellipse(0.5, 0.5, 0.04, 0.002) | ellipse(0.3, 0.8, 0.04, 0.002)
    np.testing.assert_array_equal(s.covered, want)


def test_score_batch_applies_the_pads_switch_and_not_the_rollers():
    pad, roller = polish(), layup()
    for s in (pad, roller):
        b = Q.ScoreBatch(s, PLANE)
        b.add((0.2, 0.1, 0.0), 20.0, True, False, (0.5, 0.5))  # tool switched off
        b.add((0.2, 0.102, 0.0), 20.0, True, False, (0.5, 0.5))
        b.flush()
    assert not pad.work.any()
    assert roller.covered.any()


def test_a_sample_whose_position_is_not_finite_counts_as_out_of_contact():
    s = layup()
    b = Q.ScoreBatch(s, PLANE)
    b.add((0.2, 0.1, 0.0), 20.0, True, True)  # r(0.5, 0.5)
    b.add((float("nan"),) * 3, 20.0, True, True)  # no (u, v) to find
    out = b.summary()
    np.testing.assert_array_equal(s.covered, ellipse(0.5, 0.5, 0.04, 0.002))
    assert out["coverage"] > 0.0


def test_a_polishing_slide_across_a_batch_end_keeps_its_distance():
    whole, cut = polish(), polish()
    pos = [(0.2, 0.1 + 0.001 * k, 0.0) for k in range(6)]
    for s, size in ((whole, 100), (cut, 3)):  # cut: the 4th sample starts a new batch
        b = Q.ScoreBatch(s, PLANE, size=size)
        for p in pos:
            b.add(p, 10.0, True, True, (0.5, 0.5))
        b.flush()
    pad = ellipse(0.5, 0.5, 0.015, 0.015)
    np.testing.assert_allclose(whole.work[pad], 10.0 * 0.005, rtol=1e-12)  # 5 slides of 1 mm
    np.testing.assert_array_equal(cut.work, whole.work)


@pytest.mark.parametrize("make", [polish, layup])
def test_batches_agree_with_the_scorers_own_footprints_sample_by_sample(make):
    """An independent reference: the per-sample algorithm the scorers had before they
    took batches (a footprint's slice per sample; the slide by np.linalg.norm, so the
    work agrees to rounding, the cells exactly)."""
    uv, pos, force, contact = random_samples(400, 11)
    s = make()
    s.update_many(uv, pos, force, contact)
    ref, g = make(), make().grid
    last = None
    for i in range(len(force)):
        if isinstance(ref, Q.PolishScore):
            if not contact[i] or force[i] <= 0.0:
                last = None
                continue
            if last is not None:
                ds = float(np.linalg.norm(pos[i] - last))
                fp = g.footprint(uv[i, 0], uv[i, 1], ref.r, ref.r)
                if fp and ds > 0.0:
                    i0, i1, j0, j1, m = fp
                    ref.work[i0:i1, j0:j1] += m * (force[i] * ds)
            last = pos[i]
        elif contact[i] and force[i] >= ref.min_force:
            fp = g.footprint(uv[i, 0], uv[i, 1], ref.width / 2, 0.002)
            if fp:
                i0, i1, j0, j1, m = fp
                ref.covered[i0:i1, j0:j1] |= m
    if isinstance(ref, Q.PolishScore):
        assert ref.work.any()
        np.testing.assert_array_equal(s.work > 0.0, ref.work > 0.0)
        np.testing.assert_allclose(s.work, ref.work, rtol=1e-12, atol=0.0)
    else:
        assert ref.covered.any()
        np.testing.assert_array_equal(s.covered, ref.covered)
