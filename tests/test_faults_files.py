"""Bad files given to csa's readers: every case one ``error:`` line and exit 2, never a
traceback, never a partial output (issue 26)."""

from __future__ import annotations

import errno
import os
import shutil

import pytest
import yaml
from conftest import ROOT

from csa_cli.cli import main
from csa_cli.errors import FormatError, one_line
from csa_cli.files import reading
from csa_cli.files.fields import load_yaml
from csa_cli.learn import learn_task


def _error(capsys, argv, code=2) -> str:
    """Run the CLI in-process; the one ``error:`` line it printed."""
    got = main([str(a) for a in argv])
    err = capsys.readouterr().err
    assert got == code, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


@pytest.fixture
def project(tmp_path):
    """The bundled layout in a temporary folder: tasks/ beside surfaces/."""
    (tmp_path / "tasks").mkdir()
    shutil.copytree(ROOT / "surfaces", tmp_path / "surfaces")
    shutil.copy(ROOT / "tasks" / "rivets.yaml", tmp_path / "tasks" / "rivets.yaml")
    return tmp_path


def _task(project, **changes):
    p = project / "tasks" / "rivets.yaml"
    doc = yaml.safe_load(p.read_text())
    doc.update(changes)
    p.write_text(yaml.safe_dump(doc, sort_keys=False))
    return p


def _loop(path):
    """A symbolic link loop at ``path`` (a -> b -> a)."""
    other = path.with_name(path.name + ".other")
    os.symlink(other, path)
    os.symlink(path, other)
    return path


# -- 1. tracebacks: link loops, unreadable files, magnitudes ----------------------------


def test_a_link_loop_as_the_task_model_mesh_or_yaml_file_is_one_error(tmp_path, capsys):
    loop = _loop(tmp_path / "loop.yaml")
    out = tmp_path / "o.model"
    line = _error(capsys, ["learn", loop, "-o", out])
    assert "symbolic link loop" in line and str(loop) in line
    assert not out.exists()
    line = _error(
        capsys, ["run", _loop(tmp_path / "m.model"), "-o", tmp_path / "run", "--operator", "expert"]
    )
    assert "symbolic link loop" in line
    assert not (tmp_path / "run").exists()
    mesh = _loop(tmp_path / "x.stl")
    line = _error(capsys, ["fit-surface", mesh, "-o", tmp_path / "s.surface.yaml"])
    assert "symbolic link loop" in line
    line = _error(capsys, ["surface", "info", _loop(tmp_path / "s.surface.yaml")])
    assert "symbolic link loop" in line
    # a device profile is read by the same reader
    with pytest.raises(FormatError, match="symbolic link loop"):
        load_yaml(_loop(tmp_path / "profile.yaml"))


def test_a_link_loop_named_by_a_task_names_the_task_and_its_field(project, capsys):
    loop = _loop(project / "surfaces" / "loop.surface.yaml")
    task = _task(project, surface=f"../surfaces/{loop.name}")
    out = project / "o.model"
    line = _error(capsys, ["learn", task, "-o", out, "--allow-outside"])
    assert f"{task}: surface: " in line and "symbolic link loop" in line
    assert not out.exists()
    task = _task(
        project,
        surface="../surfaces/cowling.surface.yaml",
        workpiece={"mesh": f"../surfaces/{_loop(project / 'surfaces' / 'l.stl').name}"},
    )
    line = _error(capsys, ["learn", task, "-o", out, "--allow-outside"])
    assert f"{task}: workpiece.mesh: " in line and "symbolic link loop" in line


