"""csa run: the study tasks in the simulated cell (issue: csa run).

Simulation tests are marked slow (they still run in CI, `make test`).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
from conftest import ROOT, FullDisk

from csa_cli.cli import main
from csa_cli.core.constants import (
    PANDA_DDDQ_MAX,
    PANDA_DDQ_MAX,
    PANDA_DQ_MAX,
    PANDA_DTAU_MAX,
    PANDA_Q_MAX,
    PANDA_Q_MIN,
    PANDA_TAU_MAX,
)
from csa_cli.core.surface import closest_points
from csa_cli.devices.trace import read_trace
from csa_cli.errors import CsaError
from csa_cli.files.model_file import load_model
from csa_cli.files.outdir import write_marker
from csa_cli.learn import learn_task, model_surface
from csa_cli.report.runs import read_run
from csa_cli.run import RunOptions, run_task

ZERO = "# format: csa.trace/1\nt,ax,ay,az,buttons\n0.0,0.0,0.0,0.0,0\n"


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    d = tmp_path_factory.mktemp("models")
    out = {}
    for name in ("rivets", "polishing", "layup"):
        learn_task(ROOT / "tasks" / f"{name}.yaml", d / f"{name}.model")
        out[name] = d / f"{name}.model"
    (d / "zero.csv").write_text(ZERO)
    out["zero"] = d / "zero.csv"
    return out


def run(models, name, tmp_path, tag, **kw):
    opts = RunOptions(**kw)
    return run_task(models[name], tmp_path / f"{name}-{tag}", opts)


# -- without input every task fails on its injected error; the expert fixes it ------------


@pytest.fixture(scope="module")
def expert_runs(models, tmp_path_factory):
    """The expert's run of a task, made once for the module: ``expert_runs(name)`` ->
    (run directory, summary)."""
    made = {}
    d = tmp_path_factory.mktemp("expert")

    def get(name):
        if name not in made:
            made[name] = (d / name, run_task(models[name], d / name, RunOptions(operator="expert")))
        return made[name]

    return get


@pytest.mark.slow
@pytest.mark.parametrize("name", ["rivets", "polishing", "layup"])
def test_no_input_fails_on_the_injected_error_the_expert_passes(
    models, expert_runs, tmp_path, name
):
    """Without input the task fails its score; the expert passes it, and the robot's
    limits, the force caps and contact hold on every tick of its run
    (:func:`check_invariants`)."""
    zero = run(models, name, tmp_path, "zero", trace=str(models["zero"]), formats=())
    expert_dir, expert = expert_runs(name)
    check_invariants(expert_dir, models[name], expert)
    assert zero["status"] == expert["status"] == "completed"
    assert zero["passed"] is False and expert["passed"] is True
    qz, qe = zero["quality"], expert["quality"]
    if name == "rivets":  # the hole without registration error is fine either way
        assert [r["inserted"] for r in qz["rivets"]] == [False, True, False]
        assert all(r["lateral_error_mm"] > 2.5 for r in qz["rivets"] if not r["inserted"])
    elif name == "polishing":  # the rest is polished, the marked region is not
        assert qz["rest_polished"] >= 0.9 and qz["marked_cleared"] < 0.5
        assert qe["marked_cleared"] >= 0.95
    else:  # one strip is missed (measured: 18 mm, coverage 0.953); the other nine passes
        # cover theirs: at most about a tenth of the area is left, in a gap narrower
        # than the 50 mm roller
        assert qz["largest_gap_mm"] > 5.0 and qe["largest_gap_mm"] <= 5.0
        assert 0.9 <= qz["coverage"] < 0.98 and qz["largest_gap_mm"] < 50.0
        assert qe["coverage"] >= 0.98
    assert zero["input_time_s"] == 0.0 and expert["input_time_s"] > 0.5
    # the expert's input is written as a trace of its own
    assert (expert_dir / "input.csv").read_text().startswith("# format: csa.trace/1")


# -- invariants, logs, determinism, replay ------------------------------------------------


@pytest.fixture(scope="module")
def polishing_run(expert_runs):
    return expert_runs("polishing")


def torque_rate_ratio(tk) -> float:
    """From the logged ``tau`` of a run: the largest ratio of the measured torque rate
    (difference of ``tau`` over dt) to PANDA_DTAU_MAX, over its ticks and joints.

    The limiter holds the torque rate the command causes through the arm's inertia: off
    the surface by the jerk steps, on it by the scaling of the change, the tracker's
    step and the check of the joints' sum (ControllerConfig.dtau_scale; docs/robot-cell.md,
    decisions 0025, 0027 to 0031). The measured one also has the contact's own changes
    and the motors' tracking in it."""
    dt = float(np.median(np.diff(tk["t"])))
    ratio = np.abs(np.diff(np.asarray(tk["tau"]), axis=0)) / dt / PANDA_DTAU_MAX
    return float(ratio.max(initial=0.0))


