"""DMP benchmark: csa_cli.core.dmp against movement_primitives on the same job.

Job: a 3-D min-jerk trajectory through 4 waypoints, 2000 samples at 1 kHz (1.999 s),
50 basis functions per dimension, alpha = 25, beta = 6.25, end phase 0.01 in both.

Figures (medians over repeats):
- learn: one imitate call, ms;
- step: one control tick for all 3 variables through each library's public per-tick API
  (ours: ``step(dmp, state, dt)``; theirs: ``DMP.step(y, yd)`` with its Cython Euler and
  Cython RK4 step functions), us, timed with ``time.perf_counter_ns`` over whole passes
  of 1999 ticks;
- RMSE of the open-loop reproduction against the reference over all samples, metres
  (ours: ``rollout``; theirs: ``open_loop`` with the same step function).

Run as ``python benchmarks/bench_dmp.py``; ``main()`` prints the table and returns the
figures as a dict (for ``benchmarks/run_all.py``).
"""

from __future__ import annotations

import importlib
import pathlib
import statistics
import sys
import time
import types

import numpy as np

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from csa_cli.core import dmp as ours  # noqa: E402
from csa_cli.core.minjerk import minjerk, sample_times  # noqa: E402

N_BASIS = 50
DT = 1e-3
LEARN_REPEATS = 21
STEP_PASSES = 15


def _their_dmp_class():
    """movement_primitives' DMP class.

    ``movement_primitives.dmp``'s ``__init__`` also imports the Cartesian DMPs, which
    need pytransform3d; where that is not installed, load the plain-DMP module
    (``_dmp.py``, with its Cython steps) without the package ``__init__``.
    """
    try:
        from movement_primitives.dmp import DMP

        return DMP
    except ImportError:
        import movement_primitives

        pkg = types.ModuleType("movement_primitives.dmp")
        pkg.__path__ = [str(pathlib.Path(movement_primitives.__file__).parent / "dmp")]
        sys.modules["movement_primitives.dmp"] = pkg
        return importlib.import_module("movement_primitives.dmp._dmp").DMP


def reference() -> tuple[np.ndarray, np.ndarray]:
    """The benchmark trajectory: t shape (2000,), s; y shape (2000, 3), m."""
    t = sample_times(0.0, 1.999, 1000.0)
    t_way = np.array([0.0, 0.6, 1.3, 1.999])
    y_way = np.array([[0.45, 0.0, 0.35], [0.6, 0.15, 0.3], [0.5, 0.3, 0.2], [0.35, 0.1, 0.25]])
    return t, minjerk(t_way, y_way, t)


def _median_ms(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        fn()
        times.append(time.perf_counter_ns() - t0)
    return statistics.median(times) / 1e6


def _rmse(x: np.ndarray, y: np.ndarray) -> float:
    n = min(len(x), len(y))
    return float(np.sqrt(np.mean((x[:n] - y[:n]) ** 2)))


def _bench_ours(t, y) -> dict:
    learn_ms = _median_ms(lambda: ours.imitate(t, y, n_basis=N_BASIS), LEARN_REPEATS)
    dmp = ours.imitate(t, y, n_basis=N_BASIS)
    n_ticks = len(t) - 1
    per_tick, per_tick_varying = [], []
    rates = [1.0 - 0.25 * (k % 2) for k in range(n_ticks)]  # a new rate every tick
    for _ in range(STEP_PASSES):
        state = ours.start_state(dmp)
        step, d = ours.step, dmp
        t0 = time.perf_counter_ns()
        for _ in range(n_ticks):
            step(d, state, DT)
        per_tick.append((time.perf_counter_ns() - t0) / n_ticks)
        state = ours.start_state(dmp)
        t0 = time.perf_counter_ns()
        for r in rates:
            step(d, state, DT, r)
        per_tick_varying.append((time.perf_counter_ns() - t0) / n_ticks)
    _, x, _ = ours.rollout(dmp, DT, n_steps=len(t))
    return {
        "learn_ms": learn_ms,
        "step_us": statistics.median(per_tick) / 1e3,
        "step_varying_rate_us": statistics.median(per_tick_varying) / 1e3,
        "rmse_m": _rmse(x, y),
    }


def _bench_theirs(t, y, step_function: str) -> dict:
    DMP = _their_dmp_class()

    def make():
        d = DMP(
            n_dims=3,
            execution_time=float(t[-1]),
            dt=DT,
            n_weights_per_dim=N_BASIS,
            int_dt=DT,
        )
        d.imitate(t, y)
        return d

    learn_ms = _median_ms(make, LEARN_REPEATS)
    d = make()
    n_ticks = len(t) - 1
    per_tick = []
    for _ in range(STEP_PASSES):
        d.reset()
        yy, yd = d.start_y.copy(), d.start_yd.copy()
        t0 = time.perf_counter_ns()
        for _ in range(n_ticks):
            yy, yd = d.step(yy, yd, step_function=step_function)
        per_tick.append((time.perf_counter_ns() - t0) / n_ticks)
    d.reset()
    _, x = d.open_loop(step_function=step_function)
    return {
        "learn_ms": learn_ms,
        "step_us": statistics.median(per_tick) / 1e3,
        "rmse_m": _rmse(x, y),
    }


def main() -> dict:
    """Run the benchmark, print a table, return the figures."""
    t, y = reference()
    res = {"ours": _bench_ours(t, y)}
    for name in ("euler-cython", "rk4-cython"):
        res[f"movement_primitives[{name}]"] = _bench_theirs(t, y, name)
    o = res["ours"]
    print(f"DMP benchmark: 3 variables, {len(t)} samples at 1 kHz, {N_BASIS} basis functions")
    print(f"{'':34} {'learn ms':>9} {'step us':>9} {'RMSE m':>10}")
    for name, r in res.items():
        print(f"{name:34} {r['learn_ms']:9.2f} {r['step_us']:9.2f} {r['rmse_m']:10.2e}")
    print(f"{'ours, new rate every tick':34} {'':9} {o['step_varying_rate_us']:9.2f}")
    ratios = {}
    for name, r in res.items():
        if name == "ours":
            continue
        ratios[name] = {
            "learn_speedup": r["learn_ms"] / o["learn_ms"],
            "step_speedup": r["step_us"] / o["step_us"],
            "rmse_ratio_theirs_over_ours": r["rmse_m"] / o["rmse_m"],
        }
        q = ratios[name]
        print(
            f"vs {name}: learn x{q['learn_speedup']:.1f} faster, step x{q['step_speedup']:.1f} "
            f"faster, RMSE {q['rmse_ratio_theirs_over_ours']:.1f}x ours"
        )
    res["ratios"] = ratios
    return res


if __name__ == "__main__":
    main()
