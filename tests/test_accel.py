"""The executor's tick, interpreted and compiled: the same code, the same commands bit for
bit, and the commands recorded before the tick was rewritten (tests/golden/executor.json,
scripts/make_executor_goldens.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, compiled

from csa_cli import accel
from csa_cli.accel import tick as A
from csa_cli.core import executor as E
from csa_cli.core import tick as T
from csa_cli.core.surface import Surface, clamped_uniform_knots
from csa_cli.learn import model_surface

sys.path.insert(0, str(ROOT / "scripts"))
import make_executor_goldens as G  # noqa: E402


@pytest.fixture(scope="module")
def model_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("models")


@pytest.fixture(scope="module")
def models(model_dir):
    return G.learn_models(model_dir)


@pytest.fixture(scope="module")
def golden():
    return json.loads(G.GOLDEN.read_text())


def assert_commands_identical(a: E.Command, b: E.Command, where: str) -> None:
    """Every field equal with ``==`` and of the same type (arrays: dtype, shape, bytes)."""
    for name in E.Command._fields:
        x, y = getattr(a, name), getattr(b, name)
        assert type(x) is type(y), f"{where}: {name}: {type(x)} against {type(y)}"
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.shape == y.shape, f"{where}: {name}"
            assert x.tobytes() == y.tobytes(), f"{where}: {name}: {x} against {y}"
        elif isinstance(x, tuple):
            assert [type(c) for c in x] == [type(c) for c in y], f"{where}: {name}"
            assert x == y, f"{where}: {name}: {x} against {y}"
        else:
            assert x == y, f"{where}: {name}: {x!r} against {y!r}"


def lockstep(a, b, seed: int, max_ticks: int = G.MAX_TICKS):
    """Drive ``a`` with the golden's pattern and tick ``b`` with the same arguments,
    comparing each command; yields ``a``'s commands."""
    calls = []
    tick_a = a.tick

    def recorded(u, f, hold):
        calls.append((u, f, hold))
        return tick_a(u, f, hold)

    a.tick = recorded
    try:
        for k, ca in enumerate(G.drive(a, seed, max_ticks)):
            cb = b.tick(*calls[-1])
            assert_commands_identical(ca, cb, f"seed {seed}, tick {k}")
            assert b.done == a.done and b.onload_done == a.onload_done and b.t == a.t
            yield ca
    finally:
        del a.tick


def or_flags(commands, into: list):
    """Pass ``commands`` through, OR-ing their flags into ``into[0]``."""
    for c in commands:
        into[0] |= c.flags
        yield c


#: The validation flags each bundled task's golden drive raises (as recorded with the
#: golden); between them, every flag (checked below).
FLAGS_RAISED = {
    "layup": {"collision_limited", "edge_clamped", "onloading", "reverse_limit"},
    "polishing": {"force_limited", "onload_timeout", "onloading"},
    "rivets": {"input_ignored"},
}


def test_the_golden_drives_raise_every_validation_flag_between_them():
    assert set().union(*FLAGS_RAISED.values()) == set(E.FLAG_NAMES.values())
    assert set(FLAGS_RAISED) == set(G.TASKS)


@compiled
@pytest.mark.parametrize("task", G.TASKS)
def test_interpreted_and_compiled_ticks_agree_and_match_the_golden(models, golden, task):
    """A bundled task to its end, interpreted and compiled in lockstep, every command
    compared; the commands' digests are the golden's (recorded with the former
    executor), and so are the validation flags raised (:data:`FLAGS_RAISED`). (One task
    a test: the layup alone takes most of a minute interpreted.)"""
    a = G.executor_of(models[task])
    b = G.executor_of(models[task], A.CompiledExecutor)
    assert b.compiled and not getattr(a, "compiled", False)
    flags = [0]
    got = G.digests(or_flags(lockstep(a, b, G.seed_of(task)), flags))
    assert a.done, f"{task}: the task ran to its end"
    for field, digest in golden[task]["fields"].items():
        assert got["fields"][field] == digest, f"{task}: {field} differs from the golden"
    assert got["ticks"] == golden[task]["ticks"]
    assert {name for bit, name in E.FLAG_NAMES.items() if flags[0] & bit} == FLAGS_RAISED[task]
    # after the end, both hold the last command
    assert_commands_identical(a.tick((0.5, 0, 0)), b.tick((0.5, 0, 0)), f"{task}: end")


