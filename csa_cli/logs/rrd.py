"""Write ``log.rrd`` with the Rerun SDK (the only module that imports ``rerun``).

A recording stream of our own (never the global one) writes to a file sink; the bulk
time series go in with ``send_columns`` once per BATCH_S of run time (every block, BLOCK_S,
when a viewer streams live), the 3-D transforms at POSE_RATE_HZ, and with them one piece
of each path (nominal, executed: the points sampled since the last piece), the surface and
work piece once as static data. A blueprint opens on the 3-D view beside the plots.
With a robot model (:mod:`csa_cli.logs.robot`) its links are entities nested as its tree
under ``world/robot``, their meshes static, the moving joints' transforms at the pose rate.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..errors import CsaError, shown
from . import schema as S
from .jsonutil import json_bytes, json_text
from .viewer import unreachable, viewer_address, viewer_binary

TIMELINE = "time"
#: Entity of the robot's tree (its links nested below, from the URDF's root link).
ROBOT_ENTITY = "world/robot"
FORCE_ARROW_SCALE = 0.005  # metres of arrow per newton
#: Run time (s) of the time series sent to the file at once (plots, tool, force, links):
#: each send_columns is one Arrow chunk per entity with a fixed cost (the SDK's Python
#: layer and its threads). 5 s instead of every 1 s block: the log writer's CPU for
#: log.rrd alone 1.71 -> 1.16 s (imports included) for a 93 s layup run (its child input
#: replayed, medians of 10 interleaved repeats).
BATCH_S = 5.0
#: s the end of a run waits for a live viewer (``--rerun``) to take the rest of its data;
#: a viewer that went away during the run costs the run this much, then a warning
LIVE_FLUSH_S = 10.0

#: (entity path, per-tick column, series names or None for one series)
PLOTS: tuple[tuple[str, str, tuple[str, ...] | None], ...] = (
    ("plots/input", "input", ("x", "y", "z")),
    ("plots/correction", "correction", None),
    ("plots/nominal", "nominal", None),
    ("plots/commanded", "commanded", None),
    ("plots/force/measured", "force_measured", ("measured",)),
    ("plots/force/setpoint", "force_setpoint", ("setpoint",)),
    ("plots/rate", "rate", ("rate",)),
    ("plots/phase", "phase", ("phase",)),
    ("plots/segment", "segment", ("segment",)),
    ("plots/flags", "_flags", S.FLAG_NAMES),
)


def durations(t):
    """Run times (s, a float or an array) as whole nanoseconds (``np.timedelta64``),
    rounded to the nearest: Rerun turns float seconds into nanoseconds by truncating in
    some releases and by rounding in others, so csa does it, the same in every one."""
    ns = np.round(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
    return ns.astype("timedelta64[ns]") if ns.ndim else np.timedelta64(int(ns), "ns")


def blueprint() -> rrb.Blueprint:
    """3-D scene on the left, the plots on the right, config and events in tabs."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="world", name="scene"),
                rrb.Tabs(
                    rrb.TextLogView(origin="events", name="events"),
                    rrb.TextDocumentView(origin="config", name="config"),
                    rrb.TextDocumentView(origin="summary", name="summary"),
                ),
                row_shares=[4, 1],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="plots/input", name="input"),
                rrb.TimeSeriesView(origin="plots/correction", name="correction"),
                rrb.TimeSeriesView(origin="plots/force", name="force (N)"),
                rrb.Tabs(
                    rrb.TimeSeriesView(origin="plots/rate", name="rate"),
                    rrb.TimeSeriesView(origin="plots/phase", name="phase"),
                    rrb.TimeSeriesView(origin="plots/segment", name="segment"),
                    rrb.TimeSeriesView(origin="plots/flags", name="flags"),
                    rrb.TimeSeriesView(origin="plots/nominal", name="nominal"),
                    rrb.TimeSeriesView(origin="plots/commanded", name="commanded"),
                ),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )


def live_sink(live: str):
    """The gRPC sink that streams to the live viewer ``live`` (``"spawn"`` or a URL); it
    connects only once it is set. A URL rerun cannot use raises CsaError (--rerun)."""
    try:
        return rr.GrpcSink() if live == "spawn" else rr.GrpcSink(live)
    except RuntimeError as exc:  # the SDK's for a URL it cannot use
        raise CsaError("--rerun", f"not a URL rerun can connect to: {shown(str(exc))}") from None


class RrdLogWriter:
    """One ``log.rrd``; ``live``: None (file only), ``"spawn"`` (start a viewer, if one is
    installed) or a ``rerun+http://...`` URL of a running viewer.

    A live viewer must accept a connection when the writer opens (a spawned one does once
    ``rr.spawn`` returns): where nothing does within ``viewer.LIVE_PROBE_S``, one warning
    line says so and the writer writes the file alone (rerun's own sink would retry for
    seconds at the start and again at the end). A viewer that goes away during the run gets
    LIVE_FLUSH_S at the end, then a warning line. The file is written in full either
    way."""

    def __init__(self, path: str | Path, recording_id: str, live: str | None = None):
        self.rec = rr.RecordingStream("csa", recording_id=recording_id)
        self.path = Path(path)
        self.live = live
        sinks = [rr.FileSink(str(path))]
        if live == "spawn":
            if viewer_binary() is None:
                raise CsaError("--rerun", "no Rerun viewer ('rerun') found on PATH")
            # (this recording's: with none given, spawn looks for the global recording,
            # which csa never makes, and silently does nothing)
            rr.spawn(connect=False, recording=self.rec)
        if live:
            sink = live_sink(live)  # (first: rerun's own reading of the URL)
            reason = unreachable(viewer_address(live))
            if reason is None:
                sinks.append(sink)
            else:
                sys.stderr.write(
                    f"warning: --rerun {live}: the viewer was not reached ({reason}); "
                    f"the run is logged to {self.path} alone\n"
                )
                self.live = live = None
        try:
            self.rec.set_sinks(*sinks, default_blueprint=blueprint())
        except RuntimeError as exc:  # the SDK's for a file it cannot create
            if "Failed to create file" not in str(exc):
                raise
            reason = str(exc).split(", path:")[0].removeprefix("Failed to create file: ")
            raise OSError(f"cannot create the file: {reason}") from None
        self.link_names: tuple[str, ...] = ()
        self.paths: dict[str, np.ndarray] = {
            "nominal": np.zeros((0, 3)),
            "executed": np.zeros((0, 3)),
        }
        self.piece = 0
        self._t_last = 0.0  # run time of the last tick written
        # a live viewer gets every block as it comes; a file, BATCH_S of run time at once
        self.batch_s = 0.0 if live else BATCH_S
        self._pending = _empty_pending()
        self.robot = None
        self.joint_paths: list[str] = []

    def begin(self, header: dict, scene: S.Scene, t0: float, robot=None) -> None:
        rec = self.rec
        self.link_names = tuple(scene.link_names)
        text = json_text(header)
        rec.log("config", rr.TextDocument(text, media_type="text/plain"), static=True)
        for name, mesh, color in (
            ("world/workpiece", scene.workpiece, [150, 150, 165, 255]),
            ("world/workpiece_model", scene.workpiece_model, [230, 150, 50, 64]),
            ("world/surface", scene.surface, [50, 150, 255, 128]),
        ):
            if mesh is None:
                continue
            rec.log(
                name,
                rr.Mesh3D(
                    vertex_positions=mesh.world_vertices(),
                    triangle_indices=np.asarray(mesh.faces, dtype=np.uint32),
                    albedo_factor=color,
                ),
                static=True,
            )
        self.robot = robot
        if robot is not None:
            self._log_robot(robot)
        else:  # a point per link, at the link poses the run logs
            for link in self.link_names:
                rec.log(f"world/robot/{link}", rr.Points3D([[0, 0, 0]], radii=0.02), static=True)
        rec.log(
            "world/tool",
            rr.Arrows3D(vectors=np.eye(3) * 0.05, colors=[[255, 0, 0], [0, 255, 0], [0, 0, 255]]),
            static=True,
        )
        for path, _col, names in PLOTS:
            if names:
                rec.log(path, rr.SeriesLines(names=list(names)), static=True)
        self._commit(wait=True)

    def _log_robot(self, robot) -> None:
        """The robot from its URDF, once: an entity per link nested as the tree
        (``world/robot/panda_link0/panda_link1/...``), each fixed joint's transform
        static, each visual a static child of its link (meshes as Mesh3D with vertex
        normals, boxes, spheres, cylinders); the moving joints' transforms follow at
        the pose samples (:meth:`_send`)."""
        rec = self.rec
        path = {robot.root: f"{ROBOT_ENTITY}/{robot.root}"}
        for j in robot.joints:
            path[j.child] = f"{path[j.parent]}/{j.child}"
        self.joint_paths = [path[j.child] for j in robot.joints]
        zero = robot.joint_poses(
            np.zeros((1, max((j.index for j in robot.joints), default=-1) + 1))
        )[0]
        for i, j in enumerate(robot.joints):
            if j.index < 0:
                rec.log(self.joint_paths[i],
                        rr.Transform3D(translation=zero[i, :3], quaternion=zero[i, 3:]),
                        static=True)  # fmt: skip
        count: dict[str, int] = {}
        for v in robot.visuals:
            k = count[v.link] = count.get(v.link, -1) + 1
            entity = f"{path[v.link]}/visual_{k}"
            color = [int(round(255 * c)) for c in v.color]
            pos, quat = v.pose[:3], v.pose[3:]
            if v.kind == "mesh":
                verts = _rotate(quat, v.vertices) + pos
                rec.log(entity, rr.Mesh3D(
                    vertex_positions=verts.astype(np.float32),
                    triangle_indices=v.faces.astype(np.uint32),
                    vertex_normals=_vertex_normals(verts, v.faces).astype(np.float32),
                    albedo_factor=color,
                ), static=True)  # fmt: skip
            elif v.kind == "box":
                rec.log(entity, rr.Boxes3D(half_sizes=[0.5 * v.size], centers=[pos],
                                           quaternions=[quat], colors=[color],
                                           fill_mode="solid"), static=True)  # fmt: skip
            elif v.kind == "sphere":
                r = float(v.size[0])
                rec.log(entity, rr.Ellipsoids3D(half_sizes=[[r, r, r]], centers=[pos],
                                                colors=[color], fill_mode="solid"),
                        static=True)  # fmt: skip
            else:
                rec.log(entity, rr.Cylinders3D(lengths=[v.size[1]], radii=[v.size[0]],
                                               centers=[pos], quaternions=[quat],
                                               colors=[color], fill_mode="solid"),
                        static=True)  # fmt: skip

    def block(self, blk) -> None:
        cols = blk.cols
        if blk.path_points:
            # the path's pieces go with the batch's time series (_send), one piece per
            # path and batch, at the batch's last tick: each rr.log of a new entity has
            # a fixed cost (docs/decisions/0005-decimated-log-channels.md)
            self._pending["path"] += blk.path_points
        if blk.path_tail is not None:
            self._pending["path"].append(blk.path_tail[1])
        if len(cols["t"]):
            self._t_last = float(cols["t"][-1])
            self._buffer(blk)
        for _i, tr in blk.transitions:
            self._text(tr["t"], f"segment {tr['segment']} '{tr['segment_name']}' ({tr['mode']})")
        for e in blk.events:
            self._text(e.t, f"{e.name}: {json_bytes(e.detail).decode()}")

    def _buffer(self, blk) -> None:
        """Keep the block's time series until batch_s of run time is buffered: each
        send_columns call (an Arrow chunk per entity) has a fixed cost in the SDK's
        Python layer and its threads, so fewer, longer chunks cost less."""
        cols, pend = blk.cols, self._pending
        t = cols["t"]
        pend["t"].append(t)
        for path, col, _names in PLOTS:
            if col == "_flags":
                flags = cols["flags"].astype(np.int64)
                vals = np.stack([(flags >> i) & 1 for i in range(len(S.FLAG_NAMES))], 1)
                vals = vals.astype(float)
            else:
                vals = np.asarray(cols[col], dtype=float)
            pend[path].append(vals)
        idx = blk.pose_idx
        if len(idx):
            quat = cols["tool_orientation"][idx]
            bad = ~np.all(np.isfinite(quat), axis=1) | ~np.any(quat, axis=1)
            pend["pose_t"].append(t[idx])
            pend["tool_quat"].append(np.where(bad[:, None], [0.0, 0.0, 0.0, 1.0], quat))
            pend["tool_pos"].append(np.nan_to_num(cols["tool_position"][idx]))
            pend["force"].append(np.nan_to_num(cols["wrench"][idx, :3]) * FORCE_ARROW_SCALE)
            if self.robot is not None:
                q = cols["q"][idx]
                good = np.all(np.isfinite(q), axis=1)
                if np.any(good):
                    pend["q_t"].append(t[idx[good]])
                    pend["q"].append(q[good])
            elif blk.links is not None and self.link_names:
                have = [j for j, lk in enumerate(blk.links) if lk is not None]
                if have:
                    links = np.asarray([blk.links[j] for j in have], dtype=float)
                    if pend["links"] and pend["links"][-1].shape[1:] != links.shape[1:]:
                        self._send()  # another number of links: not one column
                        pend = self._pending
                    pend["links_t"].append(t[idx[have]])
                    pend["links"].append(links)
        if float(t[-1]) - float(pend["t"][0][0]) >= self.batch_s:
            self._send()

    def _send(self) -> None:
        """send_columns of everything buffered (one chunk per entity)."""
        pend, self._pending = self._pending, _empty_pending()
        if pend["path"]:  # the batch's pieces of each path as one (a rr.log each)
            merged = {
                name: np.concatenate([pts[name] for pts in pend["path"]])
                for name in ("nominal", "executed")
            }
            self._log_path_piece(self._t_last, merged)
        if not pend["t"]:
            return
        rec = self.rec
        times = [rr.TimeColumn(TIMELINE, duration=durations(np.concatenate(pend["t"])))]
        for path, _col, _names in PLOTS:
            vals = np.concatenate(pend[path])
            rec.send_columns(path, indexes=times, columns=rr.Scalars.columns(scalars=vals))
        if pend["pose_t"]:
            ptimes = [rr.TimeColumn(TIMELINE, duration=durations(np.concatenate(pend["pose_t"])))]
            pos = np.concatenate(pend["tool_pos"])
            rec.send_columns(
                "world/tool",
                indexes=ptimes,
                columns=rr.Transform3D.columns(
                    translation=pos, quaternion=np.concatenate(pend["tool_quat"])
                ),
            )
            rec.send_columns(
                "world/force",
                indexes=ptimes,
                columns=rr.Arrows3D.columns(origins=pos, vectors=np.concatenate(pend["force"])),
            )
        if pend["q"]:  # the moving joints of the robot, each on its link's entity
            rel = self.robot.joint_poses(np.concatenate(pend["q"]))
            qtimes = [rr.TimeColumn(TIMELINE, duration=durations(np.concatenate(pend["q_t"])))]
            for i, j in enumerate(self.robot.joints):
                if j.index >= 0:
                    rec.send_columns(
                        self.joint_paths[i],
                        indexes=qtimes,
                        columns=rr.Transform3D.columns(
                            translation=rel[:, i, :3], quaternion=rel[:, i, 3:]
                        ),
                    )
        if pend["links"]:
            links = np.concatenate(pend["links"])
            ltimes = [rr.TimeColumn(TIMELINE, duration=durations(np.concatenate(pend["links_t"])))]
            for j, link in enumerate(self.link_names[: links.shape[1]]):
                rec.send_columns(
                    f"world/robot/{link}",
                    indexes=ltimes,
                    columns=rr.Transform3D.columns(
                        translation=links[:, j, :3], quaternion=links[:, j, 3:7]
                    ),
                )
        self._commit()

    def _commit(self, wait: bool = False) -> None:
        """Hand what was logged to the file now (a file only: not with a live viewer).

        The SDK holds ``rr.log`` data (the config, the scene, the events, the path
        pieces) in its batcher up to its flush tick before it writes it, so a run killed
        within that time would leave a file without it. ``wait``: block until it is in
        the file (the config and the scene, once, before the first tick); otherwise the
        write is started and the run goes on (after each batch: no stall in the loop).
        """
        if not self.live:
            self.rec.flush(timeout_sec=1e38 if wait else 0.0)

    def _text(self, t: float, text: str) -> None:
        self.rec.set_time(TIMELINE, duration=durations(t))
        self.rec.log("events", rr.TextLog(text))

    def _log_path_piece(self, t: float, points: dict[str, np.ndarray]) -> None:
        """Each piece of a path is its own entity (``world/path/executed/17``): logged
        once, it stays visible from its time on, so the whole path costs O(n)."""
        self.rec.set_time(TIMELINE, duration=durations(t))
        for name, color in (("nominal", [128, 128, 128]), ("executed", [30, 200, 50])):
            pts = points[name]
            pts = pts[np.all(np.isfinite(pts), axis=1)]
            pts = np.concatenate([self.paths[name], pts]) if len(self.paths[name]) else pts
            if len(pts) >= 2:
                self.rec.log(
                    f"world/path/{name}/{self.piece}",
                    rr.LineStrips3D([pts], colors=[color], radii=0.0015),
                )
                self.paths[name] = pts[-1:]
            elif len(pts):
                self.paths[name] = pts[-1:]
        self.piece += 1

    def end(self, summary_msg: dict, t_end: float) -> None:
        self._send()
        text = json_text(summary_msg)
        self.rec.log("summary", rr.TextDocument(text, media_type="text/plain"), static=True)
        self.abort()

    def abort(self) -> None:
        try:
            self._send()  # what is buffered (an error elsewhere: keep the ticks logged)
        finally:
            self._close_sinks()

    def _close_sinks(self) -> None:
        """Flush and close the file and, with ``--rerun``, the live viewer's stream: a
        viewer that cannot be reached (not running, gone, never started) gets
        LIVE_FLUSH_S and a warning line; log.rrd is written in full either way."""
        if not self.live:
            self.rec.flush()
            self.rec.disconnect()
            return
        try:
            self.rec.flush(timeout_sec=LIVE_FLUSH_S)
        except RuntimeError as exc:
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            sys.stderr.write(
                f"warning: --rerun {self.live}: the viewer was not reached ({reason}); "
                f"{self.path} is written in full\n"
            )
        finally:
            self.rec.disconnect()


def _rotate(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Points v (n, 3) rotated by the unit quaternion quat [x y z w]."""
    from .robot import quat_rotate

    return quat_rotate(quat[None, :], v)


def _vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit vertex normals (n, 3): the area-weighted sum of the faces' normals."""
    a, b, c = (verts[faces[:, k]] for k in range(3))
    face = np.cross(b - a, c - a)
    out = np.zeros_like(verts)
    for k in range(3):
        np.add.at(out, faces[:, k], face)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return np.divide(out, norm, out=np.zeros_like(out), where=norm > 0)


def _empty_pending() -> dict[str, list]:
    keys = ["t", "pose_t", "tool_pos", "tool_quat", "force", "links_t", "links", "path",
            "q_t", "q"]  # fmt: skip
    return {k: [] for k in keys + [path for path, _c, _n in PLOTS]}
