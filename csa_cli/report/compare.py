"""A report's comparison with a published table (``csa report --compare FILE``).

The reference file (``csa.reference/1``, docs/formats.md) is a CSV of ``task, measure,
condition, mean, sd[, n]`` rows, with ``# format: csa.reference/1`` as its first line
and any other ``#`` lines as notes (its source, how its tasks map onto csa's). The
report prints, per row of the reference, its mean (SD) beside the runs' own.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

from ..errors import FormatError
from ..files.fields import csv_number
from ..logs.schema import CONDITIONS
from .tables import Cell, Table, fmt, md_cell

FORMAT = "csa.reference/1"
_COLUMNS = ("task", "measure", "condition", "mean", "sd")


@dataclass(frozen=True)
class Reference:
    """A published table: ``rows`` of (task, measure, condition, Cell); ``notes`` its
    comment lines (without the ``#``)."""

    path: Path
    rows: tuple
    notes: tuple


def read_reference(path) -> Reference:
    """Read and check a reference table (every field named in its error)."""
    path = Path(path)
    src = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise FormatError(src, f"cannot read it: {exc}") from None
    lines = text.splitlines()
    if not lines or lines[0].strip() != f"# format: {FORMAT}":
        raise FormatError(src, f"expected '# format: {FORMAT}' as the first line", "format")
    notes = tuple(ln[1:].strip() for ln in lines[1:] if ln.startswith("#"))
    body = [ln for ln in lines if not ln.startswith("#") and ln.strip()]
    reader = csv.reader(body)
    header = next(reader, None)
    if header is None or tuple(header[:5]) != _COLUMNS or header[5:] not in ([], ["n"]):
        raise FormatError(src, f"expected the header {','.join(_COLUMNS)}[,n]", "header")
    rows = []
    for i, cells in enumerate(reader, start=1):
        where = f"row {i}"
        if len(cells) != len(header):
            raise FormatError(src, f"expected {len(header)} cells, got {len(cells)}", where)
        task, measure, cond = (c.strip() for c in cells[:3])
        if not task or not measure:
            raise FormatError(src, "expected a task and a measure", where)
        if cond not in CONDITIONS:
            raise FormatError(src, f"expected a condition of {', '.join(CONDITIONS)}, got "
                              f"'{cond}'", f"{where}.condition")  # fmt: skip
        vals = []
        for col, c in zip(("mean", "sd", "n"), cells[3:], strict=False):
            try:
                x = csv_number(c)
            except ValueError:
                raise FormatError(src, f"expected a number, got '{c}'", f"{where}.{col}") from None
            if not math.isfinite(x) or (col != "mean" and x < 0):
                raise FormatError(src, f"expected a finite number >= 0, got '{c}'",
                                  f"{where}.{col}")  # fmt: skip
            vals.append(x)
        n = int(vals[2]) if len(vals) > 2 else 0
        rows.append((task, measure, cond, Cell(n, vals[0], vals[1])))
    if not rows:
        raise FormatError(src, "expected at least one row")
    return Reference(path, tuple(rows), notes)


def comparison(table: Table, ref: Reference) -> list[tuple]:
    """(task, measure, condition, reference Cell, the runs' Cell or None) per reference
    row, in the reference's order."""
    mine = {(t, m): cells for t, m, cells in table.rows}
    return [(t, m, c, r, mine.get((t, m), {}).get(c)) for t, m, c, r in ref.rows]


def comparison_markdown(rows: list[tuple], ref: Reference) -> list[str]:
    out = [f"## Compared with {md_cell(ref.path.name)}", ""]
    out += [f"> {md_cell(n)}" for n in ref.notes] + ([""] if ref.notes else [])
    out += ["| task | measure | condition | reference mean (SD) | these runs mean (SD) |",
            "|---|---|---|---|---|"]  # fmt: skip
    for t, m, c, r, cell in rows:
        mine = "-" if cell is None else fmt(m, cell)
        out.append(f"| {md_cell(t)} | {md_cell(m)} | {c} | {fmt(m, r)} | {mine} |")
    return out + [""]


def comparison_csv(rows: list[tuple]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["task", "measure", "condition", "reference_mean", "reference_sd", "n",
                "mean", "sd"])  # fmt: skip
    for t, m, c, r, cell in rows:
        mean, sd, n = ("", "", 0) if cell is None else (cell.mean, cell.sd, cell.n)
        w.writerow([t, m, c, r.mean, r.sd, n, mean, sd])
    return buf.getvalue()
