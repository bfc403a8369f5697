"""csa learn: task files -> forward/backward DMP models, to the issue's tolerances."""

from __future__ import annotations

import datetime
import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
import yaml
from click.testing import CliRunner
from conftest import ROOT

from csa_cli.cli import cli, main
from csa_cli.core import dmp as D
from csa_cli.core.frames import quat_nlerp
from csa_cli.core.minjerk import minjerk_fraction
from csa_cli.errors import FormatError
from csa_cli.files.model_file import content_sha256, load_model
from csa_cli.files.task_file import load_task
from csa_cli.learn import learn_segments, learn_task, reference

TASKS = ["rivets", "polishing", "layup"]
TOL = {"free": np.array([5e-4, 5e-4, 5e-4]), "surface": np.array([1e-3, 1e-3, 0.1])}


@pytest.fixture(scope="module")
def learned():
    out = {}
    for name in TASKS:
        task = load_task(ROOT / "tasks" / f"{name}.yaml")
        out[name] = (task, *learn_segments(task))
    return out


@pytest.mark.parametrize("name", TASKS)
def test_rollouts_reproduce_references_both_ways(learned, name):
    task, segments, refs = learned[name]
    dt = 1.0 / task.control_rate
    for seg, entry, ref in zip(task.segments, segments, refs, strict=True):
        tol = TOL[seg.mode]
        fwd = D.DMP.from_dict(entry["forward"])
        bwd = D.DMP.from_dict(entry["backward"])
        _, xf, _ = D.rollout(fwd, dt)
        _, xb, _ = D.rollout(bwd, dt)
        assert xf.shape == ref.y.shape
        err_f = np.abs(xf - ref.y).max(axis=0)
        err_b = np.abs(xb - ref.y[::-1]).max(axis=0)
        assert np.all(err_f <= tol), f"{name}/{seg.name} forward {err_f}"
        assert np.all(err_b <= tol), f"{name}/{seg.name} backward {err_b}"
        # converges to the goal (and the backward DMP to the start)
        assert np.all(np.abs(xf[-1] - seg.values[-1]) <= tol)
        assert np.all(np.abs(xb[-1] - seg.values[0]) <= tol)


def test_free_orientation_is_unit_norm_and_hits_waypoints(learned):
    task, segments, _ = learned["polishing"]
    entry = segments[0]
    t_way = np.array(entry["orientation"]["t"])
    q_way = np.array(entry["orientation"]["q"])
    t = np.linspace(0, t_way[-1], 500)
    idx, frac = minjerk_fraction(t_way, t)
    q = np.array(
        [quat_nlerp(q_way[i], q_way[i + 1], [f])[0] for i, f in zip(idx, frac, strict=True)]
    )
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(q[-1], q_way[-1], atol=1e-12)


@pytest.mark.parametrize("name", TASKS)
def test_learning_is_deterministic_byte_for_byte(tmp_path, name):
    a, b = tmp_path / "a.model", tmp_path / "b.model"
    learn_task(ROOT / "tasks" / f"{name}.yaml", a)
    D._DESIGNS.clear()  # the cached designs must not change a bit either
    learn_task(ROOT / "tasks" / f"{name}.yaml", b)
    assert a.read_bytes() == b.read_bytes()


def test_model_holds_task_content_hashes_and_round_trips(tmp_path):
    out = tmp_path / "p.model"
    learn_task(ROOT / "tasks/polishing.yaml", out)
    model = load_model(out)
    doc = json.loads(out.read_text())
    assert doc["format"] == "csa.model/2"
    assert doc["task"] == yaml.safe_load((ROOT / "tasks/polishing.yaml").read_text())
    assert len(doc["task_sha256"]) == 64 and len(doc["surface"]["sha256"]) == 64
    assert model.surface_path == (ROOT / "surfaces/cowling.surface.yaml").resolve()
    assert [s.name for s in model.segments] == [s.name for s in model.task.segments]
    seg = model.segments[1]
    assert seg.mode == "surface" and seg.forward.to_dict() == doc["segments"][1]["forward"]


