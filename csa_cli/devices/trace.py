"""Recorded operator input, ``csa.trace/1`` (CSV; see docs/devices.md).

A trace is a piecewise-constant signal: the value at time t is the last row at or
before t (zero-order hold); before the first row it is zero. That rule is causal, like
a live device, so a run's recorded per-tick input replays bit-identically through
:class:`TraceSource` at the same tick times. Floats are written with ``repr`` and so
round-trip exactly.

Why this module is long: the format's reader, its writer (:class:`TraceWriter`, used
by live runs) and its replaying source share the columns, the number rules and the
zero-order hold that makes a replay bit-identical; kept together so they cannot drift.
"""

from __future__ import annotations

import bisect
import contextlib
import itertools
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import CsaError, FormatError
from ..files.atomic import atomic_path, os_reason
from ..files.fields import csv_lines, csv_number, csv_whole
from .base import BUTTONS_MAX, ZERO_AXES, InputSample, InputSource

FORMAT = "csa.trace/1"
MAGIC_LINE = f"# format: {FORMAT}"
AXES_COLUMNS = ("ax", "ay", "az")
POSITION_COLUMNS = ("px", "py", "pz")
ALL_COLUMNS = ("t", *AXES_COLUMNS, *POSITION_COLUMNS, "buttons")
#: Rows written between flushes by :class:`TraceWriter` (100 ms of a 1 kHz run).
FLUSH_EVERY = 100
#: Data rows :func:`read_trace` parses at a time (memory: the block's text and cells),
#: from FIRST_BLOCK doubling up to READ_BLOCK.
READ_BLOCK = 1 << 16
FIRST_BLOCK = 1 << 10


@dataclass(frozen=True)
class Trace:
    """A validated trace.

    Attributes
    ----------
    t : array, shape (n,), s
        Strictly increasing, t[0] >= 0.
    axes : array, shape (n, 3) or None
        Device axes in [-1, 1] (None: a positions-only trace).
    positions : array, shape (n, 3), metres, or None
    buttons : array of int64, shape (n,)
        Zeros when the file has no ``buttons`` column.
    kind : str
        ``axes``, ``positions`` or ``axes+positions``.
    clipped : int
        Axis values outside [-1, 1] that were clipped (non-strict reading).
    comments : dict
        ``# key: value`` lines of the file's head (``format`` included).
    """

    t: np.ndarray
    axes: np.ndarray | None
    positions: np.ndarray | None
    buttons: np.ndarray
    kind: str
    clipped: int = 0
    comments: dict[str, str] = field(default_factory=dict)
    source: str = ""

    def __len__(self) -> int:
        return len(self.t)


def read_trace(path: str | os.PathLike, strict: bool = False, until: float | None = None) -> Trace:
    """Read and validate a ``csa.trace/1`` file.

    Parameters
    ----------
    path : str or path
    strict : bool
        Refuse axis values outside [-1, 1] (default: clip them and count them in
        ``Trace.clipped``).
    until : float, optional
        s: read only up to the first row later than ``until`` (``csa run --until``:
        the rows after it are neither read nor checked). The file is read a block of
        READ_BLOCK rows at a time either way.

    Raises
    ------
    FormatError
        ``FILE: row N, column C: what is wrong``; row N is the line number in the file.
    """
    src = str(path)
    if src.endswith(".mcap"):
        return trace_from_log(path, strict)
    try:
        with open(path, encoding="utf-8", newline="") as f:
            # (newline="": lines end at \n, \r\n or \r, as csv_lines splits them)
            return _read_lines((ln.rstrip("\r\n") for ln in f), src, strict, until)
    except FileNotFoundError:
        raise FormatError(src, "file not found") from None
    except IsADirectoryError:
        raise FormatError(src, "is a directory, expected a trace file (.csv)") from None
    except UnicodeDecodeError:
        raise FormatError(src, "not a UTF-8 text file") from None
    except OSError as exc:  # a symlink loop, no permission, ...
        raise FormatError(src, f"cannot read the file: {os_reason(exc)}") from None


