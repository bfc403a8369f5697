"""csa from Python, notebook style: fit a surface, learn a task, run it with simulated
operators under two conditions, and report. Each ``# %%`` block is one notebook cell.

Run it from anywhere: ``python demos/api_example.py [OUT_DIR]`` (default
``build/api-example``). ``CSA_EXAMPLE_UNTIL`` (seconds of run time) cuts the runs short:
the tests set it so the example runs in seconds; the report then says the runs are
incomplete. docs/api.md is the manual of every call used here.
"""

# %% Set-up: where the bundled files are, and where the outputs go
import os
import sys
from pathlib import Path

import csa_cli as csa

ROOT = Path(__file__).resolve().parents[1]
OUT = Path(sys.argv[1] if len(sys.argv) > 1 else ROOT / "build" / "api-example")
UNTIL = float(os.environ["CSA_EXAMPLE_UNTIL"]) if "CSA_EXAMPLE_UNTIL" in os.environ else None

# %% Fit a B-spline surface to the plate's mesh (csa fit-surface)
fit = csa.fit_surface(ROOT / "surfaces" / "plate.stl", OUT / "plate.surface.yaml",
                      control_points=12)  # fmt: skip
print(f"surface: {fit['rms_mm']:.3f} mm RMS over {fit['n_vertices']} vertices")

# %% Learn the rivet task (csa learn): it names its own surface, the bundled fit of this mesh
learned = csa.learn_task(ROOT / "tasks" / "rivets.yaml", OUT / "rivets.model")
print(f"model: {learned['segments']} segments, {learned['samples']} reference samples")

# %% Run it: two simulated participants, each under the corrective and manual conditions
runs = []
for participant, seed in (("P1", 0), ("P2", 1)):
    for condition in ("corrective", "manual"):
        opts = csa.RunOptions(
            condition=condition, operator="expert", participant=participant,
            expert=csa.ExpertConfig(seed=seed), formats=("mcap",), until=UNTIL,
        )  # fmt: skip
        out = OUT / "runs" / f"{participant}-{condition}"
        summary = csa.run_task(OUT / "rivets.model", out, opts)
        runs.append(out)
        print(f"{out.name}: {summary['status']}, total {summary['total_time_s']:.1f} s, "
              f"input {summary['input_time_s'] or 0:.1f} s")  # fmt: skip

# %% Report: Table I, figures and tables (csa report); a bad input is a CsaError
try:
    result = csa.make_report(runs, OUT / "report")
except csa.CsaError as exc:
    print(f"error: {exc.format()}")
    raise SystemExit(2) from None
print(f"report: {result.out_dir / 'report.md'} from {result.n_runs} runs "
      f"({result.n_incomplete} incomplete)")  # fmt: skip
