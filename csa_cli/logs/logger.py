"""RunLogger: what ``csa run`` calls once per tick to write ``log.mcap`` and ``log.rrd``.

``tick`` (or a ``ticker``'s function) only appends the record to a list. Every BLOCK_S
of run time the buffered ticks are turned into columns once and handed to each writer
(:mod:`csa_cli.logs.writers`), which writes every tick (MCAP ``/csa/tick``, Rerun
``plots/*`` via ``send_columns``) and the 3-D channels at their decimated rates
(schema.POSE_RATE_HZ, ...). A killed run therefore loses at most the last block plus
the MCAP chunk being filled. With ``background=True`` the blocks go to the log-writer
process instead (:mod:`csa_cli.logs.worker`), whose own ``RunLogger`` writes them.

Why this module is long: one class cuts the blocks and turns them into columns for
both the run's process and the log-writer process (``rows_in``, ``packed_in``); the
logs are byte-identical either way only because both sides run this same code.
"""

from __future__ import annotations

import operator
import pickle
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CsaError
from . import schema as S
from .jsonutil import json_bytes
from .rowcodec import RowLayout, columns_from_rows, make_ticker
from .writers import open_writer

_KNOWN = set(S.TICK_FIELD_BY_NAME) | {"links"}
_dumps = pickle.dumps
_PICKLE = pickle.HIGHEST_PROTOCOL
#: What ``formats`` may name: log.mcap, log.rrd, log.ros2.mcap.
#: The log each format writes into a run directory.
LOG_FILES = {"mcap": "log.mcap", "rrd": "log.rrd", "ros2": "log.ros2.mcap"}
FORMATS = tuple(LOG_FILES)
#: Every file a format writes into a run directory: its log, then the files beside it.
FORMAT_FILES: dict[str, tuple[str, ...]] = {
    "mcap": (LOG_FILES["mcap"], S.FOXGLOVE_LAYOUT_FILE),
    "rrd": (LOG_FILES["rrd"],),
    "ros2": (LOG_FILES["ros2"], S.ROS2_METADATA_FILE, S.ROS2_QOS_OVERRIDES_FILE),
}
_MODE_INDEX = {m: i for i, m in enumerate(S.MODES)}


@dataclass
class Block:
    """Ticks in columns, plus what the decimated channels need (indices into the block)."""

    cols: dict[str, np.ndarray]
    links: list | None  # per pose sample: (n_links, 7) array or None; None: no links
    pose_idx: np.ndarray
    arrow_idx: np.ndarray
    path_pub_idx: np.ndarray
    path_points: list[dict[str, np.ndarray]]  # one dict per path_pub_idx entry
    transitions: list[tuple[int, dict]]  # (index, segment record)
    events: list[S.Event] = field(default_factory=list)
    #: the end of the paths, ``(t, {"nominal": points, "executed": points})``, when the
    #: final block has no tick to close them at (the run's last tick cut the block before)
    path_tail: tuple[float, dict[str, np.ndarray]] | None = None


class _Decimator:
    """Picks the ticks where floor(t * rate) changes (the first tick always)."""

    def __init__(self, rate_hz: float):
        self.rate = rate_hz
        self.last: int | None = None

    def pick(self, t: np.ndarray) -> np.ndarray:
        k = np.floor(t * self.rate + 1e-9).astype(np.int64)
        prev = np.concatenate([[k[0] - 1 if self.last is None else self.last], k[:-1]])
        self.last = int(k[-1])
        return np.flatnonzero(k != prev)


