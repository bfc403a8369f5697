"""Regenerate tests/golden/table.csv from a fixed set of synthetic runs.

    .venv/bin/python tests/golden/make_golden.py

The runs: 2 participants x 2 tasks x 3 conditions, 1.5 s at 1 kHz, with input windows
that differ per run so means and SDs are distinct. ``test_report_golden`` rebuilds the
same runs and compares its report's table.csv with the file written here.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parents[1]))

from csa_cli.logs.logger import write_logs  # noqa: E402
from csa_cli.logs.synthetic import Window, synthetic_run  # noqa: E402

TASKS = ("polishing", "layup")
CONDITIONS = ("corrective", "manual", "divisible")
PARTICIPANTS = ("P01", "P02")


def golden_runs(root: Path) -> list[Path]:
    """Write the runs' logs (MCAP only) under ``root``; return their directories."""
    dirs = []
    for pi, p in enumerate(PARTICIPANTS):
        for ti, task in enumerate(TASKS):
            for ci, cond in enumerate(CONDITIONS):
                k = 1 + pi + 2 * ti + ci
                w = [Window(0.2, 0.2 + 0.1 * k, (0.2 + 0.05 * k, 0.0, 0.0), (0.03 * k, 0, 0))]
                dur = 1.0 + 0.1 * k
                quality = {"fraction_polished": 0.8 + 0.02 * k, "inserted": [True, k % 2 == 0]}
                run = synthetic_run(
                    dur,
                    windows=w,
                    condition=cond,
                    task=task,
                    participant=p,
                    trial=1,
                    quality=quality,
                    passed=k % 3 != 0,
                    seed=k,
                )
                d = root / f"{task}-{cond}-{p}"
                write_logs(
                    d, run.config, run.scene, run.ticks, run.events, run.summary, formats=("mcap",)
                )
                dirs.append(d)
    return dirs


def golden_table(root: Path) -> str:
    from csa_cli.report.build import ReportOptions, make_report

    dirs = golden_runs(root / "runs")
    make_report(dirs, root / "report", options=ReportOptions(run_figures=False))
    return (root / "report" / "table.csv").read_text(encoding="utf-8")


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        text = golden_table(Path(tmp))
    (HERE / "table.csv").write_text(text, encoding="utf-8")
    print(f"wrote {HERE / 'table.csv'}")


if __name__ == "__main__":
    main()
