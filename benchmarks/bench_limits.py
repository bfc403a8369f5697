"""Time the controller's rate limiter (csa_cli/sim/kernel.py, ``limit_into``) per tick.

Run ``python benchmarks/bench_limits.py``. The limiter runs inside the compiled tick
(``kernel.command`` inlines it), so it is timed the same way: a compiled loop calls
``limit_into`` on a sequence of commands (a smooth desired velocity with noise, so that
the velocity, acceleration and jerk limits all act on some ticks) and the same loop
without the call is subtracted. Two cases: the arm far from its position limits (the
usual tick) and every joint near one (the braking bounds computed too). It also reports
the call from Python (``kernel.limit``), dispatch included. Goal: <= 2 us per tick.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _util import row  # noqa: E402

from csa_cli.accel import njit  # noqa: E402
from csa_cli.core.constants import PANDA_Q_MAX  # noqa: E402
from csa_cli.sim import kernel as K  # noqa: E402
from csa_cli.sim.controller import ControllerConfig, controller_tables  # noqa: E402

TICKS = 20000
GOAL_US = 2.0


def _loop(cmds, q, lim, dt, call):
    """Apply the limiter to each row of ``cmds`` in turn (``call``) or only copy it."""
    state = np.zeros((2, 7))
    dq = np.empty(7)
    bits = 0
    for k in range(cmds.shape[0]):
        for i in range(7):
            dq[i] = cmds[k, i]
        if call:
            bits |= K.limit_into(dq, q, state, lim, dt)
        else:
            state[0, 0] += dq[0]
    return bits


_compiled = njit(cache=False, nogil=True, error_model="numpy")(_loop) if njit else _loop


def _per_tick(cmds, q, lim, dt) -> tuple[float, int]:
    """Microseconds per tick of the limiter (loop with the call less the loop without)."""
    best = {True: np.inf, False: np.inf}
    bits = 0
    for _ in range(5):
        for call in (True, False):
            t0 = time.perf_counter()
            b = _compiled(cmds, q, lim, dt, call)
            best[call] = min(best[call], time.perf_counter() - t0)
            bits |= b if call else 0
    return (best[True] - best[False]) / cmds.shape[0] * 1e6, bits


def main() -> dict:
    cfg = ControllerConfig()
    dt = 1e-3
    lim = controller_tables(cfg, dt, 1.0, (0.0, 0.0, 0.0))[1]
    rng = np.random.default_rng(0)
    t = np.arange(TICKS)[:, None] * dt
    cmds = 2.5 * np.sin(2 * np.pi * 0.5 * t + np.arange(7)) + rng.normal(0, 0.05, (TICKS, 7))
    far = cfg.q_home.copy()
    near = PANDA_Q_MAX - cfg.q_margin - 0.05
    _compiled(cmds[:10], far, lim, dt, True)  # compile
    figures = {}
    print("rate limiter (kernel.limit_into), per tick, compiled loop:")
    for name, q in (("far_from_limits", far), ("near_limits", near)):
        us, bits = _per_tick(cmds, q, lim, dt)
        figures[f"{name}_us"] = us
        active = [n for n, b in (("velocity", K.VELOCITY_BIT), ("acceleration",
                  K.ACCELERATION_BIT), ("position", K.POSITION_BIT), ("jerk", K.JERK_BIT))
                  if bits & b]  # fmt: skip
        print(row(name.replace("_", " "), f"{us:.3f} us", f"goal <= {GOAL_US} us", us <= GOAL_US))
        print(f"    limits that acted: {', '.join(active)}")
    state = np.zeros((2, 7))
    dq = cmds[0].copy()
    n = 20000
    K.limit(dq, far, state, lim, dt)  # (compiled on its first call)
    t0 = time.perf_counter()
    for k in range(n):
        dq[:] = cmds[k % TICKS]
        K.limit(dq, far, state, lim, dt)
    figures["python_call_us"] = (time.perf_counter() - t0) / n * 1e6
    print(row("called from Python (dispatch, copy)", f"{figures['python_call_us']:.2f} us"))
    return figures


if __name__ == "__main__":
    main()