def trace_from_log(path: str | os.PathLike, strict: bool = False) -> Trace:
    """The operator input a run logged, as a trace: a run's ``log.mcap`` (``csa.log/1``)
    replays like its ``input.csv``, so a run can be reproduced from its log alone.

    One row per logged tick: ``t``, the device axes (``input``), the operator's hand or
    device position (``hand_position``; where every tick has one, as in the divisible
    and manual conditions) and ``buttons``. ``comments`` carries the log's condition and
    model sha256 (``log_condition``, ``log_model_sha256``).

    Raises
    ------
    FormatError
        Not a csa run log, or an incomplete one (the run was killed or the file
        truncated: its input is not all there).
    """
    from ..logs.mcap_read import read_mcap

    src = str(path)
    data = read_mcap(path)  # (a missing file, a directory: its FormatError)
    if not data.complete:
        raise FormatError(
            src,
            "the log is incomplete (its run was killed or the file truncated), so its "
            "input is not all there; replay the run's input.csv instead",
        )
    status = data.summary.get("status") if isinstance(data.summary, dict) else None
    if status in ("stopped", "crashed", "interrupted", "terminated"):
        # the tick that ended the run read its input (input.csv has it) but was not logged
        raise FormatError(
            src,
            f"the run ended {status}: the input of the tick that ended it is not in the "
            "log; replay the run's input.csv instead",
        )
    tk = data.ticks
    t = np.asarray(tk["t"], dtype=float)
    if t[0] < 0 or not np.all(np.diff(t) > 0):
        raise FormatError(src, "tick times are not increasing from 0", "/csa/tick.t")
    axes = np.asarray(tk["input"], dtype=float)
    if not np.all(np.isfinite(axes)):
        raise FormatError(src, "non-finite device input", "/csa/tick.input")
    clipped = 0
    if np.any(np.abs(axes) > 1.0):
        if strict:
            raise FormatError(src, "device input outside [-1, 1] (--strict)", "/csa/tick.input")
        clipped = int(np.count_nonzero(np.abs(axes) > 1.0))
        axes = np.clip(axes, -1.0, 1.0)
    hand = np.asarray(tk["hand_position"], dtype=float)
    positions = hand if np.all(np.isfinite(hand)) else None
    buttons = np.asarray(tk["buttons"], dtype=np.int64)
    if np.any((buttons < 0) | (buttons > BUTTONS_MAX)):
        raise FormatError(src, f"buttons outside 0..{BUTTONS_MAX}", "/csa/tick.buttons")
    model = data.config.get("model")
    sha = model.get("sha256") if isinstance(model, dict) else None
    condition = data.config.get("condition")
    comments = {  # '' where the log names none
        "format": FORMAT,
        "source": f"the logged input of {src}",
        "log_condition": str(condition) if condition is not None else "",
        "log_model_sha256": str(sha) if sha is not None else "",
    }
    return Trace(
        t, axes, positions, buttons, "axes" if positions is None else "axes+positions",
        clipped, comments, src,
    )  # fmt: skip


def parse_trace(text: str, src: str, strict: bool = False, until: float | None = None) -> Trace:
    """Validate trace text (see :func:`read_trace`)."""
    return _read_lines(iter(csv_lines(text)), src, strict, until)


def _read_lines(lines, src: str, strict: bool, until: float | None) -> Trace:
    """A trace from an iterator of its lines (without their line ends), read a block of
    data rows at a time (FIRST_BLOCK, doubling up to READ_BLOCK); with ``until``,
    reading stops after the first row later than ``until`` (the rows after it are
    neither read nor checked)."""
    first = next(lines, None)
    if first is None or first.strip() != MAGIC_LINE:
        got = first.strip()[:60] if first is not None else "an empty file"
        raise FormatError(src, f"first line must be '{MAGIC_LINE}', got '{got}'", "row 1")
    comments: dict[str, str] = {}
    line, header_row = first, 1
    while line is not None and line.lstrip().startswith("#"):
        body = line.lstrip()[1:].strip()
        key, sep, value = body.partition(":")
        if sep and key.strip():
            comments.setdefault(key.strip(), value.strip())
        line = next(lines, None)
        header_row += 1
    if line is None:
        raise FormatError(src, "missing the header row (e.g. 't,ax,ay,az,buttons')")
    cols = [c.strip() for c in line.split(",")]
    col_index = _check_header(cols, src, header_row)
    has_axes, has_pos = "ax" in col_index, "px" in col_index
    kind = "axes+positions" if has_axes and has_pos else ("axes" if has_axes else "positions")
    parts: list[tuple] = []
    clipped = 0
    t_prev = -math.inf
    lineno = header_row  # the line number of the last line read
    blank_at = None  # the first of the empty lines that ended the last block
    size = FIRST_BLOCK
    while True:
        block = list(itertools.islice(lines, size))
        size = min(2 * size, READ_BLOCK)  # (small blocks first: --until may end soon)
        if not block:
            break
        end = len(block)
        while end and not block[end - 1].strip():
            end -= 1
        if end and blank_at is not None:
            raise FormatError(src, "empty line inside the data", f"row {blank_at}")
        if end < len(block) and blank_at is None:
            blank_at = lineno + end + 1
        rows = block[:end]
        part = _parse_block(rows, lineno + 1, cols, col_index, strict, t_prev, src)
        lineno += len(block)
        if part is None:
            continue
        done = until is not None and part[0][-1] > until
        if done:  # keep one row after until (its hold ends there), parsed alone again
            m = int(np.searchsorted(part[0], until, side="right")) + 1
            if m < len(rows):
                part = _parse_block(rows[:m], 0, cols, col_index, strict, t_prev, src)
        parts.append(part[:4])
        clipped += part[4]
        t_prev = float(part[0][-1])
        if done:
            break
    if not parts:
        raise FormatError(src, "no data rows after the header", f"row {header_row}")

    def joined(k):
        if parts[0][k] is None:
            return None
        return parts[0][k] if len(parts) == 1 else np.concatenate([p[k] for p in parts])

    return Trace(t=joined(0), axes=joined(1), positions=joined(2), buttons=joined(3), kind=kind,
                 clipped=clipped, comments=comments, source=src)  # fmt: skip


