"""The run log's contract: per-tick fields, events, the static scene, topics and rates.

Everything here is plain Python and numpy, so the run, the writers, the readers and the
report share one definition. ``docs/logs.md`` describes the same contract for people.

Conventions: metres, seconds, newtons, radians; quaternions scalar-last ``[x, y, z, w]``;
poses ``[x, y, z, qx, qy, qz, qw]`` in the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: Version of the log contract; written into ``/csa/config`` of every MCAP and RRD.
LOG_FORMAT = "csa.log/1"

#: Names of the bits of the per-tick ``flags`` bitmask, bit 0 first (values 1, 2, 4, ...
#: as in ``csa_cli.core.executor``; bit 7, 128, is the run loop's joint-limit flag).
FLAG_NAMES: tuple[str, ...] = (
    "edge_clamped",
    "force_capped",
    "collision_limited",
    "onloading",
    "reverse_limit",
    "input_ignored",
    "onload_timeout",
    "limit_active",
)

#: Bit value of each flag: ``flags & FLAG_BITS["force_capped"]``.
FLAG_BITS: dict[str, int] = {name: 1 << i for i, name in enumerate(FLAG_NAMES)}

MODES: tuple[str, ...] = ("free", "surface")

#: Conditions of the study, in the order tables and figures show them (Sec. V).
CONDITIONS: tuple[str, ...] = ("manual", "divisible", "corrective")

# Rates (Hz) of the channels that are not written at the tick rate. The tick channels
# (/csa/tick in the MCAP, plots/* in the RRD) carry every tick.
POSE_RATE_HZ = 50.0  # link and tool transforms, tool pose, force arrow (3-D views)
FORCE_ARROW_RATE_HZ = 10.0  # Foxglove force arrow (SceneUpdate)
PATH_RATE_HZ = 2.0  # nominal / executed path pieces (Foxglove LinePrimitive)
PATH_SAMPLE_HZ = 20.0  # points per second kept in the path polylines
BLOCK_S = 1.0  # the logger writes its buffered ticks every BLOCK_S of run time


@dataclass(frozen=True)
class TickField:
    """One per-tick field.

    ``kind``: ``f8`` float, ``i4`` signed int, ``u4`` unsigned int (bitmask), ``b1``
    bool, ``mode`` ("free"/"surface", stored as 0/1), ``str`` (per-segment constant,
    stored once per segment, not per tick), ``strs`` (tuple of 3 names, per segment).
    ``shape``: ``()`` for scalars, ``(k,)`` for short vectors.
    """

    name: str
    kind: str
    shape: tuple[int, ...]
    unit: str
    doc: str
    number: int = 0  # protobuf field number in csa.Tick (0: not in the message)


TICK_FIELDS: tuple[TickField, ...] = (
    TickField("t", "f8", (), "s", "run time since the start of the run", 1),
    TickField("segment", "i4", (), "", "index of the current segment", 2),
    TickField("mode", "mode", (), "", "'free' (x, y, z) or 'surface' (u, v, force)", 3),
    TickField("phase", "f8", (), "", "phase s of the segment's DMPs (1 -> 0)", 4),
    TickField("direction", "i4", (), "", "+1 forward DMP, -1 backward DMP", 5),
    TickField("rate", "f8", (), "", "execution rate (Eq. 7), <= 1, < 0 runs backward", 6),
    TickField("input", "f8", (3,), "", "device axes, each in [-1, 1] (0: neutral)", 7),
    TickField("buttons", "u4", (), "", "device buttons bitmask", 8),
    TickField("input_stale", "b1", (), "", "no fresh input this tick (held value)", 9),
    TickField("correction", "f8", (3,), "var", "correction dy in the segment's variables", 10),
    TickField("nominal", "f8", (3,), "var", "nominal state in the segment's variables", 11),
    TickField("commanded", "f8", (3,), "var", "nominal + correction (Eq. 1)", 12),
    TickField("tool_position", "f8", (3,), "m", "measured tool point, world frame", 13),
    TickField("tool_orientation", "f8", (4,), "", "tool quaternion [x, y, z, w]", 14),
    TickField("commanded_position", "f8", (3,), "m", "commanded tool point, world", 15),
    TickField("nominal_position", "f8", (3,), "m", "nominal tool point, world", 16),
    TickField("q", "f8", (7,), "rad", "joint positions", 17),
    TickField("dq", "f8", (7,), "rad/s", "joint velocities", 18),
    TickField("tau", "f8", (7,), "N m", "joint motor torques (NaN: none, e.g. older logs)", 41),
    TickField("wrench", "f8", (6,), "N, Nm", "tool wrench [fx fy fz tx ty tz], world", 19),
    TickField("force_measured", "f8", (), "N", "measured normal force", 20),
    TickField("force_setpoint", "f8", (), "N", "commanded normal force", 21),
    TickField("flags", "u4", (), "", "validation bitmask, bits in FLAG_NAMES order", 22),
    TickField("hand_position", "f8", (3,), "m", "operator hand / device position (NaN: none)", 23),
    TickField("lateness", "f8", (), "s", "wall-clock lateness of the tick (NaN: not paced)", 40),
    TickField("segment_name", "str", (), "", "name of the current segment"),
    TickField("correction_variables", "strs", (3,), "", "names of the 3 corrected variables"),
)

TICK_FIELD_BY_NAME: dict[str, TickField] = {f.name: f for f in TICK_FIELDS}
#: Fields stored per tick (numeric), in csa.Tick order.
NUMERIC_FIELDS: tuple[TickField, ...] = tuple(f for f in TICK_FIELDS if f.number)
#: protobuf field number of each flag's bool in csa.Tick (plot-ready copies of ``flags``).
FLAG_FIELD_NUMBERS: dict[str, int] = {name: 24 + i for i, name in enumerate(FLAG_NAMES)}


def default_value(f: TickField) -> Any:
    """Value used for a field the run did not pass (NaN for floats, 0 for ints)."""
    if f.kind == "f8":
        return np.full(f.shape, np.nan) if f.shape else float("nan")
    if f.kind == "str":
        return ""
    if f.kind == "strs":
        return ("", "", "")
    if f.kind == "mode":
        return "free"
    if f.kind == "b1":
        return False
    return 0


# MCAP topics (Foxglove opens them as they are; docs/logs.md lists schemas and rates).
TOPIC_CONFIG = "/csa/config"
TOPIC_TICK = "/csa/tick"
TOPIC_SEGMENT = "/csa/segment"
TOPIC_EVENT = "/csa/event"
TOPIC_SUMMARY = "/csa/summary"
TOPIC_TF = "/tf"
TOPIC_SCENE = "/scene/static"
TOPIC_ROBOT = "/scene/robot"
TOPIC_PATH = "/scene/path"
TOPIC_FORCE = "/scene/force"
#: Files written beside a log: the Foxglove layout (beside log.mcap), rosbag2's
#: metadata and the QoS overrides for ``ros2 bag play`` (beside log.ros2.mcap).
FOXGLOVE_LAYOUT_FILE = "foxglove-layout.json"
ROS2_METADATA_FILE = "metadata.yaml"
ROS2_QOS_OVERRIDES_FILE = "ros2-qos-overrides.yaml"
WORLD_FRAME = "world"
TOOL_FRAME = "tool"
#: Joints whose angles the ``q``, ``dq`` and ``tau`` tick fields hold, in order (those of
#: ``csa_cli.sim.panda.ARM_JOINTS``; a test checks they agree).
JOINT_NAMES: tuple[str, ...] = tuple(f"panda_joint{i}" for i in range(1, 8))


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh posed in the world.

    vertices : array, shape (n, 3), metres, in the mesh's own frame
    faces : array, shape (m, 3), int vertex indices
    pose : array, shape (7,), [x y z qx qy qz qw] of the mesh frame in the world
    """

    vertices: np.ndarray
    faces: np.ndarray
    pose: np.ndarray = field(default_factory=lambda: np.array([0, 0, 0, 0, 0, 0, 1.0]))

    def world_vertices(self) -> np.ndarray:
        """Vertices in the world frame, shape (n, 3). (No scipy here: the log writer's
        process would import it for this alone.)"""
        from ..core.frames import matrix_from_quat

        pose = np.asarray(self.pose, dtype=float)
        rot = matrix_from_quat(pose[3:7] / np.linalg.norm(pose[3:7]))
        return np.asarray(self.vertices, dtype=float) @ rot.T + pose[:3]


