"""Corrections learned from demonstrations: the maths (core.learned), the files, the
executor's mapping, `csa learn` on bad demonstrations and `csa demos from-runs`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml
from conftest import ROOT

from csa_cli.cli import main
from csa_cli.core import learned as L
from csa_cli.core.executor import Executor, ExecutorConfig, plans_from_model
from csa_cli.errors import FormatError
from csa_cli.files.demo_file import demo_text
from csa_cli.files.model_file import load_model, save_model
from csa_cli.files.task_file import load_task
from csa_cli.learn import learn_task, model_surface, reference

SCALE = np.array([0.02, 0.02, 0.02])


def synthetic_runs(direction, n=8, sd=0.004, seed=0, k=201):
    """n demonstrations of a straight 1 s segment varying along ``direction`` (m) with a
    bump in phase (largest mid-segment)."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, 1.0, k)
    base = np.stack([0.4 + 0.1 * t, 0.0 * t, 0.3 + 0.0 * t], axis=1)
    d = np.asarray(direction, dtype=float) / np.linalg.norm(direction)
    bump = np.sin(np.pi * t)[:, None]
    return [(t * (1 + 0.1 * i), base + sd * rng.normal() * bump * d) for i in range(n)]


def test_recovers_a_known_direction():
    d = np.array([1.0, 2.0, 0.0]) / math.sqrt(5.0)
    lc = L.learn_corrections(synthetic_runs(d), (0, 1, 2), ("x", "y", "z"), SCALE, 2.0, 0.1, 0.05)
    mid = len(lc.phase) // 2
    e0 = lc.directions[mid][:, 0]
    assert abs(abs(e0 @ d) - 1.0) < 1e-9
    assert lc.sd[mid, 0] > 0.05 and lc.sd[mid, 1] < 1e-9  # one direction varies
    assert lc.scales[mid, 0] > 0.1 and np.all(lc.scales[mid, 1:] == 0.1)  # the others: floor
    # the mapping: full scale along d capped at 1, floor across
    m = L.mapping_table(lc, SCALE)[mid]
    assert np.allclose(m @ d / SCALE[0], lc.scales[mid, 0] * d)
    across = np.array([-2.0, 1.0, 0.0]) / math.sqrt(5.0)
    assert np.allclose(m @ across / SCALE[0], 0.1 * across)


def test_bound_by_construction_for_any_input():
    rng = np.random.default_rng(3)
    runs = synthetic_runs([1.0, 1.0, 1.0], sd=0.05)  # varies a lot: scales clip at 1
    lc = L.learn_corrections(runs, (0, 1, 2), ("x", "y", "z"), SCALE, 3.0, 0.1, 0.05)
    table = L.mapping_table(lc, SCALE)
    for _ in range(2000):
        c = rng.uniform(-3, 3, 3)
        t = L.learned_target(table, float(rng.uniform(-0.5, 1.5)), *c, SCALE)
        assert np.all(np.abs(t) <= SCALE)


def test_smooth_in_phase_and_no_sign_flips():
    # a principal direction turning through 90 degrees and two variances crossing
    n = 101
    p = np.linspace(0, 1, n)
    ang = 0.5 * math.pi * p
    e1 = np.stack([np.cos(ang), np.sin(ang), 0 * p], 1)
    e2 = np.stack([-np.sin(ang), np.cos(ang), 0 * p], 1)
    lam1, lam2 = 0.01 + 0.04 * p, 0.05 - 0.04 * p
    rng = np.random.default_rng(0)
    # eigh on each phase, columns scrambled in sign, as an eigen-solver may return them
    vec = np.stack([np.stack([e1[k], e2[k], [0, 0, 1]], 1) for k in range(n)])
    vec *= rng.choice([-1.0, 1.0], size=(n, 1, 3))
    sd = np.stack([np.sqrt(lam1), np.sqrt(lam2), 0 * p], 1)
    order = np.argsort(-sd, axis=1)
    vec = np.stack([vec[k][:, order[k]] for k in range(n)])
    sd = np.stack([sd[k][order[k]] for k in range(n)])
    e, s = L.align_bases(vec, sd)
    dots = np.einsum("pij,pij->pj", e[1:], e[:-1])
    assert np.all(dots > 0.99)  # each column continues the previous one
    assert np.allclose(s[:, 0], np.sqrt(lam2))  # the first column follows e2 through the crossing
    # the learned mapping of smoothed demonstrations changes little from phase to phase
    runs = synthetic_runs([1.0, 0.0, 1.0], sd=0.004)
    lc = L.learn_corrections(runs, (0, 1, 2), ("x", "y", "z"), SCALE, 2.0, 0.1, 0.05)
    table = L.mapping_table(lc, SCALE)
    step = np.abs(np.diff(table, axis=0)).max()
    assert step < 0.05 * SCALE[0]
    # and interpolation in phase is continuous between the samples
    a = L.learned_target(table, 0.5 - 1e-9, 1.0, 0.0, 0.0, SCALE)
    b = L.learned_target(table, 0.5 + 1e-9, 1.0, 0.0, 0.0, SCALE)
    assert np.allclose(a, b, atol=1e-9)


