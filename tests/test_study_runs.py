"""csa study run on its engines: the same results on one and two local workers and on a
real local Ray cluster; resumed after SIGKILL; status; failures recorded."""

from __future__ import annotations

import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from csa_cli.cli import main

ROOT = Path(__file__).resolve().parents[1]
CSA = [sys.executable, "-m", "csa_cli.cli"]
#: summary.json fields that measure the wall clock, not the run
WALL = ("wall_time_s", "real_time_factor", "timing_us_per_tick", "tick")

pytestmark = pytest.mark.slow


def write_study(path: Path, **over) -> Path:
    doc = {
        "format": "csa.study/1",
        "name": "small",
        "seed": 4,
        "tasks": [str(ROOT / "tasks" / "polishing.yaml")],
        "conditions": ["manual", "corrective"],
        "participants": 2,
        "trials": 1,
        "until": 3.0,
    }
    doc.update(over)
    path.write_text(yaml.safe_dump(doc))
    return path


def results(study_dir: Path) -> dict:
    """Per run: its summary less the wall-clock fields, and its input.csv's bytes."""
    out = {}
    for d in sorted((study_dir / "runs").iterdir()):
        s = json.loads((d / "summary.json").read_text())
        for k in WALL:
            s.pop(k, None)
        s["config"]["model"].pop("path")  # (each study directory has its own models/)
        out[d.name] = (s, (d / "input.csv").read_bytes())
    return out


