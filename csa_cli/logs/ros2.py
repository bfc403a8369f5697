"""Write ``log.ros2.mcap``: ROS 2 messages (CDR) that ``ros2 bag`` and ROS tools read.

The only module that imports ``mcap_ros2`` (``mcap-ros2-support``: the MCAP project's
ROS 2 CDR serialiser, pure Python, no ROS install needed). The file has the MCAP
profile ``ros2``, ``ros2msg`` schemas (full message definitions with their
``MSG:`` dependency sections, as rosbag2 records them) and ``cdr`` messages, in zstd
chunks with message and chunk indexes, statistics and summary offsets.

The serialiser costs tens of microseconds a message, so the per-tick topics are written
at RATE_HZ (the ticks where floor(t * RATE_HZ) changes, as the logger decimates its 3-D
channels), not at the 1 kHz tick rate: ``log.mcap`` keeps every tick. Header stamps and
MCAP log times are ``start_time_ns + t``; the same input and start time give the same
bytes.

With a robot model (:mod:`csa_cli.logs.robot`) the file also has ``/robot_description``
(the URDF) and ``/tf_static`` once and the moving joints on ``/tf``. The file is written
through a :class:`~.wholefile.WholeChunkFile` committed after every block, so a killed
run's file is a valid MCAP up to its last block; when it is finished, ``metadata.yaml``
(rosbag2's) and ``ros2-qos-overrides.yaml`` go beside it: the run directory is the bag.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from mcap_ros2.writer import Writer

from . import schema as S
from .jsonutil import json_bytes
from .wholefile import WholeChunkFile

#: Version of this file's topics, types and rates (docs/formats.md); in ``/csa/config``
#: (key ``ros2_format``) and in the MCAP metadata record ``csa`` (key ``format``).
ROS2_FORMAT = "csa.ros2/1"
#: Rate (Hz) of the per-tick topics (poses, wrench, joint states, forces).
RATE_HZ = 50.0
#: Uncompressed bytes per chunk (about 1 s of messages at RATE_HZ): a killed run keeps
#: every complete chunk.
CHUNK_SIZE = 48 * 1024
#: Joint names of ``/joint_states``, in the order of the ``q`` and ``dq`` tick fields.
JOINT_NAMES: tuple[str, ...] = S.JOINT_NAMES

TOPIC_TOOL_POSE = "/csa/tool_pose"
TOPIC_COMMANDED = "/csa/commanded_position"
TOPIC_NOMINAL = "/csa/nominal_position"
TOPIC_WRENCH = "/csa/wrench"
TOPIC_JOINTS = "/joint_states"
TOPIC_FORCE_MEASURED = "/csa/force_measured"
TOPIC_FORCE_SETPOINT = "/csa/force_setpoint"
TOPIC_TF = "/tf"
TOPIC_TF_STATIC = "/tf_static"
TOPIC_DESCRIPTION = "/robot_description"
#: Topics a late subscriber must still get (QoS durability transient_local: "latched")
#: when the bag is played; the others are volatile.
LATCHED = ("/tf_static", "/robot_description", "/csa/config")
#: Topics only a run with a robot model (``Scene.robot_urdf``) writes.
ROBOT_TOPICS = (TOPIC_TF, TOPIC_TF_STATIC, TOPIC_DESCRIPTION)
#: The rosbag2 metadata file written beside the file (the run directory is the bag).
METADATA_FILE = S.ROS2_METADATA_FILE

#: The ``.msg`` files of the ROS 2 interfaces used here (fields and constants as in the
#: ROS 2 packages, comments left out), keyed by ``package/Type``.
MSG_FILES: dict[str, str] = {
    "builtin_interfaces/Time": "int32 sec\nuint32 nanosec\n",
    "std_msgs/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "std_msgs/String": "string data\n",
    "std_msgs/Float64": "float64 data\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/Wrench": "Vector3 force\nVector3 torque\n",
    "geometry_msgs/PoseStamped": "std_msgs/Header header\nPose pose\n",
    "geometry_msgs/PointStamped": "std_msgs/Header header\nPoint point\n",
    "geometry_msgs/WrenchStamped": "std_msgs/Header header\nWrench wrench\n",
    "geometry_msgs/Transform": "Vector3 translation\nQuaternion rotation\n",
    "geometry_msgs/TransformStamped": (
        "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"
    ),
    "tf2_msgs/TFMessage": "geometry_msgs/TransformStamped[] transforms\n",
    "sensor_msgs/JointState": (
        "std_msgs/Header header\n"
        "string[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"
    ),
}

#: topic -> ROS 2 type, in the order the channels are registered.
TOPICS: dict[str, str] = {
    S.TOPIC_CONFIG: "std_msgs/msg/String",
    TOPIC_TOOL_POSE: "geometry_msgs/msg/PoseStamped",
    TOPIC_COMMANDED: "geometry_msgs/msg/PointStamped",
    TOPIC_NOMINAL: "geometry_msgs/msg/PointStamped",
    TOPIC_WRENCH: "geometry_msgs/msg/WrenchStamped",
    TOPIC_JOINTS: "sensor_msgs/msg/JointState",
    TOPIC_FORCE_MEASURED: "std_msgs/msg/Float64",
    TOPIC_FORCE_SETPOINT: "std_msgs/msg/Float64",
    S.TOPIC_SEGMENT: "std_msgs/msg/String",
    S.TOPIC_EVENT: "std_msgs/msg/String",
    S.TOPIC_SUMMARY: "std_msgs/msg/String",
    TOPIC_TF: "tf2_msgs/msg/TFMessage",
    TOPIC_TF_STATIC: "tf2_msgs/msg/TFMessage",
    TOPIC_DESCRIPTION: "std_msgs/msg/String",
}

_SEPARATOR = "=" * 80 + "\n"
_PRIMITIVES = {
    "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
    "int32", "uint32", "int64", "uint64", "string", "wstring",
}  # fmt: skip


def _short(type_name: str) -> str:
    """``geometry_msgs/msg/Pose`` -> ``geometry_msgs/Pose``."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return f"{parts[0]}/{parts[2]}"
    if len(parts) == 2:
        return type_name
    raise ValueError(f"expected a ROS 2 message type 'pkg/msg/Type', got {type_name!r}")


