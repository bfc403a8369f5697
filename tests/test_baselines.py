"""The baseline conditions: divisible shared control and manual (csa_cli.conditions).

Simulation tests are marked slow; the divisible runs are cut (``until``) after the
part of each task that shows its behaviour, so the file stays well under a minute.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import ROOT, assert_allclose

from csa_cli.cli import main
from csa_cli.conditions.divisible import DivisibleConfig
from csa_cli.core.divisible import ClutchMapping, force_setpoint, surface_orientation
from csa_cli.core.frames import matrix_from_quat
from csa_cli.core.reference import nominal_reference
from csa_cli.devices.base import BUTTON_CLUTCH, BUTTON_GRIPPER
from csa_cli.devices.trace import read_trace
from csa_cli.errors import CsaError
from csa_cli.files.model_file import load_model
from csa_cli.learn import learn_task, model_surface
from csa_cli.operators.baseline import BaselineExpertConfig, DivisibleExpert, ManualExpert
from csa_cli.operators.expert import ExpertConfig, Observation
from csa_cli.report.measures import MeasureOptions, input_time
from csa_cli.report.runs import read_run
from csa_cli.run import RunOptions, run_task

TASKS = ("rivets", "polishing", "layup")
#: Divisible runs are cut here: rivets after the first (mis-registered) insert, the
#: surface tasks a few seconds into their first pass.
UNTIL = {"rivets": 12.0, "polishing": 6.0, "layup": 8.0}
SUMMARY_KEYS = {
    "format", "status", "task", "condition", "total_time_s", "input_time_s", "quality",
    "passed", "input_sha256", "source", "versions", "config",
}  # fmt: skip
AXES_ONLY = "# format: csa.trace/1\nt,ax,ay,az,buttons\n0.0,0.0,0.0,0.0,0\n0.5,0.1,0.0,0.0,0\n"


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    d = tmp_path_factory.mktemp("models")
    out = {}
    for name in TASKS:
        learn_task(ROOT / "tasks" / f"{name}.yaml", d / f"{name}.model")
        out[name] = d / f"{name}.model"
    return out


def run(models, name, out, **kw):
    return run_task(models[name], out, RunOptions(**kw))


def assert_ticks_equal(a, b):
    assert a.keys() == b.keys()
    for k in a:
        if a[k].dtype.kind in "fc":
            assert np.array_equal(a[k], b[k], equal_nan=True), k
        else:
            assert np.array_equal(a[k], b[k]), k


def data_rows(path):
    return [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]


# -- pure parts ------------------------------------------------------------------------------


def test_clutch_mapping_scales_4_to_1_and_holds_while_clutched():
    rot = np.diag([-1.0, -1.0, 1.0])
    x0 = np.array([0.4, 0.1, 0.3])
    m = ClutchMapping(x0, rot, 4.0)
    p0 = np.array([0.01, -0.02, 0.0])
    assert_allclose(m.update(p0, False), x0, 0.0)  # the first sample anchors
    d = np.array([0.002, 0.001, -0.003])
    assert_allclose(m.update(p0 + d, False), x0 + 4.0 * rot @ d, 1e-15)
    held = m.update(p0 + d, False)
    assert_allclose(m.update(p0 + d + 0.05, True), held, 0.0)  # clutch: device re-centred
    assert_allclose(m.update(np.zeros(3), True), held, 0.0)
    assert_allclose(m.update(np.zeros(3), False), held, 0.0)  # released: re-anchored
    e = np.array([0.0, 0.004, 0.001])
    assert_allclose(m.update(e, False), held + 4.0 * rot @ e, 1e-15)


def test_force_from_commanded_penetration_is_capped():
    k = DivisibleConfig().k_virtual
    assert force_setpoint(0.005, k, 30.0) == (pytest.approx(5.0), False)
    assert force_setpoint(-0.01, k, 30.0) == (0.0, False)  # above the surface: no push
    assert force_setpoint(0.05, k, 30.0) == (30.0, True)


@pytest.mark.parametrize("seed", range(5))
def test_surface_orientation_z_into_the_surface_x_along_the_heading(seed):
    rng = np.random.default_rng(seed)
    n = rng.normal(size=3)
    n /= np.linalg.norm(n)
    h = rng.normal(size=3)
    rm = matrix_from_quat(surface_orientation(n, h))
    assert_allclose(rm[:, 2], -n, 1e-12)
    hx = h - (h @ n) * n
    assert_allclose(rm[:, 0], hx / np.linalg.norm(hx), 1e-12)
    rm = matrix_from_quat(surface_orientation(n, n))  # heading along the normal: any tangent
    assert_allclose(rm[:, 2], -n, 1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_nlerp_the_shorter_way_normalised(seed):
    """core.divisible.nlerp: the ends at w <= 0 and >= 1, between them the normalised blend
    of q0 and the q1 of q0's hemisphere (numpy's reference)."""
    from csa_cli.core.divisible import nlerp as _nlerp

    rng = np.random.default_rng(seed)
    q0, q1 = (q / np.linalg.norm(q) for q in rng.normal(size=(2, 4)))
    assert _nlerp(q0, q1, 0.0) is q0 and _nlerp(q0, q1, 1.0) is q1
    for w in (0.1, 0.5, 0.9):
        for b in (q1, -q1):
            near = b if q0 @ b >= 0.0 else -b
            want = (1.0 - w) * q0 + w * near
            assert_allclose(_nlerp(q0, b, w), want / np.linalg.norm(want), atol=1e-15)


def test_surface_probe_gives_the_same_floats_seeded_and_unseeded(models):
    """The divisible condition's probe: its seeded path (the compiled probe from the
    last answer) and its first, unseeded one (the core's closest point and frame, which
    a fresh probe takes) give the same tuples of floats, and None for points far from
    the surface."""
    from csa_cli.conditions.divisible import SurfaceProbe

    model = load_model(models["rivets"])
    surf = model_surface(model)
    seeded = SurfaceProbe(surf, 0.03)
    ref = nominal_reference(model, surf)
    k = np.flatnonzero(ref.surface)
    for i, p in enumerate(ref.position[k[:: max(len(k) // 50, 1)]]):
        assert (seeded.seed is None) == (i == 0)  # (after the first: the seeded path)
        flat = []
        for probe in (seeded, SurfaceProbe(surf, 0.03)):
            u, v, r, n, dist = probe(p + 0.001)
            flat.append((u, v, *r, *n, dist))
            assert all(type(x) is float for x in flat[-1])
        assert flat[0] == pytest.approx(flat[1], abs=1e-9)  # (the seeds differ)
    far = ref.position[0] + np.array([0.0, 0.0, 1.0])
    assert seeded(far) is None and SurfaceProbe(surf, 0.03)(far) is None


def test_divisible_expert_reaches_the_true_holes_through_clutches(models):
    """Offline (no simulation): a robot that tracks the mapped device perfectly follows
    the expert's intended path, also with a small workspace that forces clutching."""
    model = load_model(models["rivets"])
    task, surf = model.task, model_surface(model)
    ref = nominal_reference(model, surf)
    cfg = BaselineExpertConfig(workspace_use=0.3)
    dc = DivisibleConfig()
    ex = DivisibleExpert(task, surf, ref, ExpertConfig(), cfg, dc, 1e-3)
    m = ClutchMapping(ref.position[0], task.input_rotation, dc.scaling)
    x = ref.position[0].copy()
    releases, worst, k, prev = [], 0.0, 0, 0
    while ex.active(k * 1e-3):
        ex.observe(Observation(k * 1e-3, "", "free", x.copy(), 0.0))
        s = ex.read(k * 1e-3)
        x = np.array(m.update(s.position, bool(s.buttons & BUTTON_CLUTCH)))
        assert np.all(np.abs(s.position) <= dc.device_range_m)
        if ex.clutch is None:
            worst = max(worst, float(np.linalg.norm(x - ex._target(ex.tau))))
        if prev & BUTTON_GRIPPER and not s.buttons & BUTTON_GRIPPER:
            releases.append(x.copy())
        prev, k = s.buttons, k + 1
    true = _true_holes(task)
    assert ex.clutches >= 3
    assert worst < 0.002  # noise only (m at the robot)
    assert len(releases) == 3
    for x_rel, hole in zip(releases, true, strict=True):
        assert np.hypot(*(x_rel[:2] - hole[:2])) < 5e-4


