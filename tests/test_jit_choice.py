"""A run's tick compiled or interpreted (``csa run --jit``, :func:`csa_cli.accel.choose`):
the same bits either way, and an interpreted process never imports numba."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT, compiled

from csa_cli.cli import main
from csa_cli.learn import learn_task
from csa_cli.loop.options import SHORT_RUN_TICKS, RunOptions, jit_wanted
from csa_cli.report.runs import read_run

#: summary fields of how a run went on this machine, not of what it did
WALL = {"wall_time_s", "real_time_factor", "timing_us_per_tick", "finished_at", "tick"}


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    d = tmp_path_factory.mktemp("models")
    for name in ("rivets", "polishing", "layup"):
        learn_task(ROOT / "tasks" / f"{name}.yaml", d / f"{name}.model")
    return d


def _python(code: str, *args: str, env: dict | None = None) -> subprocess.CompletedProcess:
    """``code`` in a fresh interpreter (``args`` its ``sys.argv[1:]``); asserts that it
    exited 0."""
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True,
                         env=env)  # fmt: skip
    assert out.returncode == 0, out.stderr
    return out


#: ``csa ARGS`` (``sys.argv[1:]``), as the ``csa`` executable runs it
CSA = "import sys\nfrom csa_cli.cli import main\nsys.exit(main(sys.argv[1:]))\n"
#: the same, asserting at its end that numba was never imported
CSA_WITHOUT_NUMBA = """
import sys
from csa_cli.cli import main
rc = main(sys.argv[1:])
assert 'numba' not in sys.modules, 'numba imported'
sys.exit(rc)
"""


@compiled
@pytest.mark.slow
@pytest.mark.parametrize("task", ["rivets", "polishing", "layup"])
@pytest.mark.parametrize("condition", ["corrective", "divisible"])
def test_an_interpreted_run_is_the_compiled_run_bit_for_bit(models, tmp_path, task, condition):
    """The bundled s0 trace's first 3 s (polishing and layup reach their surfaces and are
    scored there): run in a process that never imports numba (``--jit off``) and in this
    one, compiled, the logs hold the same bits on every tick, the same configuration and
    events, and the summaries agree but for the wall clock's fields."""
    trace = ROOT / "demos" / "traces" / f"{task}_{condition}_s0.csv"
    args = ["run", str(models / f"{task}.model"), "--condition", condition, "--trace",
            str(trace), "--until", "3", "--log-formats", "mcap"]  # fmt: skip
    _python(CSA_WITHOUT_NUMBA, *args, "--jit", "off", "-o", str(tmp_path / "off" / "run"))
    assert main([*args, "--jit", "on", "-o", str(tmp_path / "on" / "run")]) == 0
    off, on = (json.loads((tmp_path / w / "run" / "summary.json").read_text())
               for w in ("off", "on"))  # fmt: skip
    assert (off["tick"], on["tick"]) == ("interpreted", "compiled")
    assert on["ticks"] == off["ticks"] == 3000
    assert {k: v for k, v in off.items() if k not in WALL} == {
        k: v for k, v in on.items() if k not in WALL
    }
    a, b = read_run(tmp_path / "off" / "run"), read_run(tmp_path / "on" / "run")
    assert a.ticks.keys() == b.ticks.keys() and a.n_ticks == b.n_ticks == 3000
    for name in a.ticks:
        x, y = np.asarray(a.ticks[name]), np.asarray(b.ticks[name])
        assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), name
    assert a.config == b.config
    assert [(e.t, e.name, e.detail) for e in a.events] == [
        (e.t, e.name, e.detail) for e in b.events
    ]
    if task != "rivets":  # (on the surface: the scorers' closest points ran)
        assert max(np.abs(np.asarray(b.ticks["force_measured"])).ravel()) > 5.0


def test_auto_compiles_all_but_a_short_recorded_headless_run():
    rate = 1000.0
    short = SHORT_RUN_TICKS / rate

    def wanted(**kw):
        return jit_wanted(RunOptions(**kw), rate)

    assert not wanted(trace="t.csv", until=short)
    assert wanted(trace="t.csv", until=short + 0.001)
    assert wanted(trace="t.csv")  # (no --until: the whole task)
    assert wanted(trace="t.csv", until=short, gui=True)
    assert wanted(device="udp://127.0.0.1:5005", until=short)  # (live: paced ticks)
    assert not wanted(operator="expert", until=0.1)
    assert jit_wanted(RunOptions(trace="t.csv", until=short), 2 * rate)  # (twice the ticks)
    assert not jit_wanted(RunOptions(trace="t.csv", until=2 * short), rate / 2)
    assert wanted(trace="t.csv", until=short, jit="on")
    assert not wanted(trace="t.csv", jit="off")