def _dependencies(name: str) -> list[str]:
    """Message types a ``.msg`` file's fields name, as ``package/Type``, sorted."""
    pkg = name.split("/")[0]
    deps = set()
    for line in MSG_FILES[name].splitlines():
        ftype = line.split()[0].split("[")[0]
        if ftype not in _PRIMITIVES:
            deps.add(ftype if "/" in ftype else f"{pkg}/{ftype}")
    return sorted(deps)


def message_definition(type_name: str) -> str:
    """The full definition of a ROS 2 message type as rosbag2 writes it into an MCAP
    ``ros2msg`` schema: the type's ``.msg`` text, then each type it depends on
    (depth first, each once) after a line of 80 ``=`` and ``MSG: package/Type``."""
    root = _short(type_name)
    if root not in MSG_FILES:
        raise ValueError(f"no message definition for {type_name!r}; known: {sorted(MSG_FILES)}")
    seen: set[str] = set()

    def text(name: str) -> str:
        out = MSG_FILES[name]
        for dep in _dependencies(name):
            if dep not in seen:
                seen.add(dep)
                out += "\n" + _SEPARATOR + f"MSG: {dep}\n" + text(dep)
        return out

    return text(root)


def check_rate(rate_hz: float) -> float:
    """A positive, finite rate (Hz) as a float."""
    rate = float(rate_hz)
    if not (rate > 0 and math.isfinite(rate)):
        raise ValueError(f"rate_hz: expected a positive finite rate in Hz, got {rate_hz!r}")
    return rate