def _parse_block(rows, first_lineno, cols, col_index, strict, t_prev, src):
    """Data rows (no empty line at the end) as arrays ``(t, axes, positions, buttons,
    clipped)``, or None without rows; FormatError naming the row of the first problem
    (``t_prev``: the time of the row before them)."""
    if not rows:
        return None
    ncol = len(cols)
    fast = _parse_well_formed(rows, col_index, ncol, strict)
    if fast is not None and fast[0][0] > t_prev:  # (None: something to report, below)
        t_arr, ax_arr, pos_arr, btn_arr, clipped = fast
        if btn_arr is None:
            btn_arr = np.zeros(len(t_arr), dtype=np.int64)
        return t_arr, ax_arr, pos_arr, btn_arr, clipped
    has_axes, has_pos, has_buttons = "ax" in col_index, "px" in col_index, "buttons" in col_index
    t_list: list[float] = []
    ax_list: list[list[float]] = []
    pos_list: list[list[float]] = []
    btn_list: list[int] = []
    clipped = 0
    for k, line in enumerate(rows):
        lineno = first_lineno + k
        if not line.strip():  # (not at the end: rows end with a non-empty one)
            raise FormatError(src, "empty line inside the data", f"row {lineno}")
        if line.lstrip().startswith("#"):
            raise FormatError(
                src, "comment lines are allowed only above the header", f"row {lineno}"
            )
        cells = line.split(",")
        if len(cells) != ncol:
            raise FormatError(
                src,
                f"expected {ncol} values ({', '.join(cols)}), got {len(cells)}",
                f"row {lineno}",
            )
        t = _number(cells[col_index["t"]], src, lineno, "t")
        if t < 0.0:
            raise FormatError(src, f"time must be >= 0, got {t!r}", f"row {lineno}, column t")
        if t <= t_prev:
            raise FormatError(
                src,
                f"time must be strictly increasing: {t!r} after {t_prev!r}",
                f"row {lineno}, column t",
            )
        t_prev = t
        t_list.append(t)
        if has_axes:
            row = []
            for name in AXES_COLUMNS:
                v = _number(cells[col_index[name]], src, lineno, name)
                if v > 1.0 or v < -1.0:
                    if strict:
                        raise FormatError(
                            src,
                            f"axis value must be in [-1, 1], got {v!r}",
                            f"row {lineno}, column {name}",
                        )
                    clipped += 1
                    v = 1.0 if v > 1.0 else -1.0
                row.append(v)
            ax_list.append(row)
        if has_pos:
            pos_list.append(
                [_number(cells[col_index[n]], src, lineno, n) for n in POSITION_COLUMNS]
            )
        if has_buttons:
            btn_list.append(_buttons(cells[col_index["buttons"]], src, lineno))
    n = len(t_list)
    return (
        np.array(t_list, dtype=float),
        np.array(ax_list, dtype=float).reshape(n, 3) if has_axes else None,
        np.array(pos_list, dtype=float).reshape(n, 3) if has_pos else None,
        np.array(btn_list if has_buttons else [0] * n, dtype=np.int64),
        clipped,
    )


