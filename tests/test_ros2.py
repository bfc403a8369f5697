"""log.ros2.mcap: ROS 2 messages (CDR) read back with mcap + mcap_ros2, definitions,
determinism, bad input. (``ros2 bag`` itself is not installed here: see docs/logs.md.)"""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from collections import defaultdict

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2._dynamic import generate_dynamic, serialize_dynamic
from mcap_ros2._vendor.rosidl_adapter.parser import parse_message_string
from mcap_ros2.decoder import DecoderFactory

from csa_cli.cli import main
from csa_cli.logs import ros2
from csa_cli.logs import schema as S
from csa_cli.logs.logger import RunLogger, write_logs
from csa_cli.logs.mcap_read import check_mcap
from csa_cli.logs.synthetic import Window, synthetic_run, tick_records

START = 1_700_000_000_123_456_789
WINDOWS = [Window(0.4, 0.9, (0.3, -0.1, 0.0), (0.04, 0.0, 0.0))]
STAMPED = [t for t in set(ros2.TOPICS.values()) if t.endswith("Stamped") or "JointState" in t]


@pytest.fixture(scope="module")
def run():
    return synthetic_run(3.0, windows=WINDOWS, seed=5)


def write(d, run, start=START):
    """The run written tick by tick through RunLogger, as csa run does."""
    logger = RunLogger(d, run.config, run.scene, formats=("ros2",), start_time_ns=start)
    for t, rec in tick_records(run):
        logger.tick(t, rec)
        if t == 1.2:
            logger.event(t, "gripper", {"open": True})
    logger.close(run.summary)
    return d / "log.ros2.mcap"


@pytest.fixture(scope="module")
def logged(tmp_path_factory, run):
    return write(tmp_path_factory.mktemp("ros2") / "r", run)


def read(path):
    """topic -> [(log_time, publish_time, decoded message)], and the reader's summary."""
    out = defaultdict(list)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header, summary = reader.get_header(), reader.get_summary()
        for _sch, ch, msg, dec in reader.iter_decoded_messages(log_time_order=False):
            out[ch.topic].append((msg.log_time, msg.publish_time, dec))
    return out, header, summary


def picked(t):
    """Ticks at RATE_HZ, computed here independently: the first of every 1/RATE_HZ."""
    k = np.floor(np.asarray(t) * ros2.RATE_HZ + 1e-9).astype(int)
    return np.flatnonzero(np.r_[True, k[1:] != k[:-1]])