@pytest.mark.parametrize("kind", ["directory", "fifo", "device"])
def test_a_surface_that_is_not_a_regular_file_says_what_it_is(project, capsys, kind):
    if kind == "directory":
        where, what = project / "surfaces" / "dir.surface.yaml", "is a directory"
        where.mkdir()
    elif kind == "fifo":
        where, what = project / "surfaces" / "fifo.surface.yaml", "a FIFO"
        os.mkfifo(where)
    else:
        where, what = "/dev/zero", "a device"
    task = _task(project, surface=os.path.relpath(where, project / "tasks"))
    line = _error(capsys, ["learn", task, "-o", project / "o.model", "--allow-outside"])
    assert f"{task}: surface: " in line and what in line and "not found" not in line
    # given directly, it is refused before a byte is read (a FIFO would block)
    line = _error(capsys, ["surface", "info", where])
    assert what in line and "not found" not in line


def test_a_surface_without_read_permission_is_one_error(project, capsys, monkeypatch):
    """Tests run as root, who may read anything: the open is made to fail as it would
    for another user."""
    target = str(project / "surfaces" / "cowling.surface.yaml")
    real_open = os.open

    def no_permission(path, *args, **kw):
        if os.fspath(path).endswith("cowling.surface.yaml"):
            raise PermissionError(errno.EACCES, "Permission denied", os.fspath(path))
        return real_open(path, *args, **kw)

    monkeypatch.setattr(reading.os, "open", no_permission)
    task = project / "tasks" / "rivets.yaml"
    out = project / "o.model"
    line = _error(capsys, ["learn", task, "-o", out, "--allow-outside"])
    assert target in line and "permission denied" in line
    assert not out.exists()


def test_every_oserror_is_named(tmp_path):
    for code, text in ((errno.ELOOP, "link loop"), (errno.EACCES, "permission denied"),
                       (errno.EISDIR, "is a directory"), (errno.ENXIO, "not a regular file"),
                       (errno.EIO, "cannot be read (input/output error)")):  # fmt: skip
        assert text in reading.read_reason(OSError(code, "x"))
    with pytest.raises(FormatError, match="not a valid path"):
        reading.read_bytes("a\0b")
    big = tmp_path / "big"
    big.write_bytes(b"x" * 2000)
    with pytest.raises(FormatError, match="more than"):
        reading.read_bytes(big, max_bytes=1000)


def test_a_control_point_beyond_the_workspace_is_refused_where_it_is_read(project, capsys):
    p = project / "surfaces" / "cowling.surface.yaml"
    doc = yaml.safe_load(p.read_text())
    doc["control_points"][1][2][0] = 1e308
    p.write_text(yaml.safe_dump(doc))
    task = project / "tasks" / "rivets.yaml"
    out = project / "o.model"
    line = _error(capsys, ["learn", task, "-o", out, "--allow-outside"])
    assert f"{p}: control_points: " in line and "within 10 m" in line and "[1, 2, 0]" in line
    assert not out.exists()


def test_a_mesh_beyond_the_workspace_is_refused(tmp_path, capsys):
    import numpy as np
    from conftest import grid_faces

    from csa_cli.files.mesh import save_mesh

    g = np.stack(np.meshgrid(np.linspace(0, 1, 5), np.linspace(0, 1, 5), indexing="ij"), -1)
    v = np.concatenate([g.reshape(-1, 2), np.zeros((25, 1))], 1)
    v[3, 2] = 1e308
    save_mesh(tmp_path / "m.obj", v, grid_faces(5, 5))
    line = _error(capsys, ["fit-surface", tmp_path / "m.obj", "-o", tmp_path / "s.surface.yaml"])
    assert "expected coordinates within 10 m" in line
    assert not (tmp_path / "s.surface.yaml").exists()


# -- 2. messages: bounded, never a foreign file's lines, YAML 1.2 numbers ---------------


def test_an_echoed_value_is_bounded(project, capsys):
    task = _task(project, robot="x" * 100_000)
    line = _error(capsys, ["learn", task, "-o", project / "o.model", "--allow-outside"])
    assert "robot: " in line and "xxx..." in line and len(line) < 1200
    task = _task(project, robot="panda", dmp={"n_basis": 10**4000})
    line = _error(capsys, ["learn", task, "-o", project / "o.model", "--allow-outside"])
    assert "dmp.n_basis: " in line and len(line) < 1200
    # a path of thousands of characters as the file: its name is cut too
    long = project.joinpath(*[c * 250 for c in "defgh"]) / "t.yaml"
    line = _error(capsys, ["learn", long, "-o", project / "o.model", "--allow-outside"])
    assert "..." in line and len(line) < 2000


