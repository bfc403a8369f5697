"""Tasks as data: what declared measures and the general simulated operator cost a tick.

- Scoring: the contact samples and ticks of a recorded expert run of the layup and
  polishing tasks (a sample every fourth surface tick, as the corrective condition takes
  them) fed to the run's ``Scores`` (the declared measures and the general ones), per
  tick of the run; beside it, the same samples fed to the hand-written scorers of the
  code at ``bench_run.BEFORE_REV`` (a git worktree under build/, as bench_run makes it),
  in the same run, the two taken in turn ``ROUNDS`` times and the best of each kept (the
  machine's load moves both alike). Goal: no slower.
- The simulated operator: the corrective operator's ``observe`` + ``read`` per tick over
  the observations of the same runs (goal <= 20 us a tick).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import row  # noqa: E402
from bench_run import BEFORE_REV, _before_tree  # noqa: E402

from csa_cli.files.model_file import load_model  # noqa: E402
from csa_cli.learn import learn_task, model_surface  # noqa: E402
from csa_cli.loop.context import RunContext  # noqa: E402
from csa_cli.loop.scores import Scores  # noqa: E402
from csa_cli.run import RunOptions, run_task  # noqa: E402

TASKS = ("layup", "polishing")
REPEATS = 3
#: Rounds of the new and the old scoring, in turn (each the best of REPEATS).
ROUNDS = 3

OLD_SCORER = """
import json, sys, time
import numpy as np
sys.path.insert(0, sys.argv[1])
from csa_cli.files.model_file import load_model
from csa_cli.learn import model_surface
from csa_cli.core.quality import batched, scorer_for
from csa_cli import run as R
model = load_model(sys.argv[2])
surface = model_surface(model)
d = np.load(sys.argv[3])
uv = R._nominal_uv(R.E.plans_from_model(model))
best = None
for _ in range(int(sys.argv[4])):
    scorer = scorer_for(model.task.name, model.task.scenario, surface, uv)
    batch = batched(scorer, surface, R._compiled_closest(surface))
    t0 = time.perf_counter()
    for p, f, c in zip(d["position"], d["force"], d["contact"]):
        batch.add(p, float(f), bool(c), True)
    q = batch.summary()
    dt = time.perf_counter() - t0
    best = dt if best is None else min(best, dt)
