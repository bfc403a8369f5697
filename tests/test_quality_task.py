"""A csa.task/2 task's declared quality, end to end: learned and run with zero input, its
measures and the general ones in summary.json; a task without measures; csa learn's
exit 2 on a bad quality block."""

from __future__ import annotations

import json

import pytest
import yaml
from conftest import ROOT

from csa_cli.cli import main

ZERO = "# format: csa.trace/1\nt,ax,ay,az,buttons\n0.0,0.0,0.0,0.0,0\n"
VARIABILITY = [
    {"name": "spot", "kind": "region", "center_uv": [0.55, 0.5], "radius_uv": 0.02,
     "force": 8.0},
    {"name": "far", "kind": "region", "center_uv": [0.2, 0.2], "radius_uv": 0.02, "force": 8.0},
    {"name": "hole", "kind": "target_offset", "target": [0.5, 0.0, 0.2],
     "offset": [0.001, 0.0, 0.0], "segments": ["approach"]},
]  # fmt: skip
QUALITY = [
    {"name": "spot_worked", "kind": "region_work", "region": "spot", "work": 1e-4,
     "pass": {"min_fraction": 0.5}},
    {"name": "far_worked", "kind": "region_work", "region": "far", "work": 1e-4,
     "pass": {"min_fraction": 0.5}},
    {"name": "peak", "kind": "peak_force", "pass": {"max": 100.0}},
    {"name": "deviation_mm", "kind": "path_deviation", "segments": ["press"],
     "pass": {"max": 5.0}},
]  # fmt: skip


def task_doc(quality=None):
    """A press on the bundled plate: an approach, a pass along u with the pad on."""
    doc = {
        "format": "csa.task/2",
        "name": "press",
        "surface": str(ROOT / "surfaces" / "plate.surface.yaml"),
        "workpiece": {"mesh": str(ROOT / "surfaces" / "plate.stl"), "position": [0.5, 0.0, 0.15]},
        "tool": {"name": "pad"},
        "segments": [
            {"name": "approach", "mode": "free",
             "waypoints": [{"t": 0.0, "on_surface": {"uv": [0.5, 0.5], "standoff": 0.08}},
                           {"t": 1.0, "on_surface": {"uv": [0.5, 0.5], "standoff": 0.0}}]},
            {"name": "press", "mode": "surface", "events": {"start": ["tool_on"]},
             "waypoints": [{"t": 0.0, "uv": [0.5, 0.5], "force": 5.0},
                           {"t": 1.5, "uv": [0.6, 0.5], "force": 5.0}]},
        ],
        "variability": VARIABILITY,
    }  # fmt: skip
    if quality is not None:
        doc["quality"] = quality
    return doc


def learn_and_run(tmp_path, doc, tag):
    task, model, out = tmp_path / f"{tag}.yaml", tmp_path / f"{tag}.model", tmp_path / tag
    task.write_text(yaml.safe_dump(doc, sort_keys=False))
    assert main(["learn", "--allow-outside", str(task), "-o", str(model)]) == 0
    trace = tmp_path / "zero.csv"
    trace.write_text(ZERO)
    assert main(["run", str(model), "--trace", str(trace), "--no-logs", "-o", str(out)]) == 0
    return json.loads((out / "summary.json").read_text())


def test_a_declared_quality_block_is_scored_in_the_summary(tmp_path):
    s = learn_and_run(tmp_path, task_doc(QUALITY), "press")
    assert s["status"] == "completed"
    q = s["quality"]
    assert list(q) == ["spot_worked", "far_worked", "peak", "deviation_mm", "passed", "general"]
    assert q["spot_worked"] > 0.5  # the pass runs through the spot with the pad on
    assert q["far_worked"] == 0.0  # never touched
    assert q["passed"] is False and s["passed"] is False  # (far_worked fails)
    g = q["general"]
    assert g["completed"] is True
    assert 0.0 < q["peak"] <= g["peak_force_n"]  # (the contact samples are some ticks)
    assert g["force_tracking_rms_n"] is not None and g["force_tracking_rms_n"] < 5.0
    assert 0.0 <= q["deviation_mm"] < 5.0  # zero input: the tool follows the path


def test_a_task_without_measures_gets_the_general_ones(tmp_path):
    s = learn_and_run(tmp_path, task_doc(), "plain")
    q = s["quality"]
    assert set(q) == {"passed", "general"}
    assert q["passed"] is True and s["passed"] is True  # completed, nothing else asked
    assert q["general"]["completed"] is True and q["general"]["peak_force_n"] > 0.0
    assert set(q["general"]["flag_ticks"]) >= {"limit_active", "force_capped"}


@pytest.mark.parametrize(
    "quality, field, says",
    [
        ([{"name": "m", "kind": "region_work", "region": "hole", "work": 0.3}],
         "quality[0].region", "'hole' is a target_offset variability: expected a region"),
        ([{"name": "m", "kind": "targets_reached", "targets": ["nowhere"]}],
         "quality[0].targets[0]", "no variability named 'nowhere'"),
        ([{"name": "m", "kind": "smoothness"}], "quality[0].kind", "expected one of"),
        ([{"name": "d", "kind": "path_deviation", "segments": ["roll"]}],
         "quality[0].segments[0]", "expected one of approach, press"),
    ],
)  # fmt: skip
def test_csa_learn_exits_2_on_a_bad_quality_block_and_writes_nothing(tmp_path, capsys, quality,
                                                                     field, says):  # fmt: skip
    task = tmp_path / "press.yaml"
    task.write_text(yaml.safe_dump(task_doc(quality), sort_keys=False))
    out = tmp_path / "press.model"
    assert main(["learn", "--allow-outside", str(task), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {task}: {field}: ") and "\n" not in err, err
    assert says in err, err
    assert not out.exists() and list(tmp_path.iterdir()) == [task]
