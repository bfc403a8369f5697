"""Executor tick benchmark: one full tick of corrective shared autonomy.

All three correction variables driven by a changing input, the execution-rate
heuristic on, surface evaluation (surface segments) and closest-point projection
(free segments next to the surface) included.

Measured twice: back to back ("warm": the tick's code and data stay in the CPU caches)
and with 2 MB of memory swept and some unrelated numpy work between ticks ("cold", as
in ``csa run``, where the simulator's step runs between two ticks; this roughly
doubles the cost, and matches the executor section of a run's timing split).
Targets: warm median <= 15 us; cold median <= 25 us; p99 <= 100 us. This input is the
worst case (a correction on every tick: two surface evaluations, clamps, a new
execution rate each tick); a run's budget for the executor is 20 us a tick (of 100 us
for 10x real time), measured by ``csa run``'s timing split on a recorded layup run,
where most ticks are uncorrected. ``csa run`` ticks the compiled twin
(``csa_cli.accel.executor``, the same commands bit for bit), measured last on the
same input.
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

from csa_cli.accel.executor import CompiledExecutor  # noqa: E402
from csa_cli.core import executor as E  # noqa: E402
from csa_cli.files.model_file import load_model  # noqa: E402
from csa_cli.learn import learn_task, model_surface  # noqa: E402

KEYS = ("free", "free+projection", "surface")
TARGET_MEDIAN = {"warm": 15.0, "cold": 25.0}
TARGET_P99 = 100.0


def ticks(model, seed: int = 0, cold: bool = False, max_ticks: int = 500_000, cls=E.Executor):
    cfg = E.ExecutorConfig(input_rotation=model.task.input_rotation)
    ex = cls(E.plans_from_model(model), model_surface(model), cfg)
    rng = np.random.default_rng(seed)
    # a new random input every 50 ms: corrections, slowing and reversing all happen
    u = np.repeat(rng.uniform(-1, 1, (10_000, 3)), 50, axis=0)
    samples = {k: [] for k in KEYS}
    sweep = np.ones(256 * 1024)  # 2 MB
    m = rng.random((60, 60))
    k = 0
    clock = time.perf_counter
    while not ex.done and k < min(len(u), max_ticks):
        plan = ex.plan
        uk = u[k].tolist()
        if cold:
            sweep.sum()
            np.linalg.inv(m)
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
        models = []
        for name in ("polishing", "layup", "rivets"):
            path = Path(tmp) / f"{name}.model"
            learn_task(ROOT / "tasks" / f"{name}.yaml", path)
            models.append(load_model(path))
        for cache in ("warm", "cold"):
            all_samples = {k: [] for k in KEYS}
            for model in models:
                ticks(model, max_ticks=5000)  # warm-up: tables, caches
                for key, vals in ticks(model, 1, cold=cache == "cold").items():
                    all_samples[key] += vals
            every = sum(all_samples.values(), [])
            print(f"  {cache} caches:")
            for key, vals in [*all_samples.items(), ("all ticks", every)]:
                if not vals:
                    continue
                d = distribution_us(vals)
                out[f"{cache} {key}"] = d
                ok = d["median_us"] <= TARGET_MEDIAN[cache] and d["p99_us"] <= TARGET_P99
                print(row(f"{key} ({len(vals):,} ticks)",
                          f"{d['median_us']:.1f} / {d['p99_us']:.1f} us",
                          f"median / p99; target <= {TARGET_MEDIAN[cache]:g} / "
                          f"{TARGET_P99:g} us", ok))  # fmt: skip
                print(f"      p90 {d['p90_us']:.1f} us, max {d['max_us']:.1f} us")
        # the compiled twin csa run uses (csa_cli.accel.executor): the same commands
        print("compiled executor (csa_cli.accel.executor, what csa run ticks): the same input")
        for cache in ("warm", "cold"):
            every = []
            for model in models:
                ticks(model, max_ticks=5000, cls=CompiledExecutor)  # warm-up, compiling
                for vals in ticks(model, 1, cache == "cold", cls=CompiledExecutor).values():
                    every += vals
            d = distribution_us(every)
            out[f"compiled {cache} all ticks"] = d
            core = out[f"{cache} all ticks"]["median_us"]
            ratio = core / d["median_us"]
            print(row(f"{cache} caches, all ticks ({len(every):,})",
                      f"{d['median_us']:.1f} / {d['p99_us']:.1f} us",
                      f"median / p99; {ratio:.1f}x faster than the core"))  # fmt: skip
    return out


if __name__ == "__main__":
    main()
