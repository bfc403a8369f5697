"""The bundled runs' quality blocks (tests/golden/runs.json) against the ones recorded
before the measures were declared as data (tests/golden/quality_before.json): every
key and value there is unchanged; the only addition is the ``general`` block."""

from __future__ import annotations

import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = json.loads((ROOT / "tests" / "golden" / "runs.json").read_text())["runs"]
BEFORE = json.loads((ROOT / "tests" / "golden" / "quality_before.json").read_text())["runs"]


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
            assert q[key] == value, (run, key)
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
