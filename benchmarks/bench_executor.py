"""Executor tick benchmark: one full tick of corrective shared autonomy.

All three correction variables driven by a changing input, the execution-rate
heuristic on, surface evaluation (surface segments) and closest-point projection
(free segments next to the surface) included. Targets: median <= 50 us, p99 <= 200 us.
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import distribution_us, row  # noqa: E402

from csa_cli.core import executor as E  # noqa: E402
from csa_cli.files.model_file import load_model  # noqa: E402
from csa_cli.learn import learn_task, model_surface  # noqa: E402


def ticks(model, seed: int = 0):
    cfg = E.ExecutorConfig(input_rotation=model.task.input_rotation)
    ex = E.Executor(E.plans_from_model(model), model_surface(model), cfg)
    rng = np.random.default_rng(seed)
    # a new random input every 50 ms: corrections, slowing and reversing all happen
    u = np.repeat(rng.uniform(-1, 1, (10_000, 3)), 50, axis=0)
    samples = {"free": [], "free+projection": [], "surface": []}
    k = 0
    clock = time.perf_counter
    while not ex.done and k < len(u):
        plan = ex.plan
        uk = u[k].tolist()
        t0 = clock()
        ex.tick(uk, 5.0)
        dt = clock() - t0
        key = "surface" if plan.mode == "surface" else (
            "free+projection" if plan.near_surface else "free")  # fmt: skip
        samples[key].append(dt)
        k += 1
    return samples


def main() -> dict:
    out = {}
    print("executor (csa_cli.core.executor): one full tick, random corrections")
    with tempfile.TemporaryDirectory() as tmp:
        all_samples = {"free": [], "free+projection": [], "surface": []}
        for name in ("polishing", "layup", "rivets"):
            path = Path(tmp) / f"{name}.model"
            learn_task(ROOT / "tasks" / f"{name}.yaml", path)
            model = load_model(path)
            ticks(model)  # warm-up: tables, caches
            for key, vals in ticks(model, 1).items():
                all_samples[key] += vals
    every = sum(all_samples.values(), [])
    for key, vals in [*all_samples.items(), ("all ticks", every)]:
        if not vals:
            continue
        d = distribution_us(vals)
        out[key] = d
        ok = d["median_us"] <= 50 and d["p99_us"] <= 200
        print(row(f"{key} ({len(vals):,} ticks)",
                  f"{d['median_us']:.1f} / {d['p99_us']:.1f} us",
                  "median / p99; target <= 50 / 200 us", ok))  # fmt: skip
        print(f"      p90 {d['p90_us']:.1f} us, max {d['max_us']:.1f} us")
    return out


if __name__ == "__main__":
    main()
