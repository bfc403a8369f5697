"""csa fit-surface end to end, its bad inputs, and the surface file format."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
import trimesh
import yaml
from click.testing import CliRunner
from conftest import ROOT, Analytic, grid_faces, rotation

from csa_cli.cli import cli, main
from csa_cli.core import surface as S
from csa_cli.errors import FormatError
from csa_cli.files.surface_file import load_surface, save_surface


def run_main(args, capsys):
    code = main(args)
    out = capsys.readouterr()
    return code, out.out, out.err


def write_patch(path, kind="cylinder", scale=1.0):
    patch = Analytic(kind, rotation([0.2, 0.1, 0.3]), np.array([0.3, 0.0, 0.2]), n=40)
    trimesh.Trimesh(patch.vertices * scale, patch.faces, process=False).export(path)
    return patch


def test_cli_fits_a_mesh_and_writes_a_valid_surface_file(tmp_path):
    mesh = tmp_path / "patch.stl"
    write_patch(mesh)
    out = tmp_path / "patch.surface.yaml"
    res = CliRunner().invoke(cli, ["fit-surface", str(mesh), "-o", str(out), "--json"])
    assert res.exit_code == 0, res.output
    summary = json.loads(res.output)
    assert summary["n_vertices"] == 1600 and summary["rms_mm"] < 0.01
    surf, doc = load_surface(out)
    assert doc["format"] == "csa.surface/1" and doc["units"] == "m"
    assert surf.shape == (16, 16) and surf.degree == (3, 3)
    assert doc["fit"]["n_vertices"] == 1600 and doc["fit"]["rms_m"] < 1e-5
    assert len(doc["fit"]["source_sha256"]) == 64


def test_cli_options_degree_net_units_and_human_summary(tmp_path):
    mesh = tmp_path / "patch.obj"
    patch = write_patch(mesh, "saddle", scale=1000.0)  # millimetres
    out = tmp_path / "s.surface.yaml"
    res = CliRunner().invoke(
        cli,
        [
            "fit-surface",
            str(mesh),
            "-o",
            str(out),
            "--units",
            "mm",
            "--degree",
            "2x3",
            "--control-points",
            "10x12",
            "--smoothing",
            "0",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "control net 10 x 12, degree 2 x 3" in res.output and "fit RMS" in res.output
    surf, _ = load_surface(out)
    assert surf.degree == (2, 3) and surf.shape == (10, 12)
    # millimetre input comes out in metres
    pts = S.evaluate(surf, [0.5], [0.5])
    assert np.linalg.norm(pts[0] - patch.vertices.mean(0)) < 0.05


def test_real_subprocess_on_a_bundled_work_piece(tmp_path):
    out = tmp_path / "cowling.surface.yaml"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "csa_cli.cli",
            "fit-surface",
            str(ROOT / "surfaces/cowling.stl"),
            "-o",
            str(out),
            "--json",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["max_mm"] < 0.01
    committed, _ = load_surface(ROOT / "surfaces/cowling.surface.yaml")
    fresh, _ = load_surface(out)
    # bit-identical on the machine that made it; another CPU's BLAS kernels round the
    # least squares differently (seen: 9e-15 m in the control points, 7e-11 in the
    # frame, on an AMD EPYC against the machine the file was made on). A change to the
    # fit itself moves them by micrometres at least.
    np.testing.assert_allclose(
        fresh.control_points, committed.control_points, rtol=0, atol=1e-12,
        err_msg="surfaces/cowling.surface.yaml is stale: run `make surfaces`",
    )  # fmt: skip
    np.testing.assert_allclose(fresh.frame, committed.frame, rtol=0, atol=1e-9)


def _bad(tmp_path, capsys, args, expect_in):
    out = tmp_path / "out.surface.yaml"
    code, stdout, err = run_main(["fit-surface", *args, "-o", str(out)], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert expect_in in lines[0], lines[0]
    assert "Traceback" not in err
    assert not out.exists()
    assert not list(tmp_path.glob(".out.surface.yaml.*")), "temporary file left behind"
    return lines[0]


def test_bad_input_empty_file(tmp_path, capsys):
    p = tmp_path / "empty.stl"
    p.write_bytes(b"")
    _bad(tmp_path, capsys, [str(p)], f"{p}: file is empty")


def test_bad_input_missing_file(tmp_path, capsys):
    _bad(tmp_path, capsys, [str(tmp_path / "nope.stl")], "file not found")


def test_bad_input_truncated_stl(tmp_path, capsys):
    p = tmp_path / "cut.stl"
    data = (ROOT / "surfaces/plate.stl").read_bytes()
    p.write_bytes(data[: len(data) // 3 + 7])
    _bad(tmp_path, capsys, [str(p)], str(p))


def test_bad_input_not_a_mesh(tmp_path, capsys):
    p = tmp_path / "notes.obj"
    p.write_text("this is a shopping list\nmilk\neggs\n")
    _bad(tmp_path, capsys, [str(p)], "no triangles")


def test_bad_input_unknown_extension(tmp_path, capsys):
    p = tmp_path / "mesh.xyz1"
    p.write_text("1 2 3\n")
    _bad(tmp_path, capsys, [str(p)], "unsupported mesh format")


def test_bad_input_nan_vertices(tmp_path, capsys):
    p = tmp_path / "nan.obj"
    lines = [f"v {x} {y} 0" for x in range(5) for y in range(5)]
    lines[7] = "v nan 1 0"
    lines += ["f 1 2 8", "f 1 8 6"]  # vertex 8 is the NaN one
    p.write_text("\n".join(lines) + "\n")
    _bad(tmp_path, capsys, [str(p)], "NaN or infinite")


def test_bad_input_too_few_vertices(tmp_path, capsys):
    p = tmp_path / "small.stl"
    v = np.stack(np.meshgrid(np.linspace(0, 1, 5), np.linspace(0, 1, 5), indexing="ij"), -1)
    v = np.concatenate([v.reshape(-1, 2), np.zeros((25, 1))], 1)
    trimesh.Trimesh(v, grid_faces(5, 5), process=False).export(p)
    _bad(tmp_path, capsys, [str(p)], "too few for a 16x16 control net")


def test_bad_input_closed_mesh(tmp_path, capsys):
    p = tmp_path / "ball.stl"
    trimesh.creation.icosphere(3).export(p)
    _bad(tmp_path, capsys, [str(p)], "closed (watertight)")


def test_bad_input_folded_patch(tmp_path, capsys):
    # a 300 degree arc folds over its best-fit plane
    th, y = np.meshgrid(np.linspace(-2.6, 2.6, 40), np.linspace(0, 0.2, 20), indexing="ij")
    v = np.stack([0.1 * np.sin(th), y, 0.1 * np.cos(th)], -1).reshape(-1, 3)
    p = tmp_path / "fold.stl"
    trimesh.Trimesh(v, grid_faces(40, 20), process=False).export(p)
    _bad(tmp_path, capsys, [str(p)], "folds over its best-fit plane")


@pytest.mark.parametrize(
    "value, expect",
    [
        ("16xq", "whole numbers"),
        ("1_6", "whole numbers"),  # int() would take it as 16
        ("\u0663", "whole numbers"),  # an Arabic-Indic 3
        ("1x1", "from 2 to 200"),
        ("3x4x5", "expected N or NxM"),
        ("3x3", "too few for degree 3"),
    ],
)
def test_bad_control_points_option(tmp_path, capsys, value, expect):
    line = _bad(
        tmp_path, capsys, [str(ROOT / "surfaces/plate.stl"), "--control-points", value], expect
    )
    assert "--control-points" in line


@pytest.mark.parametrize("value", ["-1", "nan", "inf", "1e300"])
def test_bad_smoothing_option(tmp_path, capsys, value):
    _bad(
        tmp_path,
        capsys,
        [str(ROOT / "surfaces/plate.stl"), "--smoothing", value],
        f"--smoothing: expected a value from 0 to 1e+09, got {float(value)}",
    )


# -- the surface file ---------------------------------------------------------------


def test_surface_file_round_trip_is_exact(tmp_path):
    surf, doc = load_surface(ROOT / "surfaces/wing.surface.yaml")
    save_surface(tmp_path / "w.surface.yaml", surf, doc["fit"], name="wing")
    again, _ = load_surface(tmp_path / "w.surface.yaml")
    assert np.array_equal(again.control_points, surf.control_points)
    assert np.array_equal(again.frame, surf.frame)
    assert (tmp_path / "w.surface.yaml").read_bytes() == (
        ROOT / "surfaces/wing.surface.yaml"
    ).read_bytes()


def _mutated(tmp_path, change):
    doc = yaml.safe_load((ROOT / "surfaces/plate.surface.yaml").read_text())
    change(doc)
    p = tmp_path / "m.surface.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


@pytest.mark.parametrize(
    "change, field, text",
    [
        (lambda d: d.update(format="csa.surface/9"), "format", "unsupported version"),
        (lambda d: d.update(format="csa.task/1"), "format", "expected 'csa.surface/1'"),
        (lambda d: d.pop("knots_u"), "knots_u", "missing required field"),
        (lambda d: d.update(colour="red"), "colour", "unknown field"),
        (lambda d: d.update(units="mm"), "units", "expected one of m"),
        (lambda d: d.update(degree=[3]), "degree", "expected [ku, kv]"),
        (lambda d: d.update(degree=[3, 9]), "degree[1]", "<= 5"),
        (lambda d: d["knots_u"].pop(), "knots_u", "expected 20 knots"),
        (lambda d: d["knots_v"].reverse(), "knots_v", "non-decreasing"),
        (lambda d: d["knots_u"].__setitem__(4, 0.0), "knots_u", "exactly 4 zeros and 4 ones"),
        (lambda d: d["knots_u"].__setitem__(-5, 1.0), "knots_u", "exactly 4 zeros and 4 ones"),
        (lambda d: d["knots_u"].__setitem__(5, False), "knots_u", "got a boolean"),
        (
            lambda d: d["control_points"][0][0].__setitem__(0, "0.1"),
            "control_points",
            "got a string ('0.1') at index [0, 0, 0]",
        ),
        (
            lambda d: d["control_points"][2][3].__setitem__(1, float("nan")),
            "control_points",
            "non-finite",
        ),
        (lambda d: d["control_points"][0].pop(), "control_points", "ragged rows"),
        (lambda d: d.update(control_points=[[[0.0, 1.0]]]), "control_points", "expected shape"),
        (lambda d: d.update(frame=[[1, 0, 0], [0, 1, 0], [0, 0, 2]]), "frame", "rotation"),
        (lambda d: d["fit"].update(rms_m=-1.0), "fit.rms_m", ">= 0"),
    ],
)
def test_surface_file_validation_names_the_field(tmp_path, change, field, text):
    p = _mutated(tmp_path, change)
    with pytest.raises(FormatError) as exc:
        load_surface(p)
    assert exc.value.field == field
    assert text in str(exc.value)
    assert str(exc.value).startswith(str(p))


def test_surface_file_rejects_non_yaml_and_python_tags(tmp_path):
    p = tmp_path / "x.surface.yaml"
    p.write_text("format: csa.surface/1\nunits: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(FormatError, match="not valid YAML"):
        load_surface(p)
    p.write_text("{{{")
    with pytest.raises(FormatError, match="not valid YAML"):
        load_surface(p)


@pytest.mark.parametrize(
    "prefix",
    [b"# caf\xe9 (a Latin-1 comment)\n", b"\xef\xbb\xbf"],
    ids=["latin-1-comment", "utf-8-bom"],
)
def test_obj_files_that_are_not_plain_utf8_still_load(tmp_path, prefix):
    """An OBJ with a Latin-1 comment was refused as unreadable (trimesh needs
    charset-normalizer to decode it) and one with a byte-order mark lost its first
    vertex line (trimesh read the mark as text)."""
    from csa_cli.files.mesh import load_mesh

    patch = Analytic("cylinder", rotation([0.2, 0.1, 0.3]), np.array([0.3, 0.0, 0.2]), n=10)
    text = trimesh.Trimesh(patch.vertices, patch.faces, process=False).export(file_type="obj")
    p = tmp_path / "patch.obj"
    p.write_bytes(prefix + text.encode())
    mesh = load_mesh(p)
    assert mesh.faces.shape == patch.faces.shape
    np.testing.assert_allclose(np.sort(mesh.vertices, axis=0), np.sort(patch.vertices, axis=0),
                               atol=1e-6)  # (OBJ keeps 8 digits)  # fmt: skip
