"""The bundled runs' quality blocks (tests/golden/runs.json) against the ones recorded
before the measures were declared as data (tests/golden/quality_before.json): every
key and value there is unchanged; the only addition is the ``general`` block.

Unchanged means equal, except that a continuous value (a float: a peak force) may move
by round-off, :data:`ROUND_OFF` of itself: the IK's start pose on the one kinematic
chain moved the contact physics at round-off level (decision 0014); a count, a
fraction of cells, a gap, a pass is still equal."""

from __future__ import annotations

import json
import math
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = json.loads((ROOT / "tests" / "golden" / "runs.json").read_text())["runs"]
BEFORE = json.loads((ROOT / "tests" / "golden" / "quality_before.json").read_text())["runs"]
#: The relative change a continuous value may show (docs/decisions/0014).
ROUND_OFF = 1e-12


def same(now, before) -> bool:
    """Equal; a float within :data:`ROUND_OFF` of itself (a bool or int exactly)."""
    if isinstance(before, float) and isinstance(now, float):
        return math.isclose(now, before, rel_tol=ROUND_OFF, abs_tol=0.0)
    if isinstance(before, list) and isinstance(now, list):
        return len(now) == len(before) and all(map(same, now, before))
    if isinstance(before, dict) and isinstance(now, dict):
        return set(now) == set(before) and all(same(now[k], before[k]) for k in before)
    return type(now) is type(before) and now == before


def test_every_run_recorded_before_is_in_the_golden_file():
    assert set(BEFORE) == set(GOLDEN)


def test_every_quality_key_and_value_recorded_before_is_unchanged():
    for run, before in BEFORE.items():
        now = GOLDEN[run]["summary"]
        assert now["passed"] == before["passed"], run
        if before["quality"] is None:  # (the manual condition is not scored)
            assert now["quality"] is None, run
            continue
        q = now["quality"]
        for key, value in before["quality"].items():
            assert same(q[key], value), (run, key, q[key], value)
        assert set(q) == set(before["quality"]) | {"general"}, run


def test_the_scored_runs_carry_the_general_measures():
    keys = {"completed", "peak_force_n", "force_tracking_rms_n", "limit_active_ticks",
            "flag_ticks"}  # fmt: skip
    scored = [r for r, b in BEFORE.items() if b["quality"] is not None]
    assert len(scored) == 6
    for run in scored:
        general = GOLDEN[run]["summary"]["quality"]["general"]
        assert set(general) == keys, run
        assert general["completed"] is True
        assert general["limit_active_ticks"] == general["flag_ticks"]["limit_active"]