def _true_holes(task) -> np.ndarray:
    """Where the rivets' holes really are (the task's drawn target offsets)."""
    from csa_cli.core.variability import world_of

    return np.array([t.true for t in world_of(task.variability).targets.values()])


# -- manual ------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", TASKS)
def test_manual_expert_each_task(models, tmp_path, name):
    s = run(models, name, tmp_path / "m", condition="manual", operator="expert", formats=("mcap",))
    assert SUMMARY_KEYS <= s.keys()
    assert json.loads((tmp_path / "m" / "summary.json").read_text())["ticks"] == s["ticks"]
    assert s["status"] == "completed" and s["condition"] == "manual" and s["task"] == name
    assert s["quality"] is None and s["passed"] is None
    assert "not measured in simulation" in s["quality_note"]
    # the hand's time is its motor model's over the intended path, faster than the robot
    model = load_model(models[name])
    surf = model_surface(model)
    ref = nominal_reference(model, surf)
    ex = ManualExpert(model.task, surf, ref, ExpertConfig(), BaselineExpertConfig(), 1e-3)
    script = sum(st[1] if st[0] == "wait" else (st[2] - st[1]) / st[3] for st in ex.steps
                 if st[0] in ("wait", "move"))  # fmt: skip
    assert s["total_time_s"] == pytest.approx(script, abs=0.02)
    assert s["total_time_s"] < 0.6 * ref.duration
    assert 0.7 * s["total_time_s"] < s["input_time_s"] < s["total_time_s"]  # with pauses
    run_log = read_run(tmp_path / "m")
    tk = run_log.ticks
    assert run_log.n_ticks == s["ticks"]
    assert np.all(tk["input"] == 0.0) and np.all(np.isfinite(tk["hand_position"]))
    assert_allclose(tk["tool_position"], tk["hand_position"], 0.0)
    tr = read_trace(tmp_path / "m" / "input.csv")
    assert tr.axes is None and np.array_equal(tr.positions, tk["hand_position"])
    # the report's measure, from the log, is the summary's
    t_in, _ = input_time(tk, run_log.config, "manual", MeasureOptions())
    assert t_in == s["input_time_s"]
    if name == "rivets":  # the hand goes to the true holes, not the registered ones
        for hole in _true_holes(load_model(models[name]).task):
            d = np.hypot(*(tk["hand_position"][:, :2] - hole[:2]).T)
            assert d.min() < 5e-4


