"""Demonstrations for ``csa learn --demo``: ``csa.demo/1`` CSV (docs/formats.md).

    # format: csa.demo/1
    # task: polishing
    t,segment,x,y,z,qx,qy,qz,qw,u,v,force
    0.000,approach,0.40,0.00,0.35,1,0,0,0,,,
    ...

One row per sample: ``t`` (s, increasing over the file), ``segment`` (a segment name
of the task, in the task's order). Free-space rows give ``x, y, z`` (m) and optionally
``qx, qy, qz, qw``; surface rows give ``u, v`` (in [0, 1]) and ``force`` (N >= 0).
Columns a row does not need may be empty. An optional comment line ``# task: NAME``
names the task demonstrated; a file of another task is refused.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError
from .fields import csv_lines, csv_number
from .reading import read_text
from .task_file import MAX_POSITION_M, MAX_SEGMENT_S

FORMAT = "csa.demo/1"
COLUMNS = ("t", "segment", "x", "y", "z", "qx", "qy", "qz", "qw", "u", "v", "force")


@dataclass(frozen=True)
class DemoSegment:
    """One segment of a demonstration, as sampled.

    Attributes
    ----------
    t : array, shape (n,), seconds
        Sample times from the segment's first sample (``t[0] == 0``), increasing.
    y : array, shape (n, 3)
        Free segments: position ``x, y, z`` (m); surface segments: ``u, v`` (in
        [0, 1]) and ``force`` (N).
    q : array, shape (n, 4), or None
        Free segments whose every row gives one: unit orientation quaternions
        ``qx, qy, qz, qw``; else None.
    """

    t: np.ndarray
    y: np.ndarray
    q: np.ndarray | None


def load_demo(path: str | Path, task) -> dict[str, DemoSegment]:
    """Read one demonstration of ``task``.

    Parameters
    ----------
    path : path
        The ``csa.demo/1`` file.
    task : Task
        The task it demonstrates (:func:`csa_cli.files.task_file.load_task`): its
        segments' names, order and modes, and its control rate.

    Returns
    -------
    dict
        Segment name -> :class:`DemoSegment`, in the task's order.

    Raises
    ------
    FormatError
        Naming the file, line and column of the first thing that is not as above.
    """
    path = Path(path)
    src = str(path)
    lines = csv_lines(read_text(path))
    if not lines or lines[0].replace(" ", "") != f"#format:{FORMAT}":
        raise FormatError(src, f"expected a first line '# format: {FORMAT}'", "line 1")
    for i, ln in enumerate(lines[1:], start=2):  # an optional '# task: NAME' line
        head = ln.replace(" ", "")
        if head.startswith("#task:") and head[6:] != task.name.replace(" ", ""):
            raise FormatError(
                src, f"a demonstration of task '{ln.split(':', 1)[1].strip()}', not of "
                f"'{task.name}'", f"line {i}",
            )  # fmt: skip
    body = [(i + 1, ln) for i, ln in enumerate(lines) if ln.strip() and not ln.startswith("#")]
    if not body:
        raise FormatError(src, "no header row")
    header_line, header = body[0][0], next(csv.reader([body[0][1]]))
    header = [h.strip() for h in header]
    for col in ("t", "segment"):
        if col not in header:
            raise FormatError(src, f"missing column '{col}'", f"line {header_line}")
    for col in header:
        if col not in COLUMNS:
            raise FormatError(
                src, f"unknown column '{col}' (expected {', '.join(COLUMNS)})",
                f"line {header_line}",
            )  # fmt: skip
    twice = sorted({c for c in header if header.count(c) > 1})
    if twice:
        raise FormatError(src, f"column(s) given twice: {', '.join(twice)}", f"line {header_line}")
    idx = {c: header.index(c) for c in header}
    modes = {s.name: s.mode for s in task.segments}
    order = [s.name for s in task.segments]
    rows: dict[str, list] = {n: [] for n in order}
    last_t, seen = -math.inf, []
    for line_no, text in body[1:]:
        cells = [c.strip() for c in next(csv.reader([text]))]
        if len(cells) != len(header):
            raise FormatError(
                src, f"expected {len(header)} columns, got {len(cells)}", f"line {line_no}"
            )
        name = cells[idx["segment"]]
        if name not in modes:
            raise FormatError(
                src, f"unknown segment '{name}' (the task has {', '.join(order)})",
                f"line {line_no}, column segment",
            )  # fmt: skip
        if not seen or seen[-1] != name:
            if name in seen:
                raise FormatError(src, f"segment '{name}' appears twice", f"line {line_no}")
            seen.append(name)
        # every number of the row, read once: a cell the row does not need may be empty,
        # not anything else
        nums = {c: _num(cells, idx, c, src, line_no) for c in header
                if c != "segment" and cells[idx[c]]}  # fmt: skip
        t = _need(nums, "t", src, line_no)
        if t <= last_t:
            raise FormatError(src, f"times must increase ({t:g} after {last_t:g})",
                              f"line {line_no}, column t")  # fmt: skip
        last_t = t
        if modes[name] == "free":
            y = [_need(nums, c, src, line_no) for c in ("x", "y", "z")]
            for c, val in zip(("x", "y", "z"), y, strict=True):
                if abs(val) > MAX_POSITION_M:
                    raise FormatError(
                        src, f"expected a position within {MAX_POSITION_M:g} m of the "
                        f"robot's base, got {val:g}", f"line {line_no}, column {c}",
                    )  # fmt: skip
            q = None
            if all(c in nums for c in ("qx", "qy", "qz", "qw")):
                q = [nums[c] for c in ("qx", "qy", "qz", "qw")]
                n = math.sqrt(sum(c * c for c in q))
                if n < 1e-9:
                    raise FormatError(src, "quaternion of zero norm", f"line {line_no}, column qx")
                q = [c / n for c in q]
        else:
            y = [_need(nums, c, src, line_no) for c in ("u", "v", "force")]
            for c, val in zip(("u", "v"), y[:2], strict=True):
                if not 0.0 <= val <= 1.0:
                    raise FormatError(src, f"expected a value in [0, 1], got {val:g}",
                                      f"line {line_no}, column {c}")  # fmt: skip
            if y[2] < 0.0:
                raise FormatError(src, f"expected a force >= 0, got {y[2]:g}",
                                  f"line {line_no}, column force")  # fmt: skip
            q = None
        rows[name].append((t, y, q))
    out = {}
    for name in order:
        r = rows[name]
        if len(r) < 3:  # (a DMP is fitted to its samples: three at least)
            raise FormatError(src, f"segment '{name}' has {len(r)} samples, expected >= 3")
        t = np.array([x[0] for x in r])
        span = float(t[-1] - t[0])
        lo = 2.0 / task.control_rate
        if not lo <= span <= MAX_SEGMENT_S:  # (as a task's segment)
            raise FormatError(
                src, f"segment '{name}' lasts {span:g} s: expected {lo:g} to "
                f"{MAX_SEGMENT_S:g} s (2 control periods to an hour)",
            )  # fmt: skip
        qs = [x[2] for x in r]
        q = np.array(qs) if all(v is not None for v in qs) else None
        out[name] = DemoSegment(t - t[0], np.array([x[1] for x in r]), q)
    if seen != order:
        raise FormatError(src, f"segments must follow the task's order ({', '.join(order)})")
    return out


def _need(nums: dict, col: str, src: str, line_no: int) -> float:
    """The row's number in ``col``, which the row needs (``nums``: its non-empty cells)."""
    if col not in nums:
        raise FormatError(src, "missing value", f"line {line_no}, column {col}")
    return nums[col]


