"""The compiled executor (csa_cli.accel.executor): the core executor's commands, bit for bit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import ROOT

from csa_cli.accel import executor as A
from csa_cli.core import executor as E
from csa_cli.core.surface import Surface, clamped_uniform_knots
from csa_cli.files.model_file import load_model
from csa_cli.learn import learn_task, model_surface

compiled = pytest.mark.skipif(A.njit is None, reason="numba is not installed")


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    out = {}
    for name in ("layup", "polishing", "rivets"):
        path = tmp_path_factory.mktemp(name) / f"{name}.model"
        learn_task(ROOT / "tasks" / f"{name}.yaml", path)
        out[name] = load_model(path)
    return out


def pair(model, surface=None):
    cfg = E.ExecutorConfig(
        input_rotation=model.task.input_rotation, edge_margin=model.task.edge_margin
    )
    surface = model_surface(model) if surface is None else surface
    return (
        E.Executor(E.plans_from_model(model), surface, cfg),
        A.CompiledExecutor(E.plans_from_model(model), surface, cfg),
    )


def assert_commands_identical(a: E.Command, b: E.Command, where: str) -> None:
    """Every field equal with ``==`` and of the same type (arrays: dtype, shape, bytes)."""
    for f in dataclasses.fields(E.Command):
        x, y = getattr(a, f.name), getattr(b, f.name)
        assert type(x) is type(y), f"{where}: {f.name}: {type(x)} against {type(y)}"
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, f"{where}: {f.name}"
            assert x.tobytes() == y.tobytes(), f"{where}: {f.name}: {x} against {y}"
        elif isinstance(x, tuple):
            assert [type(c) for c in x] == [type(c) for c in y], f"{where}: {f.name}"
            assert x == y, f"{where}: {f.name}: {x} against {y}"
        else:
            assert x == y, f"{where}: {f.name}: {x!r} against {y!r}"


def drive(a, b, seed: int, max_ticks: int = 400_000) -> tuple[int, set, int]:
    """Tick both executors with the same random corrections (a new input every 40 ms,
    30 % of them zero, some beyond [-1, 1]), a held phase now and then, and a measured
    force from a stand-in for the cell: none on the first surface segment (on-loading
    times out), elsewhere 0.3 or 0.7 of the set-point in turns (on-loading waits, then
    goes). Returns (ticks, validation bits seen, ticks the kernel computed)."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(-1.2, 1.2, (12_000, 3)), 40, axis=0)
    u[np.repeat(rng.random(12_000) < 0.3, 40)] = 0.0
    # and every other 3 s, one axis held at full input (edges, force limits, reversal
    # back to a segment's start)
    for k0 in range(0, len(u), 6000):
        u[k0 : k0 + 3000] = 0.0
        u[k0 : k0 + 3000, rng.integers(3)] = rng.choice([-1.0, 1.0])
    first_surface = next(i for i, p in enumerate(a.plans + [None]) if p is None or
                         p.mode == "surface")  # fmt: skip
    core_ticks = [0]
    core = b._core_tick

    def counted(*args):
        core_ticks[0] += 1
        return core(*args)

    b._core_tick = counted
    seen = 0
    f = None
    k = 0
    while not a.done and k < min(len(u), max_ticks):
        uk = u[k].tolist() if k % 2 else tuple(u[k])  # (lists and tuples alike)
        hold = k % 997 < 15
        ca = a.tick(uk, f, hold)
        cb = b.tick(uk, f, hold)
        assert_commands_identical(ca, cb, f"seed {seed}, tick {k}")
        assert b.done == a.done and b.onload_done == a.onload_done and b.t == a.t
        seen |= ca.flags
        if ca.mode != "surface":  # (None, no force feedback, now and then)
            f = None if k % 7 == 0 else 0.0
        elif ca.segment == first_surface:
            f = 0.0
        else:
            f = (0.3 if (k // 300) % 2 else 0.7) * ca.force_setpoint
        k += 1
    return k, {bit for bit in E.FLAG_NAMES if seen & bit}, k - core_ticks[0]


@compiled
def test_every_command_is_the_core_executors_bit_for_bit(models):
    """The three bundled tasks to their ends; between them every validation branch."""
    seen_all: set = set()
    for task in ("layup", "polishing", "rivets"):
        a, b = pair(models[task])
        assert b.compiled
        n, seen, by_kernel = drive(a, b, seed=len(task))
        assert a.done, f"{task}: the task ran to its end"
        # the kernel did the ticks, the core code the rare ones (transitions, events)
        assert by_kernel > 0.99 * n, task
        seen_all |= seen
        # after the end, both hold the last command
        assert_commands_identical(a.tick((0.5, 0, 0)), b.tick((0.5, 0, 0)), f"{task}: end")
    missing = set(E.FLAG_NAMES) - seen_all
    assert not missing, [E.FLAG_NAMES[m] for m in missing]


@compiled
def test_reset_and_state_agree_with_the_core(models):
    a, b = pair(models["polishing"])
    for _ in range(2):
        drive(a, b, seed=7, max_ticks=4000)
        sa, sb = a.state, b.state
        assert sa.s == sb.s and sa.x.tolist() == sb.x.tolist() and sa.z.tolist() == sb.z.tolist()
        a.reset()
        b.reset()
        assert_commands_identical(a.tick((0, 0, 0)), b.tick((0, 0, 0)), "after a reset")


@compiled
def test_the_kernel_is_called_with_one_type_signature(models):
    """accel.entry skips numba's type dispatch: every tick must pass the types of the
    first (inputs as tuples, lists or arrays, forces None, floats or numpy floats,
    holds, every segment's tables)."""
    a, b = pair(models["rivets"])
    seen = set()
    calls = [0]

    segments = set()

    def record(*args):
        if calls[0] % 20 == 0 or b.k not in segments:  # (every segment's tables)
            segments.add(b.k)
            seen.add(tuple(A.tick.typeof_pyval(x) for x in args))
        calls[0] += 1
        return A.tick(*args)

    b._fn = record
    k = 0
    while not b.done:
        u = ((0.1, 0.0, -0.2), [0.0, 0.3, 0.0], np.array([0.2, -0.1, 0.0]))[k % 3]
        f = (None, 2.0, np.float64(1.5))[k % 3]
        b.tick(u, f, k % 50 == 0)
        k += 1
    assert calls[0] > 0.99 * k and segments == set(range(len(b.plans)))
    assert len(seen) == 1


def test_a_surface_the_kernel_does_not_cover_runs_the_core_code(models):
    """Not bicubic: every tick is the core's (and so identical)."""
    model = models["polishing"]
    surf = model_surface(model)
    c = surf.control_points
    ku = clamped_uniform_knots(4, 2)
    grid = np.linspace(0.0, 1.0, 4)
    lo, hi = c.reshape(-1, 3).min(axis=0), c.reshape(-1, 3).max(axis=0)
    pts = np.zeros((4, 4, 3))
    pts[..., 0] = lo[0] + (hi[0] - lo[0]) * grid[:, None]
    pts[..., 1] = lo[1] + (hi[1] - lo[1]) * grid[None, :]
    pts[..., 2] = c[..., 2].mean()
    quadratic = Surface((2, 2), ku, ku, pts, surf.frame)
    a, b = pair(model, quadratic)
    assert not b.compiled
    n, _seen, by_kernel = drive(a, b, seed=3, max_ticks=6000)
    assert n == 6000 and by_kernel == 0
