"""Tick rows of a fixed field order, packed into bytes as they are logged.

:meth:`RunLogger.ticker <csa_cli.logs.logger.RunLogger.ticker>` declares the field order
once; each tick then passes its values positionally, and a background logger packs the
numeric ones with one ``struct`` call into a fixed-size record (``RowLayout.size``
bytes, little-endian float64 and int64) while they are still in the CPU's caches. A
block of records goes to the log-writer process as one ``bytes`` object, which it reads
back with one numpy structured dtype: no per-tick objects to unpickle, no lists to
convert. The per-segment names (``segment_name``, ``correction_variables``) are sent
only where they change, the link poses only on the ticks that have them.

The same installation packs and unpacks (parent and child of one run), so the layout is
private: it is rebuilt from the field names on both sides.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from . import schema as S

_MODE_INDEX = {m: i for i, m in enumerate(S.MODES)}
#: struct code of each numeric kind (bools as one byte: numpy bools have no __index__)
_CODES = {"f8": "d", "i4": "q", "u4": "q", "mode": "q", "b1": "?"}
_DTYPES = {"d": "<f8", "q": "<i8", "?": "?"}
#: fields that are not packed: names sent on change, link poses sent where given
SPARSE = ("segment_name", "correction_variables", "links")


class RowLayout:
    """The packed record of a field order: struct format, numpy dtype, sparse fields.

    names : the declared field names, in the order of the ticker's values (``t`` is
        always the first value and not named)
    """

    def __init__(self, names: Sequence[str]):
        names = tuple(names)
        known = set(S.TICK_FIELD_BY_NAME) | {"links"}
        unknown = [n for n in names if n not in known or n == "t"]
        if unknown:
            raise ValueError(f"unknown tick field(s): {', '.join(unknown)}")
        if len(set(names)) != len(names):
            raise ValueError(f"tick fields named twice: {names}")
        self.names = names
        numeric = [S.TICK_FIELD_BY_NAME["t"]]
        numeric += [S.TICK_FIELD_BY_NAME[n] for n in names if n not in SPARSE]
        self.numeric = tuple(numeric)
        fmt, dtype = ["<"], []
        for f in self.numeric:
            code = _CODES[f.kind]
            fmt.append(f"{f.shape[0]}{code}" if f.shape else code)
            dtype.append((f.name, _DTYPES[code], f.shape))
        self.struct = struct.Struct("".join(fmt))
        self.dtype = np.dtype(dtype)
        assert self.dtype.itemsize == self.struct.size
        self.size = self.struct.size
        self.sparse = tuple(n for n in names if n in SPARSE)


def make_ticker(
    layout: RowLayout,
    rows: list,
    changes: list,
    links: list,
    block_s: float,
    flush: Callable[[], None],
) -> Callable[..., None]:
    """The per-tick function of ``layout``: ``tick(t, *values)`` (one value per name).

    It packs the values (nothing is recorded if one is bad); appends ``(row, field,
    value)`` to ``changes`` when ``segment_name`` or ``correction_variables`` differ
    from the row before (and on every block's first row), ``(row, poses)`` to ``links``
    when ``links`` is not None, then the record to ``rows``; and calls ``flush()`` when
    ``t`` is ``block_s`` or more after the block's first row (as ``RunLogger.tick`` cuts
    blocks; ``flush`` empties the three lists). Bad values raise ValueError
    naming the field, at this call. (Entries of a row that never reached ``rows``, after
    an interrupt between the two, are ignored by :func:`columns_from_rows`.)
    """
    args = [f"v{i}" for i in range(len(layout.names))]
    by_name = dict(zip(layout.names, args, strict=True))
    packed, checks = ["t"], []
    for f in layout.numeric[1:]:
        v = by_name[f.name]
        if f.kind == "mode":
            packed.append(f"mode_index[{v}]")
        elif f.shape:
            packed.append(f"*{v}")
            checks.append(f"len({v}) != {f.shape[0]}")
        else:
            packed.append(v)
    lines = [f"def tick(t, {', '.join(args)}, /):"]
    if checks:
        lines.append(f"    if {' or '.join(checks)}:")
        lines.append(f"        raise bad(({', '.join(args)},))")
    lines += [
        "    try:",
        f"        record = pack({', '.join(packed)})",
        "    except Exception:",
        f"        raise bad(({', '.join(args)},)) from None",
        "    i = len(rows)",
    ]
    first = "i == 0"
    for name in ("segment_name", "correction_variables"):
        if name in by_name:
            v = by_name[name]
            lines += [
                f"    if {first} or {v} != last_{name}[0]:",
                f"        last_{name}[0] = {v}",
                f"        changes.append((i, {name!r}, {v}))",
            ]
    if "links" in by_name:
        v = by_name["links"]
        lines += [f"    if {v} is not None:", f"        links.append((i, link_array({v})))"]
    lines += [
        "    rows.append(record)",
        "    if i == 0:",
        "        t0[0] = t",
        "    elif t - t0[0] >= block_s:",
        "        flush()",
    ]
    env = {
        "rows": rows,
        "changes": changes,
        "links": links,
        "t0": [0.0],  # t of the block's first row
        "block_s": block_s,
        "flush": flush,
        "pack": layout.struct.pack,
        "mode_index": _MODE_INDEX,
        "link_array": _link_array,
        "bad": lambda values: _bad(layout, values),
        "last_segment_name": [None],
        "last_correction_variables": [None],
    }
    exec("\n".join(lines), env)  # noqa: S102 - code generated from the fixed schema only
    return env["tick"]


def _link_array(value: Any) -> np.ndarray:
    arr = np.array(value, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 7:
        raise ValueError(f"tick field links: expected (n_links, 7), got {arr.shape}")
    return arr


def _bad(layout: RowLayout, values: tuple) -> ValueError:
    """The error for values the packer refused, naming the first bad field."""
    for name, v in zip(layout.names, values, strict=True):
        if name in SPARSE:
            continue
        f = S.TICK_FIELD_BY_NAME[name]
        try:
            if f.kind == "mode":
                if v not in _MODE_INDEX:
                    raise ValueError
            elif f.shape:
                if len(v) != f.shape[0]:
                    return ValueError(
                        f"tick field {name}: expected shape {f.shape} per tick, got {len(v)} values"
                    )
                struct.pack(f"<{f.shape[0]}{_CODES[f.kind]}", *v)
            else:
                struct.pack(f"<{_CODES[f.kind]}", v)
        except Exception:  # noqa: BLE001 - anything struct refuses: say which field
            want = {"f8": "float", "mode": f"one of {S.MODES}", "b1": "bool"}.get(f.kind, "integer")
            shape = f" of shape {f.shape}" if f.shape else ""
            return ValueError(f"tick field {name}: expected {want}{shape}, got {v!r}")
    return ValueError(f"tick: expected {len(layout.names)} values ({', '.join(layout.names)})")


def columns_from_rows(
    layout: RowLayout, data: bytes, changes: list, links: list
) -> tuple[dict[str, Any], int]:
    """The columns of a block of packed rows (as ``RunLogger`` cuts blocks from ticks),
    and the number of rows. Numeric columns are arrays, the sparse fields per-tick lists
    (``links``: None on the ticks without poses)."""
    n = len(data) // layout.size
    arr = np.frombuffer(data, dtype=layout.dtype, count=n)
    cols: dict[str, Any] = {f.name: np.ascontiguousarray(arr[f.name]) for f in layout.numeric}
    for name in ("segment_name", "correction_variables"):
        if name in layout.sparse:
            runs = [(i, v) for i, f, v in changes if f == name and i < n]
            col: list = []
            for k, (i, v) in enumerate(runs):
                end = runs[k + 1][0] if k + 1 < len(runs) else n
                col += [v] * (end - i)
            cols[name] = col
    if "links" in layout.sparse:
        per_tick: list = [None] * n
        for i, poses in links:
            if i < n:
                per_tick[i] = poses
        cols["links"] = per_tick
    return cols, n
