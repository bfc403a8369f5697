"""The corrective execution core: properties and scenarios (issue: execution core)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml
from conftest import ROOT
from hypothesis import given, settings
from hypothesis import strategies as st

from csa_cli.core import dmp as D
from csa_cli.core import executor as E
from csa_cli.core.surface import closest_point, point_frame
from csa_cli.files.model_file import load_model
from csa_cli.learn import learn_task, model_surface


def model_from_doc(tmp_path, doc, name="t"):
    (tmp_path / "tasks").mkdir(exist_ok=True)
    p = tmp_path / "tasks" / f"{name}.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    out = tmp_path / f"{name}.model"
    learn_task(p, out)
    return load_model(out)


def executor(model, **cfg) -> E.Executor:
    config = E.ExecutorConfig(
        input_rotation=model.task.input_rotation, edge_margin=model.task.edge_margin, **cfg
    )
    return E.Executor(E.plans_from_model(model), model_surface(model), config)


def line_task(gamma=1.9, scale=0.02):
    return {
        "format": "csa.task/1",
        "name": "line",
        "segments": [
            {"name": "a", "mode": "free",
             "waypoints": [{"t": 0, "position": [0.4, -0.1, 0.3]},
                           {"t": 2.0, "position": [0.4, 0.1, 0.3]}],
             "corrections": {"scale": {"x": scale, "y": scale, "z": scale}, "gamma": gamma}},
            {"name": "b", "mode": "free",
             "waypoints": [{"t": 0, "position": [0.4, 0.1, 0.3]},
                           {"t": 1.0, "position": [0.5, 0.1, 0.3]}],
             "corrections": {"scale": {"x": scale, "y": scale, "z": scale}}},
        ],
    }  # fmt: skip


@pytest.fixture(scope="module")
def polishing(tmp_path_factory):
    out = tmp_path_factory.mktemp("m") / "polishing.model"
    learn_task(ROOT / "tasks/polishing.yaml", out)
    return load_model(out)


@pytest.fixture(scope="module")
def line(tmp_path_factory):
    return model_from_doc(tmp_path_factory.mktemp("l"), line_task())


# -- properties ------------------------------------------------------------------------


def test_zero_input_gives_exactly_the_nominal(polishing):
    ex = executor(polishing)
    cmds = ex.run(np.zeros((0, 3)))
    assert cmds[-1].done
    for c in cmds:
        assert c.correction == (0.0, 0.0, 0.0)
        assert c.commanded == c.nominal
        assert c.rate == 1.0 and c.direction == 1 and c.flags == 0
    # and the nominal is each segment's forward DMP rollout, bit for bit, each started
    # where the previous one ended (its residual at the goal carried over)
    plans = ex.plans
    start = plans[0].forward.x0
    for k, plan in enumerate(plans):
        nominal = np.array([c.nominal for c in cmds if c.segment == k])
        _, x, _ = D.rollout(plan.forward, 1e-3, x0=start, n_steps=len(nominal) + 1)
        assert np.array_equal(nominal, x[1:]), plan.name
        if k + 1 < len(plans):
            nxt = plans[k + 1]
            # the residual is far inside the learning tolerance
            assert np.abs(nominal[-1] - plan.forward.goal).max() < 1e-4
            if nxt.mode == plan.mode:
                start = nxt.forward.x0 + (nominal[-1] - plan.forward.goal)
            elif nxt.mode == "surface":  # the contact point's (u, v)
                start = nxt.forward.x0.copy()
                start[:2] = closest_point(ex.surface, nominal[-1])[:2]
                assert np.abs(start - nxt.forward.x0).max() < 1e-5
            else:  # no correction: the free segment starts at its own start
                start = nxt.forward.x0 + 0.0


inputs = st.lists(
    st.tuples(st.integers(1, 400), st.lists(st.floats(-1.5, 1.5), min_size=3, max_size=3)),
    min_size=1,
    max_size=6,
)


def expand(pieces):
    return np.concatenate([np.tile(u, (n, 1)) for n, u in pieces])


@settings(max_examples=40, deadline=None)
@given(pieces=inputs)
def test_correction_never_exceeds_its_scale_and_rate_stays_in_range(line, pieces):
    ex = executor(line)
    u = expand(pieces)
    cmds = ex.run(u, max_ticks=len(u))
    for c in cmds:
        plan = ex.plans[c.segment]
        assert all(abs(d) <= s for d, s in zip(c.correction, plan.scale, strict=True))
        assert -1.0 <= c.rate <= 1.0


@pytest.fixture(scope="module")
def into_circles(polishing):
    """The polishing executor ticked into its circles, per start, made once each
    (copied for each example)."""
    made: dict[int, E.Executor] = {}

    def get(start: int) -> E.Executor:
        if start not in made:
            made[start] = executor(polishing)
            made[start].run(np.zeros((0, 3)), max_ticks=2300 + 1500 * start)
        return copy.deepcopy(made[start])  # (a copy runs on like the original)

    return get


@settings(max_examples=25, deadline=None)
@given(pieces=inputs, start=st.integers(0, 3))
def test_surface_corrections_never_leave_the_domain(polishing, into_circles, pieces, start):
    ex = into_circles(start)
    u = expand(pieces)
    m = polishing.task.edge_margin
    for c in ex.run(u, max_ticks=len(u)):
        if c.mode == "surface":
            for k in range(2):
                lo, hi = min(m, c.nominal[k]), max(1 - m, c.nominal[k])
                assert lo <= c.commanded[k] <= hi
            assert 0.0 <= c.commanded[2] <= ex.plans[c.segment].force_cap


def test_no_input_rate_is_exactly_one_and_deterministic_bits(polishing):
    rng = np.random.default_rng(3)
    u = np.repeat(rng.uniform(-1, 1, (60, 3)), 300, axis=0)
    a = executor(polishing).run(u)
    b = executor(polishing).run(u)
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert x.nominal == y.nominal and x.correction == y.correction
        assert x.commanded == y.commanded and x.rate == y.rate and x.flags == y.flags
        assert np.array_equal(x.position, y.position)
        assert np.array_equal(x.orientation, y.orientation)


def test_reversal_then_release_retraces_the_same_path(line):
    ex = executor(line)
    plan = ex.plans[0]
    # push against the motion (+y in the world is -y on the device here) for 0.7 s
    push = np.zeros((3000, 3))
    push[900:1600] = [0.0, 1.0, 0.0]  # device +y -> world -y (identity rotation: -y is push)
    push[900:1600] = [0.0, -1.0, 0.0]
    cmds = ex.run(push)
    seg_a = [c for c in cmds if c.segment == 0]
    rates = np.array([c.rate for c in seg_a])
    times = np.array([c.path_time for c in seg_a])
    assert rates.min() < -0.5, "a push against the motion with gamma 1.9 reverses"
    assert np.any(np.diff(times) < 0) and times[-1] == pytest.approx(plan.forward.duration, 1e-2)
    # the nominal stays on the path (a straight line along y) while reversing
    nominal = np.array([c.nominal for c in seg_a])
    assert np.abs(nominal[:, 0] - 0.4).max() < 5e-4 and np.abs(nominal[:, 2] - 0.3).max() < 5e-4
    # and at equal path times, the same point of the path
    back = [c for c in seg_a if c.direction == -1]
    assert back
    _, ref, _ = D.rollout(plan.forward, 1e-3)
    for c in back[::50]:
        k = int(round(c.path_time * 1e3))
        assert abs(c.nominal[1] - ref[k, 1]) < 5e-4
    assert cmds[-1].done


def test_reversal_stops_at_the_segment_start(line):
    ex = executor(line)
    push = np.tile([0.0, -1.0, 0.0], (4000, 1))
    push[:200] = 0.0
    cmds = ex.run(push, max_ticks=4000)
    assert all(c.segment == 0 for c in cmds)
    assert any(c.flags & E.REVERSE_LIMIT for c in cmds)
    assert min(c.path_time for c in cmds) >= -1e-9


def test_gamma_below_one_only_slows(tmp_path):
    model = model_from_doc(tmp_path, line_task(gamma=0.8))
    ex = executor(model)
    push = np.tile([0.0, -1.0, 0.0], (2500, 1))
    cmds = ex.run(push, max_ticks=2500)
    assert min(c.rate for c in cmds) >= 0.2 - 1e-12
    assert all(c.direction == 1 for c in cmds)


# -- scenarios ---------------------------------------------------------------------------


def test_correction_held_at_end_of_approach_lands_surface_at_corrected_uv(polishing):
    ex = executor(polishing)
    n_app = int(round(ex.plans[0].forward.duration * 1000))
    u = np.zeros((n_app + 5, 3))
    u[:, 0] = 1.0  # device +x -> world -x (the operator faces the robot)
    cmds = ex.run(u, max_ticks=n_app + 5)
    last_free = [c for c in cmds if c.segment == 0][-1]
    first_surf = next(c for c in cmds if c.segment == 1)
    corrected = np.array(last_free.nominal) + np.array(last_free.correction)
    assert np.linalg.norm(last_free.correction) > 0.015
    uu, vv, _ = closest_point(ex.surface, corrected)
    # (the first command is one 1 ms step of the DMP, starting at rest, past the start)
    assert first_surf.nominal[0] == pytest.approx(uu, abs=1e-6)
    assert first_surf.nominal[1] == pytest.approx(vv, abs=1e-6)
    # the nominal start would have been elsewhere
    assert abs(uu - ex.plans[1].forward.x0[0]) > 0.01


def test_force_corrections_are_not_carried_into_free_space(polishing):
    ex = executor(polishing)
    n_surf = sum(int(round(p.forward.duration * 1000)) for p in ex.plans[:4])
    u = np.zeros((n_surf + 10, 3))
    u[:, 2] = -1.0  # device -z -> world down, into the surface: more force
    cmds = ex.run(u, max_ticks=n_surf + 10)
    surf = [c for c in cmds if c.segment == 3]
    assert surf[-1].correction[2] > 10.0  # 12 N at full input
    free = [c for c in cmds if c.segment == 4]
    assert free, "reached the retreat"
    # one tick of growth from zero, not the carried 12 N (nor 12 N worth of metres)
    assert all(abs(d) < 1e-4 for d in free[0].correction)


def test_calibrated_phase_ignores_bumps_and_says_so(tmp_path):
    model = model_from_doc(tmp_path, line_task(scale=0.0))
    ex = executor(model)
    cmds = ex.run(np.tile([0.7, -0.3, 1.0], (500, 1)), max_ticks=500)
    assert all(c.correction == (0.0, 0.0, 0.0) and c.commanded == c.nominal for c in cmds)
    assert all(c.flags & E.IGNORED for c in cmds)


def test_edge_and_force_cap_are_enforced_and_flagged(polishing):
    ex = executor(polishing)
    ex.run(np.zeros((0, 3)), max_ticks=3000)
    # push hard along e_u and into the surface: u would pass its scale? (0.05) - force cap
    cmds = ex.run(np.tile([0.0, 0.0, -1.0], (2000, 1)), max_ticks=2000)
    assert max(c.commanded[2] for c in cmds) <= ex.plans[1].force_cap
    near_edge = ex.plans[1]
    del near_edge
    # drive u towards the edge with a wide-scale plan: the margin holds
    plans = list(ex.plans)
    import dataclasses

    plans[1] = dataclasses.replace(plans[1], scale=(1.0, 1.0, 40.0))
    ex2 = E.Executor(plans, ex.surface, ex.config)
    ex2.run(np.zeros((0, 3)), max_ticks=2300)
    out = ex2.run(np.tile([1.0, 1.0, -1.0], (1500, 1)), max_ticks=1500)
    assert any(c.flags & E.EDGE for c in out)
    assert any(c.flags & E.FORCE_LIMIT for c in out)
    m = ex2.config.edge_margin
    assert all(m - 1e-12 <= c.commanded[k] <= 1 - m + 1e-12 for c in out for k in (0, 1)
               if c.mode == "surface")  # fmt: skip


def test_corrections_into_the_surface_are_diminished_near_it(polishing):
    ex = executor(polishing)
    cmds = ex.run(np.tile([0.0, 0.0, -1.0], (2200, 1)), max_ticks=2200)  # the approach
    app = [c for c in cmds if c.segment == 0]
    assert any(c.flags & E.COLLISION for c in app)
    surf = ex.surface
    for c in app[-400:]:
        u, v, _ = closest_point(surf, c.position)
        r, _, _, n = point_frame(surf, u, v)
        d_c = float((c.position - r) @ n)
        d_n = float((c.nominal_position - r) @ n)
        assert d_c >= min(d_n, ex.config.clearance) - 1e-6


def test_force_onloading_holds_the_phase_until_half_the_setpoint(polishing):
    ex = executor(polishing)
    n_app = int(round(ex.plans[0].forward.duration * 1000))
    ex.run(np.zeros((0, 3)), max_ticks=n_app)
    held = [ex.tick((0, 0, 0), force_measured=0.5) for _ in range(200)]
    assert all(c.flags & E.ONLOADING and c.segment == 1 for c in held)
    assert held[0].path_time == held[-1].path_time
    go = ex.tick((0, 0, 0), force_measured=2.6)  # > half of 5 N
    assert not go.flags & E.ONLOADING and go.path_time > held[-1].path_time


def test_events_fire_at_segment_boundaries(tmp_path):
    doc = line_task()
    doc["segments"][0]["events"] = {"start": ["gripper_open"], "end": ["gripper_close"]}
    doc["segments"][1]["events"] = {"start": ["tool_on"], "end": ["tool_off"]}
    ex = executor(model_from_doc(tmp_path, doc))
    cmds = ex.run(np.zeros((0, 3)))
    fired = [(c.segment, c.events) for c in cmds if c.events]
    assert fired[0] == (0, ("gripper_open",))
    assert fired[1][1] == ("gripper_close", "tool_on")
    assert fired[-1][1] == ("tool_off",) and cmds[-1].done


def test_commands_are_immutable_named_records():
    """Command is a named tuple built normally: positional and keyword construction
    agree, fields are read by name, and it cannot be changed."""
    names = E.Command._fields
    values = list(range(len(names)))
    c = E.Command(*values)
    assert c == E.Command(**dict(zip(names, values, strict=True)))
    assert c.flags == names.index("flags") and c._replace(done=True).done is True
    with pytest.raises(AttributeError):
        c.t = 1.0


def test_command_fields_have_the_documented_types(polishing):
    ex = executor(polishing)
    rng = np.random.default_rng(5)
    u = np.repeat(rng.uniform(-1, 1, (40, 3)), 200, axis=0)
    for c in ex.run(u, forces=lambda c: 6.0):
        for name in ("nominal", "correction", "commanded"):
            v = getattr(c, name)
            assert type(v) is tuple and len(v) == 3 and all(type(x) is float for x in v)
        for name, shape in (("position", (3,)), ("nominal_position", (3,)),
                            ("orientation", (4,)), ("velocity", (6,))):  # fmt: skip
            v = getattr(c, name)
            assert isinstance(v, np.ndarray) and v.shape == shape and v.dtype == float
        assert (c.normal is None) == (c.mode == "free")
        if c.normal is not None:
            assert isinstance(c.normal, np.ndarray) and c.normal.shape == (3,)
        for name in ("t", "phase", "path_time", "rate", "force_setpoint"):
            assert type(getattr(c, name)) is float, name
        assert type(c.segment) is int and type(c.flags) is int and type(c.direction) is int
        assert type(c.events) is tuple and type(c.done) is bool


def test_trace_samples_are_input_samples():
    """TraceSource.read returns ordinary, frozen InputSamples, all six fields set."""
    import dataclasses

    from csa_cli.devices.base import InputSample
    from csa_cli.devices.trace import Trace, TraceSource

    t = np.arange(5) * 0.01
    axes = np.tile([0.1, -0.2, 0.3], (5, 1))
    trace = Trace(t=t, axes=axes, positions=None, buttons=np.full(5, 2), kind="axes")
    src = TraceSource(trace)
    s = src.read(0.025)
    assert type(s) is InputSample
    assert s == InputSample(t=0.02, axes=(0.1, -0.2, 0.3), buttons=2, seq=2, stale=False)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.t = 1.0