def live_in_group(pgid: int) -> list[int]:
    """The processes of a process group that are alive (not zombies), from /proc."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            out.append(int(d.name))
    return out


@pytest.fixture(scope="module")
def one_worker(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("study1")
    study = write_study(tmp / "s.yaml")
    rc = main(["study", "run", str(study), "-o", str(tmp / "out"), "--workers", "1"])
    assert rc == 0
    return study, tmp / "out"


def test_a_study_makes_every_run_and_its_report(one_worker, capsys):
    _, out = one_worker
    runs = sorted(p.name for p in (out / "runs").iterdir())
    assert runs == sorted(f"P0{p}-polishing-{c}-t1" for p in (1, 2)
                          for c in ("manual", "corrective"))  # fmt: skip
    row = json.loads((out / "runs" / "P01-polishing-manual-t1" / "study-row.json").read_text())
    assert row["format"] == "csa.study-row/1" and row["status"] == "cut"
    assert row["row"]["participant_parameters"]["reaction_time"] > 0
    p2 = out / "runs" / "P02-polishing-corrective-t1"
    summary = json.loads((p2 / "summary.json").read_text())
    assert summary["config"]["participant"] == "P02"
    assert (out / "report" / "report.md").is_file()
    assert (out / "models" / "polishing.model").is_file()
    # the participants differ, and so do their inputs
    res = results(out)
    assert res["P01-polishing-corrective-t1"][1] != res["P02-polishing-corrective-t1"][1]
    assert main(["study", "status", str(out), "--json"]) == 0
    st = json.loads(capsys.readouterr().out)
    assert (st["total"], st["done"], st["missing"]) == (4, 4, [])


def test_the_same_results_on_two_workers_and_on_ray(one_worker, tmp_path, monkeypatch):
    study, out1 = one_worker
    ref = results(out1)
    rc = main(["study", "run", str(study), "-o", str(tmp_path / "w2"), "--workers", "2",
               "--no-report"])  # fmt: skip
    assert rc == 0
    assert results(tmp_path / "w2") == ref
    # a real Ray cluster on 127.0.0.1, started as a user would, joined by its address
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ray = str(Path(sys.executable).parent / "ray")
    # Ray's token authentication (its default): the cluster and this client share a token
    monkeypatch.setenv("RAY_AUTH_TOKEN", secrets.token_hex(16))
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    subprocess.run([ray, "start", "--head", "--node-ip-address", "127.0.0.1", "--port",
                    str(port), "--num-cpus", "2", "--include-dashboard", "false",
                    "--disable-usage-stats"], check=True, env=env, capture_output=True,
                   timeout=120)  # fmt: skip
    try:
        rc = main(["study", "run", str(study), "-o", str(tmp_path / "ray"), "--engine", "ray",
                   "--address", f"127.0.0.1:{port}", "--no-report"])  # fmt: skip
        assert rc == 0
    finally:
        subprocess.run([ray, "stop", "--force"], env=env, capture_output=True, timeout=120)
    assert results(tmp_path / "ray") == ref


def test_resumed_after_sigkill_redoes_only_what_is_missing(one_worker, tmp_path):
    study, out1 = one_worker
    out = tmp_path / "killed"
    proc = subprocess.Popen([*CSA, "study", "run", str(study), "-o", str(out), "--workers",
                             "1", "--no-report"], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
    runs = out / "runs"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline:  # until one run is whole and the next is under way
        done = [p for p in runs.iterdir() if not p.name.startswith(".")] if runs.is_dir() else []
        partial = [p for p in runs.iterdir() if p.name.startswith(".")] if runs.is_dir() else []
        if done and partial:
            break
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)  # the study's process only: its worker must follow
    proc.wait()
    for _ in range(100):  # the worker ends with it (no orphan writing into the study)
        if not live_in_group(proc.pid):
            break
        time.sleep(0.05)
    else:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail("a worker outlived the study's process")
    assert done, "no run finished before the deadline"
    n_before = len([p for p in runs.iterdir() if not p.name.startswith(".")])
    assert 1 <= n_before < 4
    res = subprocess.run([*CSA, "study", "run", str(study), "-o", str(out), "--workers", "1",
                          "--json", "--no-report"], capture_output=True, text=True)  # fmt: skip
    assert res.returncode == 0, res.stderr
    outcome = json.loads(res.stdout)
    assert outcome["skipped"] == n_before and outcome["ran"] == 4 - n_before
    assert not [p for p in runs.iterdir() if p.name.startswith(".")]
    assert results(out) == results(out1)
    # and once more: nothing left to do
    again = subprocess.run([*CSA, "study", "run", str(study), "-o", str(out), "--json",
                            "--no-report"], capture_output=True, text=True)  # fmt: skip
    assert json.loads(again.stdout)["ran"] == 0


def test_another_study_file_is_refused_in_a_study_directory(one_worker, tmp_path, capsys):
    _, out1 = one_worker
    other = write_study(tmp_path / "other.yaml", participants=3)
    before = sorted(p.name for p in (out1 / "runs").iterdir())
    rc = main(["study", "run", str(other), "-o", str(out1)])
    err = capsys.readouterr().err
    assert rc == 2 and "another study" in err
    assert sorted(p.name for p in (out1 / "runs").iterdir()) == before


def test_a_run_that_stops_is_recorded_and_the_study_goes_on(tmp_path, capsys):
    from test_unreachable import TASK  # a target drawn beyond the arm's reach

    (tmp_path / "reach.yaml").write_text(TASK)
    study = write_study(tmp_path / "s.yaml", tasks=["reach.yaml"], conditions=["corrective"],
                        until=None)  # fmt: skip
    out = tmp_path / "out"
    assert main(["study", "run", str(study), "-o", str(out), "--workers", "2", "--json"]) == 0
    outcome = json.loads(capsys.readouterr().out)
    assert (outcome["ran"], outcome["stopped"], outcome["passed"]) == (2, 2, 0)
    for p in ("P01", "P02"):
        d = out / "runs" / f"{p}-reach-corrective-t1"
        rec = json.loads((d / "study-row.json").read_text())
        assert rec["status"] == "stopped" and "unreachable" in rec["error"]
        assert json.loads((d / "summary.json").read_text())["status"] == "stopped"
        assert (d / "log.mcap").is_file()
    assert main(["study", "status", str(out)]) == 0
    assert "2 stopped" in capsys.readouterr().out
    assert (out / "report" / "report.md").is_file()
