"""csa.task/2: surface-relative free waypoints (resolve, learn, run), their bad input, and
csa learn's warnings about tool orientations that fight the surface."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
import yaml
from conftest import ROOT, assert_allclose, rotation

from csa_cli.cli import main
from csa_cli.core.frames import matrix_from_quat
from csa_cli.core.surface import Surface, point_frame, transformed
from csa_cli.errors import CsaError
from csa_cli.files.model_file import load_model
from csa_cli.files.surface_file import load_surface, save_surface
from csa_cli.files.task_file import load_task
from csa_cli.learn import CONTACT_TURN_WARN_DEG, TOOL_AXIS_WARN_DEG, learn_task

PLANE = Surface(
    (1, 1), [0, 0, 1, 1], [0, 0, 1, 1],
    [[[-0.15, -0.1, 0.0], [-0.15, 0.1, 0.0]], [[0.15, -0.1, 0.0], [0.15, 0.1, 0.0]]],
)  # fmt: skip
TILT_DEG = 30.0
POSE = [0.5, 0.0, 0.2]
DOWN = [1.0, 0.0, 0.0, 0.0]
ALONG = {"along_normal": True, "heading": [1.0, 0.0, 0.0]}


def tilted_task(tmp_path, approach_orientation, tilt=TILT_DEG):
    """A sanding task on a plane tilted ``tilt`` degrees about y: approach to uv (0.5, 0.5),
    4 mm off the surface, then a pass along u."""
    surf = transformed(PLANE, rotation([0.0, np.radians(tilt), 0.0]), np.zeros(3))
    save_surface(tmp_path / "tilted.surface.yaml", surf)
    last = {"t": 1.5, "on_surface": {"uv": [0.5, 0.5], "standoff": 0.004}}
    last["orientation"] = approach_orientation
    doc = {
        "format": "csa.task/2",
        "name": "sanding",
        "surface": "tilted.surface.yaml",
        "workpiece": {"position": POSE},
        "segments": [
            {"name": "approach", "mode": "free",
             "waypoints": [{"t": 0.0, "position": [0.4, 0.0, 0.45], "orientation": DOWN}, last]},
            {"name": "sand", "mode": "surface",
             "orientation": {"mode": "fixed", "heading": [1.0, 0.0, 0.0]},
             "waypoints": [{"t": 0.0, "uv": [0.5, 0.5], "force": 5.0},
                           {"t": 1.0, "uv": [0.7, 0.5], "force": 5.0}]},
        ],
    }  # fmt: skip
    p = tmp_path / "sanding.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def world(tmp_path):
    surf, _ = load_surface(tmp_path / "tilted.surface.yaml")
    return transformed(surf, np.eye(3), POSE)


def test_on_surface_resolves_to_the_point_plus_standoff_along_the_normal(tmp_path):
    task = load_task(tilted_task(tmp_path, ALONG))
    r, _, _, n = point_frame(world(tmp_path), 0.5, 0.5)
    assert_allclose(task.segments[0].values[1], r + 0.004 * n, 1e-15)
    tilt = np.radians(TILT_DEG)
    assert_allclose(n, [np.sin(tilt), 0.0, np.cos(tilt)], 1e-12)
    m = matrix_from_quat(task.segments[0].orientations[1])
    assert_allclose(m[:, 2], -n, 1e-12)  # tool z into the surface
    x = np.array([1.0, 0.0, 0.0]) - np.sin(tilt) * n  # heading in the tangent plane
    assert_allclose(m[:, 0], x / np.linalg.norm(x), 1e-12)
    # the task's document holds the resolved values (what the model embeds)
    wp = task.doc["segments"][0]["waypoints"][1]
    assert "on_surface" not in wp and wp["position"] == task.segments[0].values[1].tolist()
    assert wp["orientation"] == task.segments[0].orientations[1].tolist()


def test_along_normal_without_on_surface_uses_the_closest_surface_point(tmp_path):
    p = tilted_task(tmp_path, ALONG)
    doc = yaml.safe_load(p.read_text())
    resolved = load_task(p).segments[0]
    wp = doc["segments"][0]["waypoints"][1]
    wp["position"] = resolved.values[1].tolist()
    del wp["on_surface"]
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    again = load_task(p).segments[0]
    assert_allclose(again.orientations[1], resolved.orientations[1], 1e-9)


def test_heading_defaults_to_the_u_direction(tmp_path):
    q = load_task(tilted_task(tmp_path, {"along_normal": True})).segments[0].orientations[1]
    _, ru, _, _ = point_frame(world(tmp_path), 0.5, 0.5)
    assert_allclose(matrix_from_quat(q)[:, 0], ru / np.linalg.norm(ru), 1e-12)


def _make_tasks():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_tasks", ROOT / "scripts/make_tasks.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _v1(tmp_path, name: str):
    """The bundled study task ``name`` as its csa.task/1 document (a scenario), written
    where its relative paths hold."""
    doc = getattr(_make_tasks(), name)()
    assert doc["format"] == "csa.task/1" and doc["scenario"]
    (tmp_path / "tasks").mkdir(exist_ok=True)
    if not (tmp_path / "surfaces").exists():
        shutil.copytree(ROOT / "surfaces", tmp_path / "surfaces")
    p = tmp_path / "tasks" / f"{name}.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p, doc


@pytest.mark.parametrize("name", ["rivets", "polishing", "layup"])
def test_csa_migrate_writes_version_2_that_loads_to_the_same_task(tmp_path, name):
    """``csa migrate`` turns a bundled csa.task/1 file (its scenario) into a csa.task/2
    file (variability, fixtures and quality blocks, no scenario) that loads to the same
    segments, variabilities and measures."""
    from csa_cli.migrate import migrate_task

    p, _doc = _v1(tmp_path, name)
    out = tmp_path / "tasks" / f"{name}.v2.yaml"
    migrate_task(p, out)
    v1, v2 = load_task(p), load_task(out)
    assert v1.format == "csa.task/1" and v2.format == "csa.task/2" and not v2.scenario
    for a, b in zip(v1.segments, v2.segments, strict=True):
        assert np.array_equal(a.values, b.values)
        assert (a.orientations is None) == (b.orientations is None)
        if a.orientations is not None:
            assert np.array_equal(a.orientations, b.orientations)
    assert [(m.name, m.kind, m.criterion) for m in v1.quality] == [
        (m.name, m.kind, m.criterion) for m in v2.quality
    ]
    assert [(v.name, v.kind) for v in v1.variability] == [(v.name, v.kind) for v in v2.variability]
    # the file it wrote is never replaced without --force, nor the source itself
    with pytest.raises(CsaError, match="exists"):
        migrate_task(p, out)
    with pytest.raises(CsaError, match="source"):
        migrate_task(p, p, force=True)
    with pytest.raises(CsaError, match="already csa.task/2"):
        migrate_task(out, tmp_path / "again.yaml")


@pytest.mark.parametrize("name", ["rivets", "polishing", "layup"])
def test_the_bundled_study_tasks_are_the_generators_csa_task_2_files(tmp_path, name):
    """tasks/NAME.yaml is, text for text, what scripts/make_tasks.py writes: its
    csa.task/1 document converted by csa migrate (so regenerating moves nothing)."""
    from csa_cli.migrate import migrate_task

    p, _doc = _v1(tmp_path, name)
    migrate_task(p, tmp_path / "tasks" / f"{name}.v2.yaml")
    bundled = (ROOT / "tasks" / f"{name}.yaml").read_text()
    assert (tmp_path / "tasks" / f"{name}.v2.yaml").read_text() == bundled
    assert load_task(ROOT / "tasks" / f"{name}.yaml").format == "csa.task/2"


def test_a_half_turn_gets_one_sign_whatever_the_round_off():
    """The generator's tool orientations: q and -q are one rotation; for a half-turn
    (w = 0) the sign is fixed by the first non-zero component, not by a 1e-17 residue."""
    from csa_cli.core.frames import matrix_from_quat

    mt = _make_tasks()
    q = np.array([0.999848, 0.0, 0.017442, 0.0]) / np.linalg.norm([0.999848, 0.017442])
    m = matrix_from_quat(q)
    for eps in (-1e-16, 0.0, 1e-16):  # the residue's sign flipped quat_from_matrix's answer
        m2 = m.copy()
        m2[2, 1] += eps
        got = mt.stable_quat(m2)
        assert got[0] > 0 and got[3] == 0.0
        np.testing.assert_allclose(got, q, atol=1e-12)
    assert mt.stable_quat(np.eye(3))[3] == 1.0  # (w > 0: quat_from_matrix's sign)


def polishing_v2(tmp_path):
    """The bundled polishing task with its approach written relative to the surface."""
    doc = yaml.safe_load((ROOT / "tasks/polishing.yaml").read_text())
    doc["format"] = "csa.task/2"
    w = doc["segments"][0]["waypoints"]
    w[2] = {"t": w[2]["t"], "on_surface": {"uv": [0.48, 0.5], "standoff": 0.004},
            "orientation": ALONG}  # fmt: skip
    (tmp_path / "tasks").mkdir(exist_ok=True)
    if not (tmp_path / "surfaces").exists():
        shutil.copytree(ROOT / "surfaces", tmp_path / "surfaces")
    p = tmp_path / "tasks" / "polishing2.yaml"
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def test_the_bundled_approach_written_on_the_surface_resolves_to_its_numbers(tmp_path):
    """scripts/make_tasks.py computed the approach by hand (rounded to 6 digits)."""
    a = load_task(ROOT / "tasks/polishing.yaml").segments[0]
    b = load_task(polishing_v2(tmp_path)).segments[0]
    assert_allclose(b.values, a.values, 1e-6)
    dots = np.abs(np.sum(a.orientations * b.orientations, axis=1))
    assert np.all(dots > 1.0 - 1e-10), dots


def test_a_task_with_on_surface_learns_and_runs(tmp_path, capsys):
    task = polishing_v2(tmp_path)
    model = tmp_path / "p.model"
    assert main(["learn", "--allow-outside", str(task), "-o", str(model)]) == 0
    assert "warning" not in capsys.readouterr().err
    m = load_model(model)
    # the model embeds the resolved task: run reads world positions and quaternions only
    wps = m.doc["task"]["segments"][0]["waypoints"]
    assert all("on_surface" not in w and isinstance(w["orientation"], list) for w in wps)
    assert_allclose(m.task.segments[0].values, load_task(task).segments[0].values, 0)
    trace = tmp_path / "zero.csv"
    trace.write_text("# format: csa.trace/1\nt,ax,ay,az,buttons\n0.0,0.0,0.0,0.0,0\n")
    out = tmp_path / "run"
    code = main(["run", str(model), "--trace", str(trace), "--until", "3", "--no-logs",
                 "-o", str(out), "--json"])  # fmt: skip
    captured = capsys.readouterr()
    assert code == 0, captured.err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "cut" and summary["task"] == "polishing"


# -- bad input ---------------------------------------------------------------------------

WP = "segments[0].waypoints[1]"


def _set(key, value):
    return lambda w: w.update({key: value})


BAD = [
    (lambda w: w["on_surface"].update(depth=1), f"{WP}.on_surface.depth", "unknown field"),
    (lambda w: w["on_surface"].update(uv=[1.2, 0.5]), f"{WP}.on_surface.uv[0]", "[0, 1]"),
    (lambda w: w["on_surface"].update(uv=[0.5]), f"{WP}.on_surface.uv", "expected shape (2)"),
    (lambda w: w["on_surface"].update(standoff=-0.01), f"{WP}.on_surface.standoff", ">= 0"),
    (lambda w: w["on_surface"].update(standoff=float("inf")), f"{WP}.on_surface.standoff",
     "finite"),
    (lambda w: w["on_surface"].update(standoff="5 cm"), f"{WP}.on_surface.standoff",
     "expected a number"),
    (lambda w: w["on_surface"].pop("uv"), f"{WP}.on_surface.uv", "missing required field"),
    (_set("on_surface", [0.5, 0.5]), f"{WP}.on_surface", "expected a mapping"),
    (_set("position", [0.5, 0.0, 0.3]), f"{WP}.on_surface", "either 'position' or 'on_surface'"),
    (lambda w: w.pop("on_surface"), f"{WP}.position", "missing required field (or on_surface)"),
    (_set("orientation", {"along_normal": False}), f"{WP}.orientation.along_normal",
     "expected true"),
    (_set("orientation", {"along_normal": True, "roll": 3}), f"{WP}.orientation.roll",
     "unknown field"),
    (_set("orientation", {"heading": [1, 0, 0]}), f"{WP}.orientation.along_normal",
     "missing required field"),
    (_set("orientation", {"along_normal": True, "heading": [0, 0, 0]}),
     f"{WP}.orientation.heading", "zero length"),
    (_set("orientation", {"along_normal": True, "heading": [0.5, 0, 0.866025]}),
     f"{WP}.orientation", "along the surface normal"),
    (_set("uv", [0.5, 0.5]), f"{WP}.uv", "unknown field"),
]  # fmt: skip


@pytest.mark.parametrize("change, field, text", BAD)
def test_bad_surface_relative_waypoints_exit_2_naming_the_field(tmp_path, capsys, change,
                                                                field, text):  # fmt: skip
    p = tilted_task(tmp_path, ALONG)
    doc = yaml.safe_load(p.read_text())
    change(doc["segments"][0]["waypoints"][1])
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    out = tmp_path / "o.model"
    code = main(["learn", "--allow-outside", str(p), "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith(f"error: {p}: {field}: ") and text in err, err
    assert not out.exists()


def test_on_surface_needs_a_surface_and_version_2(tmp_path, capsys):
    p = tilted_task(tmp_path, DOWN)
    doc = yaml.safe_load(p.read_text())
    for change, field, text in [
        (lambda d: d.pop("surface"), f"{WP}.on_surface", "needs the task's 'surface' file"),
        (lambda d: d.update(format="csa.task/1"), f"{WP}.on_surface", "need format: csa.task/2"),
    ]:
        d = json.loads(json.dumps(doc))
        change(d)
        if "surface" not in d:
            d["segments"] = d["segments"][:1]
        p.write_text(yaml.safe_dump(d, sort_keys=False))
        code = main(["learn", "--allow-outside", str(p), "-o", str(tmp_path / "o.model")])
        err = capsys.readouterr().err
        assert code == 2 and err.startswith(f"error: {p}: {field}: ") and text in err, err
    d = json.loads(json.dumps(doc))
    d["format"] = "csa.task/1"
    d["segments"][0]["waypoints"][0]["orientation"] = ALONG
    d["segments"][0]["waypoints"][1] = {"t": 1.5, "position": [0.5, 0.0, 0.21]}
    p.write_text(yaml.safe_dump(d, sort_keys=False))
    assert main(["learn", "--allow-outside", str(p), "-o", str(tmp_path / "o.model")]) == 2
    err = capsys.readouterr().err
    assert "segments[0].waypoints[0].orientation: " in err and "csa.task/2" in err, err
    assert not (tmp_path / "o.model").exists()


# -- warnings ----------------------------------------------------------------------------


def test_tool_down_on_a_tilted_plane_warns_with_the_angle_and_a_quaternion(tmp_path, capsys):
    p = tilted_task(tmp_path, DOWN)
    out = tmp_path / "o.model"
    assert main(["learn", "--allow-outside", str(p), "-o", str(out)]) == 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 2, lines
    near, contact = lines
    assert near.startswith(f"warning: {p}: {WP}: the tool axis is 30.0 degrees")
    assert f"more than {TOOL_AXIS_WARN_DEG:g}" in near and "along_normal" in near
    assert contact.startswith(f"warning: {p}: segments[1]: the contact starts 30.0 degrees")
    assert f"more than {CONTACT_TURN_WARN_DEG:g}" in contact
    # the suggested quaternion is the along_normal one (what the executor commands)
    q = np.array(json.loads(contact.split("suggested orientation for ")[1].split(": ")[1]
                            .split(" (or")[0]))  # fmt: skip
    (tmp_path / "along").mkdir()
    want = load_task(tilted_task(tmp_path / "along", ALONG)).segments[0].orientations[1]
    assert abs(q @ want) > 1.0 - 1e-10
    assert out.exists()  # a warning, not an error


def test_along_normal_gives_no_warning(tmp_path, capsys):
    summary = learn_task(tilted_task(tmp_path, ALONG), tmp_path / "o.model")
    assert summary["warnings"] == []
    assert (
        main(
            [
                "learn",
                "--allow-outside",
                str(tilted_task(tmp_path, ALONG)),
                "-o",
                str(tmp_path / "p"),
            ]
        )
        == 0
    )
    assert capsys.readouterr().err == ""


def test_a_small_tilt_is_not_warned(tmp_path):
    """Below both thresholds: a 4 degree tilt of a tool-down approach."""
    p = tilted_task(tmp_path, DOWN, tilt=4.0)
    assert learn_task(p, tmp_path / "o.model")["warnings"] == []


def test_bundled_tasks_learn_without_warnings(tmp_path):
    for name in ("rivets", "polishing", "layup"):
        proc = subprocess.run(
            [sys.executable, "-m", "csa_cli.cli", "learn", "--allow-outside",
             str(ROOT / f"tasks/{name}.yaml"), "-o", str(tmp_path / f"{name}.model")],
            capture_output=True, text=True, check=False,
        )  # fmt: skip
        assert proc.returncode == 0 and proc.stderr == "", proc.stderr


def _first_and_last_surface_commands(model_path):
    """The executor's commands of the first surface segment: its first and last tick."""
    from csa_cli.core import executor as E
    from csa_cli.learn import model_surface

    model = load_model(model_path)
    k = next(i for i, s in enumerate(model.segments) if s.mode == "surface")
    ex = E.Executor(E.plans_from_model(model), model_surface(model), E.ExecutorConfig())
    on = []
    while not ex.done:
        cmd = ex.tick((0.0, 0.0, 0.0), None if not on else on[-1].force_setpoint)
        if cmd.segment == k:
            on.append(cmd)
        elif on:
            break
    return model, k, on[0], on[-1]