def test_manual_same_inputs_identical_and_replay_reproduces(models, tmp_path):
    kw = dict(condition="manual", formats=("mcap",))
    a = run(models, "polishing", tmp_path / "a", operator="expert", **kw)
    b = run(models, "polishing", tmp_path / "b", operator="expert", **kw)
    c = run(models, "polishing", tmp_path / "c", trace=str(tmp_path / "a" / "input.csv"), **kw)
    d = run(models, "polishing", tmp_path / "d", trace=str(tmp_path / "a" / "log.mcap"), **kw)
    assert data_rows(tmp_path / "a" / "input.csv") == data_rows(tmp_path / "b" / "input.csv")
    for s in (b, c, d):
        assert s["total_time_s"] == a["total_time_s"] and s["input_time_s"] == a["input_time_s"]
    assert c["input_sha256"] == d["input_sha256"] == a["input_sha256"]
    assert c["source"]["kind"] == d["source"]["kind"] == "trace"
    ta = read_run(tmp_path / "a").ticks
    for other in "bcd":  # d: reproduced from the log alone
        assert_ticks_equal(ta, read_run(tmp_path / other).ticks)


# -- divisible ---------------------------------------------------------------------------------


class RunsMadeOnUse(dict):
    """task name -> (run directory, summary), each run made when first asked for: a
    module fixture of these costs a test worker only the runs of its own tests (pytest's
    workers split a module's tests between them, and each makes its module fixtures)."""

    def __init__(self, make):
        super().__init__()
        self.make = make

    def __missing__(self, name):
        self[name] = self.make(name)
        return self[name]


@pytest.fixture(scope="module")
def divisible_runs(models, tmp_path_factory):
    d = tmp_path_factory.mktemp("div")
    return RunsMadeOnUse(lambda name: (d / name, run(
        models, name, d / name, condition="divisible", operator="expert", formats=("mcap",),
        until=UNTIL[name])))  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("name", TASKS)
def test_divisible_expert_each_task(divisible_runs, name):
    out, s = divisible_runs[name]
    assert SUMMARY_KEYS <= s.keys()
    assert s["status"] == "cut" and s["condition"] == "divisible" and s["task"] == name
    assert s["total_time_s"] == pytest.approx(UNTIL[name])
    # the operator's device moves through much of the task (the corrective expert gives
    # input only at the injected errors); rivets: the slow inserts and the waits at the
    # holder and the hole are below v_alpha at the device (1/4 of the robot's speed)
    assert s["input_time_s"] > (0.35 if name == "rivets" else 0.5) * s["total_time_s"]
    tr = read_trace(out / "input.csv")
    assert tr.axes is None and np.all(np.abs(tr.positions) <= DivisibleConfig().device_range_m)
    run_log = read_run(out)
    tk = run_log.ticks
    assert np.array_equal(tk["hand_position"], tr.positions)
    assert run_log.config["divisible"]["scaling"] == 4.0
    t_in, _ = input_time(tk, run_log.config, "divisible", MeasureOptions())
    assert t_in == s["input_time_s"]
    q = s["quality"]
    if name == "rivets":  # the first hole has the 3 mm registration error: the expert aims
        assert q["rivets"][0]["inserted"]  # at the true hole
        assert [e.detail["event"] for e in run_log.events] == ["gripper_close", "gripper_open"]
    else:  # in contact, the commanded penetration sets the force the robot holds
        on = (tk["mode"] == 1) & (tk["force_setpoint"] > 1.0)
        assert on.sum() > 1000
        err = tk["force_measured"][on] - tk["force_setpoint"][on]
        assert np.median(np.abs(err)) < 1.0
        rm = matrix_from_quat(tk["tool_orientation"][on][-1])
        assert rm[2, 2] < -0.8  # tool z into the surface (roughly down on these parts)