@pytest.mark.parametrize("kind", ["interpreted", pytest.param("compiled", marks=compiled)])
def test_a_deep_copy_runs_on_like_the_original(models, kind):
    """copy.deepcopy of an executor in the middle of a task (here into polishing's
    surface segments): ticked with the same inputs, the copy and the original give the
    same commands bit for bit (numpy copies the command's field views as arrays of
    their own: the copy binds them to its own records); the compiled copy keeps the
    one compiled signature of its tick."""
    import copy

    cls = A.CompiledExecutor if kind == "compiled" else E.Executor
    a = G.executor_of(models["polishing"], cls)
    rng = np.random.default_rng(4)
    a.run(np.zeros((0, 3)), max_ticks=5000)
    b = copy.deepcopy(a)
    assert b._seg_args is b._args[b.k] and b._state is b._seg_args[0]
    assert all(x is y for x, y in zip(a._args[a.k], b._args[b.k], strict=True)
               if isinstance(x, np.ndarray) and not x.flags.writeable)  # fmt: skip
    u = np.repeat(rng.uniform(-1, 1, (30, 3)), 50, axis=0)
    ca, cb = a.run(u, max_ticks=len(u)), b.run(u, max_ticks=len(u))
    assert len(ca) == len(cb) == len(u)
    for k, (x, y) in enumerate(zip(ca, cb, strict=True)):
        assert_commands_identical(x, y, f"tick {k} after the copy")
    if kind == "compiled":
        assert len(A.tick.signatures) == 1


#: polishing's orientation digest with the csa.task/2 file's half-turn quaternions
#: negated back to the sign they were written with before it (docs/tasks.md, "The
#: bundled study tasks in csa.task/2"). It was the digest recorded before that file, and
#: the test held on the machine where the file changed; it was recorded again, with the
#: executor golden, where the machine's builds round the learned model differently, so it
#: is now today's commands sign-normalised: the test still checks that the sign is all
#: that moved at those points and that the golden's own orientation differs from it
POLISHING_ORIENTATION_BEFORE = "e671bf8907d592accfe98dadbbe009487991c40a1281f31b2822d76076e2d607"


def test_polishings_orientation_moved_only_by_its_sign(models, golden):
    """What the csa.task/2 polishing file moved in the executor golden: where the
    approach holds its last orientation and over the retreat, the commanded orientation
    is its waypoint's quaternion as written (to round-off), now written with the other
    sign (the same rotation): negated back there, the commands hash to the digest
    recorded before. (Before, the command flipped sign at those points; now it is
    continuous with the orientation interpolated before them.)"""
    import hashlib

    model = models["polishing"]
    half_turns = {i: [q for q in (() if seg.orient_q is None else np.asarray(seg.orient_q))
                      if q[3] == 0.0 and q[0] != 1.0]  # (not the written tool-down)
                  for i, seg in enumerate(model.segments)}  # fmt: skip
    ex = G.executor_of(model)
    h, flipped, prev = hashlib.sha256(), [], None
    for cmd in G.drive(ex, G.seed_of("polishing")):
        q = cmd.orientation
        if any(np.abs(q - w).max() < 1e-12 for w in half_turns[cmd.segment]):
            flipped.append(cmd.segment)
            q = np.where(q != 0.0, -q, q)  # (zeros as they were written: 0.0 and -0.0)
        elif prev is not None and cmd.segment == prev[0] and cmd.mode == "free":
            assert float(q @ prev[1]) > 0.0  # continuous in sign now
        prev = (cmd.segment, cmd.orientation)
        h.update(G.encode(q))
    assert h.hexdigest() == POLISHING_ORIENTATION_BEFORE
    assert golden["polishing"]["fields"]["orientation"] != POLISHING_ORIENTATION_BEFORE
    assert len(flipped) == 2532 and set(flipped) == {0, len(model.segments) - 1}