def test_model_refuses_a_surface_changed_after_learning(tmp_path, capsys):
    work = tmp_path / "w"
    shutil.copytree(ROOT / "tasks", work / "tasks")
    shutil.copytree(ROOT / "surfaces", work / "surfaces")
    out = work / "p.model"
    learn_task(work / "tasks/polishing.yaml", out)
    surf = work / "surfaces/cowling.surface.yaml"
    surf.write_text(surf.read_text().replace("name: cowling", "name: cowling2"))
    with pytest.raises(FormatError, match="changed after learning") as exc:
        load_model(out)
    assert exc.value.field == "surface.sha256"
    surf.unlink()
    with pytest.raises(FormatError, match="surface file is missing"):
        load_model(out)


def _edit(doc, path: str, value):
    """Set ``doc[a][b]...`` for a path like ``segments.0.orientation.q``."""
    *head, last = path.split(".")
    node = doc
    for key in head:
        node = node[int(key)] if isinstance(node, list) else node[key]
    node[int(last) if isinstance(node, list) else last] = value


@pytest.mark.parametrize(
    "path, value, field, needle",
    [
        ("segments.0.orientation.q", [[0, 0, 0, 0], [0, 0, 0, 0]],
         "segments[0].orientation.q", "expected unit quaternions, row 0 has norm 0"),
        ("segments.0.orientation.t", [0.0, 0.0], "segments[0].orientation.t",
         "expected strictly increasing times"),
        ("surface", None, "surface", "the task has surface segments: a surface is required"),
        ("control_rate", "fast", "control_rate", "expected a number"),
        ("control_rate", -1000, "control_rate", "expected a value > 0"),
        ("control_rate", 500, "control_rate", "the embedded task's is 1000 Hz"),
        ("segments.1.index", 7, "segments[1].index", "expected 1 (the segment's place)"),
        ("segments.1.duration", -2, "segments[1].duration", "expected a value >= 0.002"),
        ("segments.1.duration", 1e308, "segments[1].duration", "expected a value <= 3600"),
        ("segments.1.forward.alpha", 1e300, "segments[1].forward.alpha",
         "expected magnitudes up to 1000, got 1e+300"),
        ("segments.1.backward.duration", 1e-300, "segments[1].backward.duration",
         "expected a duration from 0.002 to 3600 s"),
        ("segments.1.forward.x0", [1e308, 0.0, 0.0], "segments[1].forward.x0",
         "expected magnitudes up to 1000"),
        ("segments.0.orientation.t", [0.0], "segments[0].orientation.t",
         "expected 2 orientation waypoints or more, got 1"),
        ("segments.0.orientation.q", [["1", "0", "0", "0"]], "segments[0].orientation.q",
         "expected numbers, got a string ('1') at index [0, 0]"),
        ("surface.path", "a\u0000b", "surface.path", "expected a file path"),
        ("segments.1.forward.alpha", "25", "segments[1].forward.alpha", "expected a number"),
        ("segments.1.forward.x0", [True, False, True], "segments[1].forward.x0",
         "expected numbers, got a boolean"),
        ("segments.1.variables", 5, "segments[1].variables", "expected a list"),
        ("segments.1.variables", ["x", "y", "z"], "segments[1].variables",
         "expected the embedded task's"),
        ("segments.1.duration", 50.0, "segments[1].duration", "but the DMPs last"),
        ("segments.1.duration", "2", "segments[1].duration", "expected a number"),
        ("task_sha256", "abc", "task_sha256", "expected a sha256"),
    ],
)  # fmt: skip
def test_a_model_edited_by_hand_is_refused_naming_the_field(tmp_path, path, value, field, needle):
    """Fields a run would trip over later (a zero quaternion divided by its norm, a
    missing surface) or that were never read (control_rate, index, duration) are
    checked when the model is loaded."""
    out = tmp_path / "p.model"
    learn_task(ROOT / "tasks/polishing.yaml", out)
    doc = json.loads(out.read_text())
    n_orient = len(doc["segments"][0]["orientation"]["t"])
    if path.startswith("segments.0.orientation.q"):
        value = [value[0]] * n_orient
    if path.startswith("segments.0.orientation.t") and len(value) > 1:
        value = [0.0] * n_orient
    if path == "segments.0.orientation.t":  # (q follows t's length)
        _edit(doc, "segments.0.orientation.q", doc["segments"][0]["orientation"]["q"][: len(value)])
    _edit(doc, path, value)
    doc["content_sha256"] = content_sha256(doc)  # (edited by a tool that knows the hash)
    out.write_text(json.dumps(doc))
    with pytest.raises(FormatError) as exc:
        load_model(out)
    assert exc.value.field == field and needle in str(exc.value), str(exc.value)