def test_a_foreign_file_as_the_surface_is_never_quoted(project, capsys):
    secret = project / "tasks" / "passwd"
    secret.write_text("root:x:0:0:root:/root:/bin/bash\ndaemon:x:1:1::/:/sbin/nologin\n")
    task = _task(project, surface=os.path.relpath(secret, project / "tasks"))
    line = _error(capsys, ["learn", task, "-o", project / "o.model", "--allow-outside"])
    assert str(secret) in line and "root" not in line.replace(str(secret), "")
    assert "expected a mapping, got a string (not a csa file?)" in line
    secret.write_text("- root: [x, 0, 0]\n")  # YAML that parses: not quoted either
    line = _error(capsys, ["learn", task, "-o", project / "o.model", "--allow-outside"])
    assert "root" not in line.replace(str(secret), "")


def test_yaml_1_2_numbers_are_numbers(project):
    from csa_cli.files.task_file import load_task

    text = (project / "tasks" / "rivets.yaml").read_text()
    p = project / "tasks" / "rivets.yaml"
    p.write_text(text.replace("control_rate: 1000", "control_rate: 1e3"))
    assert load_task(p).control_rate == 1000.0
    p.write_text(text.replace("control_rate: 1000", "control_rate: 1.0e308"))
    with pytest.raises(FormatError, match=r"control_rate: expected a value <= 10000"):
        load_task(p)
    p.write_text(text.replace("control_rate: 1000", "control_rate: 1.0e309"))
    with pytest.raises(FormatError, match=r"control_rate: expected a finite number"):
        load_task(p)


# -- 3. paths that leave the task's folder ----------------------------------------------


def test_files_outside_the_task_folder_need_allow_outside(project, capsys, monkeypatch):
    task = project / "tasks" / "rivets.yaml"
    out = project / "o.model"
    line = _error(capsys, ["learn", task, "-o", out])
    assert f"{task}: surface: '../surfaces/cowling.surface.yaml' is outside the task's " in line
    assert "--allow-outside" in line and not out.exists()
    assert main(["learn", str(task), "-o", str(out), "--allow-outside"]) == 0
    capsys.readouterr()
    # nothing outside is read before the refusal: /etc/passwd is neither read nor quoted
    read = []
    real = reading.read_bytes
    monkeypatch.setattr(reading, "read_bytes", lambda p, *a: read.append(str(p)) or real(p, *a))
    task = _task(project, surface="../../../../../../../../etc/passwd")
    line = _error(capsys, ["learn", task, "-o", project / "p.model"])
    assert "surface: '../../../../../../../../etc/passwd' is outside" in line
    assert "root:x" not in line and "/etc/passwd" not in read


def test_files_inside_the_task_folder_need_no_option(project, capsys):
    shutil.copytree(project / "surfaces", project / "tasks" / "parts")
    (project / "tasks" / "link.stl").symlink_to(project / "surfaces" / "cowling.stl")
    doc = yaml.safe_load((project / "tasks" / "rivets.yaml").read_text())
    wp = {**doc["workpiece"], "mesh": "parts/cowling.stl"}
    task = _task(project, surface="parts/cowling.surface.yaml", workpiece=wp)
    out = project / "o.model"
    assert main(["learn", str(task), "-o", str(out)]) == 0, capsys.readouterr().err
    task = _task(project, workpiece={**wp, "mesh": "link.stl"})
    line = _error(capsys, ["learn", task, "-o", project / "p.model"])
    assert "workpiece.mesh: 'link.stl' is outside the task's folder" in line


