"""Tasks as data: the two bundled tasks written in csa.task/2 alone (datums, sanding)
fail their scores without input and are passed by the simulated operators, which read
only the drawn variability; the corrective operator redoes a region it missed.
(The three study tasks are checked the same way in test_run.py and test_baselines.py.)"""

from __future__ import annotations

import pytest
from conftest import ROOT
from test_run import check_invariants

from csa_cli.files.task_file import load_task
from csa_cli.learn import learn_task
from csa_cli.operators.expert import ExpertConfig
from csa_cli.run import RunOptions, run_task

NEW_TASKS = ("datums", "sanding")
ZERO = "# format: csa.trace/1\nt,ax,ay,az,buttons\n0.0,0,0,0,0\n"


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    d = tmp_path_factory.mktemp("task_data")
    out = {}
    for name in (*NEW_TASKS, "polishing"):
        learn_task(ROOT / "tasks" / f"{name}.yaml", d / f"{name}.model")
        out[name] = d / f"{name}.model"
    (d / "zero.csv").write_text(ZERO)
    out["zero"] = d / "zero.csv"
    return out


def test_the_new_tasks_declare_their_variability_and_measures():
    for name in NEW_TASKS:
        task = load_task(ROOT / "tasks" / f"{name}.yaml")
        assert task.format == "csa.task/2" and not task.scenario
        assert task.variability and task.quality
    kinds = {v.kind for v in load_task(ROOT / "tasks" / "sanding.yaml").variability}
    assert "part_pose" in kinds  # the real part differs from its model


@pytest.mark.slow
@pytest.mark.parametrize("trial", [1, 2])
@pytest.mark.parametrize("name", NEW_TASKS)
def test_zero_input_fails_the_corrective_operator_passes(models, tmp_path, name, trial):
    zero = run_task(models[name], tmp_path / "zero",
                    RunOptions(trace=str(models["zero"]), trial=trial, formats=()))  # fmt: skip
    expert = run_task(models[name], tmp_path / "expert", RunOptions(operator="expert", trial=trial))
    assert zero["status"] == expert["status"] == "completed"
    assert zero["passed"] is False and expert["passed"] is True
    assert zero["variability"] == expert["variability"]  # the same draw for the same trial
    check_invariants(tmp_path / "expert", models[name], expert)


@pytest.mark.slow
@pytest.mark.parametrize("name", NEW_TASKS)
def test_the_divisible_operator_passes(models, tmp_path, name):
    s = run_task(models[name], tmp_path / "div",
                 RunOptions(condition="divisible", operator="expert", formats=()))  # fmt: skip
    assert s["status"] == "completed" and s["passed"] is True, s["quality"]


@pytest.mark.slow
def test_a_region_missed_for_a_late_reaction_is_redone(models, tmp_path):
    """Seen late (no anticipation, 0.7 s to react), the marked region's first passage is
    not pressed for; where the segment can reverse (gamma 1.9) the operator runs back
    over it and redoes it slowly, pressing for its force: the region is cleared."""
    late = {"reaction_delay": 0.7, "anticipation": 0.0}
    no_redo = run_task(models["polishing"], tmp_path / "no_redo", RunOptions(
        operator="expert", expert=ExpertConfig(**late, redo_fraction=0.0), formats=()))  # fmt: skip
    redo = run_task(models["polishing"], tmp_path / "redo", RunOptions(
        operator="expert", expert=ExpertConfig(**late), formats=("mcap",)))  # fmt: skip
    assert no_redo["quality"]["marked_cleared"] < 0.5
    assert redo["quality"]["marked_cleared"] >= 0.95
    assert redo["total_time_s"] > no_redo["total_time_s"] + 1.0  # it went back
    from csa_cli.report.runs import read_run

    ticks = read_run(tmp_path / "redo").ticks
    assert (ticks["direction"] < 0).sum() > 100  # the task ran backward