def check_invariants(run_dir, model_path, summary, operator_lifts=False):
    """The Panda's limits (joint position, velocity, acceleration, jerk, torque and torque
    rate: :func:`torque_rate_ratio`), the force caps (commanded and measured) and
    contact hold every tick of a logged run, on the measured values.

    Contact: on a surface segment, once on-loaded, the tool stays within 3 mm of the
    surface every tick. ``operator_lifts``: the operator commands the position (the
    divisible baseline), so the tool may leave the surface where the operator lifts it;
    then the check is that wherever the tool presses (measured force > 1 N on 5 ticks in
    a row: the sensor also reads the tool's inertia, about 2 N where it lands still
    accelerating) it is on the surface."""
    data = read_run(run_dir)
    assert data.complete and not data.warnings
    tk = data.ticks
    assert len(tk["t"]) == summary["ticks"]
    assert np.all(tk["q"] >= PANDA_Q_MIN - 1e-9) and np.all(tk["q"] <= PANDA_Q_MAX + 1e-9)
    assert np.all(np.abs(tk["dq"]) <= PANDA_DQ_MAX + 1e-6)
    # acceleration between consecutive ticks (what the robot did, not what was asked)
    dt = float(np.median(np.diff(tk["t"])))
    assert np.all(np.abs(np.diff(tk["dq"], axis=0)) / dt <= PANDA_DDQ_MAX * (1 + 1e-6))
    # jerk: the second difference of the measured velocities
    jerk = np.abs(np.diff(np.asarray(tk["dq"]), n=2, axis=0)) / dt**2
    assert np.all(jerk <= PANDA_DDDQ_MAX * (1 + 1e-6)), float((jerk / PANDA_DDDQ_MAX).max())
    assert np.all(np.isfinite(tk["tau"])) and np.all(np.abs(tk["tau"]) <= PANDA_TAU_MAX)
    # torque rate, measured: every tick, on a surface as off it
    ratio = torque_rate_ratio(tk)
    assert ratio <= 1.0 + 1e-6, (summary["task"], summary["condition"], ratio)
    model = load_model(model_path)
    caps = {s.name: s.force_cap for s in model.task.segments}
    cap = np.array([caps[n] for n in tk["segment_name"]])
    assert np.all(tk["force_setpoint"] <= cap + 1e-9)
    surface = tk["mode"] == 1
    assert np.all(tk["force_measured"][surface] <= cap[surface])
    # on the surface, once on-loaded, the tool stays on it: every tick, whatever its force
    surf = model_surface(model)
    on = surface & ((tk["flags"] & 8) == 0)
    if operator_lifts:  # pressing: over 1 N for 5 ticks in a row (not the tool's inertia
        # read as a force in the few ticks where it lands while still accelerating)
        held = np.convolve((tk["force_measured"] > 1.0).astype(int), np.ones(5, int), "same")
        on &= held == 5
    if surf is not None and on.any():
        _uv, dist = closest_points(surf, tk["tool_position"][on])
        assert dist.max() < 0.003
    # the run's configuration is in the log, so it can be reproduced from it
    assert data.config["model"]["sha256"] == model.sha256
    assert data.config["operator"]["kind"] == "expert"
    assert data.config["scenario"] or data.config["variability"]  # what the world was
    assert data.summary["passed"] == summary["passed"]


@pytest.mark.slow
def test_same_inputs_bit_identical_and_replay_reproduces(models, polishing_run, tmp_path):
    """The expert again, its input.csv replayed, and the run reproduced from its log
    alone (--trace log.mcap): every tick field bit for bit, the same scores and input."""
    run_dir, first = polishing_run
    again = run_task(models["polishing"], tmp_path / "b", RunOptions(operator="expert"))
    replay = run_task(
        models["polishing"], tmp_path / "c", RunOptions(trace=str(run_dir / "input.csv"))
    )
    from_log = run_task(
        models["polishing"], tmp_path / "d", RunOptions(trace=str(run_dir / "log.mcap"))
    )
    a = read_run(run_dir).ticks
    assert {"q", "dq", "tau", "wrench", "flags", "segment_name"} <= a.keys()
    assert len(a["t"]) == first["ticks"]
    for other in ("b", "c", "d"):
        b = read_run(tmp_path / other).ticks
        assert b.keys() == a.keys()
        for name in a:
            x, y = np.asarray(a[name]), np.asarray(b[name])
            assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), (other, name)
    assert first["quality"] == again["quality"] == replay["quality"] == from_log["quality"]
    assert len({s["input_sha256"] for s in (first, again, replay, from_log)}) == 1
    assert from_log["source"]["trace_kind"] == "axes"  # the log's input, no hand positions


# -- bad input -------------------------------------------------------------------------------


def test_a_run_that_fails_before_its_logs_leaves_no_log_writer(tmp_path, started_writers):
    """run_task starts the log writer first; a model that cannot be read ends it."""
    started = started_writers
    bad = tmp_path / "bad.model"
    bad.write_text("not a model\n")
    with pytest.raises(CsaError):
        run_task(bad, tmp_path / "r", RunOptions(trace=str(bad)))
    assert len(started) == 1 and started[0]._proc.poll() is not None
    assert not (tmp_path / "r").exists()


