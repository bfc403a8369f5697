"""Report benchmark: ``make_report`` over 81 runs with vector figures.

Figures: ``make_report`` over 81 synthetic runs (3 tasks x 3 conditions x 9
participants, 20 s each at 1 kHz, with NASA-TLX responses for every run, paired
t-tests, Holm-corrected) with ``figure_formats=("svg", "pdf")``:
- the summary figures (times, TLX) as SVG and PDF, no per-run figures, s (target
  <= 10 s);
- the same with the per-run figures, each run as SVG and PDF, s.
Each report runs in a fresh process, as ``csa report`` does (its imports of matplotlib
and scipy count), once (the machine is shared: the CPU time of all its processes and
the load average before it are printed beside the wall time). bench_logs.py times the
PNG report.

Run as ``python benchmarks/bench_report.py``; ``main()`` prints and returns the figures.
"""

from __future__ import annotations

import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from _util import row  # noqa: E402

from csa_cli.logs.logger import write_logs  # noqa: E402
from csa_cli.logs.synthetic import Window, synthetic_run  # noqa: E402

TASKS = ("fasteners", "polishing", "layup")
CONDITIONS = ("manual", "divisible", "corrective")
PARTICIPANTS = 9
TLX_HEADER = "participant,task,condition,mental,physical,temporal,performance,effort,frustration"

_REPORT = """
import json, resource, sys, time
t0 = time.perf_counter()
from csa_cli.report.build import ReportOptions, make_report
out, tlx, figs, dirs = sys.argv[1], sys.argv[2], sys.argv[3] == "1", sys.argv[4:]
opts = ReportOptions(paired_tests="t", run_figures=figs, figure_formats=("svg", "pdf"))
make_report(dirs, out, tlx, options=opts)
wall = time.perf_counter() - t0
cpu = sum(getattr(resource.getrusage(w), f) for w in (resource.RUSAGE_SELF,
          resource.RUSAGE_CHILDREN) for f in ("ru_utime", "ru_stime"))
print(json.dumps({"wall": wall, "cpu": cpu}))
"""


def make_runs(root: pathlib.Path) -> tuple[list[pathlib.Path], pathlib.Path]:
    """81 run directories (MCAP only) and a TLX CSV with a response per run."""
    dirs, lines = [], [TLX_HEADER]
    for ti, task in enumerate(TASKS):
        for ci, cond in enumerate(CONDITIONS):
            for p in range(PARTICIPANTS):
                w = [Window(2.0 + p * 0.3, 6.0 + p * 0.5, (0.2, 0.1, 0), (0.03, 0, 0))]
                r = synthetic_run(
                    20.0, windows=w, condition=cond, task=task, participant=f"P{p:02d}", seed=p
                )
                d = root / f"{task}-{cond}-P{p:02d}"
                write_logs(d, r.config, r.scene, r.ticks, r.events, r.summary, formats=("mcap",))
                dirs.append(d)
                ratings = [5 * ((3 * ci + p + 2 * s + ti) % 21) for s in range(6)]
                lines.append(f"P{p:02d},{task},{cond},{','.join(map(str, ratings))}")
    tlx = root / "tlx.csv"
    tlx.write_text("\n".join(lines) + "\n")
    return dirs, tlx


def report_once(dirs, tlx, out: pathlib.Path, figs: bool) -> dict:
    """One ``make_report`` in a fresh process: wall and CPU seconds, load before it."""
    load = os.getloadavg()[0]
    proc = subprocess.run(
        [sys.executable, "-c", _REPORT, str(out), str(tlx), "1" if figs else "0",
         *map(str, dirs)],
        capture_output=True, text=True, check=True,
        cwd=pathlib.Path(__file__).resolve().parents[1],
    )  # fmt: skip
    return json.loads(proc.stdout.splitlines()[-1]) | {"load": load}


def main() -> dict:
    out: dict = {}
    with tempfile.TemporaryDirectory() as d:
        tmp = pathlib.Path(d)
        t0 = time.perf_counter()
        dirs, tlx = make_runs(tmp / "study")
        out["setup_81_runs_s"] = time.perf_counter() - t0
        for figs in (False, True):
            key = f"report_81_vector_s{'_with_run_figures' if figs else ''}"
            r = report_once(dirs, tlx, tmp / f"report-{figs}", figs)
            out[key], out[key + "_cpu"], out[key + "_load"] = r["wall"], r["cpu"], r["load"]
    print("report (81 synthetic runs x 20 s, TLX, paired tests, figures as SVG + PDF)")
    for figs in (False, True):
        key = f"report_81_vector_s{'_with_run_figures' if figs else ''}"
        print(row(f"report, vector figures, {'with' if figs else 'no'} run figures",
                  f"{out[key]:.2f} s", "" if figs else "<= 10 s",
                  None if figs else out[key] <= 10))  # fmt: skip
        print(row("  CPU s (all processes) / load before",
                  f"{out[key + '_cpu']:.1f} / {out[key + '_load']:.1f}"))  # fmt: skip
    return out


if __name__ == "__main__":
    main()