def test_the_choice_is_made_once_per_process():
    """choose(False) first: nothing compiles and numba is not imported; a later
    choose(True), or reading JIT, keeps it."""
    code = """
import sys
from csa_cli import accel
assert not accel.chosen()
assert accel.choose(False) is False and accel.chosen()
assert accel.choose(True) is False and accel.JIT is False and accel.njit is None
import inspect
from csa_cli.sim import kernel
assert inspect.isfunction(kernel.command)  # (the source itself, no dispatcher)
assert "numba" not in sys.modules
print("ok")
"""
    assert _python(code).stdout.split() == ["ok"]


@compiled
def test_reading_jit_first_chooses_compiled():
    code = """
import sys
from csa_cli import accel
assert accel.JIT is True and accel.chosen() and "numba" in sys.modules
assert accel.choose(False) is True
print("ok")
"""
    assert _python(code).stdout.split() == ["ok"]


def test_a_bad_jit_value_is_refused(models, tmp_path, capsys):
    trace = ROOT / "demos" / "traces" / "rivets_corrective_s0.csv"
    rc = main(["run", str(models / "rivets.model"), "--trace", str(trace), "--jit", "fast",
               "-o", str(tmp_path / "r")])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err == ["error: --jit: expected one of auto, on, off, got 'fast'"]
    assert not (tmp_path / "r").exists()


def test_jit_on_without_the_jit_says_the_tick_runs_interpreted(models, tmp_path):
    """NUMBA_DISABLE_JIT=1 (numba's own switch) with --jit on: one warning, and the
    summary says what ran."""
    import os

    trace = ROOT / "demos" / "traces" / "rivets_corrective_s0.csv"
    out = _python(
        CSA, "run", str(models / "rivets.model"), "--trace", str(trace), "--until", "0.05",
        "--no-logs", "--jit", "on", "-o", str(tmp_path / "r"),
        env={**os.environ, "NUMBA_DISABLE_JIT": "1"},
    )  # fmt: skip
    warned = [ln for ln in out.stderr.splitlines() if ln.startswith("warning: --jit on")]
    assert warned == ["warning: --jit on: numba is not importable or NUMBA_DISABLE_JIT is "
                      "set, the tick runs interpreted"]  # fmt: skip
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["tick"] == "interpreted" and summary["ticks"] == 50


def test_a_live_run_is_not_interpreted(models, tmp_path, capsys):
    rc = main(["run", str(models / "rivets.model"), "--device", "udp://127.0.0.1:5999",
               "--jit", "off", "-o", str(tmp_path / "r")])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error: --jit: a live run needs")
    assert not (tmp_path / "r").exists()


def test_jit_is_not_a_part_of_a_study_runs_digest():
    """A study made before --jit existed resumes: its runs' digests do not take it
    (and do take an option that changes the run)."""
    from csa_cli.study.runner import digest_options, job_digest

    row = {"name": "P01-rivets-corrective-t1", "task": "rivets"}

    def digest(**kw):
        return job_digest(row, digest_options(RunOptions(operator="expert", **kw)), "0" * 64)

    assert digest() == digest(jit="on") == digest(jit="off")
    assert digest(until=1.0) != digest()
    assert "jit" not in digest_options(RunOptions())


def test_a_live_run_in_an_interpreted_process_warns(models, tmp_path):
    """A process that chose interpreted (an earlier short run) keeps it: a live run
    there still runs, says so on stderr, and its summary says what ran."""
    code = "from csa_cli import accel\naccel.choose(False)\n" + CSA
    out = _python(code, "run", str(models / "rivets.model"), "--device", "sine", "--until",
                  "0.05", "--no-logs", "-o", str(tmp_path / "r"))  # fmt: skip
    warned = [ln for ln in out.stderr.splitlines() if ln.startswith("warning: the tick runs")]
    assert len(warned) == 1 and "this live run's ticks may be late" in warned[0]
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["tick"] == "interpreted" and summary["ticks"] == 50