class RunLogger:
    """Write a run's logs as it goes.

    Parameters
    ----------
    run_dir : path
        Directory for ``log.mcap`` and ``log.rrd`` (created).
    config : mapping
        The run's configuration (task, model hash, scenario, operator, condition,
        versions, participant, trial, ...), JSON-serialisable; written verbatim into both
        logs.
    scene : Scene, optional
        Link names, work-piece mesh, fitted-surface mesh.
    formats : sequence of "mcap", "rrd", "ros2"
        ``ros2``: ``log.ros2.mcap``, ROS 2 messages for ``ros2 bag`` (``logs/ros2.py``).
    rerun_live : None, "spawn" or a ``rerun+http://`` URL
        Also stream to a Rerun viewer (spawn only works where a viewer is installed).
    start_time_ns : int, optional
        Wall-clock time of t = 0 (MCAP log times are start_time_ns + t); default now.
    block_s : float
        Run time between writes of the buffered ticks.
    background : bool
        Run the logger itself in a child process (:mod:`csa_cli.logs.worker`): the
        caller only buffers the tick records and hands them over every ``block_s``; the
        columns, the blocks and the encoding happen on another core. ``csa run`` does
        this; the files are the same byte for byte either way. Field errors then come
        back from the child as one-line errors (at a later call or at ``close``).
    process : worker.LoggerProcess, optional
        With ``background``: a child started beforehand for these ``formats``
        (``LoggerProcess(formats)``, which imports the writers at once), to open instead
        of starting one now. The logger owns it from here (``close`` ends it).
    """

    def __init__(
        self,
        run_dir: str | Path,
        config: Mapping[str, Any],
        scene: S.Scene | None = None,
        formats: Sequence[str] = ("mcap", "rrd"),
        *,
        rerun_live: str | None = None,
        start_time_ns: int | None = None,
        block_s: float = S.BLOCK_S,
        background: bool = False,
        process=None,
    ):
        bad = [f for f in formats if f not in FORMATS]
        if bad or not formats:
            raise ValueError(f"formats must be a non-empty subset of {FORMATS}, got {formats}")
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.config = dict(config)
        json_bytes(self.config)  # fail now, not at the end of the run
        self.scene = scene or S.Scene()
        self.start_ns = time.time_ns() if start_time_ns is None else int(start_time_ns)
        self.block_s = float(block_s)
        self.header = {
            "format": S.LOG_FORMAT,
            "config": self.config,
            "link_names": list(self.scene.link_names),
            "start_time_ns": self.start_ns,
            "rates_hz": {
                "tick": "every tick",
                "pose": S.POSE_RATE_HZ,
                "force_arrow": S.FORCE_ARROW_RATE_HZ,
                "path": S.PATH_RATE_HZ,
                "path_samples": S.PATH_SAMPLE_HZ,
            },
        }
        self.writers: list = []
        self.robot = None  # logs/robot.Robot, read by _open_writers
        self._remote = None
        self._keys: tuple | None = None  # background: the field names of value-only rows
        if background:
            from .worker import LoggerProcess

            if rerun_live == "spawn":  # fail here, not in the child (as rrd.py would)
                from .viewer import viewer_binary

                if viewer_binary() is None:
                    raise CsaError("--rerun", "no Rerun viewer ('rerun') found on PATH")
            self._remote = process if process is not None else LoggerProcess(tuple(formats))
            self._remote.open(
                self.run_dir, self.config, self.scene, tuple(formats),
                {"rerun_live": rerun_live, "start_time_ns": self.start_ns,
                 "block_s": self.block_s},
            )  # fmt: skip
        else:
            self._open_writers(formats, rerun_live)
        self._rows: list[tuple[float, dict]] = []
        self._events: list[S.Event] = []
        self._begun = False
        self._closed = False
        self._ticked = False  # tick() has been called
        self._final_flushed = False  # the last block is written (close only ends the files)
        self._layout: RowLayout | None = None  # set by ticker(): rows are packed records
        self._packed: tuple[list, list, list] = ([], [], [])  # records, name changes, links
        self._layouts: dict[tuple, RowLayout] = {}  # the child's, by field names
        self._block_t0: float | None = None
        self._t_last = 0.0
        self._n = 0
        self._seg_key: tuple | None = None
        self._last_links = None
        self._tail = None  # (t, nominal, tool position) of the last tick written
        self._pose = _Decimator(S.POSE_RATE_HZ)
        self._arrow = _Decimator(S.FORCE_ARROW_RATE_HZ)
        self._path_sample = _Decimator(S.PATH_SAMPLE_HZ)
        self._path_pub = _Decimator(S.PATH_RATE_HZ)
        self._path_pending: dict[str, list[np.ndarray]] = {"nominal": [], "executed": []}

    def _open_writers(self, formats, rerun_live) -> None:
        from .robot import load_robot

        # the robot's tree and meshes, read once for every writer (None: no robot, or
        # one that cannot be read, which load_robot says once; the logs go on without)
        self.robot = load_robot(self.scene.robot_urdf, self.scene.joint_names)
        specs = []
        path = {fmt: str(self.run_dir / name) for fmt, name in LOG_FILES.items()}
        if "rrd" in formats:  # first: its --rerun may be refused before any log is written
            rid = recording_id(self.run_dir, self.header)
            specs.append(("rrd", {"path": path["rrd"], "recording_id": rid,
                                  "live": rerun_live}))  # fmt: skip
        if "mcap" in formats:
            specs.append(("mcap", {"path": path["mcap"], "start_time_ns": self.start_ns}))
        if "ros2" in formats:
            specs.append(("ros2", {"path": path["ros2"], "start_time_ns": self.start_ns}))
        try:
            for kind, kw in specs:
                try:
                    self.writers.append(open_writer(kind, kw))
                except OSError as exc:
                    raise CsaError(
                        kw["path"], f"cannot write the log: {type(exc).__name__}: {exc}"
                    ) from exc
        except BaseException:
            for w in self.writers:
                w.abort()
            raise
        if "mcap" in formats:
            write_foxglove_layout(self.run_dir)

    # --- the per-tick API -------------------------------------------------------------
    def tick(self, t: float, record: Mapping[str, Any] | None = None, **fields: Any) -> None:
        """Log one control tick at run time ``t`` (s); fields as in ``schema.TICK_FIELDS``
        plus ``links`` (n_links, 7). Pass them as keywords or as one ``record`` mapping."""
        if self._layout is not None:
            raise ValueError("this logger takes its ticks from its ticker()")
        if record is not None:
            fields = {**record, **fields} if fields else record  # the record is not copied
        if self._remote is not None:
            # for the child, pickled now while the values are still in the CPU's caches;
            # the values alone when the keys are the first row's, in its order (usual)
            keys = tuple(fields)
            if self._keys is None:
                self._keys = keys
            row = (t, tuple(fields.values())) if keys == self._keys else (t, fields)
            self._rows.append(_dumps(row, _PICKLE))
        else:
            self._rows.append((t, fields))
        if self._block_t0 is None:
            self._block_t0 = t
            self._ticked = True
            self._check_keys(fields)
        elif t - self._block_t0 >= self.block_s:
            self._flush()

    def ticker(self, names: Sequence[str]) -> Callable[..., None]:
        """A per-tick function for a fixed field order, cheaper than ``tick``: ``tick =
        logger.ticker(names)`` once, then ``tick(t, *values)`` every tick, one value per
        name, in the order of ``names`` (fields of ``schema.TICK_FIELDS`` and
        ``links``; ``t`` is the first value, not named).

        Numeric values are numbers (floats; ints for integer, bitmask and bool fields)
        or flat sequences of the field's length, ``mode`` one of ``schema.MODES``,
        ``segment_name`` a str and ``correction_variables`` a tuple of 3 str, ``links``
        (n_links, 7) or None. The values are packed into bytes at the call (see
        :mod:`csa_cli.logs.rowcodec`), so a bad value raises ValueError naming the field
        there, not when its block is written. The logs are the same, byte for byte, as
        those of ``tick(t, **dict(zip(names, values)))``. A logger takes its ticks from
        one ticker or from ``tick``, not both.
        """
        if self._layout is not None or self._ticked:
            raise ValueError("ticker(): this logger already has ticks or a ticker")
        layout = RowLayout(names)
        self._layout = layout
        rows, changes, links = self._packed
        return make_ticker(layout, rows, changes, links, self.block_s, self._flush)

    def wait_ready(self) -> None:
        """Return once the logs are open: at once in process; a background logger waits
        for its child to have imported its writers and begun the files, and raises
        :class:`~csa_cli.logs.worker.WriterError` if it could not. Optional (ticks
        before it wait in the pipe); ``csa run`` calls it before its loop."""
        if self._remote is not None:
            self._remote.wait_ready()

    def event(self, t: float, name: str, detail: Any = None) -> None:
        """Log an event (segment change, gripper, watchdog, validation, ...)."""
        json_bytes(detail)
        if self._remote is not None:  # in call order with the rows (see worker.py)
            self._remote.event(float(t), str(name), detail)
            return
        self._events.append(S.Event(float(t), str(name), detail))

    def close(self, summary: Mapping[str, Any] | None = None) -> None:
        """Write what is buffered and the summary, then finish both files. Safe to call
        twice and from a ``finally`` / Ctrl-C path (``summary=None`` marks the run as
        ended without a summary)."""
        if self._closed:
            return
        self._closed = True
        if self._remote is not None:
            try:
                self._flush(final=True)
            finally:
                self._remote.close(dict(summary) if summary is not None else None)
            return
        try:
            if not self._final_flushed:
                self._flush(final=True)
            msg = {
                "summary": dict(summary) if summary is not None else None,
                "complete": summary is not None,
                "n_ticks": self._n,
                "t_end": self._t_last,
            }
            if not self._begun:
                self._begin(0.0)
            for w in self.writers:
                w.end(msg, self._t_last)
        except BaseException:
            for w in self.writers:
                try:
                    w.abort()
                except Exception:  # noqa: BLE001 - already failing, keep the first error
                    pass
            raise

    def __enter__(self) -> RunLogger:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None and not self._closed:
            self.event(self._t_last, "aborted", {"error": exc_type.__name__})
        self.close(None)

    @property
    def closed(self) -> bool:
        return self._closed

    # --- columns in (export of a recorded run) --------------------------------------------
    def tick_columns(self, columns: Mapping[str, Any]) -> None:
        """Log many ticks given as columns: ``columns[name]`` of length n per field
        (``links`` shape (n, n_links, 7), ``correction_variables`` (n, 3) or one triple)."""
        if self._remote is not None:
            raise ValueError("tick_columns: a background logger takes its ticks one by one")
        n = len(columns["t"])
        t = np.asarray(columns["t"], dtype=float)
        step = max(1, int(round(self.block_s / np.median(np.diff(t))))) if n > 1 else 1
        for a in range(0, n, step):
            b = min(n, a + step)
            rows = {k: _slice(v, a, b, n) for k, v in columns.items()}
            self._write_block(self._block_from_columns(rows, b - a))

    # --- internals ---------------------------------------------------------------------
    def _check_keys(self, fields: Mapping[str, Any]) -> None:
        unknown = set(fields) - _KNOWN
        if unknown:
            raise ValueError(f"unknown tick field(s): {', '.join(sorted(unknown))}")

    def _begin(self, t0: float) -> None:
        self._begun = True
        for w in self.writers:
            w.begin(self.header, self.scene, t0, self.robot)

    def _flush(self, final: bool = False) -> None:
        self._block_t0 = None
        if self._layout is not None:
            records, changes, links = (list(x) for x in self._packed)
            for x in self._packed:
                x.clear()  # in place: the ticker appends to these lists
            if self._remote is not None:
                self._remote.packed(self._layout.names, records, changes, links, final)
            else:
                data = b"".join(records)
                self._flush_columns(*columns_from_rows(self._layout, data, changes, links), final)
            return
        rows, self._rows = self._rows, []
        if self._remote is not None:  # the child makes the same block of the same rows
            self._remote.rows(self._keys, rows, final)
            return
        self._flush_rows(rows, final)

    def _flush_rows(self, rows: list[tuple[float, Mapping]], final: bool) -> None:
        """Write the block of ``(t, fields)`` rows (none: only events, or the end)."""
        cols: dict[str, Any] = {}
        if rows:
            times = [t for t, _r in rows]
            recs = [r for _t, r in rows]
            self._check_keys(dict.fromkeys(set().union(recs[0], recs[-1])))
            cols = _transpose(recs)
            cols["t"] = times
        self._flush_columns(cols, len(rows), final)

    def _flush_columns(self, raw: Mapping[str, Any], n: int, final: bool) -> None:
        """Write one block of n ticks given as raw columns (n = 0: events, the end)."""
        blk = self._block_from_columns(raw, n) if n else None
        if final:
            self._final_flushed = True
        if blk is not None or final or self._events:
            self._write_block(blk, final=final)

    # --- the child's side of a background logger (worker.py) --------------------------
    def rows_in(self, keys: tuple | None, rows: list[bytes], final: bool) -> None:
        """A block of rows pickled by a background logger's ``tick``: ``(t, values)``
        with the field names ``keys``, or ``(t, fields)``."""
        loads = pickle.loads
        parsed = [loads(r) for r in rows]  # noqa: S301 - from our parent, see worker.py
        if parsed and keys and len(keys) > 1 and all(type(v) is tuple for _t, v in parsed):
            if "t" not in keys:  # what _transpose makes of dicts with these keys
                self._check_keys(dict.fromkeys(keys))
                cols = dict(zip(keys, zip(*[v for _t, v in parsed], strict=True), strict=True))
                cols["t"] = [t for t, _v in parsed]
                self._flush_columns(cols, len(parsed), final)
                return
        pairs = [(t, v if type(v) is dict else dict(zip(keys, v, strict=True))) for t, v in parsed]
        self._flush_rows(pairs, final)

    def packed_in(self, names: tuple, data: bytes, changes: list, links: list, final: bool) -> None:
        """A block of rows packed by a background logger's ticker."""
        layout = self._layouts.get(names)
        if layout is None:
            layout = self._layouts[names] = RowLayout(names)
        self._flush_columns(*columns_from_rows(layout, data, changes, links), final)

    def _block_from_columns(self, raw: Mapping[str, Any], n: int) -> Block:
        cols: dict[str, np.ndarray] = {}
        for f in S.NUMERIC_FIELDS:
            v = raw.get(f.name)
            if v is None:
                dflt = 0 if f.kind == "mode" else S.default_value(f)
                dtype = float if f.kind == "f8" else np.int64
                cols[f.name] = np.broadcast_to(np.asarray(dflt, dtype=dtype), (n, *f.shape)).copy()
                continue
            if f.kind == "mode":
                arr = (
                    np.array([_MODE_INDEX[m] for m in v], dtype=np.int64)
                    if not isinstance(v, np.ndarray) or v.dtype.kind in "USO"
                    else np.asarray(v, dtype=np.int64)
                )
            elif f.kind == "f8":
                arr = np.asarray(v, dtype=float)
            else:
                arr = np.asarray(v).astype(np.int64)
            if arr.shape != (n, *f.shape):
                raise ValueError(
                    f"tick field {f.name}: expected shape {f.shape} per tick, got "
                    f"{arr.shape[1:] if arr.ndim else 'a scalar column'}"
                )
            cols[f.name] = arr
        t = cols["t"]
        # segment transitions (first tick of the run, then every change)
        names = _per_tick(raw.get("segment_name"), n, False)
        cvars = _per_tick(raw.get("correction_variables"), n, True)
        seg = cols["segment"]
        mode = cols["mode"]
        # one key per tick; only the ticks whose key differs from the one before are looked
        # at (zip compares in C; a run has a handful of transitions per block)
        keys = list(zip(seg.tolist(), names, mode.tolist(), cvars, strict=True))
        prev = [self._seg_key, *keys[:-1]]
        transitions = []
        for i in [i for i, (a, b) in enumerate(zip(keys, prev, strict=True)) if a != b]:
            key = keys[i]
            self._seg_key = key
            transitions.append(
                (
                    i,
                    {
                        "t": float(t[i]),
                        "segment": key[0],
                        "segment_name": key[1],
                        "mode": S.MODES[key[2]],
                        "correction_variables": list(key[3]),
                    },
                )
            )
        pose_idx = self._pose.pick(t)
        links = None
        src = raw.get("links")
        if src is not None:
            # the run may pass links only on pose ticks (None elsewhere): carry the last
            last = self._last_links
            if isinstance(src, np.ndarray):
                links = list(src[pose_idx])
                last = src[-1] if n else last
            else:
                links = []
                picked = set(pose_idx.tolist())
                for i in range(n):
                    if src[i] is not None:
                        last = src[i]
                    if i in picked:
                        links.append(last)
            self._last_links = last
            for lk in links:
                if lk is not None and np.shape(lk)[-1:] != (7,):
                    raise ValueError(f"tick field links: expected (n_links, 7), got {np.shape(lk)}")
            if all(lk is None for lk in links):
                links = None
        arrow_idx = self._arrow.pick(t)
        samples = self._path_sample.pick(t)
        pub = self._path_pub.pick(t)
        path_points = []
        s = 0
        for p in pub.tolist():
            upto = np.searchsorted(samples, p, side="right")
            picked = samples[s:upto]
            path_points.append(
                self._path_piece(cols["nominal_position"][picked], cols["tool_position"][picked])
            )
            s = upto
        pending = self._path_pending
        pending["nominal"].append(cols["nominal_position"][samples[s:]])
        pending["executed"].append(cols["tool_position"][samples[s:]])
        return Block(cols, links, pose_idx, arrow_idx, pub, path_points, transitions)

    def _path_piece(self, nominal: np.ndarray, executed: np.ndarray) -> dict[str, np.ndarray]:
        """The next piece of each path: the points pending since the last piece, then
        ``nominal`` / ``executed`` (arrays (k, 3)); none are pending after it."""
        pending, self._path_pending = self._path_pending, {"nominal": [], "executed": []}
        pending["nominal"].append(nominal)
        pending["executed"].append(executed)
        return {k: np.concatenate(v) for k, v in pending.items()}

    def _write_block(self, blk: Block | None, final: bool = False) -> None:
        if blk is None:
            if not self._events and not final:
                return
            blk = _empty_block()
        if final and len(blk.cols["t"]):
            # close the path polylines at the last tick
            last = len(blk.cols["t"]) - 1
            blk.path_pub_idx = np.append(blk.path_pub_idx, last)
            blk.path_points.append(
                self._path_piece(
                    blk.cols["nominal_position"][last:], blk.cols["tool_position"][last:]
                )
            )
        elif final and self._tail is not None:
            # the run's last tick cut the block before: close the paths at that tick
            t_last, nominal, executed = self._tail
            blk.path_tail = (t_last, self._path_piece(nominal, executed))
        blk.events, self._events = sorted(self._events, key=lambda e: e.t), []
        if not self._begun:
            t0 = float(blk.cols["t"][0]) if len(blk.cols["t"]) else 0.0
            self._begin(t0)
        if len(blk.cols["t"]):
            self._n += len(blk.cols["t"])
            self._t_last = float(blk.cols["t"][-1])
            cols = blk.cols
            self._tail = (self._t_last, cols["nominal_position"][-1:], cols["tool_position"][-1:])
        for w in self.writers:
            w.block(blk)