def _num(cells, idx, col: str, src: str, line_no: int) -> float:
    if col not in idx or not cells[idx[col]]:
        raise FormatError(src, "missing value", f"line {line_no}, column {col}")
    try:
        x = csv_number(cells[idx[col]])
    except ValueError:
        raise FormatError(src, f"not a number: '{cells[idx[col]]}'",
                          f"line {line_no}, column {col}") from None  # fmt: skip
    if not math.isfinite(x):
        raise FormatError(src, f"not a finite number: {x}", f"line {line_no}, column {col}")
    return x


def demo_text(task_name: str, segments, digits: int | None = None) -> str:
    """A ``csa.demo/1`` file's text.

    Parameters
    ----------
    task_name : str
        Written as the ``# task:`` line.
    segments : iterable of (name, mode, t, y, q)
        In the task's order: ``t`` (k,) s, increasing across the whole file; ``y``
        (k, 3) in the segment's variables; ``q`` (k, 4) unit quaternions or None (free
        segments only).
    digits : int, optional
        Significant digits of the numbers; None: ``repr`` (reads back bit for bit).

    Returns
    -------
    str
    """

    def num(x) -> str:
        return repr(float(x)) if digits is None else f"{float(x):.{digits}g}"

    out = [f"# format: {FORMAT}", f"# task: {task_name}", ",".join(COLUMNS)]
    for name, mode, t, y, q in segments:
        for k in range(len(t)):
            vals = [num(c) for c in y[k]]
            if mode == "free":
                quat = [num(c) for c in q[k]] if q is not None else ["", "", "", ""]
                cells = [num(t[k]), name, *vals, *quat, "", "", ""]
            else:
                cells = [num(t[k]), name, "", "", "", "", "", "", "", *vals]
            out.append(",".join(cells))
    return "\n".join(out) + "\n"