def test_cli_learn_with_plot(tmp_path):
    out, png = tmp_path / "r.model", tmp_path / "r.png"
    res = CliRunner().invoke(
        cli,
        [
            "learn",
            "--allow-outside",
            str(ROOT / "tasks/rivets.yaml"),
            "-o",
            str(out),
            "--plot",
            str(png),
        ],
    )
    assert res.exit_code == 0, res.output
    assert "18 segments" in res.output
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    load_model(out)


def test_cli_learn_real_subprocess_json(tmp_path):
    out = tmp_path / "l.model"
    proc = subprocess.run(
        [sys.executable, "-m", "csa_cli.cli", "learn", "--allow-outside",
         str(ROOT / "tasks/layup.yaml"), "-o", str(out), "--json"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["segments"] == 30 and summary["source"] == "waypoints"
    assert out.is_file()


# -- learning from demonstrations ------------------------------------------------------


def write_demo(path, task, rng, warp=1.0, noise=0.0):
    rows = ["# format: csa.demo/1", "t,segment,x,y,z,qx,qy,qz,qw,u,v,force"]
    t0 = 0.0
    for seg in task.segments:
        ref = reference(seg, 1000.0 / warp)
        t = (ref.t * warp).tolist()
        y = (ref.y + noise * rng.standard_normal(ref.y.shape)).tolist()
        for k in range(len(t)):
            tt = t0 + t[k]
            if seg.mode == "free":
                q = seg.orientations[0]
                rows.append(f"{tt!r},{seg.name},{y[k][0]!r},{y[k][1]!r},{y[k][2]!r},"
                            f"{q[0]},{q[1]},{q[2]},{q[3]},,,")  # fmt: skip
            else:
                u, v, f = min(max(y[k][0], 0), 1), min(max(y[k][1], 0), 1), max(y[k][2], 0)
                rows.append(f"{tt!r},{seg.name},,,,,,,,{u!r},{v!r},{f!r}")
        t0 += t[-1] + 1e-3
    path.write_text("\n".join(rows) + "\n")


def test_learn_from_several_demonstrations(tmp_path):
    task = load_task(ROOT / "tasks/polishing.yaml")
    rng = np.random.default_rng(0)
    demos = []
    for k, warp in enumerate((0.9, 1.0, 1.1)):
        p = tmp_path / f"d{k}.csv"
        write_demo(p, task, rng, warp=warp, noise=1e-7)
        demos.append(str(p))
    out = tmp_path / "demo.model"
    summary = learn_task(ROOT / "tasks/polishing.yaml", out, tuple(demos))
    assert summary["source"] == "demonstrations"
    model = load_model(out)
    doc = json.loads(out.read_text())
    for seg, entry in zip(model.segments, doc["segments"], strict=True):
        ref = reference(seg.spec, 1000.0)
        assert seg.duration == pytest.approx(seg.spec.duration, rel=1e-3)
        _, x, _ = D.rollout(seg.forward, 1e-3)
        n = min(len(x), len(ref.y))
        err = np.abs(x[:n] - ref.y[:n]).max(axis=0)
        assert np.all(err <= 2 * TOL[seg.mode]), (seg.name, err)
        std = np.array(entry["demo_std"])
        assert std.shape[1] == 3 and np.all(std >= 0)


@pytest.mark.parametrize(
    "text, field",
    [
        ("# csa.demo/1\nt,segment\n", "line 1"),
        ("# format: csa.demo/1\nt,segment,x,y,z\n0,nope,0,0,0\n", "line 3, column segment"),
        ("# format: csa.demo/1\nt,segment,x,y,z\n0,approach,0,0,nan\n", "line 3, column z"),
        ("# format: csa.demo/1\nt,segment,x,y,z,colour\n", "line 2"),
        ("# format: csa.demo/1\nt,segment,x,y,z,x\n", "line 2: column(s) given twice: x"),
        (
            "# format: csa.demo/1\nt,segment,x,y,z\n0,approach,0.4,0,0.35\n0.0001,approach,0.4,0,"
            "0.34\n0.0002,approach,0.4,0,0.33\n",
            "segment 'approach' lasts 0.0002 s: expected 0.002",
        ),
        (
            "# format: csa.demo/1\nt,segment,x,y,z\n0,approach,40,0,0.35\n",
            "line 3, column x: expected a position within 10 m",
        ),
        (
            "# format: csa.demo/1\nt,segment,x,y,z,u\n0,approach,0.4,0,0.35,abc\n",
            "line 3, column u: not a number: 'abc'",
        ),
        (
            "# format: csa.demo/1\nt,segment,x,y,z\n0,approach,0.4,0,0.35\n1,approach,0.4,0,0.3\n",
            "segment 'approach' has 2 samples, expected >= 3",
        ),
    ],
)
def test_bad_demonstrations(tmp_path, capsys, text, field):
    p = tmp_path / "bad.csv"
    p.write_text(text)
    out = tmp_path / "o.model"
    code = main(
        [
            "learn",
            "--allow-outside",
            str(ROOT / "tasks/polishing.yaml"),
            "--demo",
            str(p),
            "-o",
            str(out),
        ]
    )
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"error: {p}: {field}"), err
    assert not out.exists()


# -- bad task files ---------------------------------------------------------------------


def v1_doc(name: str) -> dict:
    """The bundled study task ``name`` as its csa.task/1 document (with its scenario),
    from scripts/make_tasks.py (the bundled files are its csa.task/2 migrations)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_tasks", ROOT / "scripts/make_tasks.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return getattr(mod, name)()


def mutate(tmp_path, change, name="polishing"):
    doc = v1_doc(name)
    change(doc)
    p = tmp_path / "tasks" / "t.yaml"
    p.parent.mkdir(exist_ok=True)
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def wps(doc, i):
    return doc["segments"][i]["waypoints"]


BAD_TASKS = [
    (lambda d: d.pop("segments"), "segments", "missing required field"),
    (lambda d: d.update(speed=3), "speed", "unknown field"),
    (lambda d: d.update(format="csa.task/3"), "format", "unsupported version"),
    (lambda d: wps(d, 1)[2].update(t=0.1), "segments[1].waypoints[2].t", "times must increase"),
    (lambda d: wps(d, 1)[0].update(t=0.5), "segments[1].waypoints[0].t", "must be at t: 0"),
    (
        lambda d: d["segments"][2].update(waypoints=wps(d, 2)[:1]),
        "segments[2].waypoints",
        "at least 2 entries",
    ),
    (lambda d: wps(d, 1)[3].update(uv=[0.5, 1.2]), "segments[1].waypoints[3].uv[1]", "[0, 1]"),
    (
        lambda d: wps(d, 0)[1].update(position=[0.1, float("nan"), 0.2]),
        "segments[0].waypoints[1].position[1]",
        "expected a finite number, got nan",
    ),
    (
        lambda d: wps(d, 0)[1].update(orientation=[0, 0, 0, 0]),
        "segments[0].waypoints[1].orientation",
        "zero norm",
    ),
    (lambda d: wps(d, 1)[1].update(force=-2.0), "segments[1].waypoints[1].force", ">= 0"),
    (lambda d: d.update(surface="../surfaces/nope.surface.yaml"), "surface", "not found"),
    (
        lambda d: d["segments"][1]["corrections"]["scale"].update(x=0.01),
        "segments[1].corrections.scale.x",
        "not a correction variable of a surface segment",
    ),
    (
        lambda d: d["segments"][0]["corrections"]["scale"].update(force=1.0),
        "segments[0].corrections.scale.force",
        "not a correction variable of a free segment",
    ),
    (lambda d: d["segments"][1].update(mode="air"), "segments[1].mode", "expected one of"),
    (
        lambda d: wps(d, 1)[1].pop("force"),
        "segments[1].waypoints[1].force",
        "missing required field",
    ),
    (
        lambda d: wps(d, 4)[0].update(position=[0.3, 0.1, 0.2]),
        "segments[4].waypoints[0].position",
        None,
    ),
    (
        lambda d: d["segments"][1].update(events={"start": ["explode"]}),
        "segments[1].events.start[0]",
        "expected one of",
    ),
    (lambda d: wps(d, 1)[2].update(force=99.0), "segments[1].waypoints", "force_cap"),
    # what numpy or YAML would turn into something else, and JSON could not hold
    (
        lambda d: wps(d, 0)[1].update(position=["0.4", 0.0, 0.3]),
        "segments[0].waypoints[1].position",
        "expected numbers, got a string ('0.4') at index [0]",
    ),
    (
        lambda d: wps(d, 1)[1].update(uv=[True, 0.5]),
        "segments[1].waypoints[1].uv",
        "expected numbers, got a boolean (True) at index [0]",
    ),
    (
        lambda d: d.update(description=datetime.date(2021, 1, 1)),
        "description",
        "expected text, a number, a list or a mapping, got date",
    ),
    (lambda d: d.update(scenario={"x": float("nan")}), "scenario.x", "expected a finite number"),
    (lambda d: d.update(surface="a\0b"), "surface", "expected a file path"),
    (lambda d: d.update(control_rate=10**400), "control_rate", "a number within 64-bit range"),
    # the study task's scenario, as its scorer and simulated operators read it
    (
        lambda d: d["scenario"].update(marked_region="x"),
        "scenario.marked_region",
        "expected a mapping",
    ),
    (
        lambda d: d["scenario"].update(marked_region={}),
        "scenario.marked_region.center_uv",
        "missing required field",
    ),
    (lambda d: d["scenario"].update(pad_radius=-1), "scenario.pad_radius", "expected a value >"),
    (lambda d: d["scenario"].update(pad_radius="x"), "scenario.pad_radius", "expected a number"),
    (lambda d: d["scenario"].update(colour=1), "scenario.colour", "unknown field"),
    (
        lambda d: d["scenario"]["marked_region"].update(center_uv=[0.5, 1.5]),
        "scenario.marked_region.center_uv",
        "expected surface coordinates in [0, 1]",
    ),
    # at least three control ticks, at most an hour
    (
        lambda d: [w.update(t=k * 1e-4) for k, w in enumerate(wps(d, 0))],
        "segments[0].waypoints[",
        "expected at least 2 control periods (0.002 s at 1000 Hz)",
    ),
    (
        lambda d: [w.update(t=k * 4000.0) for k, w in enumerate(wps(d, 0))],
        "segments[0].waypoints[",
        "expected at most 3600 s",
    ),
]


@pytest.mark.parametrize("change, field, text", BAD_TASKS)
def test_bad_task_files_exit_2_naming_the_field(tmp_path, capsys, change, field, text):
    shutil.copytree(ROOT / "surfaces", tmp_path / "surfaces")
    p = mutate(tmp_path, change)
    out = tmp_path / "o.model"
    code = main(["learn", "--allow-outside", str(p), "-o", str(out)])
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    assert lines[0].startswith(f"error: {p}: {field}"), lines[0]
    if text:
        assert text in lines[0], lines[0]
    assert "Traceback" not in err and not out.exists()


@pytest.mark.parametrize(
    "edit, needle",
    [
        # YAML keeps the last of two equal keys silently: the task would learn at 10 Hz
        (lambda t: t.replace("name: polishing", "name: polishing\ncontrol_rate: 1000\n"
                             "control_rate: 10", 1),
         "not valid YAML at line 4, column 1: the key 'control_rate' is given twice"),
        # a "billion laughs": nine aliases nested nine deep stand for 9^9 values
        (lambda t: t.replace("\nscenario:\n", "\nscenario:\n  b0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1]\n"
                             + "".join(f"  b{k}: &a{k} [{', '.join([f'*a{k - 1}'] * 9)}]\n"
                                       for k in range(1, 9)), 1),
         "more than 1,000,000 values once its aliases (*name) are expanded"),
    ],
    ids=["duplicate-key", "alias-bomb"],
)  # fmt: skip
def test_yaml_that_would_read_as_something_else_is_refused(tmp_path, capsys, edit, needle):
    shutil.copytree(ROOT / "surfaces", tmp_path / "surfaces")
    (tmp_path / "tasks").mkdir()
    p = tmp_path / "tasks" / "t.yaml"
    p.write_text(edit(yaml.safe_dump(v1_doc("polishing"), sort_keys=False)))
    out = tmp_path / "o.model"
    code = main(["learn", "--allow-outside", str(p), "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err == f"error: {p}: {needle}\n", err
    assert not out.exists()


def test_yaml_merge_keys_may_still_be_overridden(tmp_path):
    from csa_cli.files.fields import load_yaml

    p = tmp_path / "m.yaml"
    p.write_text("base: &b {x: 1, y: 2}\nother:\n  <<: *b\n  y: 3\n")
    assert load_yaml(p) == {"base": {"x": 1, "y": 2}, "other": {"x": 1, "y": 3}}


@pytest.mark.parametrize(
    "name, key, value, field, needle",
    [
        ("rivets", "insert_tolerance", "loose", "scenario.insert_tolerance", "expected a number"),
        ("rivets", "holes", [[1, 2]], "scenario.holes", "expected shape (n, 3), got (1, 2)"),
        ("rivets", "holes", [], "scenario.holes", "expected"),
        ("rivets", "holder", [[0.4, 0.3, 0.2]], "scenario.holder", "expected shape (3, 3)"),
        ("rivets", "hole_errors", [[1]], "scenario.hole_errors", "expected shape (3, 3)"),
        ("layup", "layup_area_uv", [[0, 0]], "scenario.layup_area_uv", "expected shape (2, 2)"),
        ("layup", "layup_area_uv", [[0.9, 0.1], [0.1, 0.9]], "scenario.layup_area_uv",
         "u0 < u1 and v0 < v1"),
        ("layup", "misaligned_segment", "roll_99", "scenario.misaligned_segment",
         "expected one of"),
    ],
)  # fmt: skip
def test_a_study_scenario_of_the_wrong_kind_is_refused(tmp_path, capsys, name, key, value,
                                                       field, needle):  # fmt: skip
    """What the scorer, the operators or the cell would trip over mid-run (a string
    tolerance, two coordinates a hole) is refused when the task is read."""
    shutil.copytree(ROOT / "surfaces", tmp_path / "surfaces")
    p = mutate(tmp_path, lambda d: d["scenario"].update({key: value}), name)
    code = main(["learn", "--allow-outside", str(p), "-o", str(tmp_path / "o.model")])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"error: {p}: {field}: ") and needle in err, err
