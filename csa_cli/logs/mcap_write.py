"""Write ``log.mcap`` with the Foxglove SDK: typed Foxglove channels for the 3-D scene,
``csa.Tick`` protobuf messages for every tick, JSON for config, events and summary.

This is the only module that imports ``foxglove``. The SDK writes chunked, indexed MCAP
as it goes (LZ4 chunks of CHUNK_SIZE bytes) into a :class:`~.wholefile.WholeChunkFile`,
which puts only whole chunks on disk, each followed by a provisional footer: a killed
run's log is a valid MCAP up to its last whole chunk, for any reader; ``close`` writes
the summary section (statistics, chunk indexes, footer). With a robot model
(:mod:`csa_cli.logs.robot`) ``/tf`` is its tree, computed from the joint angles, and
``/scene/robot`` has its meshes, once.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import foxglove
import numpy as np
from foxglove import messages as fm
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from . import schema as S
from .jsonutil import json_bytes
from .tickcodec import FILE_DESCRIPTOR_SET, MESSAGE_SIZE, SCHEMA_NAME, encode_block, varint
from .wholefile import WholeChunkFile

CHUNK_SIZE = 512 * 1024  # uncompressed bytes per chunk (about 1000 ticks)
#: Chunk compression: LZ4, not the SDK's default zstd: cheaper to write and read, for a
#: somewhat larger file (docs/decisions/0004-mcap-lz4-chunks.md). Every MCAP reader
#: takes LZ4 chunks.
COMPRESSION = MCAPCompression.Lz4
FORCE_ARROW_SCALE = 0.005  # metres of arrow per newton


_OBJECT_SCHEMA = b'{"type":"object"}'


class McapLogWriter:
    """One ``log.mcap``; called by :class:`~csa_cli.logs.logger.RunLogger`."""

    def __init__(self, path: str | Path, start_time_ns: int):
        self.start_ns = int(start_time_ns)
        self.ctx = foxglove.Context()
        opts = MCAPWriteOptions(
            compression=COMPRESSION,
            chunk_size=CHUNK_SIZE,
            compression_threads=0,
        )
        # (a file object that leaves only whole chunks on disk: a killed run's log is
        # readable by any MCAP reader to its last whole chunk; .wholefile)
        self.file = WholeChunkFile(path)
        self.writer = foxglove.open_mcap(self.file, context=self.ctx, writer_options=opts)
        ctx = self.ctx

        def json_channel(topic: str, name: str) -> foxglove.Channel:
            sch = foxglove.Schema(name=name, encoding="jsonschema", data=_OBJECT_SCHEMA)
            return foxglove.Channel(topic, schema=sch, message_encoding="json", context=ctx)

        self.ch_config = json_channel(S.TOPIC_CONFIG, "csa.Config")
        self.ch_segment = json_channel(S.TOPIC_SEGMENT, "csa.Segment")
        self.ch_event = json_channel(S.TOPIC_EVENT, "csa.Event")
        self.ch_summary = json_channel(S.TOPIC_SUMMARY, "csa.Summary")
        tick_schema = foxglove.Schema(
            name=SCHEMA_NAME, encoding="protobuf", data=FILE_DESCRIPTOR_SET
        )
        self.ch_tick = foxglove.Channel(
            S.TOPIC_TICK, schema=tick_schema, message_encoding="protobuf", context=ctx
        )
        from foxglove.channels import SceneUpdateChannel

        # /tf: foxglove.FrameTransforms, encoded here a block at a time (tf_messages),
        # not through the SDK's message classes (five Python objects per transform)
        self.ch_tf = foxglove.Channel(
            S.TOPIC_TF, schema=_tf_schema(), message_encoding="protobuf", context=ctx
        )
        self.ch_scene = SceneUpdateChannel(S.TOPIC_SCENE, context=ctx)
        self.ch_robot = SceneUpdateChannel(S.TOPIC_ROBOT, context=ctx)
        self.ch_path = SceneUpdateChannel(S.TOPIC_PATH, context=ctx)
        self.ch_force = SceneUpdateChannel(S.TOPIC_FORCE, context=ctx)
        self.link_names: tuple[str, ...] = ()
        self.robot = None
        self._path_last: dict[str, list] = {"nominal": [], "executed": []}
        self._path_piece = 0

    def _ns(self, t: float) -> int:
        return self.start_ns + int(round(t * 1e9))

    def _stamp(self, t: float) -> fm.Timestamp:
        ns = self._ns(t)
        return fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)

    # --- start -------------------------------------------------------------------
    def begin(self, header: dict, scene: S.Scene, t0: float, robot=None) -> None:
        self.link_names = tuple(scene.link_names)
        self.robot = robot
        payload = json_bytes(header)
        self.ch_config.log(payload, log_time=self._ns(t0))
        self.writer.write_metadata("csa", {"format": S.LOG_FORMAT, "header": payload.decode()})
        self.file.commit()  # (the header and metadata: a valid file before the first chunk)
        entities = []
        for name, mesh, color in (
            ("workpiece", scene.workpiece, fm.Color(r=0.6, g=0.6, b=0.65, a=1.0)),
            ("workpiece_model", scene.workpiece_model, fm.Color(r=0.9, g=0.6, b=0.2, a=0.25)),
            ("surface", scene.surface, fm.Color(r=0.2, g=0.6, b=1.0, a=0.5)),
        ):
            if mesh is None:
                continue
            verts = np.asarray(mesh.vertices, dtype=float)
            pose = np.asarray(mesh.pose, dtype=float)
            tri = fm.TriangleListPrimitive(
                pose=_pose(pose[:3], pose[3:7]),
                points=[fm.Point3(x=p[0], y=p[1], z=p[2]) for p in verts.tolist()],
                indices=np.asarray(mesh.faces, dtype=int).ravel().tolist(),
                color=color,
            )
            entities.append(
                fm.SceneEntity(
                    timestamp=self._stamp(t0), frame_id=S.WORLD_FRAME, id=name, triangles=[tri]
                )
            )
        if entities:
            self.ch_scene.log(fm.SceneUpdate(entities=entities), log_time=self._ns(t0))
        if robot is not None:
            self.ch_robot.log(robot_scene(robot, self._stamp(t0)), log_time=self._ns(t0))

    # --- blocks of ticks -----------------------------------------------------------
    def block(self, blk) -> None:
        cols = blk.cols
        n = len(cols["t"])
        data = encode_block(cols)
        times = (self.start_ns + np.round(cols["t"] * 1e9).astype(np.int64)).tolist()
        extras: dict[int, list] = {}
        self._tf = tf_messages(self.start_ns, self.link_names, blk, self.robot)
        for j, i in enumerate(blk.pose_idx.tolist()):
            extras.setdefault(i, []).append(("pose", j))
        for j, i in enumerate(blk.arrow_idx.tolist()):
            extras.setdefault(i, []).append(("arrow", j))
        for j, i in enumerate(blk.path_pub_idx.tolist()):
            extras.setdefault(i, []).append(("path", j))
        for k, (i, _tr) in enumerate(blk.transitions):
            extras.setdefault(i, []).append(("segment", k))
        ev_idx = np.searchsorted(cols["t"], [e.t for e in blk.events], side="right")
        late = []
        for e, i in zip(blk.events, ev_idx.tolist(), strict=True):
            if i >= n:
                late.append(e)
            else:
                extras.setdefault(i, []).append(("event", e))
        base = getattr(self.ch_tick, "base", None)  # skips a Python wrapper per message
        if base is not None:
            log = base.log  # (message, log time, sink id)
        else:

            def log(msg: bytes, log_time: int, _sink, _log=self.ch_tick.log) -> None:
                _log(msg, log_time=log_time)

        size = MESSAGE_SIZE
        start = 0
        for i in sorted(extras):
            for k in range(start, i):
                log(data[k * size : (k + 1) * size], times[k], None)
            start = i
            for kind, arg in extras[i]:
                self._extra(kind, arg, i, blk)
        for k in range(start, n):
            log(data[k * size : (k + 1) * size], times[k], None)
        if blk.path_tail is not None:
            self._path(*blk.path_tail)
        for e in late:
            self._event(e)

    def _extra(self, kind: str, arg, i: int, blk) -> None:
        cols = blk.cols
        t = float(cols["t"][i])
        if kind == "segment":
            self.ch_segment.log(json_bytes(blk.transitions[arg][1]), log_time=self._ns(t))
        elif kind == "event":
            self._event(arg)
        elif kind == "pose":
            self._pose_sample(t, arg)
        elif kind == "arrow":
            self._arrow(t, cols["tool_position"][i].tolist(), cols["wrench"][i, :3].tolist())
        elif kind == "path":
            self._path(t, blk.path_points[arg])

    def _event(self, e: S.Event) -> None:
        msg = {"t": e.t, "name": e.name, "detail": e.detail}
        self.ch_event.log(json_bytes(msg), log_time=self._ns(e.t))

    def _pose_sample(self, t: float, j: int) -> None:
        msg = self._tf[j]
        if msg is not None:
            self.ch_tf.log(msg, log_time=self._ns(t))

    def _arrow(self, t: float, origin: list, force: list) -> None:
        """The force arrow at the tool; ``origin`` and ``force`` as float lists (plain
        float math: three floats are not worth numpy's per-call overhead)."""
        if not all(math.isfinite(v) for v in origin):
            return
        mag = math.sqrt(sum(f * f for f in force)) if all(map(math.isfinite, force)) else 0.0
        quat = _quat_from_x([f / mag for f in force]) if mag > 1e-9 else [0.0, 0.0, 0.0, 1.0]
        length = max(mag * FORCE_ARROW_SCALE, 1e-4)
        arrow = fm.ArrowPrimitive(
            pose=_pose(origin, quat),
            shaft_length=0.75 * length,
            shaft_diameter=0.004,
            head_length=0.25 * length,
            head_diameter=0.01,
            color=fm.Color(r=1.0, g=0.3, b=0.1, a=1.0),
        )
        ent = fm.SceneEntity(
            timestamp=self._stamp(t), frame_id=S.WORLD_FRAME, id="force", arrows=[arrow]
        )
        self.ch_force.log(fm.SceneUpdate(entities=[ent]), log_time=self._ns(t))

    def _path(self, t: float, points: dict[str, np.ndarray]) -> None:
        """One piece of each path polyline (the points since the last piece)."""
        entities = []
        colors = {
            "nominal": fm.Color(r=0.5, g=0.5, b=0.5, a=1.0),
            "executed": fm.Color(r=0.1, g=0.8, b=0.2, a=1.0),
        }
        for name, pts in points.items():
            pts = [p for p in pts.tolist() if all(math.isfinite(v) for v in p)]
            pts = self._path_last[name][-1:] + pts
            self._path_last[name] = pts
            if len(pts) < 2:  # a lone point: the next piece starts from it
                continue
            line = fm.LinePrimitive(
                type=fm.LinePrimitiveLineType.LineStrip,
                thickness=0.003,
                points=[fm.Point3(x=p[0], y=p[1], z=p[2]) for p in pts],
                color=colors[name],
            )
            entities.append(
                fm.SceneEntity(
                    timestamp=self._stamp(t),
                    frame_id=S.WORLD_FRAME,
                    id=f"{name}/{self._path_piece}",
                    lines=[line],
                )
            )
        self._path_piece += 1
        if entities:
            self.ch_path.log(fm.SceneUpdate(entities=entities), log_time=self._ns(t))

    # --- end -----------------------------------------------------------------------
    def end(self, summary_msg: dict, t_end: float) -> None:
        self.ch_summary.log(json_bytes(summary_msg), log_time=self._ns(t_end))
        self.writer.close()
        self.file.close()

    def abort(self) -> None:
        self.writer.close()
        self.file.close()


def robot_scene(robot, stamp: fm.Timestamp) -> fm.SceneUpdate:
    """The robot's visuals as one ``foxglove.SceneUpdate``: an entity ``robot/<link>``
    per link with visuals, in the link's frame (so /tf moves it): meshes as indexed
    ``TriangleListPrimitive``, boxes, spheres and cylinders as Foxglove's primitives,
    each at its URDF origin and in its URDF colour."""
    by_link: dict[str, dict[str, list]] = {}
    for v in robot.visuals:
        prims = by_link.setdefault(v.link, {"triangles": [], "cubes": [], "spheres": [],
                                            "cylinders": []})  # fmt: skip
        pose = _pose(v.pose[:3], v.pose[3:])
        color = fm.Color(r=v.color[0], g=v.color[1], b=v.color[2], a=v.color[3])
        size = v.size.tolist()
        if v.kind == "mesh":
            prims["triangles"].append(fm.TriangleListPrimitive(
                pose=pose,
                points=[fm.Point3(x=x, y=y, z=z) for x, y, z in v.vertices.tolist()],
                indices=v.faces.ravel().tolist(),
                color=color,
            ))  # fmt: skip
        elif v.kind == "box":
            box = fm.Vector3(x=size[0], y=size[1], z=size[2])
            prims["cubes"].append(fm.CubePrimitive(pose=pose, size=box, color=color))
        elif v.kind == "sphere":
            d = 2.0 * size[0]
            ball = fm.Vector3(x=d, y=d, z=d)
            prims["spheres"].append(fm.SpherePrimitive(pose=pose, size=ball, color=color))
        else:  # cylinder: radius, length, along z (Foxglove: scales 1 at both ends)
            d = 2.0 * size[0]
            prims["cylinders"].append(fm.CylinderPrimitive(
                pose=pose, size=fm.Vector3(x=d, y=d, z=size[1]), bottom_scale=1.0,
                top_scale=1.0, color=color,
            ))  # fmt: skip
    entities = [
        fm.SceneEntity(timestamp=stamp, frame_id=link, id=f"robot/{link}", **prims)
        for link, prims in by_link.items()
    ]
    return fm.SceneUpdate(entities=entities)


def robot_frames(robot) -> tuple[tuple[str, str], ...]:
    """(parent, child) of the robot's frames in /tf: ``world`` -> its root link, then
    each joint's parent link -> child link (the URDF tree)."""
    return ((S.WORLD_FRAME, robot.root), *((j.parent, j.child) for j in robot.joints))


def robot_tf_poses(robot, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The poses of :func:`robot_frames` for joint angles ``q`` (m, k): array (m,
    n_frames, 7), and which samples have finite angles (m,) bool (the others have no
    robot frames)."""
    q = np.asarray(q, dtype=float)
    good = np.all(np.isfinite(q), axis=1)
    rel = robot.joint_poses(np.where(good[:, None], q, 0.0))
    root = np.broadcast_to(np.array([0, 0, 0, 0, 0, 0, 1.0]), (len(q), 1, 7))
    return np.concatenate([root, rel], axis=1), good


def tf_messages(start_ns: int, link_names: tuple, blk, robot=None) -> list[bytes | None]:
    """The /tf message (``foxglove.FrameTransforms``, protobuf) of each pose sample of a
    block (None where it has no frame), stamped with its tick's time.

    A sample's frames: with a ``robot`` (:class:`~csa_cli.logs.robot.Robot`) its tree,
    :func:`robot_frames`, from the sample's joint angles ``q``; without one, ``world``
    -> each of ``link_names`` at its logged ``links`` pose (as many as both the names
    and the sample have). Then the tool, commanded and nominal points, parent
    ``world``, where their positions are finite, all three with the tool's orientation
    (identity where that is not finite or all zero). The bytes are those of encoding
    each frame in turn (the tests' reference, itself checked against the SDK's own
    encoding), built for the whole block at once: samples with the same frames and the
    same length of timestamp are one numpy array of messages, a copy of their constant
    bytes each (``_TfLayout``) with the stamps and the doubles written in column by
    column, instead of packing each frame in Python.
    """
    idx = blk.pose_idx
    m = len(idx)
    if not m:
        return []
    cols = blk.cols
    quat = cols["tool_orientation"][idx]
    bad = ~np.all(np.isfinite(quat), axis=1) | ~np.any(quat, axis=1)
    quat = np.where(bad[:, None], [0.0, 0.0, 0.0, 1.0], quat)
    points = [
        ((S.WORLD_FRAME, name), np.concatenate([cols[key][idx], quat], axis=1))
        for name, key in (
            (S.TOOL_FRAME, "tool_position"),
            ("tool_commanded", "commanded_position"),
            ("tool_nominal", "nominal_position"),
        )
    ]
    finite = np.stack([np.all(np.isfinite(pose[:, :3]), axis=1) for _n, pose in points], 1)
    if robot is not None:
        pairs = robot_frames(robot)
        poses, good = robot_tf_poses(robot, cols["q"][idx])
        links = [poses[j] if good[j] else None for j in range(m)]
    else:
        pairs = tuple((S.WORLD_FRAME, name) for name in link_names)
        links = blk.links if blk.links is not None else [None] * m
    n_pairs = len(pairs)
    t = cols["t"][idx].tolist()
    heads = []
    groups: dict[tuple, list[int]] = {}
    for j, ok in enumerate(finite.tolist()):
        ns = start_ns + int(round(t[j] * 1e9))
        inner = b"\x08" + varint(ns // 1_000_000_000) + b"\x10" + varint(ns % 1_000_000_000)
        head = b"\x0a" + bytes((len(inner),)) + inner
        heads.append(head)
        lk = links[j]
        n_links = 0 if lk is None else min(len(lk), n_pairs)
        groups.setdefault((n_links, tuple(ok), len(head)), []).append(j)
    out: list[bytes | None] = [None] * m
    for (n_links, ok, n_head), js in groups.items():
        names = pairs[:n_links]
        parts = []
        if n_links:
            parts.append(np.stack([np.asarray(links[j], dtype=float)[:n_links] for j in js]))
        for (pair, pose), good in zip(points, ok, strict=True):
            if good:
                names += (pair,)
                parts.append(pose[js][:, None, :])
        if not names:
            continue
        poses = np.concatenate(parts, axis=1)  # (samples, frames, 7)
        layout = _tf_layout(names, n_head)
        msgs = np.tile(layout.template, (len(js), 1))
        hd = np.frombuffer(b"".join([heads[j] for j in js]), dtype=np.uint8)
        hd = hd.reshape(len(js), n_head)
        rec_u8 = np.tile(_TF_POSE_TAGS, (len(js), len(names), 1))  # (.., 67) bytes
        rec = rec_u8.view(_TF_POSE_DTYPE)[..., 0]
        for c in range(7):
            rec[f"v{c}"] = poses[:, :, c]
        for f, (at_head, at_pose) in enumerate(layout.offsets):
            msgs[:, at_head : at_head + n_head] = hd
            msgs[:, at_pose : at_pose + _TF_POSE.size] = rec_u8[:, f]
        for j, msg in zip(js, msgs, strict=True):
            out[j] = msg.tobytes()
    return out


class _TfLayout:
    """A FrameTransforms message of given frames ((parent, child) pairs) and timestamp
    length: its bytes with the constant parts written (tags, lengths, names; zeros for
    stamps and doubles) and, per frame, where its copy of the timestamp and its pose
    record start."""

    def __init__(self, names: tuple, n_head: int):
        parts, offsets, at = [], [], 0
        for parent, child in names:
            up, raw = parent.encode(), child.encode()
            name = b"\x12" + varint(len(up)) + up + b"\x1a" + varint(len(raw)) + raw
            pre = b"\x0a" + varint(n_head + _TF_POSE.size + len(name))
            offsets.append((at + len(pre), at + len(pre) + n_head + len(name)))
            parts += (pre, bytes(n_head), name, _TF_POSE_TAGS.tobytes())
            at += len(pre) + n_head + len(name) + _TF_POSE.size
        self.template = np.frombuffer(b"".join(parts), dtype=np.uint8)
        self.offsets = offsets


_TF_LAYOUTS: dict[tuple, _TfLayout] = {}


def _tf_layout(names: tuple, n_head: int) -> _TfLayout:
    layout = _TF_LAYOUTS.get((names, n_head))
    if layout is None:
        if len(_TF_LAYOUTS) > 256:  # (a cache, not a leak: runs have a few)
            _TF_LAYOUTS.clear()
        layout = _TF_LAYOUTS[names, n_head] = _TfLayout(names, n_head)
    return layout


def _pose(pos, quat) -> fm.Pose:
    return fm.Pose(
        position=fm.Vector3(x=float(pos[0]), y=float(pos[1]), z=float(pos[2])),
        orientation=fm.Quaternion(
            x=float(quat[0]), y=float(quat[1]), z=float(quat[2]), w=float(quat[3])
        ),
    )


_TF_SCHEMA: foxglove.Schema | None = None
#: translation (field 4: Vector3 x, y, z) and rotation (field 5: Quaternion x, y, z, w) of
#: a FrameTransform, every double written (proto3 readers take explicit zeros as zeros)
_TF_POSE = struct.Struct("<BBBdBdBd" + "BBBdBdBdBd")
#: the same record as a numpy dtype: tag bytes, then the doubles v0..v6 (unaligned)
_TF_POSE_DTYPE = np.dtype({
    "names": [f"v{c}" for c in range(7)],
    "formats": ["<f8"] * 7,
    "offsets": [3, 12, 21, 32, 41, 50, 59],
    "itemsize": 67,
})  # fmt: skip
_TF_POSE_TAGS = np.frombuffer(_TF_POSE.pack(
    0x22, 27, 0x09, 0.0, 0x11, 0.0, 0x19, 0.0, 0x2A, 36, 0x09, 0.0, 0x11, 0.0, 0x19, 0.0, 0x21, 0.0
), dtype=np.uint8)  # fmt: skip


def _tf_schema() -> foxglove.Schema:
    """The SDK's own schema of ``foxglove.FrameTransforms`` (protobuf)."""
    global _TF_SCHEMA
    if _TF_SCHEMA is None:
        from foxglove.channels import FrameTransformsChannel

        sch = FrameTransformsChannel("/schema", context=foxglove.Context()).schema()
        _TF_SCHEMA = foxglove.Schema(name=sch.name, encoding=sch.encoding, data=sch.data)
    return _TF_SCHEMA


def _quat_from_x(direction) -> list[float]:
    """Quaternion [x y z w] rotating +x onto the unit vector ``direction`` (3 floats)."""
    dx, dy, dz = direction
    c = dx  # dot(+x, d)
    if c < -1 + 1e-12:
        return [0.0, 0.0, 1.0, 0.0]
    # cross(+x, d) = (0, -dz, dy); q = (axis, 1 + c), normalised
    qx, qy, qz, qw = 0.0, -dz, dy, 1.0 + c
    norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    return [qx / norm, qy / norm, qz / norm, qw / norm]
