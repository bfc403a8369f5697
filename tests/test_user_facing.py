"""What a user meets first: the Python API, ``python -m csa_cli``, and a report that
never replaces a folder holding the user's own files."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import csa_cli
from csa_cli.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_the_api_names_resolve():
    for name in csa_cli.__all__:
        assert callable(getattr(csa_cli, name)), name
    assert csa_cli.run_task.__module__ == "csa_cli.run"
    assert csa_cli.study_status.__name__ == "status"
    with pytest.raises(AttributeError):
        csa_cli.no_such_thing  # noqa: B018


def test_python_m_csa_cli():
    res = subprocess.run([sys.executable, "-m", "csa_cli", "--version"], capture_output=True,
                         text=True, check=True)  # fmt: skip
    assert res.stdout.strip() == f"csa, version {csa_cli.__version__}"


@pytest.fixture(scope="module")
def a_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("run")
    model = tmp / "p.model"
    csa_cli.learn_task(ROOT / "tasks" / "polishing.yaml", model)
    opts = csa_cli.RunOptions(condition="corrective", operator="expert", until=1.0,
                              formats=("mcap",))  # fmt: skip
    csa_cli.run_task(model, tmp / "r1", opts)
    return tmp / "r1"


def test_a_report_never_replaces_a_folder_with_the_users_files(a_run, tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["report", str(a_run), "-o", str(out), "--no-run-figures", "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert "report.md" in first["files"] and first["runs"] == 1
    # a report again over its own files: replaced
    assert main(["report", str(a_run), "-o", str(out), "--no-run-figures"]) == 0
    capsys.readouterr()
    (out / "runs").mkdir(exist_ok=True)
    (out / "runs" / "raw.csv").write_text("data")
    rc = main(["report", str(a_run), "-o", str(out), "--no-run-figures"])
    err = capsys.readouterr().err
    assert rc == 2 and "runs/raw.csv" in err and err.count("\n") == 1
    assert (out / "runs" / "raw.csv").read_text() == "data"
    (out / "runs" / "raw.csv").unlink()
    (out / "thesis.tex").write_text("three years of work")
    rc = main(["report", str(a_run), "-o", str(out), "--no-run-figures"])
    err = capsys.readouterr().err
    assert rc == 2 and "thesis.tex" in err
    assert (out / "thesis.tex").read_text() == "three years of work"