class Ros2LogWriter:
    """One ``log.ros2.mcap``; called by :class:`~csa_cli.logs.logger.RunLogger`.

    Parameters
    ----------
    path : path
        File to write (overwritten).
    start_time_ns : int
        Wall-clock time of t = 0; stamps and log times are ``start_time_ns + t``.
    rate_hz : float
        Rate of the per-tick topics (default RATE_HZ).
    """

    def __init__(self, path: str | Path, start_time_ns: int, rate_hz: float = RATE_HZ):
        self.rate = check_rate(rate_hz)
        self.start_ns = int(start_time_ns)
        # only whole records on disk, each block's followed by a provisional footer
        # (wholefile.py): a killed run's file reads with any MCAP reader up to its last
        # block (the mcap writer writes each chunk in one piece, never seeking back)
        self._file = WholeChunkFile(path)  # closed by end() / abort()
        try:
            self.writer = Writer(_Unbuffered(self._file), chunk_size=CHUNK_SIZE)
            schemas = {}
            for type_name in dict.fromkeys(TOPICS.values()):
                schemas[type_name] = self.writer.register_msgdef(
                    type_name, message_definition(type_name)
                )
        except BaseException:
            self._file.close()
            raise
        self.schema = {topic: schemas[type_name] for topic, type_name in TOPICS.items()}
        self.path = Path(path)
        self.robot = None
        self._moving: list[int] = []  # the robot's joints in /tf
        self.joint_names = list(JOINT_NAMES)  # /joint_states' names (the scene's, at begin)
        self._counts: dict[str, int] = {}  # messages per topic, for metadata.yaml
        self._times: list[int] = []  # first and last log time, ns
        self._last_k: int | None = None
        self._late: list[tuple[float, int, str, object]] = []  # events after the last tick
        self._closed = False

    def _ns(self, t: float) -> int:
        return self.start_ns + int(round(t * 1e9))

    def _write(self, topic: str, msg: dict, ns: int) -> None:
        self.writer.write_message(topic, self.schema[topic], msg, log_time=ns, publish_time=ns)
        self._counts[topic] = self._counts.get(topic, 0) + 1
        times = self._times
        if not times:
            times += (ns, ns)
        elif ns > times[1]:
            times[1] = ns
        elif ns < times[0]:
            times[0] = ns

    def _string(self, topic: str, value, t: float) -> None:
        self._write(topic, {"data": json_bytes(value).decode()}, self._ns(t))

    # --- start -------------------------------------------------------------------
    def begin(self, header: dict, scene: S.Scene, t0: float, robot=None) -> None:
        rates = {**header.get("rates_hz", {}), "ros2": self.rate}
        header = {**header, "ros2_format": ROS2_FORMAT, "rates_hz": rates}
        self._string(S.TOPIC_CONFIG, header, t0)
        self.writer.add_metadata(
            "csa", {"format": ROS2_FORMAT, "header": json_bytes(header).decode()}
        )
        self._file.commit()  # (header, schemas, metadata: a valid file before a chunk)
        self.joint_names = list(scene.joint_names)
        if robot is None:
            return
        # the robot: its URDF once, the fixed part of its tree once (latched topics),
        # its moving joints on /tf with the other per-tick topics
        self.robot = robot
        ns = self._ns(t0)
        self._write(TOPIC_DESCRIPTION, {"data": robot.urdf}, ns)
        # as robot_state_publisher has them: the moving joints on /tf, the rest (and
        # world -> the root link) once on /tf_static (latched: QOS_OVERRIDES_FILE)
        self._moving = [i for i, j in enumerate(robot.joints) if j.index >= 0]
        rest = [i for i, j in enumerate(robot.joints) if j.index < 0]
        zero = robot.joint_poses(np.zeros((1, max(len(scene.joint_names), 1))))[0]
        frames = [(S.WORLD_FRAME, robot.root, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])]
        frames += [(robot.joints[i].parent, robot.joints[i].child, zero[i].tolist()) for i in rest]
        self._write(TOPIC_TF_STATIC, _tf_message(_stamp(ns), frames), ns)

    # --- blocks of ticks -----------------------------------------------------------
    def pick(self, t: np.ndarray) -> np.ndarray:
        """Indices of the ticks written: where floor(t * rate) changes (the run's first
        tick always), carried across blocks."""
        if not len(t):
            return np.zeros(0, dtype=np.int64)
        k = np.floor(t * self.rate + 1e-9).astype(np.int64)
        prev = np.concatenate([[k[0] - 1 if self._last_k is None else self._last_k], k[:-1]])
        self._last_k = int(k[-1])
        return np.flatnonzero(k != prev)

    def block(self, blk) -> None:
        cols = blk.cols
        t = cols["t"]
        idx = self.pick(t)
        # what happens at a tick: segment transitions and events, in time order (an
        # event later than the block's last tick waits for the ticks of its time)
        extras, self._late = self._late, []
        for i, tr in blk.transitions:
            extras.append((float(t[i]), 0, S.TOPIC_SEGMENT, tr))
        for e in blk.events:
            extras.append((e.t, 1, S.TOPIC_EVENT, {"t": e.t, "name": e.name, "detail": e.detail}))
        extras.sort(key=lambda x: (x[0], x[1]))
        ns = (self.start_ns + np.round(t[idx] * 1e9).astype(np.int64)).tolist()
        pos = cols["tool_position"][idx].tolist()
        quat = cols["tool_orientation"][idx].tolist()
        cmd = cols["commanded_position"][idx].tolist()
        nom = cols["nominal_position"][idx].tolist()
        wrench = cols["wrench"][idx].tolist()
        q = cols["q"][idx].tolist()
        dq = cols["dq"][idx].tolist()
        tau = cols["tau"][idx].tolist()
        f_meas = cols["force_measured"][idx].tolist()
        f_set = cols["force_setpoint"][idx].tolist()
        times = t[idx].tolist()
        names = self.joint_names
        tf = [None] * len(ns)
        if self.robot is not None and self._moving:
            q_all = cols["q"][idx]
            good = np.all(np.isfinite(q_all), axis=1).tolist()
            rel = self.robot.joint_poses(np.nan_to_num(q_all))[:, self._moving].tolist()
            pairs = [(self.robot.joints[i].parent, self.robot.joints[i].child)
                     for i in self._moving]  # fmt: skip
            tf = [
                [(a, b, pose) for (a, b), pose in zip(pairs, rel[j], strict=True)]
                if good[j] else None
                for j in range(len(ns))
            ]  # fmt: skip
        write = self._write
        e = 0
        for j, stamp_ns in enumerate(ns):
            while e < len(extras) and extras[e][0] <= times[j]:
                self._string(extras[e][2], extras[e][3], extras[e][0])
                e += 1
            stamp = _stamp(stamp_ns)
            world = {"stamp": stamp, "frame_id": S.WORLD_FRAME}
            if tf[j] is not None:
                write(TOPIC_TF, _tf_message(stamp, tf[j]), stamp_ns)
            p, o = pos[j], quat[j]
            write(
                TOPIC_TOOL_POSE,
                {
                    "header": world,
                    "pose": {
                        "position": {"x": p[0], "y": p[1], "z": p[2]},
                        "orientation": {"x": o[0], "y": o[1], "z": o[2], "w": o[3]},
                    },
                },
                stamp_ns,
            )
            c = cmd[j]
            write(
                TOPIC_COMMANDED,
                {"header": world, "point": {"x": c[0], "y": c[1], "z": c[2]}},
                stamp_ns,
            )
            c = nom[j]
            write(
                TOPIC_NOMINAL,
                {"header": world, "point": {"x": c[0], "y": c[1], "z": c[2]}},
                stamp_ns,
            )
            w = wrench[j]
            write(
                TOPIC_WRENCH,
                {
                    "header": world,
                    "wrench": {
                        "force": {"x": w[0], "y": w[1], "z": w[2]},
                        "torque": {"x": w[3], "y": w[4], "z": w[5]},
                    },
                },
                stamp_ns,
            )
            write(
                TOPIC_JOINTS,
                {
                    "header": {"stamp": stamp, "frame_id": ""},
                    "name": names,
                    "position": q[j],
                    "velocity": dq[j],
                    "effort": tau[j] if tau[j][0] == tau[j][0] else [],  # NaN: none
                },
                stamp_ns,
            )
            write(TOPIC_FORCE_MEASURED, {"data": f_meas[j]}, stamp_ns)
            write(TOPIC_FORCE_SETPOINT, {"data": f_set[j]}, stamp_ns)
        for x in extras[e:]:
            if len(t) and x[0] > t[-1]:
                self._late.append(x)
            else:
                self._string(x[2], x[3], x[0])
        self._file.commit()  # what the writer has put out: whole chunks (and indexes)

    # --- end -----------------------------------------------------------------------
    def end(self, summary_msg: dict, t_end: float) -> None:
        self._write_late()
        self._string(S.TOPIC_SUMMARY, summary_msg, t_end)
        self.abort()

    def _write_late(self) -> None:
        late, self._late = self._late, []
        for x in late:
            self._string(x[2], x[3], x[0])

    def abort(self) -> None:
        """Finish the file (summary section, footer) and close it, then write the
        rosbag2 ``metadata.yaml`` beside it; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            self._write_late()
            self.writer.finish()
        finally:
            self._file.close()
        write_bag_metadata(self.path, self._counts, self._times)


class _Unbuffered:
    """The file as a plain stream (write, tell, flush): the ``mcap`` writer wraps a
    raw file object (``io.RawIOBase``, as WholeChunkFile is) in a buffer of its own
    that it never flushes at the end, and whose pieces would not be whole records."""

    def __init__(self, file: WholeChunkFile):
        self.write = file.write
        self.tell = file.tell

    def flush(self) -> None:
        """Nothing: WholeChunkFile writes at its commits and at close."""


def _stamp(ns: int) -> dict:
    """``builtin_interfaces/Time`` of a time in ns."""
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def _tf_message(stamp: dict, frames) -> dict:
    """A ``tf2_msgs/msg/TFMessage`` of ``(parent, child, [x y z qx qy qz qw])`` frames."""
    return {
        "transforms": [
            {
                "header": {"stamp": stamp, "frame_id": parent},
                "child_frame_id": child,
                "transform": {
                    "translation": {"x": p[0], "y": p[1], "z": p[2]},
                    "rotation": {"x": p[3], "y": p[4], "z": p[5], "w": p[6]},
                },
            }
            for parent, child, p in frames
        ]
    }


#: ``ros2 bag play --qos-profile-overrides-path`` file written beside metadata.yaml:
#: the latched topics as transient_local, so RViz (whose /tf_static and robot
#: description subscriptions are transient_local) gets them.
QOS_OVERRIDES_FILE = S.ROS2_QOS_OVERRIDES_FILE
QOS_OVERRIDES = "".join(
    f"{topic}:\n  history: keep_last\n  depth: 1\n  reliability: reliable\n"
    "  durability: transient_local\n"
    for topic in LATCHED
)


def write_bag_metadata(path: Path, counts: dict[str, int], times: list[int]) -> None:
    """Write ``metadata.yaml`` beside the bag file ``path`` (rosbag2's bag directory:
    the run directory, holding ``log.ros2.mcap``): version 5 (what ROS 2 Humble
    writes; later versions read it), storage ``mcap``, the topics written with their
    types, serialisation format ``cdr`` and counts; and :data:`QOS_OVERRIDES_FILE`."""
    import yaml

    from ..files.atomic import write_text

    start, end = (times[0], times[1]) if times else (0, 0)
    total = sum(counts.values())

    def span() -> dict:  # (a new mapping each time: no YAML anchors in the file)
        return {
            "starting_time": {"nanoseconds_since_epoch": start},
            "duration": {"nanoseconds": end - start},
        }

    info = {
        "version": 5,
        "storage_identifier": "mcap",
        "duration": span()["duration"],
        "starting_time": span()["starting_time"],
        "message_count": total,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": topic,
                    "type": TOPICS[topic],
                    "serialization_format": "cdr",
                    # (none, as in the file's channels: readers that compare the two,
                    # rosbags, find them equal; the latched topics: QOS_OVERRIDES_FILE)
                    "offered_qos_profiles": "",
                },
                "message_count": counts[topic],
            }
            for topic in TOPICS
            if counts.get(topic)
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [path.name],
        "files": [{"path": path.name, **span(), "message_count": total}],
    }
    text = yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False)
    write_text(path.parent / METADATA_FILE, text)
    write_text(path.parent / QOS_OVERRIDES_FILE, QOS_OVERRIDES)