def _err(capsys, args, code=2):
    rc = main(args)
    err = capsys.readouterr().err
    assert rc == code, err
    lines = [ln for ln in err.strip().splitlines() if not ln.startswith("warning:")]
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize(
    "body, expect",
    [
        ("t,ax,ay,az\n0,0,nan,0\n", "column ay"),
        ("t,ax,ay,az\n0.2,0,0,0\n0.1,0,0,0\n", "column t"),
        ("t,ax,ay\n0,0,0\n", "ax"),
        ("t,ax,ay,az\n0,0,2.0,0\n", "must be in [-1, 1]"),
    ],
)
def test_bad_traces_exit_2(models, tmp_path, capsys, body, expect):
    p = tmp_path / "bad.csv"
    p.write_text("# format: csa.trace/1\n" + body)
    line = _err(capsys, ["run", str(models["rivets"]), "--trace", str(p), "--strict",
                         "-o", str(tmp_path / "r")])  # fmt: skip
    assert str(p) in line and expect in line, line
    assert not (tmp_path / "r").exists()  # refused before anything is written: no run dir


@pytest.mark.parametrize(
    "args, expect",
    [
        (["--until", "0"], "--until: expected a run time > 0 s, got 0.0"),
        (["--until", "-1"], "--until: expected a run time > 0 s, got -1.0"),
        (["--until", "nan"], "--until: expected a run time > 0 s, got nan"),
        (["--seed", "-1"], "--seed: expected an integer >= 0, got -1"),
        (["--reaction-delay", "1e9"], "--reaction-delay: expected a delay in [0, 10] s"),
        (["--noise", "1e308"], "--noise: expected a value in [0, 1], got 1e+308"),
        (["--noise", "-0.1"], "--noise: expected a value in [0, 1], got -0.1"),
        (["--gain", "nan"], "--gain: expected a value in [0, 100], got nan"),
        (["--rerun", "bogus"], "--rerun: expected 'spawn' or a rerun+http://HOST:PORT/proxy URL"),
        (
            ["--rerun", "rerun+http://127.0.0.1:99999/proxy"],
            "--rerun: expected a port in 1-65535 in the URL, got 'rerun+http://127.0.0.1:99999/",
        ),
        (["--rerun", "rerun+http://h:x/proxy"], "--rerun: expected a port in 1-65535 in the URL"),
        (["--rerun", "rerun+http://h:0/proxy"], "--rerun: expected a port in 1-65535 in the URL"),
        (["-o", "x" * 300], "not a usable path: File name too long"),
    ],
)
def test_bad_run_options_exit_2_and_leave_no_run_dir(models, tmp_path, capsys, args, expect):
    expert = ("--seed", "--reaction-delay", "--noise", "--gain")
    src = ["--operator", "expert"] if args[0] in expert else ["--trace", str(models["zero"])]
    if args[0] == "-o":
        args = ["-o", str(tmp_path / args[1])]
        expect = f"{tmp_path / ('x' * 300)}: {expect}"
    out = tmp_path / "r"
    line = _err(capsys, ["run", str(models["rivets"]), *src, "-o", str(out), *args])
    assert line == f"error: {expect}" or line.startswith(f"error: {expect}"), line
    assert not out.exists()


def test_a_refused_run_leaves_an_earlier_run_directory_as_it_was(models, tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", str(models["rivets"]), "--trace", str(models["zero"]), "--until", "0.2",
                 "-o", str(out)]) == 0  # fmt: skip
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert {"log.mcap", "log.rrd", "summary.json", "input.csv"} <= set(before)
    bad = tmp_path / "bad.csv"
    bad.write_text("# format: csa.trace/1\nt,ax,ay,az\n0,0,nan,0\n")
    for extra in ([], ["--log-formats", "mcap"], ["--no-logs"]):
        line = _err(capsys, ["run", str(models["rivets"]), "--trace", str(bad), *extra,
                             "-o", str(out)])  # fmt: skip
        assert "column ay" in line
        assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    capsys.readouterr()


@pytest.mark.parametrize(
    "args, expect",
    [
        (["--seed", "3"], "--seed: applies to --operator expert only"),
        (["--noise", "0.1"], "--noise: applies to --operator expert only"),
        (["--watchdog", "0.2"], "--watchdog: applies to a live --device only"),
        (["--deadman"], "--deadman: applies to a live --device only"),
        (["--profile", "devices/udp.yaml"], "--profile: applies to a live --device only"),
    ],
)
def test_options_the_input_source_never_reads_are_refused(models, tmp_path, capsys, args,
                                                          expect):  # fmt: skip
    line = _err(capsys, ["run", str(models["rivets"]), "--trace", str(models["zero"]), *args,
                         "-o", str(tmp_path / "r")])  # fmt: skip
    assert line.startswith(f"error: {expect}"), line
    assert not (tmp_path / "r").exists()


def test_watchdog_of_a_live_run_is_checked(models, tmp_path, capsys):
    for value in ("0", "-1", "nan", "inf", "61"):
        line = _err(capsys, ["run", str(models["rivets"]), "--device", "udp://127.0.0.1:9",
                             "--watchdog", value, "-o", str(tmp_path / "r")])  # fmt: skip
        assert line.startswith("error: --watchdog: expected seconds in (0, 60], got "), line
    assert not (tmp_path / "r").exists()


