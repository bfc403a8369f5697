"""Write ``log.rrd`` with the Rerun SDK (the only module that imports ``rerun``).

A recording stream of our own (never the global one) writes to a file sink; the bulk
time series go in with ``send_columns`` once per block (BLOCK_S of run time), the 3-D
transforms at POSE_RATE_HZ, the surface and work piece once as static data. A blueprint
opens on the 3-D view beside the plots.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from ..errors import CsaError
from . import schema as S
from .jsonutil import json_bytes, json_text

TIMELINE = "time"
FORCE_ARROW_SCALE = 0.005  # metres of arrow per newton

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


def viewer_binary() -> str | None:
    """Path of the ``rerun`` viewer executable, or None."""
    return shutil.which("rerun")


class RrdLogWriter:
    """One ``log.rrd``; ``live``: None (file only), ``"spawn"`` (start a viewer, if one is
    installed) or a ``rerun+http://...`` URL of a running viewer."""

    def __init__(self, path: str | Path, recording_id: str, live: str | None = None):
        self.rec = rr.RecordingStream("csa", recording_id=recording_id)
        sinks = [rr.FileSink(str(path))]
        if live == "spawn":
            if viewer_binary() is None:
                raise CsaError("--rerun", "no Rerun viewer ('rerun') found on PATH")
            rr.spawn(connect=False)
            sinks.append(rr.GrpcSink())
        elif live:
            sinks.append(rr.GrpcSink(live))
        self.rec.set_sinks(*sinks, default_blueprint=blueprint())
        self.link_names: tuple[str, ...] = ()
        self.paths: dict[str, np.ndarray] = {
            "nominal": np.zeros((0, 3)),
            "executed": np.zeros((0, 3)),
        }
        self.piece = 0

    def begin(self, header: dict, scene: S.Scene, t0: float) -> None:
        rec = self.rec
        self.link_names = tuple(scene.link_names)
        text = json_text(header)
        rec.log("config", rr.TextDocument(text, media_type="text/plain"), static=True)
        for name, mesh, color in (
            ("world/workpiece", scene.workpiece, [150, 150, 165, 255]),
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

    def block(self, blk) -> None:
        rec = self.rec
        cols = blk.cols
        times = [rr.TimeColumn(TIMELINE, duration=cols["t"])]
        for path, col, _names in PLOTS:
            if col == "_flags":
                flags = cols["flags"].astype(np.int64)
                vals = np.stack([(flags >> i) & 1 for i in range(len(S.FLAG_NAMES))], 1)
                vals = vals.astype(float)
            else:
                vals = np.asarray(cols[col], dtype=float)
            rec.send_columns(path, indexes=times, columns=rr.Scalars.columns(scalars=vals))
        idx = blk.pose_idx
        if len(idx):
            ptimes = [rr.TimeColumn(TIMELINE, duration=cols["t"][idx])]
            quat = cols["tool_orientation"][idx]
            bad = ~np.all(np.isfinite(quat), axis=1) | ~np.any(quat, axis=1)
            quat = np.where(bad[:, None], [0.0, 0.0, 0.0, 1.0], quat)
            pos = np.nan_to_num(cols["tool_position"][idx])
            rec.send_columns(
                "world/tool",
                indexes=ptimes,
                columns=rr.Transform3D.columns(translation=pos, quaternion=quat),
            )
            rec.send_columns(
                "world/force",
                indexes=ptimes,
                columns=rr.Arrows3D.columns(
                    origins=pos,
                    vectors=np.nan_to_num(cols["wrench"][idx, :3]) * FORCE_ARROW_SCALE,
                ),
            )
            if blk.links is not None and self.link_names:
                have = [j for j, lk in enumerate(blk.links) if lk is not None]
                if have:
                    links = np.asarray([blk.links[j] for j in have], dtype=float)
                    ltimes = [rr.TimeColumn(TIMELINE, duration=cols["t"][idx[have]])]
                    for j, link in enumerate(self.link_names[: links.shape[1]]):
                        rec.send_columns(
                            f"world/robot/{link}",
                            indexes=ltimes,
                            columns=rr.Transform3D.columns(
                                translation=links[:, j, :3], quaternion=links[:, j, 3:7]
                            ),
                        )
        for pts in blk.path_points:
            self._log_path_piece(float(cols["t"][-1]), pts)
        for _i, tr in blk.transitions:
            self._text(tr["t"], f"segment {tr['segment']} '{tr['segment_name']}' ({tr['mode']})")
        for e in blk.events:
            self._text(e.t, f"{e.name}: {json_bytes(e.detail).decode()}")

    def _text(self, t: float, text: str) -> None:
        self.rec.set_time(TIMELINE, duration=t)
        self.rec.log("events", rr.TextLog(text))

    def _log_path_piece(self, t: float, points: dict[str, np.ndarray]) -> None:
        """Each piece of a path is its own entity (``world/path/executed/17``): logged
        once, it stays visible from its time on, so the whole path costs O(n)."""
        self.rec.set_time(TIMELINE, duration=t)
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
        text = json_text(summary_msg)
        self.rec.log("summary", rr.TextDocument(text, media_type="text/plain"), static=True)
        self.abort()

    def abort(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