@compiled
def test_the_compiled_tick_is_one_specialisation(models):
    """Every segment's records and tables, inputs as tuples, lists or arrays, forces
    None, floats or numpy floats, holds: one compiled signature of tick (and of pose)."""
    b = G.executor_of(models["rivets"], A.CompiledExecutor)
    k = 0
    segments = set()
    while not b.done:
        u = ((0.1, 0.0, -0.2), [0.0, 0.3, 0.0], np.array([0.2, -0.1, 0.0]))[k % 3]
        f = (None, 2.0, np.float64(1.5))[k % 3]
        b.tick(u, f, k % 50 == 0)
        segments.add(b.k)
        k += 1
    assert segments == set(range(len(b.plans)))
    assert len(A.tick.signatures) == 1
    assert len(A.pose.signatures) <= 1


@compiled
def test_reset_and_state_agree(models):
    a = G.executor_of(models["polishing"])
    b = G.executor_of(models["polishing"], A.CompiledExecutor)
    for _ in range(2):
        for _ in lockstep(a, b, seed=7, max_ticks=4000):
            pass
        sa, sb = a.state, b.state
        assert sa.s == sb.s and sa.x.tolist() == sb.x.tolist() and sa.z.tolist() == sb.z.tolist()
        a.reset()
        b.reset()
        assert_commands_identical(a.tick((0, 0, 0)), b.tick((0, 0, 0)), "after a reset")


@compiled
def test_a_biquadratic_surface_runs_compiled_as_interpreted(models):
    """The surface functions are one Horner scheme for every degree: a biquadratic
    patch net gives the same commands compiled and interpreted."""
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
    cfg = E.ExecutorConfig(
        input_rotation=model.task.input_rotation, edge_margin=model.task.edge_margin
    )
    a = E.Executor(E.plans_from_model(model), quadratic, cfg)
    b = A.CompiledExecutor(E.plans_from_model(model), quadratic, cfg)
    n = sum(1 for _ in lockstep(a, b, seed=3, max_ticks=6000))
    assert n == 6000


def test_the_compiled_functions_are_the_core_functions():
    """accel compiles the core's function objects, it does not rewrite them."""
    if not accel.JIT:
        assert A.tick is T.tick and A.pose is T.pose
    else:
        assert A.tick.py_func is T.tick and A.pose.py_func is T.pose
    assert A.CompiledExecutor._tick is A.tick
    assert issubclass(A.CompiledExecutor, E.Executor)


def test_without_the_jit_the_same_code_runs_interpreted(models, model_dir):
    """NUMBA_DISABLE_JIT=1: CompiledExecutor runs the core functions interpreted and
    gives the core executor's commands (``models``: the learned model files)."""
    code = f"""
import sys
sys.path.insert(0, {str(ROOT / "scripts")!r})
import make_executor_goldens as G
from csa_cli.accel import tick as A
from csa_cli.core import tick as T
from csa_cli.files.model_file import load_model
assert A.tick is T.tick and not A.CompiledExecutor.compiled
m = load_model({str(model_dir / "rivets.model")!r})
a, b = G.executor_of(m), G.executor_of(m, A.CompiledExecutor)
n = 0
for ca, cb in zip(G.drive(a, 5, 1500), G.drive(b, 5, 1500), strict=True):
    assert G.encode(tuple(ca)) == G.encode(tuple(cb)), n
    n += 1
print(n)
"""
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["1500"]


@pytest.mark.parametrize("kind", ["interpreted", pytest.param("compiled", marks=compiled)])
def test_prepare_readies_the_first_seeded_query_and_changes_no_command(models, kind):
    """Executor.prepare builds the surface's seed table and (compiled) loads the pose
    function before the first tick, so no tick of a live run pays for them; the
    prepared executor's commands are those of one that is not, bit for bit (polishing:
    its surface segments and its free segments near the surface)."""
    cls = A.CompiledExecutor if kind == "compiled" else E.Executor
    plain = G.executor_of(models["polishing"], cls)
    ready = G.executor_of(models["polishing"], cls)
    assert "lut" not in ready.surface._cache
    ready.prepare()
    assert "lut" in ready.surface._cache  # (the plate is a height field: the look-up)
    if kind == "compiled":
        assert len(A.pose.signatures) == 1
    n = 0
    for a, b in zip(G.drive(plain, 3, 6000), G.drive(ready, 3, 6000), strict=True):
        assert_commands_identical(a, b, f"tick {n}")
        n += 1
    assert n == 6000 and any(p.mode == "surface" for p in plain.plans[: plain.k + 1])
    if kind == "compiled":  # (the one signature prepare loaded is the one the ticks use)
        assert len(A.pose.signatures) == 1
