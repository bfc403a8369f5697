"""The robot in every viewer, checked without a viewer: the numbers each log gives a
viewer, read back with independent readers (the ``mcap`` library with
mcap-protobuf-support for log.mcap, rosbags with its ROS 2 type store for the bag,
Rerun's own RRD reader), composed along their trees and compared with the run's
logged tool pose; the meshes against trimesh's reading of the same files."""

from __future__ import annotations

import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections import Counter
from urllib.parse import urlparse

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from csa_cli.logs import ros2
from csa_cli.logs import schema as S
from csa_cli.logs.logger import FOXGLOVE_LAYOUT_FILE, RunLogger, recording_id
from csa_cli.logs.robot import quat_mul, quat_rotate, robot_from_urdf
from csa_cli.logs.synthetic import synthetic_run, tick_records

TOL_M = 1e-6


def compose(tree: dict, frame: str, root: str = S.WORLD_FRAME) -> np.ndarray:
    """Pose [x y z qx qy qz qw] of ``frame`` in ``root`` from ``tree``: child ->
    (parent, pose in the parent). Fails if the chain does not reach ``root``."""
    pose = np.array([0, 0, 0, 0, 0, 0, 1.0])
    seen = set()
    while frame != root:
        assert frame in tree and frame not in seen, f"{frame}: no chain to {root}"
        seen.add(frame)
        parent, rel = tree[frame]
        pose = np.concatenate(
            [rel[:3] + quat_rotate(rel[3:], pose[:3]), quat_mul(rel[3:], pose[3:])]
        )
        frame = parent
    return pose


def assert_same_rotation(q, want, atol=1e-6):
    q, want = np.asarray(q, dtype=float), np.asarray(want, dtype=float)
    assert min(np.abs(q - want).max(), np.abs(q + want).max()) < atol, (q, want)


def pose_ticks(t):
    """Indices of the pose samples (50 Hz, the first tick of every 1/50 s)."""
    k = np.floor(np.asarray(t) * S.POSE_RATE_HZ + 1e-9).astype(int)
    return np.flatnonzero(np.r_[True, k[1:] != k[:-1]])