# -- 4. one validation: names, an edited model -------------------------------------------


@pytest.mark.parametrize(
    "name", ["lay\0up", "lay\nup", "lay\u202eup", "layup ", " layup", "lay\u2028up", "\x1b[31m"]
)
def test_a_name_report_would_refuse_is_refused_by_learn(project, capsys, name):
    from csa_cli.report.runs import check_task_name

    with pytest.raises(FormatError, match="control characters") as refused:
        check_task_name({"task": {"name": name}}, "summary.json")
    task = _task(project, name=name)
    out = project / "o.model"
    line = _error(capsys, ["learn", task, "-o", out, "--allow-outside"])
    assert f"{task}: name: " in line and one_line(refused.value.message) in line
    assert "\u202e" not in line  # (shown as an escape: it would turn the line around)
    assert not out.exists()
    doc = yaml.safe_load(task.read_text())
    doc["name"] = "rivets"
    doc["segments"][1]["name"] = name
    task.write_text(yaml.safe_dump(doc, sort_keys=False))
    line = _error(capsys, ["learn", task, "-o", out, "--allow-outside"])
    assert f"{task}: segments[1].name: expected a segment's name without " in line


def test_run_refuses_a_model_edited_after_learning(project, capsys):
    import json

    from csa_cli.files.model_file import content_sha256

    model = project / "r.model"
    assert main(["learn", str(project / "tasks" / "rivets.yaml"), "-o", str(model),
                 "--allow-outside"]) == 0  # fmt: skip
    capsys.readouterr()
    doc = json.loads(model.read_text())
    assert doc["content_sha256"] == content_sha256(doc)
    good = json.loads(json.dumps(doc))
    doc["task"]["segments"][1]["force_cap"] = 500.0  # the edit; sha256s untouched
    model.write_text(json.dumps(doc))
    run = project / "run"
    line = _error(capsys, ["run", model, "-o", run, "--operator", "expert"])
    assert f"{model}: content_sha256: the model was edited after learning" in line
    assert not run.exists()
    doc = json.loads(json.dumps(good))
    doc["segments"][0]["forward"]["weights"][0][0] *= 1000.0  # a weight
    model.write_text(json.dumps(doc))
    line = _error(capsys, ["run", model, "-o", run, "--operator", "expert"])
    assert "edited after learning" in line
    doc = json.loads(json.dumps(good))
    doc["format"] = "csa.model/1"
    del doc["content_sha256"]
    model.write_text(json.dumps(doc))
    line = _error(capsys, ["run", model, "-o", run, "--operator", "expert"])
    assert "format: a csa.model/1 file" in line and "learn it again" in line
    # laid out otherwise (indented, keys reordered), the same content is the same model
    doc = json.loads(json.dumps(good))
    model.write_text(json.dumps(dict(reversed(list(doc.items()))), indent=2))
    from csa_cli.files.model_file import load_model

    assert load_model(model).task.name == "rivets"


# -- 5. memory of csa learn -------------------------------------------------------------


def _long_task(folder, rate):
    p = folder / "long.yaml"
    p.write_text(
        f"format: csa.task/2\nname: long\ncontrol_rate: {rate:g}\nsegments:\n- name: sweep\n"
        "  mode: free\n  waypoints:\n"
        "  - {t: 0.0, position: [0.4, 0.0, 0.35], orientation: [1.0, 0.0, 0.0, 0.0]}\n"
        "  - {t: 3600.0, position: [0.5, 0.1, 0.30]}\n"
    )
    return p


