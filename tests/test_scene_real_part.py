"""The logs' 3-D scene shows the real part the cell holds (moved by the drawn part pose,
deformed by the part shape), with the part as modelled beside it, faint, where they
differ (issue 20); read back from log.mcap."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from conftest import ROOT

from csa_cli.core.frames import matrix_from_quat
from csa_cli.files.mesh import load_mesh
from csa_cli.files.task_file import load_task
from csa_cli.learn import learn_task
from csa_cli.run import RunOptions, run_task

ZERO = "# format: csa.trace/1\nt,ax,ay,az,buttons\n0.0,0,0,0,0\n"
SCALE = [1.04, 0.97, 1.0]


def _scene(path):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    from csa_cli.logs.schema import TOPIC_SCENE

    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        (msg,) = [m for *_, m in reader.iter_decoded_messages(topics=[TOPIC_SCENE])]
    return {e.id: e for e in msg.entities}


def _world_points(entity):
    """The entity's triangle points in the world, shape (n, 3), and its pose (7,)."""
    (tri,) = entity.triangles
    p, o = tri.pose.position, tri.pose.orientation
    pose = np.array([p.x, p.y, p.z, o.x, o.y, o.z, o.w])
    pts = np.array([[q.x, q.y, q.z] for q in tri.points])
    return pts @ matrix_from_quat(pose[3:]).T + pose[:3], pose


def _run(tmp_path, task_path, name):
    model = tmp_path / f"{name}.model"
    learn_task(task_path, model)
    (tmp_path / "zero.csv").write_text(ZERO)
    out = tmp_path / name
    s = run_task(model, out, RunOptions(trace=str(tmp_path / "zero.csv"), trial=2, until=0.02,
                                        formats=("mcap", "rrd")))  # fmt: skip
    assert s["status"] == "cut"
    return s, _scene(out / "log.mcap")


@pytest.mark.slow
def test_the_scene_draws_the_moved_and_scaled_real_part_and_the_model_faint(tmp_path):
    doc = yaml.safe_load((ROOT / "tasks/sanding.yaml").read_text())
    doc["surface"] = str(ROOT / "surfaces/plate.surface.yaml")
    doc["workpiece"]["mesh"] = str(ROOT / "surfaces/plate.stl")
    doc["variability"].append({"name": "warp", "kind": "part_shape", "scale": SCALE})
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(doc, sort_keys=False))
    task = load_task(tmp_path / "t.yaml")
    s, scene = _run(tmp_path, tmp_path / "t.yaml", "moved")
    assert list(scene) == ["workpiece", "workpiece_model", "surface"]
    real, real_pose = _world_points(scene["workpiece"])
    model, model_pose = _world_points(scene["workpiece_model"])
    assert scene["workpiece_model"].triangles[0].color.a < scene["workpiece"].triangles[0].color.a
    # the model where the task puts it, as its mesh file has it
    mesh = load_mesh(ROOT / "surfaces/plate.stl")
    np.testing.assert_allclose(model_pose[:3], task.workpiece_position)
    np.testing.assert_allclose(model_pose[3:], task.workpiece_orientation)
    assert len(scene["workpiece_model"].triangles[0].points) == len(mesh.vertices)
    # the real part: scaled in its own axes, then moved by the drawn translation
    shift = np.asarray(s["variability"]["panel"]["translation"])
    assert 0.005 <= shift[0] <= 0.008
    np.testing.assert_allclose(real_pose[:3], task.workpiece_position + shift, atol=1e-12)
    rot = matrix_from_quat(np.asarray(task.workpiece_orientation))
    expect = (np.asarray(mesh.vertices) * SCALE) @ rot.T + task.workpiece_position + shift
    np.testing.assert_allclose(real, expect, atol=1e-6)
    assert np.abs(real - model).max() > 0.005  # a viewer shows the difference
    # the summary records what the scene draws
    assert s["variability"]["warp"]["scale"] == SCALE


@pytest.mark.slow
def test_a_part_as_modelled_is_drawn_once(tmp_path):
    _, scene = _run(tmp_path, ROOT / "tasks/datums.yaml", "datums")  # (no part variability)
    assert list(scene) == ["workpiece", "surface"]
    task = load_task(ROOT / "tasks/datums.yaml")
    _, pose = _world_points(scene["workpiece"])
    np.testing.assert_allclose(pose[:3], task.workpiece_position)
