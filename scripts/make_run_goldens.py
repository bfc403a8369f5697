"""Record the bundled traces' runs as golden files: tests/golden/runs.json.

    .venv/bin/python scripts/make_run_goldens.py [--check]

For each bundled task and condition, the first simulated participant's trace
(``demos/traces/TASK_CONDITION_s0.csv``) is replayed with ``csa run`` on the model that
``csa learn`` makes of the bundled task file. What is kept of each run:

- the summary's outcome: status, ticks, total and input time, the quality block and
  ``passed``, the input's sha256;
- a sha256 of each per-tick column of its MCAP log that says what the robot was told
  and did (commanded position and force, measured joints, tool pose, wrench, flags),
  over the column's float64 (or int64) bytes.

``tests/test_golden_runs.py`` makes the same runs and compares: the scores must be the
same, and, where the maths is unchanged, the columns bit for bit. ``--check`` compares
instead of writing (the test does the same).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "golden" / "runs.json"
TASKS = ("rivets", "polishing", "layup")
CONDITIONS = ("corrective", "divisible", "manual")
#: The log's per-tick columns whose bytes are pinned.
COLUMNS = (
    "t", "q", "dq", "tau", "tool_position", "tool_orientation", "commanded_position",
    "force_setpoint", "force_measured", "wrench", "flags", "phase", "rate", "segment",
)  # fmt: skip
#: The summary's outcome fields that are pinned.
SUMMARY = ("status", "ticks", "total_time_s", "input_time_s", "quality", "passed", "input_sha256")


def _csa(args: list[str]) -> None:
    """``csa ARGS`` in this process (the command's own entry point: the same code as the
    ``csa`` executable, without its start-up per run); raises on a non-zero exit."""
    from csa_cli.cli import main

    code = main(args)
    if code != 0:
        raise RuntimeError(f"csa {' '.join(args)}: exit {code}")


def column_digest(values) -> str:
    """sha256 of a column's values as little-endian float64 (NaN kept as its bits)."""
    import numpy as np

    a = np.ascontiguousarray(np.asarray(values, dtype=np.float64))
    return hashlib.sha256(a.astype("<f8").tobytes()).hexdigest()


def replay(task: str, condition: str, work: Path):
    """Learn ``task`` (once per ``work`` folder) and replay its s0 trace; returns the
    run's summary (dict) and its log as read back (:class:`csa_cli.logs.schema.RunData`)."""
    from csa_cli.logs.mcap_read import read_mcap

    model = work / f"{task}.model"
    if not model.exists():
        _csa(["learn", "--allow-outside", str(ROOT / "tasks" / f"{task}.yaml"), "-o",
              str(model)])  # fmt: skip
    out = work / f"{task}_{condition}"
    trace = ROOT / "demos" / "traces" / f"{task}_{condition}_s0.csv"
    _csa(["run", str(model), "--condition", condition, "--trace", str(trace), "--participant",
          "P1", "--trial", "1", "--log-formats", "mcap", "-o", str(out)])  # fmt: skip
    return json.loads((out / "summary.json").read_text()), read_mcap(out / "log.mcap")


def record(task: str, condition: str, work: Path) -> dict:
    """Replay ``task`` under ``condition`` (:func:`replay`) and return what is pinned of
    the run."""
    summary, data = replay(task, condition, work)
    cols = {}
    for name in COLUMNS:
        if name in data.ticks:
            cols[name] = column_digest(data.ticks[name])
    return {
        "summary": {k: summary.get(k) for k in SUMMARY},
        "columns": cols,
        "n_ticks": data.n_ticks,
    }


def record_all(work: Path) -> dict:
    return {f"{t}_{c}": record(t, c, work) for t in TASKS for c in CONDITIONS}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the golden file")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        runs = record_all(Path(tmp))
    doc = {
        "format": "csa.golden-runs/1",
        "about": "the bundled s0 traces replayed; written by scripts/make_run_goldens.py",
        "runs": runs,
    }
    if args.check:
        old = json.loads(GOLDEN.read_text())
        bad = [k for k in runs if old["runs"].get(k) != runs[k]]
        for k in bad:
            print(f"differs: {k}")
        return 1 if bad else 0
    GOLDEN.write_text(json.dumps(doc, indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN.relative_to(ROOT)} ({len(runs)} runs)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