def test_a_task_over_the_memory_budget_is_refused_before_learning(tmp_path, capsys,
                                                                  monkeypatch):  # fmt: skip
    import csa_cli.learn as L

    def never(*a, **k):
        raise AssertionError("learned (allocated) a task over the budget")

    monkeypatch.setattr(L, "learn_segments", never)
    out = tmp_path / "o.model"
    # the task, 3600 s at 10 kHz: 36 million samples, refused by the default
    # budget (half of the available memory, here made 8 GB)
    monkeypatch.setattr(L, "available_memory", lambda: 16 * 10**9)
    line = _error(capsys, ["learn", _long_task(tmp_path, 10000), "-o", out])
    assert "segments[0].waypoints[1].t: learning needs about 8,760 MB" in line
    assert "36,000,001 reference samples" in line and "more than the 8,000 MB" in line
    # an hour at 1 kHz under --max-memory
    line = _error(capsys, ["learn", _long_task(tmp_path, 1000), "-o", out, "--max-memory", "500M"])
    assert "learning needs about 984 MB" in line and "more than the 500 MB allowed" in line
    assert not out.exists()
    for bad in ("5x", "-1G", "nan", "1_0M", ""):
        line = _error(capsys, ["learn", _long_task(tmp_path, 1000), "-o", out,
                               "--max-memory", bad])  # fmt: skip
        assert line.startswith("error: --max-memory: expected a size such as 800M")
    assert L.parse_size("1.5G") == 1_500_000_000 and L.parse_size("800MiB") == 800 * 2**20
    assert L.parse_size("4096") == 4096


def test_fitting_in_chunks_is_fitting_the_whole(monkeypatch):
    """The weights of a segment fitted CHUNK samples at a time are those of the whole
    fitted at once (the same sums, in another order)."""
    import numpy as np

    from csa_cli.core import dmp as D
    from csa_cli.core.minjerk import minjerk, sample_times

    t = sample_times(0.0, 20.0, 1000.0)
    way_t, way_y = [0.0, 7.0, 20.0], [[0.0, 0.1, 0.2], [0.3, -0.1, 0.2], [0.1, 0.0, 0.0]]
    y, yd, ydd = (minjerk(way_t, way_y, t, derivative=k) for k in (0, 1, 2))
    for method in ("lstsq", "lwr"):
        D._DESIGNS.clear()
        whole = D.imitate_pair(t, y, yd=yd, ydd=ydd, method=method)
        monkeypatch.setattr(D, "CHUNK", 3001)
        monkeypatch.setattr(D, "LWR_CHUNK", 3001 * 7)
        D._DESIGNS.clear()
        parts = D.imitate_pair(t, y, yd=yd, ydd=ydd, method=method)
        monkeypatch.undo()
        for a, b in zip(whole, parts, strict=True):
            scale = np.abs(a.weights).max()
            assert np.abs(a.weights - b.weights).max() <= 1e-9 * scale, method
            assert not np.array_equal(a.weights, b.weights) or method == "lwr"


def test_migrate_to_a_link_loop_is_one_error(tmp_path, capsys):
    src = tmp_path / "v1.yaml"
    src.write_text(
        "format: csa.task/1\nname: short\nsegments:\n- name: a\n  mode: free\n  waypoints:\n"
        "  - {t: 0.0, position: [0.4, 0.0, 0.35]}\n  - {t: 1.0, position: [0.5, 0.0, 0.3]}\n"
    )
    line = _error(capsys, ["migrate", src, "-o", _loop(tmp_path / "v2.yaml")])
    assert (
        line
        == f"error: {tmp_path / 'v2.yaml'}: a symbolic link loop (or too many links) in the path"
    )


def test_run_with_an_unreadable_surface_is_one_error(project, capsys, monkeypatch):
    model = project / "r.model"
    learn_task(project / "tasks" / "rivets.yaml", model)
    real_open = os.open

    def no_permission(path, *args, **kw):
        if os.fspath(path).endswith("cowling.surface.yaml"):
            raise PermissionError(errno.EACCES, "Permission denied", os.fspath(path))
        return real_open(path, *args, **kw)

    monkeypatch.setattr(reading.os, "open", no_permission)
    run = project / "run"
    line = _error(capsys, ["run", model, "-o", run, "--operator", "expert"])
    assert "cowling.surface.yaml: permission denied" in line
    assert not run.exists()