@dataclass(frozen=True)
class Scene:
    """What does not change during a run.

    link_names : names of the robot links whose world poses the run passes per tick in
        the ``links`` field, shape (n_links, 7) ``[x y z qx qy qz qw]``
    workpiece : the real part, as the cell holds it (or None): where the task's drawn
        variability moves or deforms the part, its real pose and shape
    surface : the fitted surface, tessellated (or None), world frame (pose applies): the
        model's, which the executor follows
    workpiece_model : the part as modelled (nominal pose and shape), only where the real
        part differs from it (else None); the logs draw it faint, beside the real one
    robot_urdf : URDF text of the robot (mesh paths absolute or ``file://``; base at
        the world origin), or None: the logs draw it from the joint angles
        (``logs/robot.py``); a URDF or mesh that cannot be read leaves the logs
        without the robot (one warning on stderr)
    joint_names : the URDF joints whose angles the ``q`` tick field holds, in order
    """

    link_names: tuple[str, ...] = ()
    workpiece: Mesh | None = None
    surface: Mesh | None = None
    workpiece_model: Mesh | None = None
    robot_urdf: str | None = None
    joint_names: tuple[str, ...] = JOINT_NAMES


@dataclass(frozen=True)
class Event:
    """Something that happened at one instant: ``segment``, ``gripper``, ``watchdog``,
    ``validation``, ... ``detail`` is a JSON-serialisable mapping or string."""

    t: float
    name: str
    detail: Any = None


@dataclass
class RunData:
    """A run as read back from its log.

    ticks : per-tick columns, ``ticks[name]`` an array of shape (n,) or (n, k) for every
        numeric field of :data:`TICK_FIELDS`; ``segment_name`` (n,) strings.
    segments : one dict per segment change: t, segment, segment_name, mode,
        correction_variables
    complete : False when the log ended early (truncated or killed run)
    warnings : what the reader noticed (truncation, missing summary, ...)
    """

    path: str
    config: dict
    ticks: dict[str, np.ndarray]
    events: list[Event]
    segments: list[dict]
    summary: dict | None
    complete: bool
    warnings: list[str]
    link_names: tuple[str, ...] = ()

    @property
    def n_ticks(self) -> int:
        return len(self.ticks["t"]) if "t" in self.ticks else 0