def _parse_well_formed(rows: list[str], col_index: dict[str, int], ncol: int, strict: bool):
    """The data rows of a trace parsed at once, or None if anything in them is to be
    reported (the row-by-row loop of :func:`parse_trace` then finds and names it).

    The same values as that loop (:func:`~csa_cli.files.fields.csv_number` and ``int``
    of every cell, the same clipping), in a few passes over all cells instead of a dozen
    calls per row.
    """
    end = len(rows)
    while end and not rows[end - 1].strip():  # empty lines at the end are allowed
        end -= 1
    rows = rows[:end]
    n = len(rows)
    if not n or any(r.count(",") != ncol - 1 for r in rows):
        return None
    if any(not r.strip() or r.lstrip().startswith("#") for r in rows):
        return None
    text = ",".join(rows)
    if not text.isascii() or "_" in text:  # what float() takes but csv_number does not
        return None
    cells = text.split(",")
    try:
        numeric = {
            name: np.array(list(map(float, cells[j::ncol])), dtype=float)
            for name, j in col_index.items()
            if name != "buttons"
        }
    except ValueError:
        return None
    if not all(np.isfinite(v).all() for v in numeric.values()):
        return None
    t = numeric["t"]
    if t[0] < 0.0 or (n > 1 and not (np.diff(t) > 0.0).all()):
        return None
    axes, clipped = None, 0
    if "ax" in col_index:
        axes = np.column_stack([numeric[c] for c in AXES_COLUMNS])
        out = (axes > 1.0) | (axes < -1.0)
        clipped = int(out.sum())
        if clipped and strict:
            return None
        axes = np.clip(axes, -1.0, 1.0)
    pos = np.column_stack([numeric[c] for c in POSITION_COLUMNS]) if "px" in col_index else None
    buttons = None
    if "buttons" in col_index:
        bc = cells[col_index["buttons"] :: ncol]
        joined = "".join(bc)
        # every cell ASCII digits, none so long that int64 could not hold it
        if not (all(bc) and joined.isascii() and joined.isdigit()) or max(map(len, bc)) >= 12:
            return None
        buttons = np.array(list(map(int, bc)), dtype=np.int64)
        if buttons.max() > BUTTONS_MAX:
            return None
    return t, axes, pos, buttons, clipped


def _check_header(cols: list[str], src: str, row: int) -> dict[str, int]:
    where = f"row {row}"
    seen: dict[str, int] = {}
    for j, c in enumerate(cols):
        if c not in ALL_COLUMNS:
            raise FormatError(
                src, f"unknown column '{c}' (expected: {', '.join(ALL_COLUMNS)})", where
            )
        if c in seen:
            raise FormatError(src, f"column '{c}' appears twice", where)
        seen[c] = j
    if "t" not in seen:
        raise FormatError(src, "missing column 't' (time, s)", where)
    for group in (AXES_COLUMNS, POSITION_COLUMNS):
        present = [c for c in group if c in seen]
        if present and len(present) != 3:
            missing = [c for c in group if c not in seen]
            raise FormatError(
                src,
                f"columns {', '.join(group)} come together; missing {', '.join(missing)}",
                where,
            )
    if "ax" not in seen and "px" not in seen:
        raise FormatError(
            src, "a trace needs axis columns ax, ay, az or position columns px, py, pz", where
        )
    return seen


def _number(cell: str, src: str, row: int, col: str) -> float:
    s = cell.strip()
    try:
        v = csv_number(s)
    except ValueError:
        raise FormatError(
            src, f"expected a number, got '{s[:40]}'", f"row {row}, column {col}"
        ) from None
    if not math.isfinite(v):
        raise FormatError(src, f"expected a finite number, got '{s}'", f"row {row}, column {col}")
    return v


def _buttons(cell: str, src: str, row: int) -> int:
    try:
        v = csv_whole(cell)
    except ValueError:
        raise FormatError(
            src,
            f"expected a non-negative whole number (bitmask), got '{cell.strip()[:40]}'",
            f"row {row}, column buttons",
        ) from None
    if v > BUTTONS_MAX:
        raise FormatError(
            src, f"bitmask must fit in 32 bits, got {v}", f"row {row}, column buttons"
        )
    return v