def test_bad_run_directories_exit_2(models, tmp_path, capsys):
    base = ["run", str(models["rivets"]), "--trace", str(models["zero"])]
    assert (
        _err(capsys, [*base, "-o", ""]) == "error: -o: expected a run directory, got an empty path"
    )
    blocker = tmp_path / "file"
    blocker.write_text("x")
    line = _err(capsys, [*base, "-o", str(blocker / "sub")])
    assert line == f"error: {blocker / 'sub'}: cannot make the run directory: Not a directory"
    line = _err(capsys, [*base, "-o", str(blocker)])  # (click's own check, one line too)
    assert line.startswith("error: Invalid value for '-o'") and "is a file" in line, line
    with pytest.raises(CsaError, match="exists and is not a directory"):
        run_task(models["rivets"], blocker, RunOptions(trace=str(models["zero"])))
    assert blocker.read_text() == "x"
    # a directory where the run writes a file: refused before the run, not a traceback
    # when the finished record cannot be renamed onto it
    # (a directory csa did not write: refused as such; with --force, by that name)
    for name in ("summary.json", "input.csv", "log.mcap"):
        run_dir = tmp_path / f"blocked-{name}"
        (run_dir / name).mkdir(parents=True)
        line = _err(capsys, [*base, "-o", str(run_dir)])
        assert "--force" in line and line.startswith(f"error: {run_dir}: "), line
        line = _err(capsys, [*base, "-o", str(run_dir), "--force"])
        assert line == (
            f"error: {run_dir / name}: is a directory where the run writes its file: "
            "remove it or choose another -o"
        )
        assert sorted(p.name for p in run_dir.iterdir()) == [name]
    run_dir = tmp_path / "blocked-log.rrd"  # not a log this run writes: no matter
    (run_dir / "log.rrd").mkdir(parents=True)
    assert main([*base, "--log-formats", "mcap", "--until", "0.2", "-o", str(run_dir),
                 "--force"]) == 0  # fmt: skip
    assert (run_dir / "summary.json").is_file()


def test_gui_without_a_display_is_one_error_line(models, tmp_path, capsys, monkeypatch):
    """pybullet's GUI ends the whole process when it cannot reach a display (exit 1,
    and the log writer's broken pipe): refused before anything starts."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    out = tmp_path / "r"
    line = _err(capsys, ["run", str(models["rivets"]), "--trace", str(models["zero"]), "--gui",
                         "-o", str(out)])  # fmt: skip
    assert line == "error: --gui: no display (DISPLAY is not set): runs are headless without --gui"
    assert not out.exists()


@pytest.mark.slow
def test_a_reused_run_directory_keeps_no_log_of_an_earlier_run(models, tmp_path):
    """--no-logs into the directory of an earlier run with logs: the old logs go (csa
    report would have read the earlier run's log beside this run's summary)."""
    out = tmp_path / "r"
    run_task(models["rivets"], out, RunOptions(trace=str(models["zero"]), until=0.3,
                                               formats=("mcap", "rrd", "ros2")))  # fmt: skip
    assert {"log.mcap", "log.rrd", "log.ros2.mcap"} <= {p.name for p in out.iterdir()}
    (out / "notes.txt").write_text("mine\n")
    run_task(models["rivets"], out, RunOptions(trace=str(models["zero"]), until=0.2, formats=()))
    assert sorted(p.name for p in out.iterdir()) == [
        ".csa-output.json", "input.csv", "notes.txt", "summary.json",
    ]  # fmt: skip


@pytest.mark.slow
def test_out_of_range_trace_is_clipped_with_a_warning(models, tmp_path, capsys):
    p = tmp_path / "big.csv"
    p.write_text("# format: csa.trace/1\nt,ax,ay,az\n0,0,0,0\n0.5,1.5,0,0\n")
    rc = main(["run", str(models["rivets"]), "--trace", str(p), "--until", "1.0",
               "--no-logs", "-o", str(tmp_path / "r")])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 0 and "warning:" in err and "clipped" in err
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["status"] == "cut"


def test_one_of_trace_or_operator(models, tmp_path, capsys):
    line = _err(capsys, ["run", str(models["rivets"]), "-o", str(tmp_path / "r")])
    assert "--trace" in line


def test_model_whose_surface_file_is_missing_is_refused(tmp_path, capsys):
    shutil.copytree(ROOT / "tasks", tmp_path / "tasks")
    shutil.copytree(ROOT / "surfaces", tmp_path / "surfaces")
    model = tmp_path / "p.model"
    learn_task(tmp_path / "tasks/polishing.yaml", model)
    (tmp_path / "surfaces/cowling.surface.yaml").unlink()
    (tmp_path / "zero.csv").write_text(ZERO)
    line = _err(capsys, ["run", str(model), "--trace", str(tmp_path / "zero.csv"),
                         "-o", str(tmp_path / "r")])  # fmt: skip
    assert line.startswith(f"error: {model}: ") and "surface file is missing" in line
    assert "cowling.surface.yaml" in line
    assert not (tmp_path / "r").exists()
    # a model moved away from its surfaces: the line says why it cannot find them
    moved = tmp_path / "elsewhere" / "l.model"
    moved.parent.mkdir()
    learn_task(tmp_path / "tasks/layup.yaml", tmp_path / "l.model")
    shutil.move(tmp_path / "l.model", moved)
    line = _err(capsys, ["run", str(moved), "--trace", str(tmp_path / "zero.csv"),
                         "-o", str(tmp_path / "r")])  # fmt: skip
    assert line.startswith(f"error: {moved}: surface.path: the surface file is missing: ")
    assert line.endswith("(the model names it by a path relative to itself: move the two "
                         "together, or run `csa learn` again)")  # fmt: skip


def synthetic_log(directory, seconds: float, **summary):
    """``directory/log.mcap`` of a synthetic corrective run (model sha256 0...0), its
    summary updated with ``summary``; returns the log's path."""
    from csa_cli.logs.logger import write_logs
    from csa_cli.logs.synthetic import synthetic_run

    run = synthetic_run(seconds)
    write_logs(directory, run.config, run.scene, run.ticks, run.events,
               {**run.summary, **summary}, formats=("mcap",))  # fmt: skip
    return directory / "log.mcap"


