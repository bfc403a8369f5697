"""The bundled traces' runs against tests/golden/runs.json (scripts/make_run_goldens.py).

The golden file was recorded before the run loop, the executor and the cell were
restructured (issue 21): the same inputs must still give the same scores and, where the
maths did not change, the same commands and measurements bit for bit. Regenerate it only
for a change that is meant to move a number, and say why in the commit.

The digests are those of the machine and the library builds they were recorded with.
Another CPU or another numpy/scipy build can round the learned models differently, and
a run's contact physics can make such round-off grow into a different score. Where
that is the only change, record the goldens again there (scripts/make_run_goldens.py,
scripts/make_executor_goldens.py) and say so in the commit.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = json.loads((ROOT / "tests" / "golden" / "runs.json").read_text())


def _recorder():
    spec = importlib.util.spec_from_file_location(
        "make_run_goldens", ROOT / "scripts" / "make_run_goldens.py"
    )
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


REC = _recorder()


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("golden_runs")


@pytest.mark.slow
@pytest.mark.parametrize("task", REC.TASKS)
@pytest.mark.parametrize("condition", REC.CONDITIONS)
def test_run_matches_golden(work, task, condition):
    want = GOLDEN["runs"][f"{task}_{condition}"]
    got = REC.record(task, condition, work)
    assert got["summary"] == want["summary"]
    assert got["n_ticks"] == want["n_ticks"]
    differ = sorted(k for k in want["columns"] if got["columns"].get(k) != want["columns"][k])
    assert not differ, f"columns that differ from the golden run: {differ}"
