"""Time the controller's rate limiter (csa_cli/sim/kernel.py, ``limit_into``) per tick.

Run ``python benchmarks/bench_limits.py``. The limiter runs inside the compiled tick
(``kernel.command`` inlines it), so it is timed the same way: a compiled loop calls
``limit_into`` on a sequence of commands (a smooth desired velocity with noise, so that
the velocity, acceleration and jerk limits all act on some ticks) and the same loop
without the call is subtracted (best of 5 each, after a first call that compiles).

What a tick costs depends on where the arm is. Far from its position limits (the usual
tick) the limiter is a few passes over the 7 joints. Within ``near_hi``/``near_lo`` of a
position limit the braking check runs for every joint, and for a joint whose change
would not stop in time it finds the largest change that does by bisection (40 halvings,
each an evaluation of the stopping distance, :func:`csa_cli.sim.kernel._braking_change`):
that is the cost of a tick near a limit, about 40 stopping distances per joint braked.
So three cases: the arm at home, one joint held near its upper limit while the command
pushes it there and back, and every joint held there (the worst case: all seven brake
in turn); and a fourth, the arm at home with a surface tick's table, whose torque-rate
rows (the arm's inertia, step 3d) scale the change where its torque would exceed the
budget. Each case says on what share of its ticks the position limit acted (its bit),
which is where the bisection ran. Goal: <= 2 us per tick (issue 26).

Also the call from Python (``kernel.limit``, as the joint-space limiter and the IK
call it), which adds numba's dispatch and the boxing of the arguments: that is not a
tick's cost (the tick calls the limiter inside compiled code).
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
from csa_cli.sim.controller import (  # noqa: E402
    ControllerConfig,
    controller_tables,
    torque_rate_rows_into,
)

TICKS = 20000
GOAL_US = 2.0
#: The joint held near its limit in the one-joint case (the elbow, joint 4).
NEAR_JOINT = 3


def _loop(cmds, q, lim, dt, call):
    """Apply the limiter to each row of ``cmds`` in turn (``call``) or only copy it;
    returns the union of the limits' bits and the number of ticks with the position
    bit (0 without the call)."""
    state = np.zeros((2, 7))
    dq = np.empty(7)
    bits = 0
    position_ticks = 0
    for k in range(cmds.shape[0]):
        for i in range(7):
            dq[i] = cmds[k, i]
        if call:
            b = K.limit_into(dq, q, state, lim, dt)
            bits |= b
            if b & K.POSITION_BIT:
                position_ticks += 1
        else:
            state[0, 0] += dq[0]
    return bits, position_ticks


_compiled = njit(cache=False, nogil=True, error_model="numpy")(_loop) if njit else _loop


def _per_tick(cmds, q, lim, dt) -> tuple[float, int, int]:
    """Microseconds per tick of the limiter (loop with the call less the loop without),
    the bits of the limits that acted and the ticks the position limit acted on."""
    best = {True: np.inf, False: np.inf}
    bits, position_ticks = 0, 0
    for _ in range(5):
        for call in (True, False):
            t0 = time.perf_counter()
            b, n = _compiled(cmds, q, lim, dt, call)
            best[call] = min(best[call], time.perf_counter() - t0)
            if call:
                bits, position_ticks = b, n
    return (best[True] - best[False]) / cmds.shape[0] * 1e6, bits, position_ticks


def main() -> dict:
    cfg = ControllerConfig()
    dt = 1e-3
    lim = controller_tables(cfg, dt, 1.0, (0.0, 0.0, 0.0))[1]
    rng = np.random.default_rng(0)
    t = np.arange(TICKS)[:, None] * dt
    cmds = 2.5 * np.sin(2 * np.pi * 0.5 * t + np.arange(7)) + rng.normal(0, 0.05, (TICKS, 7))
    far = cfg.q_home.copy()
    all_near = PANDA_Q_MAX - cfg.q_margin - 0.05
    one_near = far.copy()
    one_near[NEAR_JOINT] = all_near[NEAR_JOINT]
    # a surface tick's table: the torque-rate rows of the arm's inertia at home (step 3d)
    from csa_cli.sim import Cell
    from csa_cli.sim import panda as sim_panda

    with Cell.create("pad") as cell:
        inertia = sim_panda.inertia_matrix(cell.world.client, cell.robot, cfg.q_home)
    surface = lim.copy()
    torque_rate_rows_into(surface, cfg, dt, inertia)
    _compiled(cmds[:10], far, lim, dt, True)  # compile
    figures = {}
    print("rate limiter (kernel.limit_into), per tick, compiled loop:")
    cases = (
        ("far_from_limits", "far from the limits (the usual tick)", far),
        ("one_joint_near", f"joint {NEAR_JOINT + 1} near its limit", one_near),
        ("every_joint_near", "every joint near its limit (worst case)", all_near),
    )
    cases = tuple((k, label, q, lim) for k, label, q in cases) + (
        ("surface_far", "far from the limits, surface (torque rate)", far, surface),
    )
    for key, label, q, table in cases:
        us, bits, position_ticks = _per_tick(cmds, q, table, dt)
        figures[f"{key}_us"] = us
        figures[f"{key}_position_share"] = position_ticks / TICKS
        active = [n for n, b in (("velocity", K.VELOCITY_BIT), ("acceleration",
                  K.ACCELERATION_BIT), ("position", K.POSITION_BIT), ("jerk", K.JERK_BIT))
                  if bits & b]  # fmt: skip
        print(row(label, f"{us:.3f} us", f"goal <= {GOAL_US} us", us <= GOAL_US))
        print(f"    limits that acted: {', '.join(active)}; the position limit on "
              f"{100 * position_ticks / TICKS:.0f}% of the ticks")  # fmt: skip
    state = np.zeros((2, 7))
    dq = cmds[0].copy()
    n = 20000
    K.limit(dq, far, state, lim, dt)  # (compiled on its first call)
    t0 = time.perf_counter()
    for k in range(n):
        dq[:] = cmds[k % TICKS]
        K.limit(dq, far, state, lim, dt)
    figures["python_call_us"] = (time.perf_counter() - t0) / n * 1e6
    print(row("called from Python (dispatch, copy; not a tick)",
              f"{figures['python_call_us']:.2f} us"))  # fmt: skip
    return figures


if __name__ == "__main__":
    main()
