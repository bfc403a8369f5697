"""csa surface eval / info: against analytic surfaces, through the CLI, and bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import ROOT, Analytic, assert_allclose, rotation

from csa_cli.cli import cli, main
from csa_cli.core.frames import matrix_from_quat
from csa_cli.core.surface import Surface, transformed
from csa_cli.core.surface_fit import fit_surface
from csa_cli.files.surface_file import save_surface
from csa_cli.files.task_surface import surface_point

#: a 0.3 m x 0.2 m plane z = 0, exactly (bilinear)
PLANE = Surface(
    (1, 1), [0, 0, 1, 1], [0, 0, 1, 1],
    [[[-0.15, -0.1, 0.0], [-0.15, 0.1, 0.0]], [[0.15, -0.1, 0.0], [0.15, 0.1, 0.0]]],
)  # fmt: skip
TILT = rotation([0.0, np.radians(30.0), 0.0])  # 30 degrees about y
OFFSET = np.array([0.5, 0.1, 0.2])
UVS = [(0.5, 0.5), (0.0, 0.0), (1.0, 0.25), (0.3, 0.9)]


def _eval_json(path, *args):
    res = CliRunner().invoke(cli, ["surface", "eval", str(path), *args, "--json"])
    assert res.exit_code == 0, res.output
    return json.loads(res.output)


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("surfaces")
    cyl = Analytic("cylinder", np.eye(3), np.zeros(3))
    out = {
        "plane": (PLANE, d / "plane.surface.yaml"),
        "tilted": (transformed(PLANE, TILT, OFFSET), d / "tilted.surface.yaml"),
        "cylinder": (fit_surface(cyl.vertices, cyl.faces).surface, d / "cyl.surface.yaml"),
    }
    for surf, p in out.values():
        save_surface(p, surf)
    return out, cyl


@pytest.mark.parametrize("kind", ["plane", "tilted"])
def test_eval_on_a_plane_gives_its_points_normal_and_tool_down(files, kind):
    _, path = files[0][kind]
    rot = np.eye(3) if kind == "plane" else TILT
    off = np.zeros(3) if kind == "plane" else OFFSET
    args = [str(c) for uv in UVS for c in uv]
    res = _eval_json(path, *args)
    assert res["coordinates"] == "part" and len(res["points"]) == len(UVS)
    for (u, v), p in zip(UVS, res["points"], strict=True):
        local = np.array([-0.15 + 0.3 * u, -0.1 + 0.2 * v, 0.0])
        assert_allclose(p["uv"], [u, v], 0)
        assert_allclose(p["point"], rot @ local + off, 1e-12)
        assert_allclose(p["normal"], rot[:, 2], 1e-12)
        assert_allclose(p["r_u"], rot @ [0.3, 0.0, 0.0], 1e-12)
        assert_allclose(p["r_v"], rot @ [0.0, 0.2, 0.0], 1e-12)
        m = matrix_from_quat(np.array(p["orientation"]))
        assert_allclose(m[:, 2], -rot[:, 2], 1e-12)  # tool z into the surface
        assert_allclose(m[:, 0], rot[:, 0], 1e-12)  # x along r_u by default
        assert_allclose(p["heading"], rot[:, 0], 1e-12)
    if kind == "plane":  # tool straight down: 180 degrees about x
        assert_allclose(res["points"][0]["orientation"], [1.0, 0.0, 0.0, 0.0], 1e-12)


def test_eval_heading_is_projected_into_the_tangent_plane(files):
    surf, path = files[0]["tilted"]
    p = _eval_json(path, "0.5", "0.5", "--heading", "0", "1", "1")["points"][0]
    n = TILT[:, 2]
    h = np.array([0.0, 1.0, 1.0]) - (np.array([0.0, 1.0, 1.0]) @ n) * n
    m = matrix_from_quat(np.array(p["orientation"]))
    assert_allclose(m[:, 0], h / np.linalg.norm(h), 1e-12)
    assert_allclose(m[:, 2], -n, 1e-12)


def test_eval_on_a_fitted_cylinder_matches_the_cylinder(files):
    (surf, path), cyl = files[0]["cylinder"], files[1]
    grid = [(u, v) for u in (0.1, 0.5, 0.85) for v in (0.2, 0.5, 0.8)]
    res = _eval_json(path, *[str(c) for uv in grid for c in uv])
    for p in res["points"]:
        x = np.array(p["point"])
        assert cyl.distance(x[None])[0] < 1e-4
        radial = np.array([x[0], 0.0, x[2]]) / np.hypot(x[0], x[2])
        assert np.degrees(np.arccos(min(1.0, radial @ p["normal"]))) < 0.1
        # r_u, r_v are the derivatives of the point: central differences agree
        u, v = p["uv"]
        h = 1e-6
        du = (surface_point(surf, u + h, v).point - surface_point(surf, u - h, v).point) / 2 / h
        dv = (surface_point(surf, u, v + h).point - surface_point(surf, u, v - h).point) / 2 / h
        assert_allclose(p["r_u"], du, 1e-6)
        assert_allclose(p["r_v"], dv, 1e-6)
        m = matrix_from_quat(np.array(p["orientation"]))
        assert_allclose(m[:, 2], -np.array(p["normal"]), 1e-12)


def test_eval_in_a_tasks_world_applies_its_work_piece_pose():
    surf = ROOT / "surfaces/cowling.surface.yaml"
    part = _eval_json(surf, "0.48", "0.5")["points"][0]
    world = _eval_json(surf, "0.48", "0.5", "--task", str(ROOT / "tasks/polishing.yaml"))
    assert world["coordinates"] == "world"
    assert_allclose(world["points"][0]["point"], np.add(part["point"], [0.5, 0.0, 0.15]), 1e-12)
    # the bundled approach's last orientation was made the same way (6 digits; q or -q)
    q = np.array(world["points"][0]["orientation"])
    assert abs(q @ [-0.999848, 0.0, -0.017442, 0.0]) > 1.0 - 1e-9


def test_info_gives_degrees_net_box_and_frame(files):
    surf, path = files[0]["tilted"]
    res = CliRunner().invoke(cli, ["surface", "info", str(path), "--json"])
    assert res.exit_code == 0, res.output
    info = json.loads(res.output)
    assert info["degree"] == [1, 1] and info["control_net"] == [2, 2]
    corners = surf.control_points.reshape(-1, 3)
    assert_allclose(info["bounding_box"]["min"], corners.min(axis=0), 1e-12)
    assert_allclose(info["bounding_box"]["max"], corners.max(axis=0), 1e-12)
    assert_allclose(info["frame"]["n"], TILT[:, 2], 1e-12)
    assert_allclose(info["center"]["point"], OFFSET, 1e-12)


def test_human_readable_output(files):
    _, path = files[0]["plane"]
    res = CliRunner().invoke(cli, ["surface", "eval", str(path), "0.5", "0.5"])
    assert res.exit_code == 0
    assert "uv [0.5, 0.5]" in res.output
    assert "orientation (tool z = -normal)  [1.000000, 0.000000, 0.000000, 0.000000]" in res.output
    res = CliRunner().invoke(cli, ["surface", "info", str(path)])
    assert res.exit_code == 0 and "control net     2 x 2" in res.output, res.output


@pytest.mark.parametrize(
    "args, expect",
    [
        (["1.5", "0.2"], "error: U: expected a value in [0, 1], got 1.5 (pair 1)"),
        (["0.2", "0.3", "0.2", "-0.1"], "error: V: expected a value in [0, 1], got -0.1 (pair 2)"),
        (["0.2", "nan"], "error: V: expected a value in [0, 1], got nan"),
        (["x", "0.2"], "error: U: expected a number, got 'x' (pair 1)"),
        (["0.2"], "error: U V: expected pairs of numbers u v, got 1 numbers"),
        ([], "error: U V: expected at least one pair"),
        (["0.2", "0.2", "--bogus"], "error: --bogus: no such option"),
        (["0.5", "0.5", "--heading", "0", "0", "1"], "error: --heading: the heading [0.0, 0.0"),
        (["0.5", "0.5", "--heading", "0", "0", "0"], "error: --heading: expected a finite"),
        (["0.5", "0.5", "--task", str(ROOT / "tasks/layup.yaml")], "error: --task: "),
    ],
)
def test_bad_eval_input_exits_2_with_one_line(capsys, args, expect):
    code = main(["surface", "eval", str(ROOT / "surfaces/cowling.surface.yaml"), *args])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(expect) and err.count("\n") == 1, err


@pytest.mark.parametrize("sub", ["eval", "info"])
def test_a_bad_surface_file_is_named(tmp_path, capsys, sub):
    bad = tmp_path / "bad.surface.yaml"
    bad.write_text("format: csa.surface/1\nunits: mm\n")
    extra = ["0.5", "0.5"] if sub == "eval" else []
    for path, needle in ((tmp_path / "none.yaml", "file not found"), (bad, "")):
        code = main(["surface", sub, str(path), *extra])
        err = capsys.readouterr().err
        assert code == 2 and err.startswith(f"error: {path}: {needle}"), err


def test_real_subprocess():
    proc = subprocess.run(
        [sys.executable, "-m", "csa_cli.cli", "surface", "eval",
         str(ROOT / "surfaces/plate.surface.yaml"), "0.5", "0.5", "--json"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    p = json.loads(proc.stdout)["points"][0]
    assert abs(np.linalg.norm(p["normal"]) - 1.0) < 1e-12
    proc = subprocess.run(
        [sys.executable, "-m", "csa_cli.cli", "surface", "info",
         str(ROOT / "surfaces/plate.surface.yaml"), "--json"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert proc.returncode == 0 and json.loads(proc.stdout)["degree"], proc.stderr