@pytest.fixture(scope="module")
def real_run(tmp_path_factory):
    """One short real ``csa run`` (gripper tool) with all three logs, and its ticks."""
    from conftest import ROOT

    from csa_cli.learn import learn_task
    from csa_cli.report.runs import read_run

    d = tmp_path_factory.mktemp("viewers")
    learn_task(ROOT / "tasks" / "rivets.yaml", d / "rivets.model")
    (d / "zero.csv").write_text("# format: csa.trace/1\nt,ax,ay,az\n0.0,0.0,0.0,0.0\n")
    out = d / "r"
    proc = subprocess.run(
        [sys.executable, "-m", "csa_cli.cli", "run", str(d / "rivets.model"),
         "--trace", str(d / "zero.csv"), "--until", "0.3",
         "--log-formats", "mcap,rrd,ros2", "-o", str(out), "--json"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "robot model" not in proc.stderr
    return out, read_run(out).ticks


@pytest.mark.slow
def test_foxglove_tree_reaches_world_and_ends_at_the_logged_tool_pose(real_run):
    out, ticks = real_run
    idx = pose_ticks(ticks["t"])
    with open(out / "log.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        tfs = [m for *_x, m in reader.iter_decoded_messages(topics=[S.TOPIC_TF])]
    assert len(tfs) == len(idx)
    for k, msg in zip(idx.tolist(), tfs, strict=True):
        tree = {}
        for tr in msg.transforms:
            r, p = tr.rotation, tr.translation
            tree[tr.child_frame_id] = (tr.parent_frame_id, np.array([p.x, p.y, p.z, r.x, r.y,
                                                                     r.z, r.w]))  # fmt: skip
        assert tree["panda_link1"][0] == "panda_link0"  # a tree, not every link on world
        assert tree["csa_tcp"][0] == "panda_link8"
        for frame in tree:
            compose(tree, frame)  # every chain reaches world
        tcp = compose(tree, "csa_tcp")
        np.testing.assert_allclose(tcp[:3], ticks["tool_position"][k], rtol=0, atol=TOL_M)
        assert_same_rotation(tcp[3:], ticks["tool_orientation"][k])


@pytest.mark.slow
def test_foxglove_meshes_once_each_linked_to_its_frame(real_run):
    import trimesh

    out, ticks = real_run
    with open(out / "log.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        msgs = [m for *_x, m in reader.iter_decoded_messages(topics=[S.TOPIC_ROBOT])]
        tf0 = next(m for *_x, m in reader.iter_decoded_messages(topics=[S.TOPIC_TF]))
    tree = {}
    for tr in tf0.transforms:
        r, p = tr.rotation, tr.translation
        tree[tr.child_frame_id] = (tr.parent_frame_id, np.array([p.x, p.y, p.z, r.x, r.y, r.z,
                                                                 r.w]))  # fmt: skip
    (scene,) = msgs  # once, not per tick
    faces = Counter()
    for e in scene.entities:
        assert e.frame_id in tree and e.id == f"robot/{e.frame_id}"
        frame = compose(tree, e.frame_id)
        for tri in e.triangles:
            assert len(tri.indices) % 3 == 0 and max(tri.indices) < len(tri.points)
            faces[e.frame_id] += len(tri.indices) // 3
            # the mesh where a viewer draws it: in the world, at the first tick's pose
            pts = np.array([[v.x, v.y, v.z] for v in tri.points])
            o, q = tri.pose.orientation, tri.pose.position
            pts = quat_rotate([o.x, o.y, o.z, o.w], pts) + [q.x, q.y, q.z]
            world = quat_rotate(frame[3:], pts) + frame[:3]
            assert world[:, 2].min() > -0.01 and np.linalg.norm(world, axis=1).max() < 1.3
            if e.frame_id == "panda_link8":  # the hand: around the TCP, not elsewhere
                gap = np.linalg.norm(world.mean(axis=0) - ticks["tool_position"][0])
                assert gap < 0.12, gap
    # the link meshes' triangles are those of the URDF's OBJ files, read by trimesh
    description = bag_messages(out, ros2.TOPIC_DESCRIPTION)[0].data
    want = Counter()
    for link in ET.fromstring(description).findall("link"):
        for mesh in link.iter("mesh"):
            path = urlparse(mesh.get("filename")).path
            m = trimesh.load(path, force="mesh", process=False)
            want[link.get("name")] += len(m.faces)
    assert faces == want and len(want) >= 8


def bag_messages(bag_dir, topic):
    """Messages of one topic of a rosbag2 bag directory, read by rosbags."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    with Reader(bag_dir) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        return [store.deserialize_cdr(raw, c.msgtype) for c, _t, raw in reader.messages(conns)]


def tf_tree(msgs) -> dict:
    return {
        tr.child_frame_id: (tr.header.frame_id, np.array([
            tr.transform.translation.x, tr.transform.translation.y, tr.transform.translation.z,
            tr.transform.rotation.x, tr.transform.rotation.y, tr.transform.rotation.z,
            tr.transform.rotation.w,
        ]))
        for m in msgs for tr in m.transforms
    }  # fmt: skip


@pytest.mark.slow
def test_ros2_bag_read_by_rosbags_gives_rviz_its_robot(real_run):
    from rosbags.rosbag2 import Reader

    out, ticks = real_run
    idx = pose_ticks(ticks["t"])
    with Reader(out) as reader:  # the run directory is the bag (metadata.yaml)
        counts = {c.topic: c.msgcount for c in reader.connections}
        assert reader.message_count == sum(counts.values())
    assert counts[ros2.TOPIC_TF_STATIC] == counts[ros2.TOPIC_DESCRIPTION] == 1
    assert counts[ros2.TOPIC_TF] == counts[ros2.TOPIC_JOINTS] == len(idx)
    # the description: a URDF whose meshes are file:// URIs of files that exist, and
    # whose moving joints are those /joint_states names (robot_state_publisher's input)
    (desc,) = bag_messages(out, ros2.TOPIC_DESCRIPTION)
    urdf = ET.fromstring(desc.data)
    for mesh in urdf.iter("mesh"):
        uri = urlparse(mesh.get("filename"))
        assert uri.scheme == "file" and (uri.path and open(uri.path, "rb").read(1))
    moving = [j.get("name") for j in urdf.findall("joint") if j.get("type") != "fixed"]
    joints = bag_messages(out, ros2.TOPIC_JOINTS)
    assert all(list(m.name) == moving for m in joints)
    np.testing.assert_array_equal([m.position for m in joints], ticks["q"][idx])
    # /tf_static + each /tf: one tree from world to the TCP, the logged tool pose
    static = tf_tree(bag_messages(out, ros2.TOPIC_TF_STATIC))
    assert static["panda_link0"][0] == S.WORLD_FRAME and "csa_tcp" in static
    for k, msg in zip(idx.tolist(), bag_messages(out, ros2.TOPIC_TF), strict=True):
        tree = {**static, **tf_tree([msg])}
        assert {j.find("child").get("link") for j in urdf.findall("joint")} <= set(tree)
        tcp = compose(tree, "csa_tcp")
        np.testing.assert_allclose(tcp[:3], ticks["tool_position"][k], rtol=0, atol=TOL_M)
        assert_same_rotation(tcp[3:], ticks["tool_orientation"][k])
    text = (out / ros2.QOS_OVERRIDES_FILE).read_text()
    assert "/tf_static:" in text and "transient_local" in text


@pytest.mark.slow
def test_rerun_robot_entities_follow_the_joints(real_run):
    from rerun.chunk import RrdReader

    out, ticks = real_run
    idx = pose_ticks(ticks["t"])
    static: dict[str, np.ndarray] = {}
    moving: dict[str, dict[int, np.ndarray]] = {}
    meshes = set()
    for chunk in RrdReader(str(out / "log.rrd")).stream():
        path = chunk.entity_path
        if not path.startswith("/world/robot/"):
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if "Mesh3D:vertex_positions" in names:
            meshes.add(path.rsplit("/", 2)[-2])
        if "Transform3D:translation" not in names:
            continue
        tr = np.array([np.ravel(v) for v in batch.column("Transform3D:translation").to_pylist()])
        qu = np.array([np.ravel(v) for v in batch.column("Transform3D:quaternion").to_pylist()])
        if chunk.is_static:
            static[path] = np.concatenate([tr[-1], qu[-1]])
        else:
            ns = batch.column("time").to_numpy().astype("timedelta64[ns]").astype(np.int64)
            for n, a, b in zip(ns.tolist(), tr, qu, strict=True):
                moving.setdefault(path, {})[n] = np.concatenate([a, b])
    assert len(moving) == 7 and {f"panda_link{i}" for i in range(8)} <= meshes
    tcp_path = next(p for p in static if p.endswith("/csa_tcp"))
    t_ns = np.round(ticks["t"][idx] * 1e9).astype(np.int64).tolist()
    for k, n in zip(idx.tolist(), t_ns, strict=True):
        tree = {}
        parts = tcp_path.strip("/").split("/")
        for depth in range(3, len(parts) + 1):  # world/robot/<root>/... nested as the URDF
            path = "/" + "/".join(parts[:depth])
            rel = moving[path][n] if path in moving else static.get(path, [0, 0, 0, 0, 0, 0, 1.0])
            tree[parts[depth - 1]] = (parts[depth - 2], np.asarray(rel, dtype=float))
        tcp = compose(tree, "csa_tcp", root="robot")
        np.testing.assert_allclose(tcp[:3], ticks["tool_position"][k], rtol=0, atol=1e-5)
        assert_same_rotation(tcp[3:], ticks["tool_orientation"][k], atol=1e-5)


@pytest.mark.slow
def test_foxglove_layout_beside_the_log_names_its_topics(real_run):
    from importlib.resources import files

    out, _ticks = real_run
    text = (out / FOXGLOVE_LAYOUT_FILE).read_text()
    assert text == files("csa_cli.logs").joinpath("foxglove_layout.json").read_text()
    layout = json.loads(text)
    with open(out / "log.mcap", "rb") as f:
        topics = {c.topic for c in make_reader(f).get_summary().channels.values()}
    named = set()
    for panel in layout["configById"].values():
        named |= set(panel.get("topics", {}))
        named |= {p["value"].split(".")[0] for p in panel.get("paths", [])}
        if "topicPath" in panel:
            named.add(panel["topicPath"])
    assert named and named <= topics
    assert layout["configById"]["3D!csa-scene"]["followTf"] == S.WORLD_FRAME


# --- the model, bad URDFs, recording ids (no simulation) ----------------------------------


def panda_urdf(tool_name: str) -> str:
    from csa_cli.sim import panda, tools

    tool = tools.get_tool(tool_name)
    return panda.display_urdf(tool, *panda.tcp_transform(tool))


@pytest.mark.parametrize("tool", ["pad", "gripper", "roller"])
def test_model_link_poses_are_the_sims_kinematics(tool):
    """The logs' URDF tree composes to the poses of the simulator's own chain
    (csa_cli.sim.kinematics) for every link and the TCP."""
    from csa_cli.sim import panda, tools
    from csa_cli.sim.kinematics import chain_table, link_poses

    robot = robot_from_urdf(panda_urdf(tool), S.JOINT_NAMES)
    chain = chain_table(panda._arm_chain(), *panda.tcp_transform(tools.get_tool(tool)))
    q = panda.PANDA_Q_HOME + np.random.default_rng(3).normal(0.0, 0.6, (12, 7))
    got = robot.link_poses(q)
    col = {name: i for i, name in enumerate(robot.links)}
    names = [*(f"panda_link{i}" for i in range(1, 9)), panda.TCP_LINK]
    for k in range(len(q)):
        want = link_poses(q[k], chain)
        for i, name in enumerate(names):
            np.testing.assert_allclose(got[k, col[name], :3], want[i, :3], rtol=0, atol=1e-12)
            assert_same_rotation(got[k, col[name], 3:], want[i, 3:], atol=1e-12)
    # the tool's other moving joints (fingers, spring slide) are drawn fixed at zero
    assert [j.name for j in robot.joints if j.index >= 0] == list(S.JOINT_NAMES)
    assert all(v.kind in ("mesh", "box", "sphere", "cylinder") for v in robot.visuals)


def write_synthetic(d, scene, background=False):
    run = synthetic_run(0.3, seed=2)
    logger = RunLogger(d, run.config, scene, formats=("mcap", "rrd", "ros2"),
                       start_time_ns=1_700_000_000_000_000_000,
                       background=background)  # fmt: skip
    for t, rec in tick_records(run):
        logger.tick(t, rec)
    logger.close(run.summary)
    return run


@pytest.mark.parametrize(
    "break_it",
    [
        lambda u: u.replace("</robot>", "<joint"),  # not XML
        lambda u: u.replace("visual/link3.obj", "visual/no_such_mesh.obj"),
        lambda u: u.replace('name="panda_link1"', 'name="panda_linkX"', 1),  # not a tree
    ],
    ids=["not-xml", "missing-mesh", "not-a-tree"],
)
@pytest.mark.parametrize("background", [False, True], ids=["inline", "child"])
def test_a_broken_urdf_leaves_the_logs_without_the_robot_and_says_so_once(
    tmp_path, capfd, break_it, background
):
    good = panda_urdf("gripper")
    broken = break_it(good)
    assert broken != good
    scene = S.Scene(link_names=(), robot_urdf=broken)
    write_synthetic(tmp_path / "r", scene, background)
    err = capfd.readouterr().err
    assert err.count("warning: robot model:") == 1, err
    with open(tmp_path / "r" / "log.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
        assert S.TOPIC_ROBOT not in {c.topic for c in summary.channels.values()}
    with open(tmp_path / "r" / "log.ros2.mcap", "rb") as f:
        channels = make_reader(f).get_summary().channels.values()
        assert not set(ros2.ROBOT_TOPICS) & {c.topic for c in channels}
    assert (tmp_path / "r" / "log.rrd").stat().st_size > 0


def test_robot_meshes_are_written_once_not_per_tick(tmp_path):
    """A longer run adds ticks, not meshes: /scene/robot is one message, and the
    RRD holds each mesh once, whatever the run's length."""
    from rerun.chunk import RrdReader

    scene = S.Scene(link_names=(), robot_urdf=panda_urdf("pad"))
    write_synthetic(tmp_path / "r", scene)
    with open(tmp_path / "r" / "log.mcap", "rb") as f:
        stats = make_reader(f).get_summary()
        by_topic = {c.topic: c.id for c in stats.channels.values()}
        assert stats.statistics.channel_message_counts[by_topic[S.TOPIC_ROBOT]] == 1
    meshes = Counter(
        c.entity_path
        for c in RrdReader(str(tmp_path / "r" / "log.rrd")).stream()
        if "Mesh3D:vertex_positions" in c.to_record_batch().schema.names
    )
    assert meshes and set(meshes.values()) == {1}


def test_recording_ids_differ_between_runs_of_one_name_and_repeat_for_one_run(tmp_path):
    a = {"format": S.LOG_FORMAT, "config": {"participant": "p1", "study": "A"},
         "start_time_ns": 1}  # fmt: skip
    b = {**a, "config": {"participant": "p1", "study": "B"}}
    later = {**a, "start_time_ns": 2}
    ids = {recording_id(tmp_path / s / "p1", h) for s, h in (("A", a), ("B", b), ("A", later))}
    assert len(ids) == 3 and all(i.startswith("p1-") for i in ids)
    assert recording_id(tmp_path / "A" / "p1", a) == recording_id(tmp_path / "x" / "p1", a)


@pytest.mark.slow
def test_a_killed_runs_ros2_log_reads_with_the_mcap_library(tmp_path):
    """SIGKILL in the middle of a run (writers in its process): log.ros2.mcap ends at
    its last block's provisional footer, and the mcap library's readers (and the ROS 2
    decoder) read every message up to there."""
    import os
    import signal
    import textwrap

    from conftest import ROOT
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

    d = tmp_path / "killed"
    script = textwrap.dedent(f"""
        import os, signal, sys
        sys.path.insert(0, {str(ROOT)!r})
        from csa_cli.logs.logger import RunLogger
        from csa_cli.logs.synthetic import synthetic_run, tick_records
        run = synthetic_run(4.0)
        logger = RunLogger({str(d)!r}, run.config, run.scene, formats=("ros2",))
        for t, rec in tick_records(run):
            logger.tick(t, rec)
            if t >= 3.5:
                os.kill(os.getpid(), signal.SIGKILL)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=120)
    assert proc.returncode == -signal.SIGKILL
    assert not (d / ros2.METADATA_FILE).exists()  # (written when the file is finished)
    with open(d / "log.ros2.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[Ros2Decoders()])
        poses = [m for _s, c, _m, m in reader.iter_decoded_messages()
                 if c.topic == ros2.TOPIC_TOOL_POSE]  # fmt: skip
    assert 100 <= len(poses) <= 175  # the blocks written before the kill, at 50 Hz
    stamps = [p.header.stamp.sec * 10**9 + p.header.stamp.nanosec for p in poses]
    assert np.all(np.diff(stamps) == 20_000_000)
    assert os.path.getsize(d / "log.ros2.mcap") > 0