def test_a_log_as_trace_must_be_a_whole_csa_run_log(models, tmp_path, capsys):
    """--trace RUN/log.mcap: another MCAP, or a killed run's log, is refused."""
    other = tmp_path / "other.mcap"
    other.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 64)
    line = _err(capsys, ["run", str(models["rivets"]), "--trace", str(other),
                         "-o", str(tmp_path / "r1")])  # fmt: skip
    assert line.startswith(f"error: {other}: ")
    log = synthetic_log(tmp_path / "syn", 2.0)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(log.read_bytes()[: log.stat().st_size * 2 // 3])  # killed mid-run
    line = _err(capsys, ["run", str(models["rivets"]), "--trace", str(cut),
                         "-o", str(tmp_path / "r2")])  # fmt: skip
    assert line.startswith(f"error: {cut}: ") and "incomplete" in line
    line = _err(capsys, ["run", str(models["rivets"]), "--trace", str(tmp_path / "no.mcap"),
                         "-o", str(tmp_path / "r3")])  # fmt: skip
    assert "file not found" in line


def test_a_log_of_another_model_replays_with_a_warning(models, tmp_path, capsys):
    log = synthetic_log(tmp_path / "syn", 1.0)  # model sha256 0...0, corrective
    rc = main(["run", str(models["rivets"]), "--trace", str(log),
               "--until", "0.2", "--no-logs", "-o", str(tmp_path / "r")])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 0, err
    assert "logged with another model (sha256 000000000000..." in err
    assert "not a reproduction" in err
    assert "logged in the" not in err  # the same condition
    s = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert s["status"] == "cut" and s["source"]["trace_kind"] == "axes+positions"


def test_model_whose_surface_changed_is_refused(tmp_path, capsys):
    shutil.copytree(ROOT / "tasks", tmp_path / "tasks")
    shutil.copytree(ROOT / "surfaces", tmp_path / "surfaces")
    model = tmp_path / "p.model"
    learn_task(tmp_path / "tasks/polishing.yaml", model)
    surf = tmp_path / "surfaces/cowling.surface.yaml"
    surf.write_text(surf.read_text() + "\n# edited\n")
    (tmp_path / "zero.csv").write_text(ZERO)
    line = _err(capsys, ["run", str(model), "--trace", str(tmp_path / "zero.csv"),
                         "-o", str(tmp_path / "r")])  # fmt: skip
    assert "changed after learning" in line


@pytest.mark.slow
def test_unreachable_waypoint_stops_safely_and_keeps_the_log(tmp_path, capsys):
    import yaml

    doc = yaml.safe_load((ROOT / "tasks/rivets.yaml").read_text())
    far = [1.5, 0.0, 0.3]  # out of the Panda's reach
    doc["segments"][0]["waypoints"][1]["position"] = far
    doc["segments"][1]["waypoints"][0]["position"] = far
    shutil.copytree(ROOT / "surfaces", tmp_path / "surfaces")
    (tmp_path / "tasks").mkdir()
    (tmp_path / "tasks/far.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    learn_task(tmp_path / "tasks/far.yaml", tmp_path / "far.model")
    (tmp_path / "zero.csv").write_text(ZERO)
    out = tmp_path / "run"
    line = _err(capsys, ["run", str(tmp_path / "far.model"), "--trace",
                         str(tmp_path / "zero.csv"), "-o", str(out)], code=3)  # fmt: skip
    assert "unreachable" in line
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "stopped" and s["ticks"] > 0
    data = read_run(out)
    assert data.n_ticks == s["ticks"] and data.summary["status"] == "stopped"
    # --json: the stopped run's summary on stdout, the error line on stderr
    rc = main(["run", str(tmp_path / "far.model"), "--trace", str(tmp_path / "zero.csv"),
               "-o", str(tmp_path / "run2"), "--json", "--no-logs"])  # fmt: skip
    cap = capsys.readouterr()
    assert rc == 3 and cap.err.startswith("error: ") and "unreachable" in cap.err
    printed = json.loads(cap.out)
    s2 = json.loads((tmp_path / "run2" / "summary.json").read_text())
    assert printed["status"] == "stopped" and printed["ticks"] == s2["ticks"] == s["ticks"]
    assert printed == {k: v for k, v in s2.items() if k != "config"}


class _StepHook:
    """A robot cell whose ``n``-th step calls ``hook`` (before the step when
    ``before``), otherwise the simulated cell it wraps."""

    def __init__(self, cell, n, hook, before=False):
        self._cell, self._n, self._hook, self._before, self._k = cell, n, hook, before, 0
        self.has_gripper = cell.has_gripper

    def __getattr__(self, name):
        return getattr(self._cell, name)

    def step(self):
        self._k += 1
        if self._before and self._k == self._n:
            self._hook()
        state = self._cell.step()
        if not self._before and self._k == self._n:
            self._hook()
        return state


def _hooked_cell(model_path, n, hook, before=False):
    from csa_cli.sim.robot_cell import build_cell

    return _StepHook(build_cell(load_model(model_path), False, 1e-3), n, hook, before)


@pytest.mark.slow
@pytest.mark.parametrize("writer", ["process", "inline"])
def test_ctrl_c_still_writes_a_readable_record(models, tmp_path, writer):
    def interrupt():
        raise KeyboardInterrupt

    # Ctrl-C as Python raises it, in the middle of tick 500 (t = 0.5 s): its input row
    # written, its physics step not
    cell = _hooked_cell(models["rivets"], 501, interrupt, before=True)
    opts = RunOptions(trace=str(models["zero"]), log_writer=writer)
    with pytest.raises(KeyboardInterrupt):
        run_task(models["rivets"], tmp_path / "int", opts, cell=cell)
    s = json.loads((tmp_path / "int" / "summary.json").read_text())
    assert s["status"] == "interrupted" and s["ticks"] == 500
    data = read_run(tmp_path / "int")
    assert data.complete and data.n_ticks == s["ticks"]
    assert data.summary["status"] == "interrupted"
    # the interrupted tick read its input: input.csv has it, the log does not
    assert len(read_trace(tmp_path / "int" / "input.csv").t) == 501


def test_ctrl_c_in_the_loop_waits_for_the_tick_a_second_interrupts_at_once():
    import signal

    from csa_cli import run as R

    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        outcome = R.Outcome()
        with outcome:
            outcome.stop_at_tick()
            os.kill(os.getpid(), signal.SIGINT)  # first: noted, the tick goes on
            assert outcome.interrupt_requested
            with pytest.raises(KeyboardInterrupt):
                os.kill(os.getpid(), signal.SIGINT)  # second: at once
                time.sleep(1.0)  # (the handler runs before this returns)
        # Python's own handler is back once the loop's block ends
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
        # Ctrl-C during the last tick: the run is whole, and still interrupted
        outcome = R.Outcome()
        with outcome:
            outcome.stop_at_tick()
            os.kill(os.getpid(), signal.SIGINT)
        assert outcome.status == "interrupted"
        with pytest.raises(KeyboardInterrupt):
            outcome.reraise({})
        # a caller's own SIGINT handler is left alone
        seen = []
        signal.signal(signal.SIGINT, lambda *a: seen.append(1))
        outcome = R.Outcome()
        with outcome:
            outcome.stop_at_tick()
            os.kill(os.getpid(), signal.SIGINT)
        assert seen == [1] and not outcome.interrupt_requested
        assert outcome.status == "completed"
    finally:
        signal.signal(signal.SIGINT, before)


@pytest.mark.slow
@pytest.mark.parametrize("condition", ["corrective", "divisible", "manual"])
def test_sigint_mid_tick_ends_logs_input_and_summary_on_the_same_tick(
    models, tmp_path, condition, monkeypatch
):
    """A real SIGINT arriving inside a tick (from the input read, after the tick's input
    row is written): the tick finishes, the next one does not start, and log.mcap,
    input.csv and summary.json all hold the same ticks."""
    import signal

    from csa_cli import run as R

    real = R._source

    def signalling(run, condition, cell):
        # the signal comes from the input read of tick 500 (t = 0.5 s), after its row
        src = real(run, condition, cell)
        read = src.read

        def read_then_signal(t):
            sample = read(t)
            if abs(t - 0.5) < 1e-9:
                os.kill(os.getpid(), signal.SIGINT)
            return sample

        src.read = read_then_signal
        return src

    monkeypatch.setattr(R, "_source", signalling)
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        out = tmp_path / "sig"
        if condition == "corrective":
            opts = RunOptions(trace=str(models["zero"]))
        else:
            opts = RunOptions(condition=condition, operator="expert")
        with pytest.raises(KeyboardInterrupt):
            run_task(models["rivets"], out, opts)
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, before)
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted" and s["ticks"] == 501  # t = 0 .. 0.5 s, whole
    data = read_run(out)
    assert data.complete and data.n_ticks == s["ticks"]
    assert len(read_trace(out / "input.csv").t) == s["ticks"]


@pytest.mark.slow
def test_sigint_to_a_real_run_closes_the_logs_with_the_summary(models, tmp_path):
    """A terminal's Ctrl-C: SIGINT to the run's process group, as a terminal sends it to
    its foreground group (the log writer runs in a session of its own and only stops
    when the run closes the logs)."""
    import signal

    out = tmp_path / "sigint"
    proc = subprocess.Popen(
        [sys.executable, "-m", "csa_cli.cli", "run", str(models["layup"]), "--trace",
         str(models["zero"]), "-o", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, process_group=0,
        # as from a terminal: a shell's background job (CI under nohup ... &) starts with
        # SIGINT ignored, which Python then keeps, and the run would never see Ctrl-C
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    # a few blocks into the loop: the log grows a chunk (~1000 ticks) at a time; the
    # file itself appears before the loop starts (the writer starts before the set-up,
    # which on a fresh checkout includes compiling the controller)
    deadline = time.monotonic() + 120
    sizes = {0}
    while len(sizes) < 5 and time.monotonic() < deadline and proc.poll() is None:
        if (out / "log.mcap").exists():
            sizes.add((out / "log.mcap").stat().st_size)
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)  # the run's group: the writer is not in it
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "interrupted" and s["ticks"] > 1000
    data = read_run(out)
    assert data.complete and data.n_ticks == s["ticks"]
    assert data.summary["status"] == "interrupted"


@pytest.mark.slow
@pytest.mark.parametrize("where", ["process", "inline"])
@pytest.mark.parametrize(
    "name, reason",
    [
        ("log.mcap", "FileNotFoundError: No such file or directory"),
        ("log.rrd", "OSError: cannot create the file: No such file or directory"),  # (rerun's)
    ],
)
def test_a_log_that_cannot_be_written_is_one_error_line(
    models, tmp_path, capsys, where, name, reason
):
    out = tmp_path / "nolog"
    out.mkdir()
    # the writer cannot create its file: a link into a directory that does not exist (a
    # directory in its place is refused before the run: test_bad_run_directories_exit_2)
    (out / name).symlink_to(tmp_path / "missing" / name)
    write_marker(out, "run", [name])  # (as an earlier run's: csa's to replace)
    line = _err(capsys, ["run", str(models["rivets"]), "--trace", str(models["zero"]),
                         "--until", "3", "-o", str(out), "--log-writer", where])  # fmt: skip
    prefix = "log writer: " if where == "process" else ""
    assert line.startswith(f"error: {out / name}: {prefix}cannot write the log: {reason}"), line
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "crashed" and s["error"] == line.removeprefix("error: ")


def test_a_full_disk_under_input_csv_is_one_error_line_and_the_summary_says_so(
    models, tmp_path, capsys, monkeypatch
):
    from csa_cli.devices import trace as T

    real_init = T.TraceWriter.__init__

    def init(self, *a, **kw):
        real_init(self, *a, **kw)
        self._f = FullDisk(self._f)

    monkeypatch.setattr(T.TraceWriter, "__init__", init)
    out = tmp_path / "r"
    line = _err(capsys, ["run", str(models["rivets"]), "--trace", str(models["zero"]),
                         "--until", "2", "--no-logs", "-o", str(out)])  # fmt: skip
    assert line == f"error: {out / 'input.csv'}: cannot write the file: No space left on device"
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "crashed" and s["error"] == line.removeprefix("error: ")
    # input.csv is written in place: it keeps what reached the disk (here its head)
    assert sorted(p.name for p in out.iterdir()) == [
        ".csa-output.json",
        "input.csv",
        "summary.json",
    ]
    assert (out / "input.csv").read_text().startswith("# format: csa.trace/1\n")
    assert s["input_time_s"] is None


def test_logs_inline_where_the_run_may_use_one_cpu(monkeypatch):
    from csa_cli.run import logs_inline

    for cpus, inline in (({0}, True), ({0, 1}, False), ({3}, True)):
        monkeypatch.setattr(os, "sched_getaffinity", lambda _pid, c=cpus: c)
        assert logs_inline(RunOptions(trace="t.csv")) is inline
        assert logs_inline(RunOptions(device="udp://127.0.0.1:9")) is False  # live: never
        assert logs_inline(RunOptions(trace="t.csv", log_writer="inline")) is True
        assert logs_inline(RunOptions(trace="t.csv", log_writer="process")) is False


@pytest.mark.parametrize(
    "args, expect",
    [
        (["--log-writer", "sideways"], "--log-writer: expected one of auto, process, inline"),
        (["--log-writer", "inline", "--device", "udp://127.0.0.1:9"], "--log-writer: a live run"),
    ],
)
def test_bad_log_writer_exit_2(models, tmp_path, capsys, args, expect):
    src = [] if "--device" in args else ["--trace", str(models["zero"])]
    out = tmp_path / "r"
    line = _err(capsys, ["run", str(models["rivets"]), *src, "-o", str(out), *args])
    assert expect in line
    assert not out.exists()


@pytest.mark.slow
def test_inline_logs_are_the_writer_process_logs(models, tmp_path, started_writers):
    """--log-writer inline writes the same logs in the run's own process: every tick
    field, event, the config and the summary (wall-clock fields aside), and no writer
    process is started."""
    runs = {}
    for where in ("process", "inline"):
        opts = RunOptions(trace=str(models["zero"]), until=2.5, log_writer=where)
        runs[where] = run_task(models["rivets"], tmp_path / where / "run", opts)
    assert len(started_writers) == 1  # the process run's only
    a, b = (read_run(tmp_path / w / "run") for w in ("process", "inline"))
    assert a.complete and b.complete and a.n_ticks == b.n_ticks == runs["inline"]["ticks"]
    assert a.ticks.keys() == b.ticks.keys()
    for name in a.ticks:
        x, y = np.asarray(a.ticks[name]), np.asarray(b.ticks[name])
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), name
    assert a.config == b.config
    assert [(e.t, e.name, e.detail) for e in a.events] == [
        (e.t, e.name, e.detail) for e in b.events
    ]
    wall = {"wall_time_s", "real_time_factor", "timing_us_per_tick", "finished_at"}
    assert {k: v for k, v in a.summary.items() if k not in wall} == {
        k: v for k, v in b.summary.items() if k not in wall
    }
    assert (tmp_path / "inline" / "run" / "log.rrd").stat().st_size > 0


@pytest.mark.slow
def test_cli_run_real_subprocess_json(models, tmp_path):
    out = tmp_path / "sub"
    proc = subprocess.run(
        [sys.executable, "-m", "csa_cli.cli", "run", str(models["rivets"]), "--trace",
         str(models["zero"]), "--until", "1.5", "--no-logs", "-o", str(out), "--json"],
        capture_output=True, text=True, check=False, env={**os.environ, "PYTHONHASHSEED": "0"},
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    s = json.loads(proc.stdout)  # stdout carries only the JSON (no pybullet banner)
    assert s["status"] == "cut" and s["task"] == "rivets" and s["ticks"] == 1500


def test_the_log_of_a_run_that_ended_early_is_not_replayed(models, tmp_path, capsys):
    """Its last tick read its input (input.csv has it) but was never logged."""
    log = synthetic_log(tmp_path / "syn", 0.5, status="stopped")
    line = _err(capsys, ["run", str(models["rivets"]), "--trace", str(log),
                         "-o", str(tmp_path / "r")])  # fmt: skip
    assert line.startswith(f"error: {log}: the run ended stopped") and "input.csv" in line


def test_logs_that_fail_to_close_make_the_summary_say_crashed(tmp_path):
    from csa_cli.run import write_record

    class Failing:
        def close(self, summary):
            raise CsaError("log.mcap", "log writer: disk full")

    summary = {"status": "completed", "error": None}
    with pytest.raises(CsaError):
        write_record(tmp_path, summary, Failing())
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["status"] == "crashed" and s["error"] == "log.mcap: log writer: disk full"


@pytest.mark.slow
def test_ticks_packed_in_batches_all_reach_the_log_and_a_refused_one_is_a_crash(
    models, tmp_path, monkeypatch
):
    """The loop packs its ticks into the logs LOG_BATCH at a time (RunLoop.flush_logs):
    a run cut between two batches still logs every tick, each event lands after the
    rows before it; a row the logs refuse while the last ticks are packed makes the run
    ``crashed``, with the summary written and the error raised."""
    from csa_cli.logs.logger import RunLogger
    from csa_cli.loop.loop import LOG_BATCH

    until = (3 * LOG_BATCH + 5) * 1e-3  # not a whole number of batches
    out = tmp_path / "cut"
    s = run_task(models["rivets"], out, RunOptions(trace=str(models["zero"]), until=until,
                                                   formats=("mcap",)))  # fmt: skip
    data = read_run(out)
    assert s["status"] == "cut" and data.n_ticks == s["ticks"] == 3 * LOG_BATCH + 5
    assert np.array_equal(data.ticks["t"], np.arange(s["ticks"]) * 1e-3)
    # the run's start events come at t = 0, before any row; none is out of order
    assert [e.t for e in data.events] == sorted(e.t for e in data.events)

    real = RunLogger.ticker

    def refusing(self, names):
        log_tick = real(self, names)

        def bad_at_the_end(*values):
            if values[0] >= until - 2e-3:
                raise ValueError("tick field flags: refused")
            return log_tick(*values)

        return bad_at_the_end

    monkeypatch.setattr(RunLogger, "ticker", refusing)
    out = tmp_path / "refused"
    with pytest.raises(ValueError, match="refused"):
        run_task(models["rivets"], out, RunOptions(trace=str(models["zero"]), until=until,
                                                   formats=("mcap",)))  # fmt: skip
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "crashed" and "ValueError: tick field flags: refused" in s["error"]
