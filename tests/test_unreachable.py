"""A run whose drawn variability makes the task unreachable (issue 20, "Bad input")
ends ``stopped`` with the reason, and its logs are kept and readable."""

from __future__ import annotations

import json

import numpy as np
import pytest

from csa_cli.errors import ExecutionError
from csa_cli.learn import learn_task
from csa_cli.run import RunOptions, run_task

#: A probe task whose nominal point is within the Panda's reach (tool horizontal, 0.86 m
#: from the shoulder) while its real point, drawn 9-10 cm further out and up, is beyond
#: it (0.99 m; the reach bound with the pad is 0.963 m): the simulated operator, which
#: corrects towards the real point, commands the arm out of reach.
TASK = """\
format: csa.task/2
name: reach
description: Touch a point near the edge of the arm's reach; its real position is drawn beyond it.
tool:
  name: pad
control_rate: 1000
segments:
- name: approach
  mode: free
  waypoints:
  - {t: 0.0, position: [0.5, 0.0, 0.5], orientation: [0.0, 0.7071068, 0.0, 0.7071068]}
  - {t: 2.0, position: [0.75, 0.0, 0.62]}
  corrections: {scale: {x: 0.1, y: 0.1, z: 0.1}}
- name: touch
  mode: free
  waypoints:
  - {t: 0.0, position: [0.75, 0.0, 0.62]}
  - {t: 1.5, position: [0.8, 0.0, 0.65]}
  corrections: {scale: {x: 0.1, y: 0.1, z: 0.1}}
variability:
- name: far_point
  kind: target_offset
  target: [0.8, 0.0, 0.65]
  offset: {uniform: {low: [0.09, 0.0, 0.09], high: [0.1, 0.0, 0.1]}}
  segments: [touch]
"""
#: The tool pointing down, the real point drawn 9-10 cm farther out than the nominal
#: one (0.84 m from the shoulder): inside the reach sphere, but beyond where the arm can
#: take the tool pointing down. The tool falls short of its command and stays there.
STALL_TASK = """\
format: csa.task/2
name: stall
description: Touch a point far out with the tool pointing down; the real point is drawn farther.
tool:
  name: pad
control_rate: 1000
segments:
- name: approach
  mode: free
  waypoints:
  - {t: 0.0, position: [0.45, 0.0, 0.35], orientation: [1.0, 0.0, 0.0, 0.0]}
  - {t: 2.0, position: [0.70, 0.0, 0.30]}
  corrections: {scale: {x: 0.1, y: 0.1, z: 0.1}}
- name: touch
  mode: free
  waypoints:
  - {t: 0.0, position: [0.70, 0.0, 0.30]}
  - {t: 2.5, position: [0.74, 0.0, 0.30]}
  - {t: 4.0, position: [0.74, 0.0, 0.30]}
  corrections: {scale: {x: 0.1, y: 0.1, z: 0.1}}
variability:
- name: far_point
  kind: target_offset
  target: [0.74, 0.0, 0.30]
  offset: {uniform: {low: [0.09, 0.0, 0.0], high: [0.1, 0.0, 0.0]}}
  segments: [touch]
"""
ZERO = "# format: csa.trace/1\nt,ax,ay,az,buttons\n0.0,0,0,0,0\n"


