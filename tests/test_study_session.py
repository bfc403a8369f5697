"""csa study session: a real participant's runs in counterbalanced order with a live
device (here the sine test signal, runs cut short), a practice run, the prompts on a
piped stdin, NASA-TLX over HTTP, pause and resume, and the runs counted by csa study run
and read by csa report like simulated ones."""

from __future__ import annotations

import io
import json
import re
import subprocess
import sys
import threading
from dataclasses import replace
from pathlib import Path

import pytest
import yaml
from test_tlx_web import answers, post

from csa_cli.cli import main
from csa_cli.report.tlx import read_tlx
from csa_cli.study.design import condition_orders
from csa_cli.study.session import run_session

ROOT = Path(__file__).resolve().parents[1]
CSA = [sys.executable, "-m", "csa_cli.cli"]


def write_study(path: Path, session: dict | None = None, **over) -> Path:
    doc = {
        "format": "csa.study/1", "name": "live", "seed": 7,
        "tasks": [str(ROOT / "tasks" / "polishing.yaml")],
        "conditions": ["corrective"], "participants": 2, "trials": 2, "until": 0.3,
        "session": {"device": "sine", "practice": True, **(session or {})},
    }  # fmt: skip
    doc.update(over)
    path.write_text(yaml.safe_dump(doc))
    return path


class Answerer:
    """The session's echo: keeps its lines and answers each TLX page it announces."""

    def __init__(self, form: dict):
        self.lines, self.form, self.threads = [], form, []

    def __call__(self, text: str) -> None:
        self.lines.append(text)
        m = re.search(r"http://127\.0\.0\.1:\d+/", text)
        if m and text.startswith("NASA-TLX for"):
            t = threading.Thread(target=post, args=(m.group(0), self.form))
            t.start()
            self.threads.append(t)


@pytest.mark.slow
def test_session_runs_practice_redo_tlx_then_pause_and_resume(tmp_path):
    study = write_study(tmp_path / "s.yaml")
    out = tmp_path / "dir"
    echo = Answerer(answers())
    # Enter: the practice run; r: redo it; Enter: run 1; then the input ends: paused
    res = run_session(study, "P02", out, stdin=io.StringIO("\nr\n\n"), echo=echo,
                      browser=False)  # fmt: skip
    assert res.paused and (res.ran, res.practice, res.tlx) == (1, 2, 0)
    runs = sorted(p.name for p in (out / "runs").iterdir())
    assert runs == ["P02-polishing-corrective-t1"]
    assert sorted(p.name for p in (out / "practice").iterdir()) == [
        "P02-polishing-corrective-t1-p1", "P02-polishing-corrective-t1-p2"]  # fmt: skip
    rec = json.loads((out / "practice/P02-polishing-corrective-t1-p2/study-row.json").read_text())
    assert rec["practice_run"] is True and rec["session"]["device"] == "sine"
    row = json.loads((out / "runs" / runs[0] / "study-row.json").read_text())
    assert row["practice_run"] is False and row["session"]["operator"] == "live"
    summary = json.loads((out / "runs" / runs[0] / "summary.json").read_text())
    assert summary["config"]["operator"]["device"] == "sine"
    assert summary["config"]["participant"] == "P02" and summary["status"] == "cut"
    assert any("Run 1/2: task polishing, condition corrective, trial 1." in s
               for s in echo.lines)  # fmt: skip
    # resumed: run 1 and the practice are skipped; run 2, then the TLX page
    res = run_session(study, "P02", out, stdin=io.StringIO("\n"), echo=echo, browser=False)
    for t in echo.threads:
        t.join(10)
    assert not res.paused and (res.ran, res.skipped, res.practice, res.tlx) == (1, 1, 0, 1)
    (r,) = read_tlx(out / "tlx.csv").responses
    assert (r.participant, r.task, r.condition) == ("P02", "polishing", "corrective")
    assert r.weights is not None
    # a third time: nothing left to do, nothing asked
    res = run_session(study, "P02", out, stdin=io.StringIO(""), echo=echo, browser=False)
    assert not res.paused and (res.ran, res.skipped, res.tlx) == (0, 2, 0)
    # csa study run fills in the simulated participant, counts P02's runs as done, and
    # the report holds both, with the TLX answers
    assert main(["study", "run", str(study), "-o", str(out), "--workers", "1"]) == 0
    assert sorted(p.name for p in (out / "runs").iterdir()) == [
        f"P0{p}-polishing-corrective-t{t}" for p in (1, 2) for t in (1, 2)]  # fmt: skip
    assert json.loads((out / "runs/P02-polishing-corrective-t1/study-row.json").read_text())[
        "session"] is not None  # (not redone)  # fmt: skip
    report = (out / "report" / "report.md").read_text()
    assert "NASA-TLX" in report and (out / "report" / "tlx.csv").is_file()
    runs_csv = (out / "report" / "runs.csv").read_text()
    assert "P01" in runs_csv and "P02" in runs_csv and "-p1" not in runs_csv