def stamp_ns(header):
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def test_every_channel_round_trips_at_the_chosen_rate(logged, run):
    msgs, header, summary = read(logged)
    assert header.profile == "ros2"
    ticks = run.ticks
    idx = picked(ticks["t"])
    assert len(idx) == round(3.0 * ros2.RATE_HZ)
    ns = START + np.round(np.asarray(ticks["t"])[idx] * 1e9).astype(np.int64)

    def col(name):
        return np.asarray(ticks[name], dtype=float)[idx]

    for topic, cols in (
        (ros2.TOPIC_TOOL_POSE, None),
        (ros2.TOPIC_COMMANDED, "commanded_position"),
        (ros2.TOPIC_NOMINAL, "nominal_position"),
        (ros2.TOPIC_WRENCH, None),
        (ros2.TOPIC_JOINTS, None),
        (ros2.TOPIC_FORCE_MEASURED, "force_measured"),
        (ros2.TOPIC_FORCE_SETPOINT, "force_setpoint"),
    ):
        got = msgs[topic]
        assert [m[0] for m in got] == ns.tolist(), topic  # log time = start + t
        assert [m[1] for m in got] == ns.tolist(), topic  # publish time too
        if hasattr(got[0][2], "header"):
            assert [stamp_ns(m[2].header) for m in got] == ns.tolist(), topic
        if topic == ros2.TOPIC_TOOL_POSE:
            pos = [[m.pose.position.x, m.pose.position.y, m.pose.position.z] for *_, m in got]
            o = [m.pose.orientation for *_, m in got]
            np.testing.assert_array_equal(pos, col("tool_position"))
            np.testing.assert_array_equal(
                [[q.x, q.y, q.z, q.w] for q in o], col("tool_orientation")
            )
        elif topic == ros2.TOPIC_WRENCH:
            w = [m.wrench for *_, m in got]
            vals = [
                [a.force.x, a.force.y, a.force.z, a.torque.x, a.torque.y, a.torque.z] for a in w
            ]
            np.testing.assert_array_equal(vals, col("wrench"))
        elif topic == ros2.TOPIC_JOINTS:
            assert all(m.name == list(ros2.JOINT_NAMES) for *_, m in got)
            assert all(m.header.frame_id == "" for *_, m in got)
            np.testing.assert_array_equal([m.position for *_, m in got], col("q"))
            np.testing.assert_array_equal([m.velocity for *_, m in got], col("dq"))
            np.testing.assert_array_equal([m.effort for *_, m in got], col("tau"))
        elif topic.startswith("/csa/force"):
            np.testing.assert_array_equal([m.data for *_, m in got], col(cols))
        else:
            np.testing.assert_array_equal(
                [[m.point.x, m.point.y, m.point.z] for *_, m in got], col(cols)
            )
        if hasattr(got[0][2], "header") and topic != ros2.TOPIC_JOINTS:
            assert {m.header.frame_id for *_, m in got} == {S.WORLD_FRAME}
    # the JSON channels: config (the full header), segments, events, summary
    ((t0, _, cfg),) = msgs[S.TOPIC_CONFIG]
    cfg = json.loads(cfg.data)
    assert t0 == START and cfg["format"] == S.LOG_FORMAT and cfg["config"] == run.config
    assert cfg["start_time_ns"] == START and cfg["rates_hz"]["ros2"] == ros2.RATE_HZ
    assert cfg["ros2_format"] == ros2.ROS2_FORMAT == "csa.ros2/1"
    segs = [json.loads(m.data) for *_, m in msgs[S.TOPIC_SEGMENT]]
    assert [s["segment_name"] for s in segs] == ["approach", "polish"]
    ((te, _, ev),) = msgs[S.TOPIC_EVENT]
    assert json.loads(ev.data) == {"t": 1.2, "name": "gripper", "detail": {"open": True}}
    assert te == START + 1_200_000_000
    ((_, _, sm),) = msgs[S.TOPIC_SUMMARY]
    sm = json.loads(sm.data)
    assert sm["complete"] is True and sm["summary"] == run.summary
    assert sm["n_ticks"] == len(ticks["t"])
    # types, encodings, statistics and indexes as rosbag2's MCAP storage reads them
    types = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    # (a synthetic run has no robot model: no /tf, /tf_static, /robot_description)
    assert types == {k: v for k, v in ros2.TOPICS.items() if k not in ros2.ROBOT_TOPICS}
    assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
    assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
    assert summary.statistics.message_count == sum(len(v) for v in msgs.values())
    assert summary.chunk_indexes and all(c.message_index_length > 0 for c in summary.chunk_indexes)
    assert check_mcap(logged).ok
    with open(logged, "rb") as f:
        (meta,) = make_reader(f).iter_metadata()
    assert meta.name == "csa" and meta.metadata["format"] == ros2.ROS2_FORMAT
    assert json.loads(meta.metadata["header"]) == cfg