def hold_index(t: list[float] | np.ndarray, t_query: float) -> int:
    """Zero-order hold: index of the last sample at or before ``t_query`` (-1: none)."""
    return bisect.bisect_right(t, t_query) - 1


class TraceSource(InputSource):
    """Replay a trace: the last row at or before ``t_run``.

    Axes (``columns="axes"``): zeros before the first row, the last row held after the
    end. Positions (``columns="positions"``: a position device or a tracked hand, for
    the baseline conditions): the first row before it, and the input ends after the
    last row (:meth:`active`). Samples have ``t`` = the row's time, ``seq`` = the row
    index, ``age`` = 0 and ``stale`` False: a trace is defined at every instant, so it
    never goes stale.

    Parameters
    ----------
    path : str or path, or a :class:`Trace`
    strict : bool
        Passed to :func:`read_trace`.
    columns : str
        ``axes`` or ``positions``: what the samples carry.
    """

    def __init__(
        self, path: str | os.PathLike | Trace, strict: bool = False, columns: str = "axes"
    ):
        trace = path if isinstance(path, Trace) else read_trace(path, strict)
        if columns == "axes" and trace.axes is None:
            raise FormatError(
                trace.source,
                "this trace has positions only (px, py, pz); replaying operator input "
                "needs axis columns ax, ay, az",
            )
        if columns == "positions" and trace.positions is None:
            raise FormatError(trace.source, "this trace has no position columns px, py, pz")
        self.trace = trace
        self.columns = columns
        self._t = trace.t.tolist()
        if columns == "axes":
            self._axes = [tuple(row) for row in trace.axes.tolist()]
        else:
            self._pos = [tuple(row) for row in trace.positions.tolist()]
        self._buttons = trace.buttons.tolist()
        self.duration = float(trace.t[-1])
        self._reads = 0

    def read(self, t_run: float) -> InputSample:
        self._reads += 1
        i = hold_index(self._t, t_run)
        if self.columns == "positions":
            i = max(i, 0)
            return InputSample(self._t[i], ZERO_AXES, self._buttons[i], i, False, 0.0, self._pos[i])
        if i < 0:
            return InputSample(t=t_run, axes=ZERO_AXES, buttons=0, seq=-1, stale=False)
        return InputSample(self._t[i], self._axes[i], self._buttons[i], i, False, 0.0)

    def active(self, t_run: float) -> bool:
        return self.columns == "axes" or t_run <= self.duration

    def close(self) -> None:
        pass

    def info(self) -> dict[str, Any]:
        return {
            "kind": "trace",
            "name": self.trace.source,
            "profile": None,
            "trace_kind": self.trace.kind,
            "rows": len(self.trace),
            "duration_s": self.duration,
            "counters": {"reads": self._reads, "clipped": self.trace.clipped},
        }