def test_no_variation_gives_the_floor():
    runs = synthetic_runs([1.0, 0.0, 0.0], sd=0.0)
    lc = L.learn_corrections(runs, (0, 2), ("x", "z"), SCALE, 2.0, 0.25, 0.05)
    assert not lc.varies
    assert np.all(lc.scales == 0.25)
    table = L.mapping_table(lc, SCALE)
    assert np.allclose(table[:, 1, 1], SCALE[1])  # y is not learned: its plain scale
    assert np.allclose(table[:, 0, 0], 0.25 * SCALE[0])


# -- the task, the model, the executor -------------------------------------------------


def learned_task(tmp_path, variables=("u", "v", "force"), free=("x", "y", "z")):
    """The bundled polishing task with learned corrections on every segment."""
    doc = yaml.safe_load((ROOT / "tasks" / "polishing.yaml").read_text())
    doc["surface"] = str(ROOT / "surfaces" / "cowling.surface.yaml")
    doc["workpiece"]["mesh"] = str(ROOT / "surfaces" / "cowling.stl")
    for s in doc["segments"]:
        v = list(variables) if s["mode"] == "surface" else list(free)
        s["corrections"]["learned"] = {"variables": v, "k_std": 2.0, "floor": 0.1}
    path = tmp_path / "task.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def write_demos(task, tmp_path, n=4, amplitude=0.01, seed=0):
    """Demonstrations along the task's reference, (u, v) and z displaced by a bump."""
    rng = np.random.default_rng(seed)
    paths = []
    for d in range(n):
        segs, t0 = [], 0.0
        for seg in task.segments:
            ref = reference(seg, 100.0)
            y = ref.y.copy()
            bump = amplitude * rng.normal() * np.sin(np.pi * ref.t / ref.t[-1])
            if seg.mode == "surface":
                y[:, 0] += bump
                y[:, 1] += bump
            else:
                y[:, 2] += 0.5 * bump
            q = np.tile(seg.orientations[0], (len(ref.t), 1)) if seg.mode == "free" else None
            segs.append((seg.name, seg.mode, ref.t + t0, y, q))
            t0 += ref.t[-1] + 0.01
        p = tmp_path / f"d{d}.demo.csv"
        p.write_text(demo_text(task.name, segs))
        paths.append(p)
    return paths