@pytest.fixture(scope="module")
def divisible_full_runs(models, tmp_path_factory):
    d = tmp_path_factory.mktemp("divfull")
    return RunsMadeOnUse(lambda name: (d / name, run(
        models, name, d / name, condition="divisible", operator="expert",
        formats=("mcap",))))  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("name", TASKS)
def test_divisible_expert_completes_and_passes_each_task_within_the_limits(
    models, divisible_full_runs, name
):
    """The whole task under the paper's baseline: the expert's clutched, 4:1-scaled
    position input gets it done, and the robot's limits, the force caps and contact
    hold every tick (the corrective runs' checks; the tool may leave the surface only
    where the operator lifts it)."""
    from test_run import check_invariants

    out, s = divisible_full_runs[name]
    assert s["status"] == "completed" and s["passed"], s["quality"]
    check_invariants(out, models[name], s, operator_lifts=True)


@pytest.mark.slow
def test_divisible_same_inputs_identical_and_replay_reproduces(models, divisible_runs, tmp_path):
    a_dir, a = divisible_runs["polishing"]
    kw = dict(condition="divisible", formats=("mcap",))
    b = run(models, "polishing", tmp_path / "b", operator="expert", until=UNTIL["polishing"], **kw)
    c = run(models, "polishing", tmp_path / "c", trace=str(a_dir / "input.csv"), **kw)
    d = run(models, "polishing", tmp_path / "d", trace=str(a_dir / "log.mcap"), **kw)
    assert data_rows(a_dir / "input.csv") == data_rows(tmp_path / "b" / "input.csv")
    # with the run's own --until the replay is cut where the run was (its trace, the
    # run's input, ends there too: without --until a replay completes with the trace)
    e = run(models, "polishing", tmp_path / "e", trace=str(a_dir / "log.mcap"),
            until=UNTIL["polishing"], **kw)  # fmt: skip
    assert a["status"] == e["status"] == "cut" and e["ticks"] == a["ticks"]
    for s in (c, d):
        assert s["status"] == "completed" and s["ticks"] == a["ticks"]
    for s in (b, c, d, e):  # (the same scores; general.completed says how each ended)
        q = {**s["quality"], "general": {**s["quality"]["general"], "completed": False}}
        assert q == a["quality"] and s["input_time_s"] == a["input_time_s"]
    assert c["input_sha256"] == d["input_sha256"] == a["input_sha256"]
    ta = read_run(a_dir).ticks
    for other in "bcd":  # d: reproduced from the log alone
        assert_ticks_equal(ta, read_run(tmp_path / other).ticks)


# -- bad input, CLI ------------------------------------------------------------------------------


@pytest.mark.parametrize("condition", ["divisible", "manual"])
def test_trace_without_positions_is_refused(models, tmp_path, capsys, condition):
    bad = tmp_path / "axes.csv"
    bad.write_text(AXES_ONLY)
    with pytest.raises(CsaError, match="px, py, pz") as exc:
        run(models, "rivets", tmp_path / "r", condition=condition, trace=str(bad))
    assert str(bad) in str(exc.value)
    assert not (tmp_path / "r" / "summary.json").exists()
    code = main(["run", str(models["rivets"]), "-o", str(tmp_path / "r2"),
                 "--condition", condition, "--trace", str(bad)])  # fmt: skip
    assert code == 2 and str(bad) in capsys.readouterr().err


def test_cli_manual_json(models, tmp_path, capsys):
    code = main(["run", str(models["polishing"]), "-o", str(tmp_path / "cli"), "--condition",
                 "manual", "--operator", "expert", "--no-logs", "--json"])  # fmt: skip
    assert code == 0
    s = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert s["condition"] == "manual" and s["quality"] is None and s["input_time_s"] > 0
    assert not (tmp_path / "cli" / "log.mcap").exists()