def test_session_follows_the_participants_counterbalanced_order(tmp_path):
    study = write_study(tmp_path / "s.yaml", {"practice": False, "tlx": False},
                        conditions=["corrective", "manual"], trials=1)  # fmt: skip
    # manual takes the lab's position traces: without a traces folder it is refused
    assert main(["study", "session", str(study), "--participant", "P01", "-o",
                 str(tmp_path / "d")]) == 2  # fmt: skip
    traces = tmp_path / "traces"
    traces.mkdir()
    study = write_study(tmp_path / "s.yaml", {"practice": False, "tlx": False,
                        "traces": str(traces)}, conditions=["corrective", "manual"],
                        trials=1)  # fmt: skip
    order = condition_orders(("corrective", "manual"), 2, "latin_square", 7)[1]
    echo = Answerer({})
    # the manual run's trace is not there yet: the prompt says so and asks again
    res = run_session(study, "P02", tmp_path / "d", stdin=io.StringIO("\n" * 4), echo=echo,
                      browser=False)  # fmt: skip
    asked = [s.split(":")[0] for s in echo.lines if s.startswith("Run ")]
    conds = [re.search(r"condition (\w+)", s).group(1) for s in echo.lines
             if s.startswith("Run ")]  # fmt: skip
    assert conds[0] == order[0] and asked[0] == "Run 1/2"
    assert any("no position trace yet" in s for s in echo.lines)
    assert res.paused and res.ran == (1 if order[0] == "corrective" else 0)


def test_bad_participant_or_another_studys_directory_exit_2_nothing_written(tmp_path):
    study = write_study(tmp_path / "s.yaml")
    out = tmp_path / "dir"
    res = subprocess.run([*CSA, "study", "session", str(study), "--participant", "P4", "-o",
                          str(out), "--no-browser"], capture_output=True, text=True,
                         input="", timeout=120)  # fmt: skip
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert res.stderr.startswith("error: --participant: 'P4' is not a participant")
    assert not out.exists()
    no_session = tmp_path / "n.yaml"
    doc = yaml.safe_load(study.read_text())
    del doc["session"]
    no_session.write_text(yaml.safe_dump(doc))
    assert main(["study", "session", str(no_session), "--participant", "P01", "-o",
                 str(out)]) == 2  # fmt: skip
    assert not out.exists()
    # a directory of another study (another seed: another design hash)
    assert main(["study", "run", str(no_session), "-o", str(out), "--no-report",
                 "--workers", "1"]) == 0  # fmt: skip
    before = sorted(p.relative_to(out) for p in out.rglob("*"))
    other = write_study(tmp_path / "o.yaml", seed=8)
    res = subprocess.run([*CSA, "study", "session", str(other), "--participant", "P01", "-o",
                          str(out), "--no-browser"], capture_output=True, text=True,
                         input="\n", timeout=120)  # fmt: skip
    assert res.returncode == 2 and "was made by another study file" in res.stderr
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before
    # the same study with a session section added later is the same study, but its
    # participants were simulated there: a real session is refused, nothing written
    with_session = write_study(tmp_path / "n.yaml", {"tlx": False})
    assert main(["study", "session", str(with_session), "--participant", "P01", "-o",
                 str(out)]) == 2  # fmt: skip
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == before