@pytest.fixture(scope="module")
def learned_model(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("learned")
    path = learned_task(tmp)
    demos = write_demos(load_task(path), tmp)
    learn_task(path, tmp / "m.model", demos=tuple(str(d) for d in demos), plot=tmp / "m.png")
    return tmp, load_model(tmp / "m.model")


def test_plot_shows_the_learned_corrections(learned_model):
    tmp, _ = learned_model
    data = (tmp / "m.png").read_bytes()
    assert data.startswith(b"\x89PNG") and len(data) > 10_000


def test_model_stores_and_validates_learned_corrections(learned_model, tmp_path):
    tmp, model = learned_model
    seg = model.segments[1]
    assert seg.learned is not None and seg.learned.variables == ("u", "v", "force")
    e = seg.learned.directions[50][:, 0]
    assert abs(abs(e @ np.array([1.0, 1.0, 0.0]) / math.sqrt(2)) - 1) < 1e-6
    doc = json.loads((tmp / "m.model").read_text())
    doc.pop("content_sha256")
    doc["segments"][1]["learned"]["directions"][3][0][0] += 0.5  # not orthonormal
    save_model(tmp_path / "bad.model", doc)
    with pytest.raises(FormatError, match=r"segments\[1\]\.learned\.directions"):
        load_model(tmp_path / "bad.model")


def test_executor_keeps_the_bound_and_compares_with_hand_set(learned_model):
    _, model = learned_model
    cfg = ExecutorConfig(dt=1e-3, input_rotation=model.task.input_rotation)
    plans = plans_from_model(model)
    ex = Executor(plans, model_surface(model), cfg)
    rng = np.random.default_rng(5)
    cmds = ex.run(rng.uniform(-1, 1, (6000, 3)), max_ticks=6000)
    for c in cmds:
        s = plans[c.segment].scale
        assert all(abs(c.correction[j]) <= s[j] for j in range(3))
    assert {c.segment for c in cmds} >= {0, 1}


def test_floor_one_is_the_hand_set_mapping(tmp_path):
    path = learned_task(tmp_path)
    doc = yaml.safe_load(path.read_text())
    for s in doc["segments"]:
        s["corrections"]["learned"]["floor"] = 1.0
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    task = load_task(path)
    demos = write_demos(task, tmp_path)
    learn_task(path, tmp_path / "l.model", demos=tuple(map(str, demos)))
    plain = json.loads((tmp_path / "l.model").read_text())
    for s in plain["segments"]:
        s.pop("learned")
    plain["task"] = json.loads(json.dumps(plain["task"]))
    for s in plain["task"]["segments"]:
        s["corrections"].pop("learned")
    plain.pop("content_sha256")
    save_model(tmp_path / "p.model", plain)
    cfg = ExecutorConfig(dt=1e-3, input_rotation=task.input_rotation)
    runs = []
    for name in ("l.model", "p.model"):
        m = load_model(tmp_path / name, check_files=False)
        ex = Executor(plans_from_model(m), model_surface(m), cfg)
        u = np.random.default_rng(2).uniform(-1, 1, (4000, 3))
        runs.append(ex.run(u, max_ticks=4000))
    for a, b in zip(*runs, strict=True):
        assert np.allclose(a.correction, b.correction, atol=1e-12)


def test_a_model_without_learned_corrections_has_none():
    path = ROOT / "tasks" / "polishing.yaml"
    task = load_task(path)
    assert all(s.corrections.learned is None for s in task.segments)
    # (bit for bit as before: tests/test_accel.py checks the executor's goldens)


# -- bad input ------------------------------------------------------------------------


def _learn(capsys, task, demos, out):
    code = main(["learn", "--allow-outside", str(task), "-o", str(out),
                 *[a for d in demos for a in ("--demo", str(d))]])  # fmt: skip
    return code, capsys.readouterr().err


def test_fewer_than_two_demonstrations(tmp_path, capsys):
    path = learned_task(tmp_path)
    demos = write_demos(load_task(path), tmp_path, n=1)
    out = tmp_path / "o.model"
    code, err = _learn(capsys, path, demos, out)
    assert code == 2 and not out.exists()
    assert err.startswith(f"error: {path}: segments[0].corrections.learned: ")
    assert "2 demonstrations" in err


@pytest.mark.parametrize(
    "edit, field",
    [
        (lambda t: t.replace("# task: polishing", "# task: rivets"), "line 2"),
        (lambda t: t.replace(",circle_2,", ",circle_3,", 1), "segment"),
        (lambda t: t.replace(",5.0\n", ",nan\n", 1), "column force"),
        (lambda t: t.replace(",,,,,,,,0.62,0.5,5.0", ",0.1,0.2,0.3,,,,,,,", 1), "column u"),
    ],
    ids=["another task", "another structure", "nan", "other variables"],
)
def test_bad_demonstrations_exit_2(tmp_path, capsys, edit, field):
    path = learned_task(tmp_path)
    demos = write_demos(load_task(path), tmp_path, n=2)
    text = demos[1].read_text()
    bad = edit(text)
    assert bad != text
    demos[1].write_text(bad)
    out = tmp_path / "o.model"
    code, err = _learn(capsys, path, demos, out)
    assert code == 2 and not out.exists(), err
    assert err.startswith(f"error: {demos[1]}: ") and field in err, err
    assert len(err.strip().splitlines()) == 1


def test_demonstrations_that_do_not_vary_warn_and_give_the_floor(tmp_path, capsys):
    path = learned_task(tmp_path)
    demos = write_demos(load_task(path), tmp_path, n=3, amplitude=0.0)
    out = tmp_path / "o.model"
    code, err = _learn(capsys, path, demos, out)
    assert code == 0
    assert "warning:" in err and "corrections.learned: the demonstrations do not vary" in err
    m = load_model(out, check_files=False)
    assert all(np.all(s.learned.scales == 0.1) for s in m.segments)


def test_bad_learned_choice_in_the_task(tmp_path, capsys):
    path = learned_task(tmp_path)
    doc = yaml.safe_load(path.read_text())
    doc["segments"][0]["corrections"]["scale"]["z"] = 0.0
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    code, err = _learn(capsys, path, [], tmp_path / "o.model")
    assert code == 2
    assert "segments[0].corrections.learned.variables[2]: 'z' needs a scale > 0" in err


# -- the bundled demonstrations, a run, and from-runs ---------------------------------


@pytest.mark.slow
def test_bundled_demos_learn_run_and_give_demos_again(tmp_path, capsys):
    from csa_cli.accel.tick import CompiledExecutor
    from csa_cli.run import RunOptions, run_task

    task = ROOT / "demos" / "learned" / "rivets_learned.yaml"
    demos = sorted((ROOT / "demos" / "learned" / "rivets").glob("*.demo.csv"))[:3]
    model_path = tmp_path / "r.model"
    learn_task(task, model_path, demos=tuple(map(str, demos)))
    model = load_model(model_path)
    assert sum(s.learned is not None for s in model.segments) == 6
    # interpreted and compiled: the same commands bit for bit
    cfg = ExecutorConfig(dt=1e-3, input_rotation=model.task.input_rotation)
    u = np.random.default_rng(1).uniform(-1, 1, (3000, 3))
    a = Executor(plans_from_model(model), model_surface(model), cfg).run(u, max_ticks=3000)
    b = CompiledExecutor(plans_from_model(model), model_surface(model), cfg).run(u, max_ticks=3000)
    assert all(x.correction == y.correction and np.array_equal(x.position, y.position)
               for x, y in zip(a, b, strict=True))  # fmt: skip
    s = run_task(model_path, tmp_path / "run", RunOptions(operator="expert", formats=("mcap",)))
    assert s["status"] == "completed"
    code = main(["demos", "from-runs", str(tmp_path / "run"), "-o", str(tmp_path / "d")])
    assert code == 0
    again = load_task(task)
    from csa_cli.files.demo_file import load_demo

    demo = load_demo(tmp_path / "d" / "run.demo.csv", again)
    assert list(demo) == [s.name for s in again.segments]


def test_from_runs_refuses_what_is_not_a_whole_run(tmp_path, capsys):
    from csa_cli.run import RunOptions, run_task

    code = main(["demos", "from-runs", str(tmp_path), "-o", str(tmp_path / "d")])
    assert code == 2
    assert capsys.readouterr().err.startswith(f"error: {tmp_path}: no log.mcap")
    model = tmp_path / "p.model"
    learn_task(ROOT / "tasks" / "polishing.yaml", model)
    opts = RunOptions(operator="expert", until=0.3, formats=("mcap",))
    run_task(model, tmp_path / "cut", opts)
    code = main(["demos", "from-runs", str(tmp_path / "cut"), "-o", str(tmp_path / "d")])
    err = capsys.readouterr().err
    assert code == 2 and "summary.status: the run did not complete" in err, err
    assert not (tmp_path / "d").exists()


@pytest.mark.slow
def test_compiled_and_interpreted_agree_on_a_learned_surface_task(tmp_path):
    from csa_cli.accel.tick import CompiledExecutor

    path = learned_task(tmp_path)
    doc = yaml.safe_load(path.read_text())
    for s in doc["segments"]:
        s["corrections"]["learned"]["floor"] = 0.8  # strong enough to reverse (gamma 1.9)
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    demos = write_demos(load_task(path), tmp_path, n=3)
    learn_task(path, tmp_path / "m.model", demos=tuple(map(str, demos)))
    model = load_model(tmp_path / "m.model")
    cfg = ExecutorConfig(dt=1e-3, input_rotation=model.task.input_rotation)
    # pushes against the motion (gamma 1.9 reverses) and along it, in turns
    u = np.repeat(np.random.default_rng(7).uniform(-1, 1, (30, 3)), 300, axis=0)
    runs = [
        cls(plans_from_model(model), model_surface(model), cfg).run(u, max_ticks=9000)
        for cls in (Executor, CompiledExecutor)
    ]
    assert any(c.direction < 0 for c in runs[0])  # the backward branch ran
    for a, b in zip(*runs, strict=True):
        assert a.correction == b.correction and a.commanded == b.commanded
        assert np.array_equal(a.position, b.position) and a.flags == b.flags
