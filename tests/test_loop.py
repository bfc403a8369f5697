"""The run loop over its interfaces: a fake robot cell, and a fourth condition written as
docs/conditions.md says (a blended shared-control arbitration), run by ``run_task``
without any change to the loop."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from conftest import ROOT

from csa_cli import conditions
from csa_cli.conditions.base import FREE_VARIABLES, NAN3, Action, Condition
from csa_cli.core import executor as E
from csa_cli.files.model_file import load_model
from csa_cli.learn import learn_task, model_surface
from csa_cli.loop.cell import RobotCell, TrackedHand
from csa_cli.report.runs import read_run
from csa_cli.run import RunOptions, run_task


@pytest.fixture(scope="module")
def polishing(tmp_path_factory):
    d = tmp_path_factory.mktemp("loop")
    learn_task(ROOT / "tasks" / "polishing.yaml", d / "polishing.model")
    (d / "zero.csv").write_text("# format: csa.trace/1\nt,ax,ay,az,buttons\n0.0,0,0,0,0\n")
    (d / "push.csv").write_text(
        "# format: csa.trace/1\nt,ax,ay,az,buttons\n0.0,0,0,0,0\n1.0,0.5,0,0,0\n2.0,0,0,0,0\n"
    )
    return d


class FakeState:
    """A point robot's measured state: where it was told to be, with the force it was
    told to press (perfect tracking)."""

    def __init__(self, t, pos, quat, force):
        self.t, self.tcp_pos, self.tcp_quat, self._force = t, pos, quat, force
        self.q = self.dq = self.tau = np.zeros(7)
        self.wrench_world = np.zeros(6)

    def normal_force(self, normal) -> float:
        return self._force


class FakeCell:
    """A :class:`RobotCell` that follows every command exactly and records it."""

    has_gripper = False

    def __init__(self, dt=1e-3):
        self.dt, self.t, self.commands, self.closed = dt, 0.0, [], False
        self._pos, self._quat, self._force = np.zeros(3), np.array([0, 0, 0, 1.0]), 0.0

    def link_names(self):
        return ()

    def start(self, position, orientation):
        self._pos, self._quat = np.asarray(position), np.asarray(orientation)
        return FakeState(0.0, self._pos, self._quat, 0.0)

    def command(self, action) -> bool:
        self.commands.append(action)
        self._pos, self._quat = action.position, action.orientation
        self._force = action.force_setpoint if action.mode == "surface" else 0.0
        return False

    def step(self):
        self.t += self.dt
        return FakeState(self.t, self._pos, self._quat, self._force)

    def gripper(self, close):
        raise AssertionError("no gripper")

    def held_position(self):
        return None

    def link_poses(self):
        return None

    def close(self):
        self.closed = True


def test_the_cells_implement_the_interface():
    assert isinstance(FakeCell(), RobotCell)
    assert isinstance(TrackedHand(1e-3), RobotCell)
    from csa_cli.sim.robot_cell import PybulletCell

    methods = ("start", "command", "step", "gripper", "held_position", "link_names",
               "link_poses", "close")  # fmt: skip
    missing = [m for m in methods if not hasattr(PybulletCell, m)]
    assert not missing


def _offline(model_path, until=None):
    """The executor run on its own, fed back the force a perfect cell would measure."""
    model = load_model(model_path)
    surface = model_surface(model)
    cfg = E.ExecutorConfig(dt=1e-3, input_rotation=model.task.input_rotation,
                           edge_margin=model.task.edge_margin)  # fmt: skip
    ex = E.Executor(E.plans_from_model(model), surface, cfg)
    cmds, f = [], 0.0
    while not ex.done and (until is None or len(cmds) < round(until * 1000)):
        cmd = ex.tick((0.0, 0.0, 0.0), f)
        cmds.append(cmd)
        f = cmd.force_setpoint if cmd.mode == "surface" else 0.0
    return cmds


@pytest.mark.slow
def test_the_loop_passes_the_executors_commands_to_the_cell_unchanged(polishing, tmp_path):
    cell = FakeCell()
    s = run_task(polishing / "polishing.model", tmp_path / "r",
                 RunOptions(trace=str(polishing / "zero.csv"), formats=()), cell=cell)  # fmt: skip
    want = _offline(polishing / "polishing.model")
    assert s["status"] == "completed" and s["ticks"] == len(want) == len(cell.commands)
    assert cell.closed
    got = np.array([c.position for c in cell.commands])
    assert np.array_equal(got, np.array([c.position for c in want]))
    f_got = np.array([c.force_setpoint for c in cell.commands])
    assert np.array_equal(f_got, np.array([c.force_setpoint for c in want]))
    assert s["quality"] is not None  # (the fake presses as told: the score is computed)


@conditions.register
class Blended(Condition):
    """A blended shared-control arbitration: the nominal path, plus the operator's axes
    as a position offset of up to ``reach`` metres, weighted by ``alpha``; on a surface
    the nominal alone. The example of docs/conditions.md."""

    name = "blended-test"
    input_kind = "axes"
    alpha, reach = 0.5, 0.02

    def __init__(self, run):
        super().__init__(run)
        self.executor = E.Executor(run.plans, run.surface, run.executor_config())
        self.rin = np.asarray(run.task.input_rotation, dtype=float)
        self.force = 0.0

    def start_pose(self):
        cmd = self.executor.tick()
        self.executor.reset()
        return cmd.position, cmd.orientation

    def step(self, t, sample, hold):
        cmd = self.executor.tick((0.0, 0.0, 0.0), self.force)
        if cmd.mode == "surface":
            return cmd
        offset = self.alpha * self.reach * (self.rin @ np.asarray(sample.axes))
        pos = cmd.position + offset
        return Action("free", pos, cmd.orientation, None, 0.0, cmd.velocity, cmd.events,
                      cmd.flags, cmd.segment, {"nominal": cmd})  # fmt: skip

    def measured_force(self, action, state):
        self.force = state.normal_force(action.normal) if action.mode == "surface" else 0.0
        return self.force

    def done(self, t):
        return "completed" if self.executor.done else None

    def log_row(self, a, sample):
        nominal = a.extra["nominal"].position if a.mode == "free" else a.position
        return (a.segment, self.run.plans[a.segment].name, a.mode, math.nan, 0, math.nan,
                sample.axes, sample.buttons, sample.stale, NAN3, FREE_VARIABLES, nominal,
                a.position, a.position, nominal, a.force_setpoint, NAN3)  # fmt: skip

    def input_time(self, out):
        return {"input_time_s": None, "input_threshold": None}


def test_a_new_condition_is_one_class_and_the_loop_runs_it(polishing, tmp_path):
    assert "blended-test" in conditions.names()
    cell = FakeCell()
    out = tmp_path / "blend"
    s = run_task(polishing / "polishing.model", out,
                 RunOptions(condition="blended-test", trace=str(polishing / "push.csv"),
                            until=2.5, formats=("mcap",)), cell=cell)  # fmt: skip
    assert s["status"] == "cut" and s["condition"] == "blended-test" and s["ticks"] == 2500
    want = _offline(polishing / "polishing.model", until=2.5)
    got = np.array([c.position for c in cell.commands])
    nominal = np.array([c.position for c in want])
    rin = np.asarray(load_model(polishing / "polishing.model").task.input_rotation)
    pushed = 0.5 * 0.02 * (rin @ np.array([0.5, 0.0, 0.0]))
    k = np.arange(2500) * 1e-3
    on = (k >= 1.0) & (k < 2.0)
    assert np.allclose(got[on] - nominal[on], pushed, atol=1e-12)
    assert np.array_equal(got[~on], nominal[~on])
    log = read_run(out)
    assert log.n_ticks == 2500 and np.array_equal(log.ticks["commanded_position"], got)
    assert json.loads((out / "summary.json").read_text())["config"]["condition"] == "blended-test"


def test_a_bundled_name_cannot_be_taken():
    class Again(Blended):
        name = "corrective"

    with pytest.raises(ValueError, match="bundled"):
        conditions.register(Again)
