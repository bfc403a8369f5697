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
    blocks; ``flush`` empties the three lists). Bad values raise ValueError naming the
    field, a wrong number of values TypeError, at this call. (Entries of a row that
    never reached ``rows``, after an interrupt between the two, are ignored by
    :func:`columns_from_rows`.)
    """
    names = layout.names
    n_values = len(names)
    index = {name: i for i, name in enumerate(names)}
    plan = _pack_plan(layout, index)
    pack = layout.struct.pack
    mode_index = _MODE_INDEX
    # the names sent where they change: (position among the values, field, last value)
    watched = [[index[n], n, None] for n in ("segment_name", "correction_variables") if n in index]
    links_at = index.get("links")
    t0 = 0.0  # t of the block's first row

    def tick(t, /, *values):
        nonlocal t0
        if len(values) != n_values:
            raise TypeError(
                f"tick() takes t and {n_values} values ({', '.join(names)}), got {len(values)}"
            )
        flat = [t]
        try:
            for kind, a, b in plan:
                if kind is _NUMBERS:
                    flat.extend(values[a:b])
                elif kind is _MODE:
                    flat.append(mode_index[values[a]])
                elif len(values[a]) == b:
                    flat.extend(values[a])  # (not +=: numpy would add an array)
                else:
                    raise ValueError
            record = pack(*flat)
        except Exception:
            raise _bad(layout, values) from None
        i = len(rows)
        for w in watched:
            v = values[w[0]]
            if i == 0 or v != w[2]:
                w[2] = v
                changes.append((i, w[1], v))
        if links_at is not None and values[links_at] is not None:
            links.append((i, _link_array(values[links_at])))
        rows.append(record)
        if i == 0:
            t0 = t
        elif t - t0 >= block_s:
            flush()

    return tick


#: Steps of a packing plan (:func:`_pack_plan`).
_NUMBERS, _MODE, _VECTOR = "numbers", "mode", "vector"


def _pack_plan(layout: RowLayout, index: dict[str, int]) -> tuple[tuple[str, int, int], ...]:
    """How a ticker's values become the struct's arguments, in record order.

    Each step is ``(_NUMBERS, a, b)``: the values ``a:b``, numbers as they are;
    ``(_MODE, a, 0)``: value ``a``, a mode, packed as its index; or ``(_VECTOR, a, n)``:
    value ``a``, a sequence of ``n`` numbers, packed one by one. Runs of numbers are
    one step, so a tick packs with a few list operations, not one per field.
    """
    plan: list[tuple[str, int, int]] = []
    for f in layout.numeric[1:]:
        at = index[f.name]
        if f.kind == "mode":
            plan.append((_MODE, at, 0))
        elif f.shape:
            plan.append((_VECTOR, at, f.shape[0]))
        elif plan and plan[-1][0] is _NUMBERS and plan[-1][2] == at:
            plan[-1] = (_NUMBERS, plan[-1][1], at + 1)
        else:
            plan.append((_NUMBERS, at, at + 1))
    return tuple(plan)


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
