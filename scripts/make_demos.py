"""Generate the bundled demos: expert traces and example NASA-TLX responses.

- ``demos/traces/TASK_CONDITION_sSEED.csv``: the simulated expert's input
  (``csa.trace/1``) for the three tasks x three conditions x SEEDS seeds, written by
  ``csa run --operator expert`` and replayable with ``csa run --trace``.
- ``demos/tlx_example.csv``: made-up NASA-TLX responses in the report's format, marked
  as example data (not study results), so ``make demo`` ends in a full report.

Run: ``python scripts/make_demos.py`` (``make demos``; it runs the simulation, a few
minutes). Deterministic.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from csa_cli.files.atomic import write_text  # noqa: E402
from csa_cli.learn import learn_task  # noqa: E402
from csa_cli.operators.expert import ExpertConfig  # noqa: E402
from csa_cli.run import RunOptions, run_task  # noqa: E402

TASKS = ("rivets", "polishing", "layup")
CONDITIONS = ("manual", "divisible", "corrective")
SEEDS = (0, 1, 2)
#: Simulated participants: seed -> (reaction delay s, gain, noise). Different people
#: react at different speeds and correct a little more or less than needed.
PARTICIPANTS = {0: (0.20, 1.00, 0.02), 1: (0.35, 0.97, 0.03), 2: (0.50, 1.03, 0.04)}
SCALES = ("mental", "physical", "temporal", "performance", "effort", "frustration")


def traces(out: Path, tasks=TASKS) -> None:
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for task in tasks:
            model = tmp / f"{task}.model"
            learn_task(ROOT / "tasks" / f"{task}.yaml", model)
            for cond in CONDITIONS:
                for seed in SEEDS:
                    run_dir = tmp / f"{task}_{cond}_s{seed}"
                    delay, gain, noise = PARTICIPANTS[seed]
                    expert = ExpertConfig(reaction_delay=delay, gain=gain, noise=noise, seed=seed)
                    opts = RunOptions(condition=cond, operator="expert", expert=expert,
                                      formats=())  # fmt: skip
                    s = run_task(model, run_dir, opts)
                    compact(run_dir / "input.csv", out / f"{run_dir.name}.csv")
                    took = f"total {s['total_time_s']:.1f} s, input {s['input_time_s'] or 0:.1f} s"
                    print(f"{run_dir.name}: {s['status']}, {took}, passed {s['passed']}")


#: Position traces (divisible, manual) are bundled at this rate, like a motion-capture
#: system (the runs recorded them every 1 kHz tick).
POSITION_RATE_HZ = 100


def compact(src: Path, dst: Path) -> None:
    """Copy a trace without the rows that change nothing under zero-order hold (a row
    equal to the previous one), and with position traces decimated to
    POSITION_RATE_HZ. Axis traces replay bit for bit; position traces are the 100 Hz
    recording of the same motion."""
    lines = src.read_text().splitlines()
    head = [ln for ln in lines if ln.startswith("#")]
    body = [ln for ln in lines if not ln.startswith("#")]
    header, rows = body[0], body[1:]
    positions = "px" in header.split(",")
    keep, last = [], None
    step = round(1000 / POSITION_RATE_HZ)
    for k, row in enumerate(rows):
        values = row.split(",", 1)[1]
        if positions:
            if k % step == 0 or k == len(rows) - 1:
                keep.append(row)
        elif values != last or k == len(rows) - 1:
            keep.append(row)
        last = values
    write_text(dst, "\n".join([*head, header, *keep]) + "\n")


# Example means per (task, condition) for the six scales, loosely in the pattern of the
# paper's Fig. 4 (corrective lowest in physical demand and effort). Made up.
MEANS = {
    "manual": (25, 25, 20, 15, 25, 15),
    "divisible": (45, 35, 35, 30, 45, 35),
    "corrective": (25, 10, 20, 15, 15, 15),
}


def tlx(path: Path, n_participants: int = 6) -> None:
    rng = np.random.default_rng(2021)
    rows = [
        "# example data, not study results: made-up NASA-TLX responses for the demo",
        "participant,task,condition,trial," + ",".join(SCALES) + ",example",
    ]
    for p in range(1, n_participants + 1):
        for task in TASKS:
            for cond in CONDITIONS:
                vals = []
                for m in MEANS[cond]:
                    v = 5 * round((m + rng.normal(0, 10)) / 5)
                    vals.append(str(int(min(max(v, 0), 100))))
                rows.append(f"P{p},{task},{cond},1," + ",".join(vals) + ",1")
    write_text(path, "\n".join(rows) + "\n")


def main(argv: list[str]) -> None:
    """``make_demos.py [TASK ...]``: all tasks (and the TLX file) by default."""
    tasks = tuple(argv) or TASKS
    unknown = [t for t in tasks if t not in TASKS]
    if unknown:
        raise SystemExit(f"unknown task(s): {', '.join(unknown)}")
    if not argv:
        tlx(ROOT / "demos" / "tlx_example.csv")
    traces(ROOT / "demos" / "traces", tasks)


if __name__ == "__main__":
    main(sys.argv[1:])