@pytest.mark.slow
def test_a_drawn_target_out_of_reach_stops_the_run_with_the_reason_and_keeps_the_log(tmp_path):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    from csa_cli.logs import schema as S

    (tmp_path / "reach.yaml").write_text(TASK)
    (tmp_path / "zero.csv").write_text(ZERO)
    model = tmp_path / "reach.model"
    learn_task(tmp_path / "reach.yaml", model)
    # the nominal task is reachable: without corrections it completes
    nominal = run_task(model, tmp_path / "zero", RunOptions(trace=str(tmp_path / "zero.csv"),
                                                            formats=()))  # fmt: skip
    assert nominal["status"] == "completed"
    out = tmp_path / "expert"
    with pytest.raises(ExecutionError) as caught:
        run_task(model, out, RunOptions(operator="expert", trial=1, formats=("mcap",)))
    s = caught.value.run_summary
    assert s["status"] == "stopped" and 0 < s["ticks"] < nominal["ticks"]
    assert s["variability"]["far_point"]["offset"][0] >= 0.09  # the draw is recorded
    # the reason: the segment, the commanded point and why it cannot be reached
    err = s["error"]
    assert "segment touch" in err and "unreachable" in err
    assert "the commanded TCP point [" in err and "from the shoulder" in err
    # the log is whole, and the mcap library reads every message of it
    seen: dict[str, int] = {}
    with open(out / "log.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_summary() is not None  # finished: its summary section written
        for _sch, ch, msg in reader.iter_messages(log_time_order=False):
            seen[ch.topic] = seen.get(ch.topic, 0) + 1
            if ch.topic == S.TOPIC_SUMMARY:
                logged = json.loads(msg.data)
        f.seek(0)
        ticks = [m for *_, m in make_reader(f, decoder_factories=[DecoderFactory()])
                 .iter_decoded_messages(topics=[S.TOPIC_TICK])]  # fmt: skip
    assert seen[S.TOPIC_TICK] == len(ticks) == s["ticks"]
    assert seen[S.TOPIC_SUMMARY] == seen[S.TOPIC_CONFIG] == 1
    assert ticks[-1].segment == 1  # it stopped in the touch segment
    assert ticks[-1].t == pytest.approx((s["ticks"] - 1) / 1000)
    assert logged["complete"] and logged["n_ticks"] == s["ticks"]
    assert logged["summary"]["status"] == "stopped" and logged["summary"]["error"] == err


@pytest.mark.slow
def test_a_drawn_target_the_arm_cannot_take_the_tool_to_stops_the_run(tmp_path):
    """Inside the reach sphere but out of the arm's workspace for the tool's
    orientation: the tool stays short of its command, and the cell stops the run
    instead of letting it complete with the tool elsewhere."""
    from csa_cli.report.runs import read_run
    from csa_cli.sim.robot_cell import STALL_DISTANCE_M, STALL_TIME_S

    (tmp_path / "stall.yaml").write_text(STALL_TASK)
    (tmp_path / "zero.csv").write_text(ZERO)
    model = tmp_path / "stall.model"
    learn_task(tmp_path / "stall.yaml", model)
    nominal = run_task(model, tmp_path / "zero", RunOptions(trace=str(tmp_path / "zero.csv"),
                                                            formats=("mcap",)))  # fmt: skip
    assert nominal["status"] == "completed"
    ticks = read_run(tmp_path / "zero").ticks
    err = np.linalg.norm(ticks["commanded_position"] - ticks["tool_position"], axis=1)
    assert err.max() < 0.1 * STALL_DISTANCE_M  # the nominal task is followed closely
    out = tmp_path / "expert"
    with pytest.raises(ExecutionError) as caught:
        run_task(model, out, RunOptions(operator="expert", trial=1, formats=("mcap",)))
    s = caught.value.run_summary
    assert s["status"] == "stopped" and s["error"].count("segment touch") == 1
    assert "the arm cannot reach it" in s["error"] and "the commanded TCP point [" in s["error"]
    ticks = read_run(out).ticks
    assert len(ticks["t"]) == s["ticks"]
    err = np.linalg.norm(ticks["commanded_position"] - ticks["tool_position"], axis=1)
    n_far = int(round(STALL_TIME_S * 1000))
    assert (err[-n_far:] > STALL_DISTANCE_M * 0.9).all()  # it had stalled, not jumped
    commanded = ticks["commanded_position"][-1]
    assert np.linalg.norm(commanded - [0.0, 0.0, 0.333]) < 0.9  # well inside the sphere
