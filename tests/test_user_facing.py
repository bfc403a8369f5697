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
    assert main(["report", str(a_run), "-o", str(out), "--json"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert "report.md" in first["files"] and first["runs"] == 1
    marker = json.loads((out / ".csa-output.json").read_text())
    assert marker["command"] == "report" and "runs/r1.png" in marker["files"]
    # a report again over its own files: replaced
    assert main(["report", str(a_run), "-o", str(out)]) == 0
    capsys.readouterr()
    # a file of the user's inside a folder the report writes: refused, even with --force
    (out / "runs" / "raw.csv").write_text("data")
    for force in ([], ["--force"]):
        rc = main(["report", str(a_run), "-o", str(out), *force])
        err = capsys.readouterr().err
        assert rc == 2 and "runs/raw.csv" in err and err.count("\n") == 1
        assert (out / "runs" / "raw.csv").read_text() == "data"
    # ... and kept when this report writes no such folder
    assert main(["report", str(a_run), "-o", str(out), "--no-run-figures"]) == 0
    capsys.readouterr()
    assert (out / "runs" / "raw.csv").read_text() == "data"
    (out / "runs" / "raw.csv").unlink()
    # a file of the user's beside a report: the report is replaced, the file kept
    (out / "thesis.tex").write_text("three years of work")
    assert main(["report", str(a_run), "-o", str(out), "--no-run-figures"]) == 0
    capsys.readouterr()
    assert (out / "thesis.tex").read_text() == "three years of work"
    assert (out / "report.md").is_file()


def test_a_folder_csa_did_not_write_is_refused_unless_forced(a_run, tmp_path, capsys):
    out = tmp_path / "thesis"
    (out / "data").mkdir(parents=True)
    (out / "thesis.tex").write_text("three years of work")
    (out / "data" / "raw.csv").write_text("1,2")
    (out / "report.md").write_text("my own notes")
    rc = main(["report", str(a_run), "-o", str(out), "--no-run-figures"])
    err = capsys.readouterr().err
    assert rc == 2 and "--force" in err and err.count("\n") == 1
    assert not (out / ".csa-output.json").exists()
    # --force: a report.md of the user's is still not replaced
    rc = main(["report", str(a_run), "-o", str(out), "--no-run-figures", "--force"])
    err = capsys.readouterr().err
    assert rc == 2 and "report.md" in err
    assert (out / "report.md").read_text() == "my own notes"
    (out / "report.md").unlink()
    assert main(["report", str(a_run), "-o", str(out), "--no-run-figures", "--force"]) == 0
    capsys.readouterr()
    assert (out / "thesis.tex").read_text() == "three years of work"
    assert (out / "data" / "raw.csv").read_text() == "1,2"
    assert "report.md" in json.loads((out / ".csa-output.json").read_text())["files"]
    # a run directory is another command's output: not a report's
    rc = main(["report", str(a_run), "-o", str(a_run)])
    assert rc == 2 and "csa run" in capsys.readouterr().err


def test_a_run_never_replaces_what_it_did_not_write(tmp_path, capsys):
    model = tmp_path / "p.model"
    csa_cli.learn_task(ROOT / "tasks" / "polishing.yaml", model)
    run = ["run", str(model), "--operator", "expert", "--until", "0.2"]
    out = tmp_path / "p1"
    assert main([*run, "-o", str(out), "--log-formats", "mcap,ros2"]) == 0
    assert json.loads((out / ".csa-output.json").read_text())["command"] == "run"
    (out / "notes.txt").write_text("participant said: tiring")
    capsys.readouterr()
    # a run again into its own directory: said, its logs replaced, the notes kept
    assert main([*run, "-o", str(out), "--log-formats", "mcap"]) == 0
    assert "replaces the csa run" in capsys.readouterr().err
    assert not (out / "log.ros2.mcap").exists() and (out / "log.mcap").is_file()
    assert (out / "notes.txt").read_text() == "participant said: tiring"
    # a folder of the user's: refused; --force writes the run's files beside the user's
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "log.rrd").write_text("not a rerun log")
    assert main([*run, "-o", str(mine), "--no-logs"]) == 2
    assert "--force" in capsys.readouterr().err
    assert sorted(p.name for p in mine.iterdir()) == ["log.rrd"]
    assert main([*run, "-o", str(mine), "--no-logs", "--force"]) == 0
    assert (mine / "log.rrd").read_text() == "not a rerun log"  # (not a stale log of ours)
    assert (mine / "summary.json").is_file()
    # ... but never over a file of the user's that the run would write
    capsys.readouterr()
    assert main([*run, "-o", str(mine), "--log-formats", "rrd", "--force"]) == 2
    assert "log.rrd" in capsys.readouterr().err
    assert (mine / "log.rrd").read_text() == "not a rerun log"


def test_a_file_output_that_is_not_csas_is_never_replaced(tmp_path, capsys):
    thesis = tmp_path / "thesis.tex"
    thesis.write_text("three years of work")
    task = str(ROOT / "tasks" / "rivets.yaml")
    learn = ["learn", "--allow-outside", task]
    assert main([*learn, "-o", str(thesis)]) == 2
    assert "not a csa model" in capsys.readouterr().err
    model = tmp_path / "r.model"
    assert main([*learn, "-o", str(model), "--plot", str(thesis)]) == 2
    assert "--plot" in capsys.readouterr().err and not model.exists()
    assert main(["fit-surface", str(ROOT / "surfaces" / "plate.stl"), "-o", str(thesis)]) == 2
    assert "not a csa surface" in capsys.readouterr().err
    assert thesis.read_text() == "three years of work"
    # a file of csa's own kind is replaced; --force replaces any file
    assert main([*learn, "-o", str(model)]) == 0
    assert main([*learn, "-o", str(model)]) == 0
    assert main([*learn, "-o", str(thesis), "--force"]) == 0
    assert thesis.read_text().startswith('{"format":"csa.model/')


def test_device_keygen_json_never_prints_the_key(tmp_path, capsys):
    key = tmp_path / "op.key"
    assert main(["device", "keygen", "-o", str(key), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out == {"output": str(key), "mode": "0600"}
    secret = [ln for ln in key.read_text().splitlines() if not ln.startswith("#")]
    assert secret and all(s.split(":")[-1].strip() not in json.dumps(out) for s in secret)


def test_a_slow_start_says_numba_is_compiling_and_then_how_long_it_took():
    import io
    import time

    from csa_cli.loop.startup import MESSAGE, SlowStart

    buf = io.StringIO()
    s = SlowStart(True, after_s=0.0, stream=buf)
    deadline = time.monotonic() + 30
    while not s.shown and time.monotonic() < deadline:
        time.sleep(0.01)
    s.done()
    lines = buf.getvalue().splitlines()
    assert lines[0] == MESSAGE and "numba" in MESSAGE
    assert lines[1].startswith("note: ready after ") and len(lines) == 2
    s.done()  # (once only)
    assert len(buf.getvalue().splitlines()) == 2
    quiet = io.StringIO()
    fast = SlowStart(True, after_s=3600, stream=quiet)
    fast.done()
    off = SlowStart(False, after_s=0.0, stream=quiet)
    time.sleep(0.05)
    off.done()
    assert quiet.getvalue() == ""


def test_the_api_example_runs_as_the_docs_say(tmp_path):
    """demos/api_example.py (docs/api.md's example), run as a user runs it, cut short."""
    import os

    env = {**os.environ, "CSA_EXAMPLE_UNTIL": "0.3"}
    res = subprocess.run([sys.executable, str(ROOT / "demos" / "api_example.py"), str(tmp_path)],
                         capture_output=True, text=True, env=env, timeout=600)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "report:" in res.stdout and "from 4 runs" in res.stdout
    assert (tmp_path / "report" / "report.md").is_file()
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == [
        "P1-corrective", "P1-manual", "P2-corrective", "P2-manual",
    ]  # fmt: skip
    # (a second run of the notebook over its own outputs needs no force=True: the run and
    # report directories carry their markers, test_a_run_never_replaces_what_it_did_not_write)
    assert (tmp_path / "runs" / "P1-manual" / ".csa-output.json").is_file()
    assert (tmp_path / "report" / ".csa-output.json").is_file()


def test_fit_surface_from_python_checks_its_arguments(tmp_path):
    with pytest.raises(csa_cli.CsaError, match="control_points"):
        csa_cli.fit_surface(ROOT / "surfaces" / "plate.stl", tmp_path / "s.yaml",
                            control_points=(3, 500))  # fmt: skip
    assert not (tmp_path / "s.yaml").exists()
