"""Learned corrections (issue 24): learning time, the tick's cost, and hand-set uniform
scales against learned ones on the same trials.

- Learning time: ``csa learn`` (DMPs and learned corrections, no file I/O) of the largest
  bundled task with learned corrections, from its 10 bundled demonstrations
  (``demos/learned/``). Target <= 0.5 s.
- The compiled executor tick with learned corrections beside the tick of the same
  model without them (the same demonstrations, hand-set scales). Target <= 10 % slower.
- The comparison: the varied rivets task (hole offsets drawn per trial in x and y only),
  learned from the same 10 demonstrations with hand-set uniform scales and with learned
  ones, run by the simulated expert (corrective condition) on the same trials (not
  those demonstrated): input time, quality (worst lateral rivet error) and peak force,
  mean (SD); learned with the task's ``k_std`` (2) and with K_WIDE. The simulated
  expert computes its input from the hand-set scales (open loop): where a learned scale
  is below the hand-set one it under-corrects, as a person who did not adapt would.
  ``BENCH_LEARNED_TRIALS`` sets the number of trials (default 4).

``python benchmarks/bench_learned.py`` (a few minutes: it runs the simulation).
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT / "scripts"))
from _util import row  # noqa: E402

DEMOS = ROOT / "demos" / "learned"
#: The comparison's trials: after the demonstrated ones (1..10).
FIRST_TRIAL = 101


#: A wider multiple of the standard deviation: the learned scale reaches the hand-set
#: one where the demonstrations vary (the simulated expert inverts the hand-set scales).
K_WIDE = 6.0


def with_k_std(path: Path, k_std: float, tmp: Path) -> Path:
    """A copy of a learned task file with another ``k_std`` (its files named absolutely)."""
    import yaml

    doc = yaml.safe_load(path.read_text())
    doc["surface"] = str((path.parent / doc["surface"]).resolve())
    doc["workpiece"]["mesh"] = str((path.parent / doc["workpiece"]["mesh"]).resolve())
    for seg in doc["segments"]:
        if "learned" in seg.get("corrections", {}):
            seg["corrections"]["learned"]["k_std"] = k_std
    out = tmp / f"{path.stem}_k{k_std:g}.yaml"
    out.write_text(yaml.safe_dump(doc, sort_keys=False))
    return out


def demos_of(task: str) -> tuple:
    return tuple(str(p) for p in sorted((DEMOS / task).glob("*.demo.csv")))


def largest_task() -> str:
    from csa_cli.files.task_file import load_task

    names = [p.name.removesuffix("_learned.yaml") for p in sorted(DEMOS.glob("*_learned.yaml"))]
    return max(
        names,
        key=lambda n: sum(s.duration for s in load_task(DEMOS / f"{n}_learned.yaml").segments),
    )


def learn_time(task: str) -> dict:
    from csa_cli.files.demo_file import load_demo
    from csa_cli.files.task_file import load_task
    from csa_cli.learn import learn_segments
    from csa_cli.learned import learned_entry

    t = load_task(DEMOS / f"{task}_learned.yaml")
    demos = [load_demo(p, t) for p in demos_of(task)]
    learn_segments(t, demos)  # warm-up
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        learn_segments(t, demos, [])
        times.append(time.perf_counter() - t0)
    s = sorted(times)[2]
    print(row(f"learn {task} from {len(demos)} demonstrations", f"{s * 1e3:.0f} ms",
              "target <= 500 ms", s <= 0.5))  # fmt: skip
    learned = [i for i, seg in enumerate(t.segments) if seg.corrections.learned is not None]
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        for i in learned:
            learned_entry(t, i, [d[t.segments[i].name] for d in demos])
        times.append(time.perf_counter() - t0)
    c = sorted(times)[2]
    print(row(f"  of which the learned corrections ({len(learned)} segments)", f"{c * 1e3:.0f} ms"))
    return {"task": task, "demos": len(demos), "learn_s": s, "corrections_s": c}


def tick_cost(models: dict) -> dict:
    from csa_cli.accel.tick import CompiledExecutor
    from csa_cli.core.executor import ExecutorConfig, plans_from_model
    from csa_cli.files.model_file import load_model
    from csa_cli.learn import model_surface

    u = np.random.default_rng(0).uniform(-1, 1, (20000, 3))
    executors = {}
    for name, path in models.items():
        m = load_model(path)
        cfg = ExecutorConfig(dt=1.0 / m.task.control_rate, input_rotation=m.task.input_rotation)
        executors[name] = ex = CompiledExecutor(plans_from_model(m), model_surface(m), cfg)
        ex.run(u[:100])  # compile / warm up
    best = {name: math.inf for name in executors}
    for _ in range(7):  # interleaved, the fastest of each (the machine's noise is one-sided)
        for name, ex in executors.items():
            ex.reset()
            t0 = time.perf_counter()
            n = len(ex.run(u))
            best[name] = min(best[name], (time.perf_counter() - t0) / n)
    out = {name: b * 1e6 for name, b in best.items()}
    ratio = out["learned"] / out["hand_set"]
    print(row("tick, hand-set scales", f"{out['hand_set']:.2f} us"))
    out = {k: out[k] for k in ("hand_set", "learned")}
    print(row("tick, learned corrections", f"{out['learned']:.2f} us",
              "target <= 1.10x", ratio <= 1.10))  # fmt: skip
    return {**{f"tick_{k}_us": v for k, v in out.items()}, "ratio": ratio}


def compare(models: dict, n_trials: int, tmp: Path) -> dict:
    from make_learned_demos import participant

    from csa_cli.run import RunOptions, run_task

    res: dict = {k: {"input_time_s": [], "error_mm": [], "peak_force_n": [], "passed": []}
                 for k in models}  # fmt: skip
    for trial in range(FIRST_TRIAL, FIRST_TRIAL + n_trials):
        for name, path in models.items():
            opts = RunOptions(condition="corrective", operator="expert",
                              expert=participant(trial), trial=trial, formats=())  # fmt: skip
            s = run_task(path, tmp / f"{name}_{trial}", opts)
            q = s["quality"]
            errs = [r["lateral_error_mm"] for r in q.get("rivets", [])]
            r = res[name]
            r["input_time_s"].append(s["input_time_s"] or 0.0)
            r["error_mm"].append(max(errs) if errs else float("nan"))
            r["peak_force_n"].append(q["general"]["peak_force_n"])
            r["passed"].append(bool(s["passed"]))
    print(f"  rivets (varied), {n_trials} trials, simulated expert, mean (SD):")
    for name, r in res.items():
        cells = []
        for key in ("input_time_s", "error_mm", "peak_force_n"):
            a = np.asarray(r[key], dtype=float)
            cells.append(f"{key} {a.mean():.2f} ({a.std(ddof=1) if len(a) > 1 else 0:.2f})")
        print(f"    {name:<11s} " + ", ".join(cells) + f", passed {sum(r['passed'])}/{n_trials}")
    return res


def main() -> dict:
    from csa_cli.learn import learn_task

    print("learned corrections: learning time, tick, hand-set vs learned")
    if not demos_of("rivets"):
        print("  (no bundled demonstrations: python scripts/make_learned_demos.py)")
        return {}
    out = {"learn": learn_time(largest_task())}
    n_trials = int(os.environ.get("BENCH_LEARNED_TRIALS", "4"))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        tasks = {
            "hand_set": DEMOS / "rivets_varied.yaml",
            "learned": DEMOS / "rivets_learned.yaml",
            f"learned_k{K_WIDE:g}": with_k_std(DEMOS / "rivets_learned.yaml", K_WIDE, tmp),
        }
        models = {}
        for name, task in tasks.items():
            models[name] = tmp / f"{name}.model"
            learn_task(task, models[name], demos=demos_of("rivets"))
        out["tick"] = tick_cost(models)
        if n_trials > 0:
            out["compare"] = compare(models, n_trials, tmp)
    return out


if __name__ == "__main__":
    main()