@pytest.mark.parametrize(
    "session, field",
    [({"device": "sine", "pairwise": "sometimes"}, "session.pairwise"),
     ({"device": "sine", "practice": "yes"}, "session.practice"),
     ({"device": "sine", "colour": 1}, "session"),
     ({"practice": True}, "session"),
     ({"device": "sine", "watchdog": 0}, "session.watchdog"),
     ({"device": "keyboard"}, "session.device")],
)  # fmt: skip
def test_bad_session_section_is_one_line_naming_the_field(tmp_path, capsys, session, field):
    study = tmp_path / "s.yaml"
    doc = yaml.safe_load(write_study(study).read_text())
    doc["session"] = session
    study.write_text(yaml.safe_dump(doc))
    assert main(["study", "session", str(study), "--participant", "P01", "-o",
                 str(tmp_path / "d")]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert err.startswith(f"error: {study}: {field}") and err.count("\n") == 1
    assert not (tmp_path / "d").exists()


def test_csa_study_session_subprocess_through_a_pipe(tmp_path):
    """The command itself: two runs started by Enter on a pipe, then the TLX page
    answered over HTTP; the command exits 0 once the answers are in."""
    study = write_study(tmp_path / "s.yaml", {"practice": False})
    out = tmp_path / "dir"
    proc = subprocess.Popen([*CSA, "study", "session", str(study), "--participant", "P01",
                             "-o", str(out), "--no-browser"], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)  # fmt: skip
    lines = []
    try:
        for line in proc.stdout:
            lines.append(line)
            if line.startswith("  [Enter to start"):
                proc.stdin.write("\n")
                proc.stdin.flush()
            m = re.search(r"http://127\.0\.0\.1:\d+/", line)
            if m:
                assert post(m.group(0), answers())[0] == 200
        assert proc.wait(timeout=60) == 0
    finally:
        proc.kill()
    text = "".join(lines)
    assert "Run 2/2: task polishing, condition corrective, trial 2." in text
    assert "session P01 ->" in text and "2/2 runs whole" in text
    assert sorted(p.name for p in (out / "runs").iterdir()) == [
        "P01-polishing-corrective-t1", "P01-polishing-corrective-t2"]  # fmt: skip
    assert len(read_tlx(out / "tlx.csv").responses) == 1


def test_a_crashed_run_is_asked_for_again_and_made_whole(tmp_path, monkeypatch):
    import csa_cli.study.session as session
    from csa_cli.study.worker import run_job

    calls = []

    def first_crashes(job):  # the first attempt's model cannot be read: a crashed record
        calls.append(job.name)
        return run_job(job if len(calls) > 1 else replace(job, model=str(tmp_path / "no")))

    monkeypatch.setattr(session, "run_job", first_crashes)
    study = write_study(tmp_path / "s.yaml", {"practice": False, "tlx": False}, trials=1)
    echo = Answerer({})
    res = run_session(study, "P01", tmp_path / "d", stdin=io.StringIO("\n\n"), echo=echo,
                      browser=False)  # fmt: skip
    assert calls == ["P01-polishing-corrective-t1"] * 2
    assert any("crashed" in s for s in echo.lines)
    assert not res.paused and res.ran == 1
    rec = json.loads((tmp_path / "d/runs/P01-polishing-corrective-t1/study-row.json").read_text())
    assert rec["status"] == "cut" and rec["session"]["device"] == "sine"