@pytest.mark.parametrize("which", ["tilted-fixed", "layup-motion"])
def test_the_contact_pose_is_what_the_executor_commands(tmp_path, which):
    """learn's contact warning compares with what the executor really commands, at the
    start and at the end of a surface segment (fixed heading, and motion-aligned)."""
    from csa_cli.learn import contact_pose, model_surface

    task = tilted_task(tmp_path, ALONG) if which == "tilted-fixed" else ROOT / "tasks/layup.yaml"
    learn_task(task, tmp_path / "m.model")
    model, k, first, last = _first_and_last_surface_commands(tmp_path / "m.model")
    surf, seg = model_surface(model), model.task.segments[k]
    tol = 1e-9 if which == "tilted-fixed" else 0.01  # degrees (motion: from the path)
    for cmd, at_start in ((first, True), (last, False)):
        q = contact_pose(surf, seg, at_start).orientation
        angle = np.degrees(2 * np.arccos(min(1.0, abs(float(q @ cmd.orientation)))))
        assert angle < tol, (at_start, angle)


@pytest.mark.slow
def test_what_the_warning_is_about_joint_limits_on_a_tilted_plane(tmp_path, capsys):
    """The reported case: with a tool-down approach to a tilted surface the arm's limits
    shape the command at the contact (the tool turns to the normal there); with
    along_normal they hardly do."""
    from csa_cli.logs.mcap_read import read_mcap
    from csa_cli.logs.schema import FLAG_BITS

    trace = tmp_path / "zero.csv"
    trace.write_text("# format: csa.trace/1\nt,ax,ay,az,buttons\n0.0,0.0,0.0,0.0,0\n")
    limits = {}
    for name, orientation in (("down", DOWN), ("along", ALONG)):
        d = tmp_path / name
        d.mkdir()
        assert (
            main(
                [
                    "learn",
                    "--allow-outside",
                    str(tilted_task(d, orientation)),
                    "-o",
                    str(d / "m.model"),
                ]
            )
            == 0
        )
        code = main(["run", str(d / "m.model"), "--trace", str(trace), "--log-formats", "mcap",
                     "-o", str(d / "run")])  # fmt: skip
        assert code == 0, capsys.readouterr().err
        ticks = read_mcap(d / "run" / "log.mcap").ticks
        flags = np.asarray(ticks["flags"]).astype(int)[np.asarray(ticks["mode"]) == 1]
        limits[name] = int(np.count_nonzero(flags & FLAG_BITS["limit_active"]))
    err = capsys.readouterr().err
    assert err.count("warning: ") == 2 and str(tmp_path / "down") in err, err
    assert limits["down"] > 4 * max(limits["along"], 1), limits