#: The Foxglove layout shipped with the package, and its name in a run directory.
FOXGLOVE_LAYOUT = "foxglove_layout.json"
FOXGLOVE_LAYOUT_FILE = S.FOXGLOVE_LAYOUT_FILE


def recording_id(run_dir: Path, header: Mapping[str, Any]) -> str:
    """The Rerun recording id of a run: the run directory's name and a hash of the
    ``csa.log/1`` header (the config and the start time, ns), so two runs (two
    studies' ``p1``) never share one in a viewer, and the same run gives the same id."""
    import hashlib

    digest = hashlib.sha256(json_bytes(dict(header))).hexdigest()[:16]
    return f"{Path(run_dir).name}-{digest}"


def write_foxglove_layout(run_dir: Path) -> None:
    """Copy the package's Foxglove layout (``csa_cli/logs/foxglove_layout.json``) into
    the run directory as ``foxglove-layout.json`` (Foxglove: Layouts, Import from
    file)."""
    from importlib.resources import files

    from ..files.atomic import write_bytes

    data = files(__package__).joinpath(FOXGLOVE_LAYOUT).read_bytes()
    write_bytes(Path(run_dir) / FOXGLOVE_LAYOUT_FILE, data)


def _transpose(rows: list[dict]) -> dict[str, Any]:
    """Rows (dicts) to columns (sequences); C-speed when every row has the first row's
    keys (the usual case), else field by field with defaults."""
    keys = tuple(rows[0])
    try:
        values = list(map(operator.itemgetter(*keys), rows))
    except KeyError:
        values = None
    if values is not None and len(keys) > 1 and "t" not in keys:
        return dict(zip(keys, zip(*values, strict=True), strict=True))
    cols: dict[str, Any] = {}
    present = set().union(*rows)
    for f in S.TICK_FIELDS:
        if f.name in present:
            dflt = S.default_value(f)
            cols[f.name] = [r.get(f.name, dflt) for r in rows]
    if "links" in present:
        cols["links"] = [r.get("links") for r in rows]
    return cols


