"""Executor tick benchmark: one full tick of corrective shared autonomy.

All three correction variables driven by a changing input, the execution-rate
heuristic on, surface evaluation (surface segments) and closest-point projection
(free segments next to the surface) included: the worst case (a correction on every
tick).

Measured for the compiled executor ``csa run`` ticks (:class:`csa_cli.accel.tick.
CompiledExecutor`: the core tick's functions compiled, call and Command included) and
for the same functions interpreted (:class:`csa_cli.core.executor.Executor`, the
reference; no target). Each back to back ("warm": code and data stay in the CPU
caches) and with 2 MB of memory swept and some unrelated numpy work between ticks
("cold", as in ``csa run``, where the simulator's step runs between two ticks).
Targets for the compiled tick: warm median <= 10 us, cold median <= 20 us, p99 <= 100
us (a run's budget for the executor is 20 us a tick of 100 us for 10x real time).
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

from csa_cli.accel.tick import CompiledExecutor  # noqa: E402
from csa_cli.core import executor as E  # noqa: E402
from csa_cli.files.model_file import load_model  # noqa: E402
from csa_cli.learn import learn_task, model_surface  # noqa: E402

KEYS = ("free", "free+projection", "surface")
TARGET_MEDIAN = {"warm": 10.0, "cold": 20.0}
#: ticks per task of the interpreted reference (slow)
INTERPRETED_TICKS = 20_000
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


def _measure(models, cls, cache: str, max_ticks: int = 500_000) -> dict:
    samples = {k: [] for k in KEYS}
    for model in models:
        ticks(model, max_ticks=5000, cls=cls)  # warm-up: compiling, tables, caches
        for key, vals in ticks(model, 1, cache == "cold", max_ticks, cls).items():
            samples[key] += vals
    samples["all ticks"] = sum(samples.values(), [])
    return samples


def main() -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        models = []
        for name in ("polishing", "layup", "rivets"):
            path = Path(tmp) / f"{name}.model"
            learn_task(ROOT / "tasks" / f"{name}.yaml", path)
            models.append(load_model(path))
        print("compiled executor (csa_cli.accel.tick.CompiledExecutor, what csa run ticks)")
        for cache in ("warm", "cold"):
            print(f"  {cache} caches:")
            for key, vals in _measure(models, CompiledExecutor, cache).items():
                if not vals:
                    continue
                d = distribution_us(vals)
                out[f"compiled {cache} {key}"] = d
                ok = d["median_us"] <= TARGET_MEDIAN[cache] and d["p99_us"] <= TARGET_P99
                print(row(f"{key} ({len(vals):,} ticks)",
                          f"{d['median_us']:.1f} / {d['p99_us']:.1f} us",
                          f"median / p99; target <= {TARGET_MEDIAN[cache]:g} / "
                          f"{TARGET_P99:g} us", ok))  # fmt: skip
                print(f"      p90 {d['p90_us']:.1f} us, max {d['max_us']:.1f} us")
        print(f"interpreted executor (csa_cli.core.executor.Executor, the reference; "
              f"the first {INTERPRETED_TICKS:,} ticks of each task)")  # fmt: skip
        for cache in ("warm", "cold"):
            every = _measure(models, E.Executor, cache, INTERPRETED_TICKS)["all ticks"]
            d = distribution_us(every)
            out[f"interpreted {cache} all ticks"] = d
            ratio = d["median_us"] / out[f"compiled {cache} all ticks"]["median_us"]
            print(row(f"{cache} caches, all ticks ({len(every):,})",
                      f"{d['median_us']:.1f} / {d['p99_us']:.1f} us",
                      f"median / p99; {ratio:.0f}x the compiled tick"))  # fmt: skip
    return out


if __name__ == "__main__":
    main()