class TraceWriter:
    """Stream rows of a ``csa.trace/1`` file as a run goes.

    Rows are written in whole lines, flushed every ``flush_every`` rows, so a killed
    process leaves a readable CSV of what was received. By default they go to a
    temporary file beside ``path`` (``.NAME.*.tmp``) that :meth:`close` renames onto
    ``path`` atomically; with ``in_place`` they go to ``path`` itself (a run's
    ``input.csv``: after SIGKILL the rows flushed so far are there, under its name).
    Leaving a ``with`` block by an exception also commits the rows written so far (they
    are a true record); call :meth:`discard` to drop them instead. Either way the bytes
    of a closed file are the same.

    Parameters
    ----------
    path : str or path
    positions : bool
        Write ``px, py, pz`` columns (pass ``positions=`` to :meth:`write`).
    axes : bool
        Write ``ax, ay, az`` columns.
    buttons : bool
        Write a ``buttons`` column.
    comments : dict, optional
        Extra ``# key: value`` head lines (e.g. ``{"source": "udp://..."}``).
    in_place : bool
        Write ``path`` itself as the rows come (made or emptied now), not a temporary
        file renamed at the end.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        axes: bool = True,
        positions: bool = False,
        buttons: bool = True,
        comments: dict[str, str] | None = None,
        flush_every: int = FLUSH_EVERY,
        in_place: bool = False,
    ):
        if not (axes or positions):
            raise ValueError("a trace needs axes or positions")
        self.path = Path(path)
        self._axes, self._pos, self._btn = axes, positions, buttons
        self._flush_every = max(1, int(flush_every))
        self._stack = contextlib.ExitStack()
        self._in_place = in_place
        self.tmp_path = self.path if in_place else self._stack.enter_context(atomic_path(self.path))
        # Rows are kept in a list and written as whole lines at each flush, so a killed
        # run never leaves half a row in the file.
        try:
            self._f = open(self.tmp_path, "wb")  # noqa: SIM115 - closed by the stack
        except OSError as exc:
            self._stack.close()
            raise CsaError(str(self.path), f"cannot write the file: {os_reason(exc)}") from None
        self._pending: list[str] = []
        self._stack.callback(self._f.close)
        head = [MAGIC_LINE]
        for key, value in (comments or {}).items():
            head.append(f"# {key}: {' '.join(str(value).split())}")
        cols = ["t"]
        cols += list(AXES_COLUMNS) if axes else []
        cols += list(POSITION_COLUMNS) if positions else []
        cols += ["buttons"] if buttons else []
        head.append(",".join(cols))
        self._f.write(("\n".join(head) + "\n").encode())
        self._f.flush()
        self.rows = 0
        self._t_last = -math.inf
        self._closed = False

    def write(
        self,
        t: float,
        axes: tuple[float, float, float] | None = None,
        buttons: int = 0,
        positions: tuple[float, float, float] | None = None,
    ) -> None:
        """Append one row. ``t`` must increase strictly (s, >= 0); values are finite.

        The row is kept as its values (a list or an array: a copy) and formatted when
        the rows are written, ``flush_every`` at a time: a value that is not a number
        raises there, in :meth:`flush` or :meth:`close`."""
        if not t > self._t_last or t < 0.0:
            raise ValueError(f"trace time must be >= 0 and increase strictly: {t!r}")
        # (tuple(): a snapshot of a list or an array; a tuple is kept as it is)
        self._pending.append((
            t,
            None if axes is None else tuple(axes),
            None if positions is None else tuple(positions),
            buttons,
        ))  # fmt: skip
        self._t_last = t
        self.rows += 1
        if len(self._pending) >= self._flush_every:
            self.flush()

    def _lines(self, rows) -> str:
        """The CSV lines of rows kept by :meth:`write` (formatted a batch at a time: one
        row between two physics steps would find this code out of the caches)."""
        out = []
        add = out.append
        ax, ps, bt = self._axes, self._pos, self._btn
        for t, axes, positions, buttons in rows:
            line = repr(float(t))
            if ax:
                a = axes if axes is not None else ZERO_AXES
                line += f",{float(a[0])!r},{float(a[1])!r},{float(a[2])!r}"
            if ps:
                p = positions if positions is not None else ZERO_AXES
                line += f",{float(p[0])!r},{float(p[1])!r},{float(p[2])!r}"
            if bt:
                line += f",{int(buttons)}"
            add(line + "\n")
        return "".join(out)

    def flush(self) -> None:
        """Write the pending rows in one system call (whole lines only)."""
        try:
            if self._pending:
                self._f.write(self._lines(self._pending).encode())
                self._pending.clear()
            self._f.flush()
        except OSError as exc:  # a full disk, ...: the path's one error line
            raise CsaError(str(self.path), f"cannot write the file: {os_reason(exc)}") from None

    def close(self) -> None:
        """Flush and rename onto ``path`` (idempotent); if the last rows cannot be
        written, the temporary file is removed and ``path`` left as it was (``in_place``:
        ``path`` keeps the rows written before)."""
        if not self._closed:
            self._closed = True
            try:
                self.flush()
            except BaseException as exc:
                self._stack.__exit__(type(exc), exc, exc.__traceback__)
                raise
            self._stack.close()

    def discard(self) -> None:
        """Drop the rows and leave ``path`` as it was (``in_place``: remove it)."""
        if not self._closed:
            self._closed = True
            self._stack.__exit__(RuntimeError, RuntimeError("discarded"), None)
            if self._in_place:
                with contextlib.suppress(OSError):
                    self.path.unlink()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def write_trace(path: str | os.PathLike, trace: Trace) -> None:
    """Write a whole :class:`Trace` (atomically)."""
    with TraceWriter(
        path,
        axes=trace.axes is not None,
        positions=trace.positions is not None,
        buttons=True,
    ) as w:
        for i in range(len(trace)):
            w.write(
                float(trace.t[i]),
                tuple(trace.axes[i].tolist()) if trace.axes is not None else None,
                int(trace.buttons[i]),
                tuple(trace.positions[i].tolist()) if trace.positions is not None else None,
            )