def _slice(v: Any, a: int, b: int, n: int) -> Any:
    if isinstance(v, (str, tuple)) or v is None:
        return v
    if (
        isinstance(v, np.ndarray)
        and v.ndim == 1
        and len(v) == 3
        and n != 3
        and v.dtype.kind in "US"
    ):
        return tuple(v.tolist())
    return v[a:b]


def _per_tick(v: Any, n: int, triple: bool) -> list:
    """A per-tick column of names (or of name triples), or one value for every tick."""
    if v is None:
        return [("", "", "") if triple else ""] * n
    if isinstance(v, str):
        return [v] * n
    if triple and len(v) == 3 and all(isinstance(x, str) for x in v):
        return [tuple(v)] * n
    return [tuple(x) for x in v] if triple else list(v)


def _empty_block() -> Block:
    cols = {}
    for f in S.NUMERIC_FIELDS:
        dt = float if f.kind == "f8" else np.int64
        cols[f.name] = np.zeros((0, *f.shape), dtype=dt)
    e = np.zeros(0, dtype=np.int64)
    return Block(cols, None, e, e, e.copy(), [], [])


def write_logs(
    run_dir: str | Path,
    config: Mapping[str, Any],
    scene: S.Scene | None,
    ticks: Mapping[str, Any],
    events: Iterable[S.Event | tuple] = (),
    summary: Mapping[str, Any] | None = None,
    formats: Sequence[str] = ("mcap", "rrd"),
    start_time_ns: int = 0,
) -> None:
    """Export a whole recorded run (columns) to ``log.mcap`` / ``log.rrd`` in one call:
    for runs converted from a real robot, for tests and for the benchmark."""
    logger = RunLogger(run_dir, config, scene, formats, start_time_ns=start_time_ns)
    try:
        for e in events:
            e = e if isinstance(e, S.Event) else S.Event(*e)
            logger.event(e.t, e.name, e.detail)
        logger.tick_columns(ticks)
    except BaseException:
        logger.close(None)
        raise
    logger.close(summary)
