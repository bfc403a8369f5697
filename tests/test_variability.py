"""Declared variability (issue 20, item 1): the per-trial draw, the World, the
``variability:`` block's bad input, the csa.task/1 scenario converted, and the real
part in the simulated cell while the model keeps the nominal one."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest
import yaml
from conftest import ROOT, assert_allclose

from csa_cli.cli import main
from csa_cli.core.frames import matrix_from_quat
from csa_cli.core.part import bump_height, real_surface, shaped_vertices
from csa_cli.core.surface import Surface, closest_point, evaluate, normals
from csa_cli.core.variability import (
    Distribution,
    PartPose,
    PartShape,
    Variability,
    World,
    draw,
    world_of,
)
from csa_cli.errors import FormatError
from csa_cli.files.task_file import load_task, task_from_doc
from csa_cli.files.task_world import check_variability, variability_doc

# -- the draw --------------------------------------------------------------------------

NORMAL = Distribution(
    "normal",
    {"mean": np.array([0.003, 0.0, 0.0]), "sd": np.array([0.002, 0.001, 0.0])},
    (np.full(3, -0.004), np.full(3, 0.004)),
)
UNIFORM = Distribution("uniform", {"low": 14.0, "high": 20.0})
DECLARED = (
    Variability("hole", "target_offset",
                {"target": np.array([0.5, 0.0, 0.2]), "offset": NORMAL, "segments": ("a",)}),
    Variability("spot", "region",
                {"center_uv": np.array([0.5, 0.6]), "radius_uv": 0.03, "force": UNIFORM}),
)  # fmt: skip


def test_same_seed_and_trial_draw_the_same_values_another_trial_others():
    a, b = draw(DECLARED, 3, 2), draw(DECLARED, 3, 2)
    assert a == b
    assert draw(DECLARED, 3, 3) != a and draw(DECLARED, 4, 2) != a
    # the generator is numpy's default_rng([seed, trial]), fields in file order
    rng = np.random.default_rng([3, 2])
    first = NORMAL.sample(rng)
    assert a["hole"]["offset"] == tuple(first.tolist())
    assert a["spot"]["force"] == float(UNIFORM.sample(rng))
    assert a["hole"]["target"] == (0.5, 0.0, 0.2) and a["spot"]["radius_uv"] == 0.03


def test_truncated_normal_stays_within_its_bounds_and_sd_zero_is_the_mean():
    rng = np.random.default_rng(0)
    x = np.array([NORMAL.sample(rng) for _ in range(2000)])
    assert np.all(np.abs(x) <= 0.004)
    assert np.all(x[:, 2] == 0.0)  # sd 0: the mean itself
    # truncation by rejection: values clipped to the bounds would pile up on them
    assert np.mean(x[:, 0] >= 0.0039) < 0.05
    assert 0.0015 < np.mean(x[:, 0]) < 0.003  # the mean pulled in by the upper bound
    u = np.array([UNIFORM.sample(rng) for _ in range(500)])
    assert u.min() >= 14.0 and u.max() <= 20.0


def test_the_world_by_kind_its_nominal_and_drawn_values_json():
    w = world_of(DECLARED, 0, 1)
    t = w.targets["hole"]
    assert_allclose(t.true - t.nominal, w.drawn["hole"]["offset"], 1e-15)
    assert t.segments == ("a",) and 14.0 <= w.regions["spot"].force <= 20.0
    n = w.nominal()
    assert np.array_equal(n.targets["hole"].true, t.nominal) and n.regions == {}
    assert n.part_pose is None and not n.part_moved and n.drawn == {}
    assert json.loads(json.dumps(w.drawn)) == w.drawn
    assert world_of(()) == World()


def test_real_surface_is_the_model_surface_moved_about_the_work_piece_origin():
    net = [[[0.4, -0.1, 0.2], [0.4, 0.1, 0.2]], [[0.6, -0.1, 0.2], [0.6, 0.1, 0.2]]]
    surf = Surface((1, 1), [0, 0, 1, 1], [0, 0, 1, 1], net)
    origin = np.array([0.5, 0.0, 0.15])
    w = World(part_pose=PartPose(np.array([0.0, 0.0, 0.004]), np.array([0.0, 0.0, np.pi / 2])))
    real = real_surface(w, surf, origin, np.eye(3))
    # (u, v) = (1, 0.5): (0.6, 0, 0.2) turns a quarter about z through the origin
    assert_allclose(evaluate(real, [1.0], [0.5])[0], [0.5, 0.1, 0.204], 1e-12)
    assert real_surface(World(), surf, origin, np.eye(3)) is surf
    scaled = real_surface(World(part_shape=PartShape(None, np.array([2.0, 1.0, 1.0]))),
                          surf, origin, np.eye(3))  # fmt: skip
    assert_allclose(evaluate(scaled, [1.0], [0.5])[0], [0.7, 0.0, 0.2], 1e-12)


def test_a_bump_moves_vertices_along_the_normal_by_a_gaussian_of_uv():
    net = [[[-0.1, -0.1, 0.0], [-0.1, 0.1, 0.0]], [[0.1, -0.1, 0.0], [0.1, 0.1, 0.0]]]
    surf = Surface((1, 1), [0, 0, 1, 1], [0, 0, 1, 1], net)
    bump = {"center_uv": np.array([0.5, 0.5]), "radius_uv": 0.1, "height": 0.003}
    g = np.linspace(0.0, 1.0, 11)
    uu, vv = np.meshgrid(g, g, indexing="ij")
    verts = evaluate(surf, uu.ravel(), vv.ravel())
    out = shaped_vertices(PartShape(bump, None), verts, surf)
    dz = out[:, 2] - verts[:, 2]
    assert_allclose(out[:, :2], verts[:, :2], 1e-12)  # along the normal (z) only
    assert_allclose(dz, bump_height(bump, np.column_stack([uu.ravel(), vv.ravel()])), 1e-12)
    centre = np.argmin(np.hypot(uu.ravel() - 0.5, vv.ravel() - 0.5))
    assert dz[centre] == pytest.approx(0.003) and dz.min() == 0.0  # cut off far away
    assert np.all(normals(surf, [0.5], [0.5])[0] == [0.0, 0.0, 1.0])


# -- the block in a task file ----------------------------------------------------------

PLATE = ROOT / "surfaces"


def _doc(variability=None, **extra):
    """A csa.task/2 document on the bundled plate: an approach, a surface pass."""
    doc = {
        "format": "csa.task/2",
        "name": "press",
        "surface": str(PLATE / "plate.surface.yaml"),
        "workpiece": {"mesh": str(PLATE / "plate.stl"), "position": [0.5, 0.0, 0.15]},
        "tool": {"name": "pad"},
        "segments": [
            {"name": "approach", "mode": "free",
             "waypoints": [{"t": 0.0, "on_surface": {"uv": [0.5, 0.5], "standoff": 0.08}},
                           {"t": 1.0, "on_surface": {"uv": [0.5, 0.5], "standoff": 0.0}}]},
            {"name": "press", "mode": "surface",
             "corrections": {"scale": {"u": 0.05, "v": 0.05, "force": 5.0}},
             "waypoints": [{"t": 0.0, "uv": [0.5, 0.5], "force": 5.0},
                           {"t": 1.5, "uv": [0.6, 0.5], "force": 5.0}]},
        ],
        **extra,
    }  # fmt: skip
    if variability is not None:
        doc["variability"] = variability
    return doc


GOOD = [
    {"name": "hole_1", "kind": "target_offset", "target": [0.5, 0.0, 0.2],
     "offset": {"normal": {"mean": [0.003, 0, 0], "sd": [0.001, 0.001, 0]},
                "within": [[-0.01, -0.01, -0.01], [0.01, 0.01, 0.01]]},
     "segments": ["approach"]},
    {"name": "marked", "kind": "region", "center_uv": [0.5, 0.62], "radius_uv": 0.03,
     "force": {"uniform": {"low": 14.0, "high": 20.0}}},
    {"name": "ply", "kind": "path_offset", "segments": ["press"], "offset_uv": [-0.05, 0.0]},
    {"name": "part", "kind": "part_pose", "translation": [0.004, 0.0, 0.0],
     "rotation": [0.0, 0.0, 0.02]},
    {"name": "bump", "kind": "part_shape",
     "bump": {"center_uv": [0.5, 0.5], "radius_uv": 0.1, "height": 0.003}},
]  # fmt: skip


def _load(tmp_path, doc):
    return task_from_doc(doc, tmp_path / "press.yaml")


def test_a_good_block_loads_and_writes_back_the_same(tmp_path):
    task = _load(tmp_path, _doc(GOOD))
    assert [v.kind for v in task.variability] == [
        "target_offset", "region", "path_offset", "part_pose", "part_shape"]  # fmt: skip
    again = check_variability(variability_doc(task.variability), "x", "variability",
                              task.segments, True, True)  # fmt: skip
    assert draw(again, 5, 7) == draw(task.variability, 5, 7)
    w = world_of(task.variability, 0, 1)
    assert set(w.drawn) == {"hole_1", "marked", "ply", "part", "bump"}
    assert w.part_pose is not None and w.part_shape.bump["height"] == 0.003


def _bad(path, value):
    """GOOD with ``value`` set at ``path`` (a tuple of keys/indices; value None: removed)."""
    v = copy.deepcopy(GOOD)
    d = v
    for k in path[:-1]:
        d = d[k]
    if value is _DROP:
        del d[path[-1]]
    else:
        d[path[-1]] = value
    return v


_DROP = object()
NORMAL_DOC = {"normal": {"mean": 0.2, "sd": 0.05}, "within": [0.05, 0.3]}

BAD = [
    ((1, "kind"), "spot", "variability[1].kind", "expected one of"),
    ((0, "offset"), [0.003, 0.0], "variability[0].offset", "expected shape (3)"),
    ((0, "offset"), [0.3, 0.0, 0.0], "variability[0].offset", "[-0.1, 0.1] m"),
    ((0, "offset"), "3 mm", "variability[0].offset", "expected numbers"),
    ((1, "center_uv"), [0.5, 1.2], "variability[1].center_uv", "[0, 1]"),
    ((1, "radius_uv"), 0.0, "variability[1].radius_uv", "expected values in"),
    ((1, "force"), -2.0, "variability[1].force", "N"),
    ((0, "segments"), [], "variability[0].segments", "at least 1"),
    ((0, "segments"), ["insert_9"], "variability[0].segments[0]", "no segment is named"),
    ((0, "segments"), _DROP, "variability[0].segments", "missing required field"),
    ((2, "segments"), ["approach"], "variability[2].segments[0]", "free segment"),
    ((0, "name"), "marked", "variability[1].name", "used by variability[0]"),
    ((0, "name"), "1st", "variability[0].name", "starting with a letter"),
    (
        (0, "target"),
        {"uniform": {"low": [0, 0, 0], "high": [1, 1, 1]}},
        "variability[0].target",
        "not a distribution",
    ),
    ((0, "offset", "within"), _DROP, "variability[0].offset", "give 'within'"),
    (
        (0, "offset", "within"),
        [[-0.5, -0.01, -0.01], [0.01, 0.01, 0.01]],
        "variability[0].offset.within",
        "[-0.1, 0.1] m",
    ),
    (
        (0, "offset", "within"),
        [[0.01, -0.01, -0.01], [0.0, 0.01, 0.01]],
        "variability[0].offset.within",
        "lo <= hi",
    ),
    (
        (0, "offset", "within"),
        [[0.009, -0.01, -0.01], [0.01, 0.01, 0.01]],
        "variability[0].offset.within",
        "probability",
    ),
    (
        (0, "offset", "normal", "sd"),
        [-0.001, 0.0, 0.0],
        "variability[0].offset.normal.sd",
        "sd >= 0",
    ),
    ((0, "offset", "normal", "sd"), 0.001, "variability[0].offset.normal.sd", "shape (3)"),
    ((1, "force"), {"uniform": {"low": -1.0, "high": 20.0}}, "variability[1].force", "can draw"),
    (
        (1, "force"),
        {"uniform": {"low": 20.0, "high": 14.0}},
        "variability[1].force.uniform.high",
        "low <= high",
    ),
    ((1, "force"), {"uniform": {"low": 1.0}}, "variability[1].force.uniform.high", "missing"),
    ((1, "force"), {"poisson": {"lam": 3}}, "variability[1].force", "distribution"),
    (
        (4, "bump", "radius_uv"),
        NORMAL_DOC | {"within": [0.0, 0.3]},
        "variability[4].bump.radius_uv.within",
        "expected values in",
    ),
    ((4, "bump", "height"), 0.2, "variability[4].bump.height", "[-0.05, 0.05] m"),
    ((4, "scale"), [1.0, 1.0, 1.01], "variability[4].scale", "exactly one of"),
    ((3, "rotation"), [0.4, 0.4, 0.0], "variability[3].rotation", "a length in"),
    ((2, "offset"), [0.0, 0.01, 0.0], "variability[2].offset", "exactly one of"),
    ((3, "colour"), "red", "variability[3].colour", "unknown field"),
]


@pytest.mark.parametrize(("path", "value", "field", "says"), BAD)
def test_bad_variability_is_refused_naming_the_field(tmp_path, path, value, field, says):
    with pytest.raises(FormatError) as exc:
        _load(tmp_path, _doc(_bad(path, value)))
    line = exc.value.format()
    assert f": {field}: " in line and says in line, line


def test_two_part_poses_and_kinds_that_need_what_the_task_lacks_are_refused(tmp_path):
    two = GOOD + [dict(GOOD[3], name="again")]
    with pytest.raises(FormatError, match=r"variability\[5\]\.kind: a task has one part_pose"):
        _load(tmp_path, _doc(two))
    doc = _doc([GOOD[1]])
    del doc["surface"]
    doc["segments"] = doc["segments"][:1]
    doc["segments"][0]["waypoints"] = [{"t": 0.0, "position": [0.5, 0.0, 0.3]},
                                       {"t": 1.0, "position": [0.5, 0.0, 0.25]}]  # fmt: skip
    with pytest.raises(FormatError, match=r"variability\[0\]\.kind: .*needs the task's 'surface'"):
        _load(tmp_path, doc)
    v1 = _doc(GOOD)
    v1["format"] = "csa.task/1"
    with pytest.raises(FormatError, match="variability: unknown field"):
        _load(tmp_path, v1)


def test_csa_learn_exits_2_on_bad_variability_and_writes_nothing(tmp_path, capsys):
    task = tmp_path / "press.yaml"
    task.write_text(yaml.safe_dump(_doc(_bad((1, "center_uv"), [1.5, 0.5])), sort_keys=False))
    out = tmp_path / "press.model"
    assert main(["learn", "--allow-outside", str(task), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {task}: variability[1].center_uv: ") and "\n" not in err
    assert not out.exists() and list(tmp_path.iterdir()) == [task]


def test_fixtures_block(tmp_path):
    fx = [{"kind": "part_holder", "positions": [[0.45, -0.3, 0.17], [0.45, -0.34, 0.17]]}]
    task = _load(tmp_path, _doc(fixtures=fx))
    assert task.fixtures[0].kind == "part_holder" and task.fixtures[0].positions.shape == (2, 3)
    with pytest.raises(FormatError, match=r"fixtures\[0\]\.kind: expected one of"):
        _load(tmp_path, _doc(fixtures=[dict(fx[0], kind="vise")]))
    with pytest.raises(FormatError, match=r"fixtures\[0\]\.positions: expected shape"):
        _load(tmp_path, _doc(fixtures=[dict(fx[0], positions=[0.4, 0.3, 0.1])]))


def _study_v1(tmp_path, name: str):
    """The study task ``name`` as its csa.task/1 document (a scenario), as
    scripts/make_tasks.py makes it before converting it, loaded from a file where its
    relative paths hold."""
    import importlib.util
    import shutil

    spec = importlib.util.spec_from_file_location("make_tasks", ROOT / "scripts/make_tasks.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    if not (tmp_path / "surfaces").exists():
        shutil.copytree(ROOT / "surfaces", tmp_path / "surfaces")
        (tmp_path / "tasks").mkdir()
    p = tmp_path / "tasks" / f"{name}.yaml"
    p.write_text(yaml.safe_dump(getattr(mod, name)(), sort_keys=False))
    task = load_task(p)
    assert task.format == "csa.task/1" and task.scenario
    return task


def test_v1_scenarios_are_converted_into_variabilities_and_fixtures(tmp_path):
    rivets = _study_v1(tmp_path, "rivets")
    w = world_of(rivets.variability)
    assert list(w.targets) == ["hole_1", "hole_2", "hole_3"]
    for k, (name, t) in enumerate(w.targets.items()):
        assert t.segments == (f"insert_{k + 1}",)
        assert_allclose(t.nominal, rivets.scenario["holes"][k], 0.0)
        assert_allclose(t.true - t.nominal, rivets.scenario["hole_errors"][k], 1e-15, name)
    assert_allclose(rivets.fixtures[0].positions, rivets.scenario["holder"], 0.0)
    polishing = world_of(_study_v1(tmp_path, "polishing").variability)
    m = polishing.regions["marked"]
    assert m.force == 18.0 and m.radius_uv == 0.03 and list(m.center_uv) == [0.5, 0.62]
    layup = _study_v1(tmp_path, "layup")
    p = world_of(layup.variability).path_offsets["misaligned"]
    assert p.segments == ("roll_6",) and p.offset is None
    assert list(p.offset_uv) == [-x for x in layup.scenario["misalignment_uv"]]


# -- the real part in the simulated cell -----------------------------------------------

ZERO = "# format: csa.trace/1\nt,ax,ay,az,buttons\n0.0,0.0,0.0,0.0,0\n"


@pytest.fixture(scope="module")
def press_models(tmp_path_factory):
    """The press task learned as modelled and with its real part 4 mm higher."""
    from csa_cli.learn import learn_task

    d = tmp_path_factory.mktemp("press")
    up = [0.0, 0.0, 0.004]
    raised = [
        {"name": "part", "kind": "part_pose", "translation": {"uniform": {"low": up, "high": up}}}
    ]
    out = {}
    for tag, var in (("nominal", None), ("raised", raised)):
        (d / f"{tag}.yaml").write_text(yaml.safe_dump(_doc(var), sort_keys=False))
        learn_task(d / f"{tag}.yaml", d / f"{tag}.model")
        out[tag] = d / f"{tag}.model"
    (d / "zero.csv").write_text(ZERO)
    out["zero"] = d / "zero.csv"
    return out


def test_the_cell_holds_the_real_part_the_model_the_nominal_one(press_models):
    from csa_cli.files.model_file import load_model
    from csa_cli.learn import model_surface
    from csa_cli.sim.robot_cell import build_cell

    model = load_model(press_models["raised"])
    world = world_of(model.task.variability)
    cell = build_cell(model, False, 1e-3, world=world)
    try:
        pos, quat = cell.cell.body_pose(cell.cell.workpieces[0])
    finally:
        cell.close()
    assert_allclose(pos, [0.5, 0.0, 0.154], 1e-12)
    assert_allclose(quat, [0.0, 0.0, 0.0, 1.0], 1e-12)
    # the model keeps the nominal surface; the real one is 4 mm higher
    nominal = load_model(press_models["nominal"])
    assert_allclose(model_surface(model).control_points,
                    model_surface(nominal).control_points, 0.0)  # fmt: skip
    p = evaluate(model_surface(model), [0.5], [0.5])[0]
    rot = matrix_from_quat(model.task.workpiece_orientation)
    real = real_surface(world, model_surface(model), model.task.workpiece_position, rot)
    assert_allclose(evaluate(real, [0.5], [0.5])[0] - p, [0.0, 0.0, 0.004], 1e-12)
    u, v, _ = closest_point(real, p + [0.0, 0.0, 0.004])
    assert (u, v) == pytest.approx((0.5, 0.5), abs=1e-9)


@pytest.mark.slow
def test_a_raised_part_is_touched_higher_and_earlier_and_its_draw_is_logged(press_models, tmp_path):
    from csa_cli.report.runs import read_run
    from csa_cli.run import RunOptions, run_task

    runs = {}
    for tag in ("nominal", "raised"):
        opts = RunOptions(trace=str(press_models["zero"]), formats=("mcap",), trial=3,
                          variability_seed=11)  # fmt: skip
        s = run_task(press_models[tag], tmp_path / tag, opts)
        assert s["status"] == "completed", s["error"]
        runs[tag] = (s, read_run(tmp_path / tag))
    s, data = runs["raised"]
    drawn = {"part": {"translation": [0.0, 0.0, 0.004], "rotation": [0.0, 0.0, 0.0]}}
    on_disk = json.loads((tmp_path / "raised" / "summary.json").read_text())
    assert s["variability"] == on_disk["variability"] == drawn
    assert data.config["variability"] == drawn
    assert data.config["trial"] == 3 and data.config["variability_seed"] == 11
    assert runs["nominal"][0]["variability"] == {}

    def contact(data):
        t = data.ticks
        pressing = t["segment_name"] == "press"
        z = float(np.median(t["tool_position"][pressing][:, 2]))
        # the first contact: over 1 N on 5 ticks in a row (not the sensor's reading of
        # the tool's own inertia, about 1 N on the first tick as the arm starts)
        over = (np.asarray(t["force_measured"]) > 1.0).astype(int)
        held = np.convolve(over, np.ones(5, int), "valid") == 5
        assert held.any()
        return z, int(np.argmax(held))

    z0, first0 = contact(runs["nominal"][1])
    z1, first1 = contact(runs["raised"][1])
    assert z1 - z0 == pytest.approx(0.004, abs=0.001)  # the tool rides on the real part
    assert first1 < first0  # and meets it earlier on the way down


@pytest.mark.parametrize(
    ("args", "says"),
    [(["--trial", "0"], "--trial: expected an integer >= 1"),
     (["--variability-seed", "-1"], "--variability-seed: expected an integer >= 0")],
)  # fmt: skip
def test_bad_trial_or_seed_exit_2_and_make_no_run_dir(press_models, tmp_path, capsys, args, says):
    out = tmp_path / "run"
    cmd = ["run", str(press_models["raised"]), "--trace", str(press_models["zero"]), "-o", str(out)]
    assert main(cmd + args) == 2
    assert says in capsys.readouterr().err and not out.exists()


def test_the_real_part_is_bumped_and_scaled_in_part_coordinates(press_models):
    from csa_cli.files.model_file import load_model
    from csa_cli.sim.robot_cell import real_workpiece
    from csa_cli.sim.world import check_mesh

    model = load_model(press_models["nominal"])
    assert real_workpiece(model, World())[0] == str(model.mesh_path)  # as modelled: the file
    v0, f0 = check_mesh(str(model.mesh_path))
    bump = {"center_uv": np.array([0.5, 0.5]), "radius_uv": 0.05, "height": 0.003}
    (v, f), (pos, quat) = real_workpiece(model, World(part_shape=PartShape(bump, None)))
    assert len(f) > len(f0)  # subdivided to resolve the bump
    dz = v[:, 2] - v0[0, 2]  # (the plate is flat: z = const)
    assert dz.max() == pytest.approx(0.003, abs=2e-4) and dz.min() >= 0.0
    assert np.mean(dz > 1e-6) < 0.5  # only around the centre
    assert_allclose(pos, model.task.workpiece_position, 0.0)
    (v, f), _ = real_workpiece(model, World(part_shape=PartShape(None, np.array([1.1, 1, 1]))))
    assert_allclose(v, v0 * [1.1, 1.0, 1.0], 1e-12) and len(f) == len(f0)
