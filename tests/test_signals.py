"""A run's record survives every signal: SIGTERM ends ``csa run`` like Ctrl-C, and after
SIGKILL ``input.csv`` holds the rows flushed so far, ``log.mcap`` is readable by the
``mcap`` library's own reader to its last whole chunk (with either log writer), and
``csa repair`` rebuilds the summary from the log."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from csa_cli.cli import main
from csa_cli.devices.trace import read_trace
from csa_cli.files.outdir import MARKER
from csa_cli.learn import learn_task
from csa_cli.logs.mcap_read import check_mcap, read_mcap
from csa_cli.logs.wholefile import PROVISIONAL_TAIL, WholeChunkFile
from csa_cli.loop.record import input_sha256

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    # (layup: the longest bundled task, so that a fast machine is still running it)
    out = tmp_path_factory.mktemp("signals") / "layup.model"
    learn_task(ROOT / "tasks" / "layup.yaml", out)
    return out


def mcap_messages(path: Path) -> int:
    """Messages the mcap library's own reader yields (it raises on a damaged file)."""
    with open(path, "rb") as f:
        return sum(1 for _ in make_reader(f).iter_messages())


def start_and_signal(model, out: Path, writer: str, signum: int) -> subprocess.CompletedProcess:
    """``csa run --operator expert`` in a subprocess, signalled ~1.5 s into its loop."""
    cmd = [sys.executable, "-m", "csa_cli.cli", "run", str(model), "--operator", "expert",
           "-o", str(out), "--log-writer", writer]  # fmt: skip
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while not (out / "log.mcap").is_file() or (out / "log.mcap").stat().st_size == 0:
            assert p.poll() is None, p.communicate()
            assert time.monotonic() < deadline, "no log.mcap after 120 s"
            time.sleep(0.05)
        time.sleep(1.5)
        assert p.poll() is None, "the run ended before it was signalled"
        p.send_signal(signum)
        so, se = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    return subprocess.CompletedProcess(cmd, p.returncode, so.decode(), se.decode())


def wait_for_log_closed(log: Path, timeout: float = 60.0) -> None:
    """The process writer's child closes the log once its parent is gone."""
    deadline = time.monotonic() + timeout
    while check_mcap(log).truncated and time.monotonic() < deadline:
        time.sleep(0.2)


@pytest.mark.slow
@pytest.mark.parametrize("writer", ["inline", "process"])
def test_sigterm_ends_the_run_like_ctrl_c(model, tmp_path, writer):
    out = tmp_path / "run"
    r = start_and_signal(model, out, writer, signal.SIGTERM)
    assert r.returncode == 143, r.stderr
    assert r.stderr.strip().splitlines()[-1] == "error: terminated"
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "terminated" and s["ticks"] > 0
    trace = read_trace(out / "input.csv")
    assert len(trace) == s["ticks"]  # whole ticks: every tick's input, nothing more
    assert s["input_sha256"] == input_sha256(out / "input.csv")
    assert not [p.name for p in out.iterdir() if p.name.startswith(".") and p.name != MARKER]
    log = read_mcap(out / "log.mcap")
    assert log.summary["status"] == "terminated" and len(log.ticks["t"]) == s["ticks"]
    assert check_mcap(out / "log.mcap").ok
    assert mcap_messages(out / "log.mcap") > s["ticks"]


@pytest.mark.slow
@pytest.mark.parametrize("writer", ["inline", "process"])
def test_after_sigkill_the_input_and_the_log_are_readable_and_repair_rebuilds(
    model, tmp_path, writer, capsys
):
    out = tmp_path / "run"
    r = start_and_signal(model, out, writer, signal.SIGKILL)
    assert r.returncode == -signal.SIGKILL
    if writer == "process":
        wait_for_log_closed(out / "log.mcap")
    assert not (out / "summary.json").exists()
    assert not [p.name for p in out.iterdir() if p.name.startswith(".") and p.name != MARKER]
    trace = read_trace(out / "input.csv")  # (whole lines: it parses)
    assert len(trace) > 100
    n = mcap_messages(out / "log.mcap")
    assert n > 0
    ticks = len(read_mcap(out / "log.mcap").ticks["t"])
    assert 0 < ticks

    assert main(["repair", str(out)]) == 0
    said = capsys.readouterr().out
    assert said.startswith(f"rebuilt {out}/summary.json from its log") and "killed" in said
    s = json.loads((out / "summary.json").read_text())
    assert s["rebuilt"] is True and s["status"] == "killed" and s["ticks"] == ticks
    assert s["input_sha256"] == input_sha256(out / "input.csv")
    assert s["task"] == "layup" and s["condition"] == "corrective"
    assert main(["repair", str(out)]) == 2  # a summary is there now
    assert "--force" in capsys.readouterr().err

    assert main(["report", str(out), "-o", str(tmp_path / "rep")]) == 0
    assert "incomplete" in capsys.readouterr().err
    replay = tmp_path / "replay"
    code = main(["run", str(model), "--trace", str(out / "input.csv"), "--until", "0.2",
                 "--no-logs", "-o", str(replay)])  # fmt: skip
    assert code == 0, capsys.readouterr().err
    assert json.loads((replay / "summary.json").read_text())["status"] == "cut"


def test_repair_refuses_what_it_cannot_rebuild(tmp_path, capsys):
    assert main(["repair", str(tmp_path / "none")]) == 2
    assert "no such run directory" in capsys.readouterr().err
    assert main(["repair", str(tmp_path)]) == 2
    assert "no log.mcap" in capsys.readouterr().err


class Patching:
    """A writer's pattern: a record with a placeholder length, patched after it."""

    def __init__(self, f):
        self.f = f

    def record(self, body: bytes) -> None:
        start = self.f.tell()
        self.f.write(b"\x06" + b"\xff" * 8)  # (a chunk's opcode, its length unknown)
        self.f.write(body)
        end = self.f.seek(0, io.SEEK_CUR)
        self.f.seek(start + 1)
        self.f.write(len(body).to_bytes(8, "little"))
        self.f.seek(0, io.SEEK_END)
        assert self.f.tell() == end


def test_only_whole_patched_records_reach_the_file(tmp_path):
    path = tmp_path / "x.mcap"
    f = WholeChunkFile(path)
    f.write(b"HEAD")
    f.commit()
    assert path.read_bytes() == b"HEAD" + PROVISIONAL_TAIL
    w = Patching(f)
    w.record(b"a" * 10)
    on_disk = path.read_bytes()
    assert on_disk == b"HEAD\x06" + (10).to_bytes(8, "little") + b"a" * 10 + PROVISIONAL_TAIL
    f.write(b"\x06" + b"\xff" * 8 + b"b" * 5)  # a record begun, not yet patched
    assert path.read_bytes() == on_disk  # not on disk
    f.seek(len(on_disk) - len(PROVISIONAL_TAIL) + 1)
    f.write((5).to_bytes(8, "little"))
    f.seek(0, io.SEEK_END)
    f.write(b"END")
    f.close()
    assert (
        path.read_bytes()
        == on_disk[: -len(PROVISIONAL_TAIL)]
        + b"\x06"
        + (5).to_bytes(8, "little")
        + b"b" * 5
        + b"END"
    )  # (the tail written over, the file cut at its end)
    assert os.stat(path).st_size == len(path.read_bytes())