print(json.dumps({"seconds": best, "quality": q}, default=float))
"""


def _samples(run_dir: Path) -> dict:
    from csa_cli.report.runs import read_run

    tk = read_run(run_dir).ticks
    n = len(tk["t"])
    surface = np.flatnonzero(tk["mode"] == 1)
    k = surface[surface % 4 == 0]
    return {
        "n_ticks": n,
        "position": tk["tool_position"][k],
        "force": tk["force_measured"][k],
        "contact": tk["force_measured"][k] > 0.5,
        "ticks": tk,
    }


def _new_scoring(model_path: Path, s: dict, out: Path) -> tuple[float, dict]:
    """Seconds to feed the samples and every tick to the run's Scores (best of
    REPEATS), and the quality block."""
    model = load_model(model_path)
    tk = s["ticks"]

    class Act:
        __slots__ = ("mode", "force_setpoint", "segment")

    class St:
        __slots__ = ("tcp_pos",)

    acts, states = [], []
    for i in range(s["n_ticks"]):
        a, st = Act(), St()
        a.mode = "surface" if tk["mode"][i] == 1 else "free"
        a.force_setpoint, a.segment = float(tk["force_setpoint"][i]), int(tk["segment"][i])
        st.tcp_pos = tk["tool_position"][i]
        acts.append(a)
        states.append(st)
    forces = tk["force_measured"].tolist()
    flags = tk["flags"].astype(int).tolist()
    best, q = None, None
    for _ in range(REPEATS):
        run = RunContext(model, model_surface(model), RunOptions(trace="-"), out)
        scores = Scores(run)
        scores.tool_on = True  # (the samples are those of the surface segments)
        t0 = time.perf_counter()
        for a, st, f, fl in zip(acts, states, forces, flags, strict=True):
            scores.tick(a, st, f, fl)
        for p, f, c in zip(s["position"], s["force"], s["contact"], strict=True):
            scores.add(p, float(f), bool(c))
        q = scores.summary("completed")
        dt = time.perf_counter() - t0
        best = dt if best is None else min(best, dt)
    return best, q


def _operator(model_path: Path, s: dict) -> float:
    """Seconds a tick of the corrective operator (observe + read), best of REPEATS."""
    from csa_cli.operators.expert import ExpertConfig, ExpertOperator, Observation

    model = load_model(model_path)
    tk = s["ticks"]
    rows = zip(
        tk["t"],
        tk["segment_name"],
        tk["mode"],
        tk["tool_position"],
        tk["force_measured"],
        strict=True,
    )
    obs = [Observation(float(t), str(n), "surface" if m == 1 else "free", p, float(f))
           for t, n, m, p, f in rows]  # fmt: skip
    best = None
    for _ in range(REPEATS):
        op = ExpertOperator(model.task, model_surface(model), ExpertConfig(), 1e-3)
        t0 = time.perf_counter()
        for o in obs:
            op.observe(o)
            op.read(o.t)
        dt = (time.perf_counter() - t0) / len(obs)
        best = dt if best is None else min(best, dt)
    return best


def main() -> dict:
    out: dict = {}
    print("tasks as data: declared measures and the general operator, per tick")
    tree = _before_tree()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in TASKS:
            model = tmp / f"{name}.model"
            learn_task(ROOT / "tasks" / f"{name}.yaml", model)
            summary = run_task(model, tmp / f"{name}_run",
                               RunOptions(operator="expert", formats=("mcap",)))  # fmt: skip
            s = _samples(tmp / f"{name}_run")
            n = s["n_ticks"]
            old_model = None
            if tree is not None:
                np.savez(tmp / f"{name}.npz", position=s["position"], force=s["force"],
                         contact=s["contact"])  # fmt: skip
                old_model = tmp / f"{name}_old.model"
                learn_old = (
                    "import sys; sys.path.insert(0, sys.argv[1]); from csa_cli.learn "
                    "import learn_task; learn_task(sys.argv[2], sys.argv[3])"
                )
                subprocess.run([sys.executable, "-c", learn_old, str(tree),
                                str(tree / "tasks" / f"{name}.yaml"), str(old_model)],
                               check=True, capture_output=True)  # fmt: skip
            new_s = old_s = old = None
            for _ in range(ROUNDS):
                dt, q = _new_scoring(model, s, tmp / f"{name}_new")
                new_s = dt if new_s is None else min(new_s, dt)
                if old_model is not None:
                    proc = subprocess.run(
                        [sys.executable, "-c", OLD_SCORER, str(tree), str(old_model),
                         str(tmp / f"{name}.npz"), str(REPEATS)],
                        check=True, capture_output=True, text=True,
                    )  # fmt: skip
                    old = json.loads(proc.stdout.strip().splitlines()[-1])
                    old_s = old["seconds"] if old_s is None else min(old_s, old["seconds"])
            res = {"new_us_per_tick": new_s / n * 1e6}
            line = f"{new_s / n * 1e6:.2f} us"
            target = ""
            if old is not None:
                res["old_us_per_tick"] = old_s / n * 1e6
                same = all(q[k] == v for k, v in old["quality"].items() if k in q)
                res["same_scores"] = same
                target = (f"hand-written scorers ({BEFORE_REV}): {res['old_us_per_tick']:.2f} us"
                          f"{'' if same else ' (scores differ)'}")  # fmt: skip
            out[f"scoring_{name}"] = res
            print(row(f"scoring a tick, {name} (declared + general)", line, target,
                      None if "old_us_per_tick" not in res
                      else res["new_us_per_tick"] <= res["old_us_per_tick"]))  # fmt: skip
            op = _operator(model, s) * 1e6
            out[f"operator_{name}_us"] = op
            print(row(f"corrective operator a tick, {name}", f"{op:.1f} us", "goal <= 20 us",
                      op <= 20.0))  # fmt: skip
            assert summary["passed"]
    return out


if __name__ == "__main__":
    main()
