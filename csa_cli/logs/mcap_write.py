"""Write ``log.mcap`` with the Foxglove SDK: typed Foxglove channels for the 3-D scene,
``csa.Tick`` protobuf messages for every tick, JSON for config, events and summary.

This is the only module that imports ``foxglove``. The SDK writes chunked, indexed MCAP
as it goes (zstd chunks of CHUNK_SIZE bytes): a killed run keeps every chunk that was
complete, and ``close`` writes the summary section (statistics, chunk indexes, footer).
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

CHUNK_SIZE = 512 * 1024  # uncompressed bytes per chunk (about 1000 ticks)
#: zstd level of the chunks. For a 93 s layup run, level 1 instead of the SDK's default
#: (3) saves ~0.15 s of the log writer's CPU (1.70 -> 1.55 s for log.mcap alone, 10
#: interleaved repeats) for a 2.5 % larger file (27.7 vs 27.1 MB).
ZSTD_LEVEL = 1
FORCE_ARROW_SCALE = 0.005  # metres of arrow per newton


_OBJECT_SCHEMA = b'{"type":"object"}'


class McapLogWriter:
    """One ``log.mcap``; called by :class:`~csa_cli.logs.logger.RunLogger`."""

    def __init__(self, path: str | Path, start_time_ns: int):
        self.start_ns = int(start_time_ns)
        self.ctx = foxglove.Context()
        opts = MCAPWriteOptions(
            compression=MCAPCompression.Zstd,
            compression_level=ZSTD_LEVEL,
            chunk_size=CHUNK_SIZE,
            compression_threads=0,
        )
        self.writer = foxglove.open_mcap(
            str(path), allow_overwrite=True, context=self.ctx, writer_options=opts
        )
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

        # /tf: foxglove.FrameTransforms, encoded here (_frame_transforms), not through
        # the SDK's message classes (five objects a transform, ~35 us a 12-frame message)
        self.ch_tf = foxglove.Channel(
            S.TOPIC_TF, schema=_tf_schema(), message_encoding="protobuf", context=ctx
        )
        self.ch_scene = SceneUpdateChannel(S.TOPIC_SCENE, context=ctx)
        self.ch_path = SceneUpdateChannel(S.TOPIC_PATH, context=ctx)
        self.ch_force = SceneUpdateChannel(S.TOPIC_FORCE, context=ctx)
        self.link_names: tuple[str, ...] = ()
        self._path_last: dict[str, list] = {"nominal": [], "executed": []}
        self._path_piece = 0

    def _ns(self, t: float) -> int:
        return self.start_ns + int(round(t * 1e9))

    def _stamp(self, t: float) -> fm.Timestamp:
        ns = self._ns(t)
        return fm.Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)

    # --- start -------------------------------------------------------------------
    def begin(self, header: dict, scene: S.Scene, t0: float) -> None:
        self.link_names = tuple(scene.link_names)
        payload = json_bytes(header)
        self.ch_config.log(payload, log_time=self._ns(t0))
        self.writer.write_metadata("csa", {"format": S.LOG_FORMAT, "header": payload.decode()})
        entities = []
        for name, mesh, color in (
            ("workpiece", scene.workpiece, fm.Color(r=0.6, g=0.6, b=0.65, a=1.0)),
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

    # --- blocks of ticks -----------------------------------------------------------
    def block(self, blk) -> None:
        cols = blk.cols
        n = len(cols["t"])
        data = encode_block(cols)
        times = (self.start_ns + np.round(cols["t"] * 1e9).astype(np.int64)).tolist()
        extras: dict[int, list] = {}
        self._poses = _pose_lists(blk)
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

            def log(msg: bytes, log_time: int, _log=base.log) -> None:
                _log(msg, log_time, None)
        else:
            log = self.ch_tick.log
        size = MESSAGE_SIZE
        start = 0
        for i in sorted(extras):
            for k in range(start, i):
                log(data[k * size : (k + 1) * size], log_time=times[k])
            start = i
            for kind, arg in extras[i]:
                self._extra(kind, arg, i, blk)
        for k in range(start, n):
            log(data[k * size : (k + 1) * size], log_time=times[k])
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
        links, frames = self._poses
        tfs = []
        if links is not None and links[j] is not None:
            tfs += zip(self.link_names, links[j], strict=False)  # (name, [x y z qx qy qz qw])
        for name, (pos, quat) in frames[j]:
            tfs.append((name, pos + quat))
        if tfs:
            ns = self._ns(t)
            self.ch_tf.log(_frame_transforms(ns // 1_000_000_000, ns % 1_000_000_000, tfs),
                           log_time=ns)  # fmt: skip

    def _arrow(self, t: float, origin: list, force: list) -> None:
        """The force arrow at the tool; ``origin`` and ``force`` as float lists (math on
        three floats: numpy's per-call cost was ~200 us an arrow)."""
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

    def abort(self) -> None:
        self.writer.close()


def _pose_lists(blk) -> tuple[list | None, list[list]]:
    """Per pose sample of a block: link poses and the (frame, (pos, quat)) of the tool,
    commanded and nominal points, as Python lists (numpy work done once per block)."""
    idx = blk.pose_idx
    cols = blk.cols
    quat = cols["tool_orientation"][idx]
    bad = ~np.all(np.isfinite(quat), axis=1) | ~np.any(quat, axis=1)
    quat = np.where(bad[:, None], [0.0, 0.0, 0.0, 1.0], quat).tolist()
    frames: list[list] = [[] for _ in range(len(idx))]
    for name, key in (
        (S.TOOL_FRAME, "tool_position"),
        ("tool_commanded", "commanded_position"),
        ("tool_nominal", "nominal_position"),
    ):
        pos = cols[key][idx]
        ok = np.all(np.isfinite(pos), axis=1).tolist()
        for j, (p, good) in enumerate(zip(pos.tolist(), ok, strict=True)):
            if good:
                frames[j].append((name, (p, quat[j])))
    links = None
    if blk.links is not None:
        links = [None if lk is None else np.asarray(lk, dtype=float).tolist() for lk in blk.links]
    return links, frames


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
_TF_PARENT = b"\x12" + bytes([len(S.WORLD_FRAME)]) + S.WORLD_FRAME.encode()
#: (child frame name, length of the message's head) -> the FrameTransform's own tag and
#: length, and its field 3 (the name: tag, length, UTF-8): both fixed for a head length
_TF_FRAME_HEADS: dict[tuple[str, int], tuple[bytes, bytes]] = {}


def _tf_schema() -> foxglove.Schema:
    """The SDK's own schema of ``foxglove.FrameTransforms`` (protobuf)."""
    global _TF_SCHEMA
    if _TF_SCHEMA is None:
        from foxglove.channels import FrameTransformsChannel

        sch = FrameTransformsChannel("/schema", context=foxglove.Context()).schema()
        _TF_SCHEMA = foxglove.Schema(name=sch.name, encoding=sch.encoding, data=sch.data)
    return _TF_SCHEMA


def _frame_transforms(sec: int, nsec: int, frames: list) -> bytes:
    """A ``foxglove.FrameTransforms`` message (protobuf): for each ``(child, pose)`` of
    ``frames`` (pose: x, y, z, qx, qy, qz, qw) a FrameTransform from ``world`` stamped
    ``sec``, ``nsec``.
    """
    inner = b"\x08" + varint(sec) + b"\x10" + varint(nsec)  # Timestamp seconds, nanos
    head = b"\x0a" + bytes((len(inner),)) + inner + _TF_PARENT  # len(inner) <= 17
    n_head = len(head)
    pack = _TF_POSE.pack
    heads = _TF_FRAME_HEADS
    out = []
    for child, p in frames:
        pre = heads.get((child, n_head))
        if pre is None:
            raw = child.encode()
            name = b"\x1a" + varint(len(raw)) + raw
            pre = heads[child, n_head] = (b"\x0a" + varint(n_head + _TF_POSE.size + len(name)),
                                          name)  # fmt: skip
        out += (pre[0], head, pre[1], pack(
            0x22, 27, 0x09, p[0], 0x11, p[1], 0x19, p[2],
            0x2A, 36, 0x09, p[3], 0x11, p[4], 0x19, p[5], 0x21, p[6],
        ))  # fmt: skip
    return b"".join(out)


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