def test_messages_are_in_time_order(logged):
    with open(logged, "rb") as f:
        times = [m.log_time for _s, _c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert times == sorted(times)


def test_cdr_layout_is_what_ros2_writes():
    """A PoseStamped laid out by hand from the CDR rules (little-endian encapsulation,
    each primitive aligned to its size from the end of the 4-byte header)."""
    enc = serialize_dynamic(
        "geometry_msgs/msg/PoseStamped",
        ros2.message_definition("geometry_msgs/msg/PoseStamped"),
    )["geometry_msgs/msg/PoseStamped"]
    msg = {
        "header": {"stamp": {"sec": 1_700_000_000, "nanosec": 123}, "frame_id": "world"},
        "pose": {
            "position": {"x": 0.5, "y": -0.25, "z": 0.125},
            "orientation": {"x": 1.0, "y": 0.0, "z": 0.0, "w": 0.0},
        },
    }
    expect = (
        b"\x00\x01\x00\x00"  # CDR_LE
        + struct.pack("<iI", 1_700_000_000, 123)
        + struct.pack("<I", 6)
        + b"world\x00"
        + b"\x00" * 6  # pad to 8 (offset 18 + 6 = 24 after the 4-byte header)
        + struct.pack("<7d", 0.5, -0.25, 0.125, 1.0, 0.0, 0.0, 0.0)
    )
    assert enc(msg) == expect


@pytest.mark.parametrize("type_name", sorted(set(ros2.TOPICS.values())))
def test_definitions_parse_with_mcap_ros2(type_name):
    text = ros2.message_definition(type_name)
    sections = text.split("\n" + "=" * 80 + "\n")
    names = [type_name] + [s.splitlines()[0].removeprefix("MSG: ") for s in sections[1:]]
    assert all(s.startswith("MSG: ") for s in sections[1:])
    assert len(set(names)) == len(names)  # each dependency once
    for name, sec in zip(names, sections, strict=True):
        body = sec if name == type_name else sec.split("\n", 1)[1]
        pkg, short = name.split("/")[0], name.split("/")[-1]
        spec = parse_message_string(pkg, short, body)  # mcap_ros2's own (rosidl) parser
        for f in spec.fields:
            if not f.type.is_primitive_type():
                assert f"{f.type.pkg_name}/{f.type.type}" in names  # defined in the text
    decoders = generate_dynamic(type_name, text)
    assert type_name in decoders and all(n in decoders for n in names)
    if type_name in STAMPED:
        assert {"std_msgs/Header", "builtin_interfaces/Time"} <= set(names)
        time_sec = sections[names.index("builtin_interfaces/Time")]
        spec = parse_message_string("builtin_interfaces", "Time", time_sec.split("\n", 1)[1])
        assert [(f.type.type, f.name) for f in spec.fields] == [
            ("int32", "sec"),
            ("uint32", "nanosec"),
        ]


def test_definitions_have_the_ros2_fields():
    def fields(type_name):
        pkg, short = type_name.split("/")
        spec = parse_message_string(pkg, short, ros2.MSG_FILES[type_name])
        return [(str(f.type), f.name) for f in spec.fields]

    assert fields("geometry_msgs/PoseStamped") == [
        ("std_msgs/Header", "header"),
        ("geometry_msgs/Pose", "pose"),
    ]
    assert fields("geometry_msgs/WrenchStamped") == [
        ("std_msgs/Header", "header"),
        ("geometry_msgs/Wrench", "wrench"),
    ]
    assert fields("sensor_msgs/JointState") == [
        ("std_msgs/Header", "header"),
        ("string[]", "name"),
        ("float64[]", "position"),
        ("float64[]", "velocity"),
        ("float64[]", "effort"),
    ]
    assert fields("std_msgs/Header") == [
        ("builtin_interfaces/Time", "stamp"),
        ("string", "frame_id"),
    ]


def test_same_input_same_bytes(tmp_path, run, logged):
    again = write(tmp_path / "again", run)
    assert again.read_bytes() == logged.read_bytes()
    other = write(tmp_path / "later", run, start=START + 1)
    assert other.read_bytes() != logged.read_bytes()


def test_written_beside_the_other_logs_and_by_export(tmp_path, run):
    write_logs(tmp_path / "x", run.config, run.scene, run.ticks, run.events, run.summary,
               formats=("mcap", "ros2"), start_time_ns=START)  # fmt: skip
    assert sorted(p.name for p in (tmp_path / "x").iterdir()) == [
        "foxglove-layout.json", "log.mcap", "log.ros2.mcap", "metadata.yaml",
        "ros2-qos-overrides.yaml",
    ]  # fmt: skip
    msgs, _h, _s = read(tmp_path / "x" / "log.ros2.mcap")
    assert len(msgs[ros2.TOPIC_TOOL_POSE]) == len(picked(run.ticks["t"]))
    # the export hands every event over with the first block: each still goes in at
    # its time, among the ticks, once
    assert run.events and len(msgs[S.TOPIC_EVENT]) == len(run.events)
    with open(tmp_path / "x" / "log.ros2.mcap", "rb") as f:
        times = [m.log_time for _s, _c, m in make_reader(f).iter_messages(log_time_order=False)]
    assert times == sorted(times)


def test_aborted_run_is_still_a_readable_file(tmp_path, run):
    with pytest.raises(RuntimeError):
        with RunLogger(tmp_path / "a", run.config, run.scene, formats=("ros2",)) as lg:
            for t, rec in tick_records(run):
                lg.tick(t, rec)
                if t >= 1.5:
                    raise RuntimeError("stop")
    msgs, _h, summary = read(tmp_path / "a" / "log.ros2.mcap")
    sm = json.loads(msgs[S.TOPIC_SUMMARY][0][2].data)
    assert sm["complete"] is False and sm["summary"] is None
    assert json.loads(msgs[S.TOPIC_EVENT][0][2].data)["name"] == "aborted"
    assert summary.statistics is not None  # rosbag2 needs the statistics record


def test_rate_is_a_module_constant_and_a_writer_option(tmp_path, run):
    default = ros2.Ros2LogWriter(tmp_path / "d.mcap", 0)
    default.abort()
    assert default.rate == ros2.RATE_HZ
    w = ros2.Ros2LogWriter(tmp_path / "w.mcap", START, rate_hz=10.0)
    assert w.rate == 10.0
    t = np.arange(0, 1.0, 0.001)
    assert w.pick(t[:500]).tolist() == list(range(0, 500, 100))
    assert w.pick(t[500:]).tolist() == list(range(0, 500, 100))  # carried across blocks
    w.abort()
    w.abort()  # twice is fine


def test_joint_names_are_the_sim_arm_joints():
    from csa_cli.sim.panda import ARM_JOINTS

    assert ros2.JOINT_NAMES == tuple(ARM_JOINTS)


@pytest.mark.parametrize("rate", [0, -50, float("nan"), float("inf")])
def test_bad_rate_is_rejected(tmp_path, rate):
    with pytest.raises(ValueError, match="rate_hz"):
        ros2.Ros2LogWriter(tmp_path / "b.mcap", 0, rate_hz=rate)


def test_unknown_type_has_no_definition():
    with pytest.raises(ValueError, match="no message definition"):
        ros2.message_definition("nav_msgs/msg/Odometry")
    with pytest.raises(ValueError, match="pkg/msg/Type"):
        ros2.message_definition("PoseStamped")


def test_unknown_log_format_is_rejected_naming_ros2(tmp_path):
    with pytest.raises(ValueError, match="ros2"):
        RunLogger(tmp_path / "f", {}, formats=("ros3",))


@pytest.mark.parametrize(
    "args, expect",
    [
        (["--log-formats", "mcap,bag"], "expected a comma-separated list of mcap, rrd, ros2"),
        (["--log-formats", ","], "expected a comma-separated list"),
        (["--log-formats", "ros2", "--no-logs"], "cannot be combined with --no-logs"),
    ],
)
def test_cli_bad_log_formats_exit_2(tmp_path, capsys, args, expect):
    rc = main(["run", str(tmp_path / "none.model"), "-o", str(tmp_path / "r"), *args])
    err = capsys.readouterr().err
    assert rc == 2 and "--log-formats" in err and expect in err, err


def test_cli_log_formats_default_stays_mcap_rrd():
    from csa_cli.cli import _log_formats

    assert _log_formats(None, False) == ("mcap", "rrd")
    assert _log_formats(None, True) == ()
    assert _log_formats(" ros2 , mcap,ros2", False) == ("ros2", "mcap")


@pytest.mark.slow
def test_csa_run_subprocess_writes_ros2_that_agrees_with_log_mcap(tmp_path):
    from conftest import ROOT

    from csa_cli.core.constants import PANDA_Q_MAX, PANDA_Q_MIN
    from csa_cli.learn import learn_task
    from csa_cli.report.runs import read_run

    learn_task(ROOT / "tasks" / "rivets.yaml", tmp_path / "rivets.model")
    (tmp_path / "zero.csv").write_text("# format: csa.trace/1\nt,ax,ay,az\n0.0,0.0,0.0,0.0\n")
    out = tmp_path / "r"
    proc = subprocess.run(
        [sys.executable, "-m", "csa_cli.cli", "run", str(tmp_path / "rivets.model"),
         "--trace", str(tmp_path / "zero.csv"), "--until", "0.5",
         "--log-formats", "mcap,ros2", "-o", str(out), "--json"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert not (out / "log.rrd").exists()
    ticks = read_run(out).ticks
    idx = picked(ticks["t"])
    msgs, header, _s = read(out / "log.ros2.mcap")
    assert header.profile == "ros2" and len(idx) == 25
    q = np.array([m.position for *_, m in msgs[ros2.TOPIC_JOINTS]])
    np.testing.assert_array_equal(q, ticks["q"][idx])
    assert np.all((q >= PANDA_Q_MIN) & (q <= PANDA_Q_MAX))
    w = [m.wrench.force for *_, m in msgs[ros2.TOPIC_WRENCH]]
    np.testing.assert_array_equal([[f.x, f.y, f.z] for f in w], ticks["wrench"][idx, :3])
    start = json.loads(msgs[S.TOPIC_CONFIG][0][2].data)["start_time_ns"]
    assert [m[0] for m in msgs[ros2.TOPIC_TOOL_POSE]] == (
        start + np.round(ticks["t"][idx] * 1e9).astype(np.int64)
    ).tolist()
