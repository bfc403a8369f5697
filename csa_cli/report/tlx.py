"""NASA-TLX responses: read a long CSV, validate it, score raw and weighted TLX.

One row per participant x task x condition (x trial). Columns (docs/report.md):
participant, task, condition, [trial], the six ratings mental, physical, temporal,
performance, effort, frustration (0-100 in steps of 5; performance runs from perfect (0)
to failure (100), so lower is better on every scale), and optionally the weights,
either as six counts ``w_<scale>`` (0-5, summing to 15) or as the 15 pairwise choices
``pair_<a>_<b>`` whose value is the chosen scale's name. Lines starting with ``#`` are
comments; a comment containing the word "example", or a column ``example`` that is
true, marks the file as example data (not study results). Errors name a row by its line
in the file (comment and blank lines counted). The file is read as a stream of lines,
and a file of more than MAX_ROWS response rows is refused when its row MAX_ROWS + 1 is
reached, so a huge file costs bounded time and memory.
"""

from __future__ import annotations

import csv
import itertools
import re
from dataclasses import dataclass
from pathlib import Path

from ..errors import FormatError
from ..files.atomic import os_reason
from ..files.fields import csv_lines, csv_number, csv_whole
from ..logs.schema import CONDITIONS

SCALES: tuple[str, ...] = ("mental", "physical", "temporal", "performance", "effort", "frustration")
PAIRS: tuple[tuple[str, str], ...] = tuple(itertools.combinations(SCALES, 2))
WEIGHT_COLUMNS = tuple(f"w_{s}" for s in SCALES)
PAIR_COLUMNS = tuple(f"pair_{a}_{b}" for a, b in PAIRS)
REQUIRED = ("participant", "task", "condition") + SCALES
#: Most response rows a TLX file may hold: a study's participants x tasks x conditions x
#: trials are far fewer (100 participants x 5 tasks x 3 conditions x 10 trials: 15,000).
MAX_ROWS = 100_000
_TRUE = {"1", "true", "yes", "y", "x"}


@dataclass(frozen=True)
class TlxResponse:
    participant: str
    task: str
    condition: str
    trial: str
    ratings: dict[str, float]
    weights: dict[str, int] | None
    example: bool = False

    @property
    def raw(self) -> float:
        """Raw TLX (RTLX): the mean of the six ratings."""
        return sum(self.ratings[s] for s in SCALES) / 6.0

    @property
    def weighted(self) -> float | None:
        """Weighted TLX: sum of weight x rating over 15 (None without weights)."""
        if self.weights is None:
            return None
        return sum(self.weights[s] * self.ratings[s] for s in SCALES) / 15.0


@dataclass
class TlxData:
    responses: list[TlxResponse]
    example: bool
    source: str


def weights_from_pairs(choices: dict[tuple[str, str], str]) -> dict[str, int]:
    """Weights (0-5, sum 15) from the 15 pairwise choices: each scale's number of wins."""
    w = dict.fromkeys(SCALES, 0)
    for pair in PAIRS:
        w[choices[pair]] += 1
    return w


def read_tlx(path: str | Path, tasks: set[str] | None = None) -> TlxData:
    """Read and validate a TLX CSV; ``tasks``: the task names allowed (those of the runs)."""
    src = str(path)
    try:
        # (newline="": lines end at \n, \r\n or \r, as csv_lines splits them)
        with open(path, encoding="utf-8-sig", newline="") as f:
            return _read_lines((ln.rstrip("\r\n") for ln in f), src, tasks)
    except FileNotFoundError:
        raise FormatError(src, "file not found") from None
    except IsADirectoryError:
        raise FormatError(src, "is a directory, expected a CSV file") from None
    except UnicodeDecodeError:
        raise FormatError(src, "not a UTF-8 text file") from None
    except csv.Error as exc:  # a cell beyond the csv module's size limit, a NUL, ...
        raise FormatError(src, f"not a readable CSV file ({exc})") from None
    except OSError as exc:  # a symlink loop, no permission, ...
        raise FormatError(src, f"cannot read the file: {os_reason(exc)}") from None


def _read_text(text: str, src: str, tasks: set[str] | None) -> TlxData:
    """:func:`read_tlx` on the file's text."""
    return _read_lines(iter(csv_lines(text)), src, tasks)


def _read_lines(lines, src: str, tasks: set[str] | None) -> TlxData:
    """:func:`read_tlx` on an iterator of the file's lines (without their line ends)."""
    comments_say_example = [False]
    # the file's line number of each line kept: rows are named by their line in the file
    kept: list[int] = []

    def body():
        for i, ln in enumerate(lines, 1):
            if ln.lstrip().startswith("#"):
                if re.search(r"\bexample\b", ln, re.IGNORECASE):
                    comments_say_example[0] = True
            elif ln.strip():
                kept.append(i)
                yield ln

    reader = csv.DictReader(body())
    header = [h.strip() for h in (reader.fieldnames or [])]
    if not header:
        raise FormatError(src, "empty file: expected a header row")
    reader.fieldnames = header
    twice = sorted({c for c in header if c and header.count(c) > 1})
    if twice:
        raise FormatError(src, f"column(s) given twice: {', '.join(twice)}", "header")
    missing = [c for c in REQUIRED if c not in header]
    if missing:
        raise FormatError(src, f"missing column(s): {', '.join(missing)}", "header")
    has_w = [c for c in WEIGHT_COLUMNS if c in header]
    has_p = [c for c in PAIR_COLUMNS if c in header]
    if has_w and len(has_w) != 6:
        miss = [c for c in WEIGHT_COLUMNS if c not in header]
        raise FormatError(src, f"weight columns incomplete, missing: {', '.join(miss)}", "header")
    if has_p and len(has_p) != 15:
        miss = [c for c in PAIR_COLUMNS if c not in header]
        raise FormatError(src, f"pairwise columns incomplete, missing: {', '.join(miss)}", "header")
    responses = []
    any_example = False
    seen: dict[tuple, int] = {}
    start = reader.line_num  # the body's lines read before the row: the header's
    for row in reader:
        rowno = kept[start]  # the row's first line (a quoted cell may span lines)
        start = reader.line_num
        if len(responses) == MAX_ROWS:
            raise FormatError(
                src,
                f"more than {MAX_ROWS} response rows (a study's responses are far fewer)",
                f"row {rowno}",
            )
        if None in row:
            raise FormatError(src, "more cells than header columns", f"row {rowno}")
        where = f"row {rowno}"
        cells = {k: (v or "").strip() for k, v in row.items()}
        participant = _nonempty(cells, "participant", src, where)
        task = _nonempty(cells, "task", src, where)
        condition = _nonempty(cells, "condition", src, where)
        if condition not in CONDITIONS:
            raise FormatError(
                src,
                f"unknown condition '{condition}' (expected one of: {', '.join(CONDITIONS)})",
                f"{where}.condition",
            )
        if tasks is not None and task not in tasks:
            known = ", ".join(sorted(tasks)) or "none"
            raise FormatError(
                src, f"unknown task '{task}' (the runs have: {known})", f"{where}.task"
            )
        trial = cells.get("trial", "")
        ratings = {s: _rating(cells[s], src, f"{where}.{s}") for s in SCALES}
        weights = None
        if has_w and any(cells[c] for c in WEIGHT_COLUMNS):
            weights = {s: _weight(cells[f"w_{s}"], src, f"{where}.w_{s}") for s in SCALES}
            total = sum(weights.values())
            if total != 15:
                raise FormatError(src, f"weights must sum to 15, got {total}", f"{where}.w_*")
        if has_p and any(cells[c] for c in PAIR_COLUMNS):
            choices = {}
            for (a, b), col in zip(PAIRS, PAIR_COLUMNS, strict=True):
                v = cells[col]
                if v not in (a, b):
                    raise FormatError(src, f"expected '{a}' or '{b}', got '{v}'", f"{where}.{col}")
                choices[(a, b)] = v
            from_pairs = weights_from_pairs(choices)
            if weights is not None and weights != from_pairs:
                raise FormatError(
                    src, "weights w_* disagree with the pairwise choices", f"{where}.w_*"
                )
            weights = from_pairs
        ex = "example" in cells and cells["example"].lower() in _TRUE
        any_example = any_example or ex
        key = (participant, task, condition, trial)
        if key in seen:
            raise FormatError(
                src,
                f"duplicate of row {seen[key]} (same participant, task, condition, trial)",
                where,
            )
        seen[key] = rowno
        responses.append(TlxResponse(participant, task, condition, trial, ratings, weights, ex))
    if not responses:
        raise FormatError(src, "no response rows")
    return TlxData(responses, any_example or comments_say_example[0], src)


def _nonempty(cells: dict, col: str, src: str, where: str) -> str:
    v = cells.get(col, "")
    if not v:
        raise FormatError(src, "empty cell", f"{where}.{col}")
    return v


def _rating(text: str, src: str, field: str) -> float:
    try:
        v = csv_number(text)
    except ValueError:
        raise FormatError(src, f"expected a number 0-100, got '{text}'", field) from None
    if not 0 <= v <= 100 or v % 5:
        raise FormatError(src, f"expected 0 to 100 in steps of 5, got {text}", field)
    return v


def _weight(text: str, src: str, field: str) -> int:
    try:
        v = csv_whole(text)
    except ValueError:
        raise FormatError(src, f"expected a whole number 0-5, got '{text}'", field) from None
    if not 0 <= v <= 5:
        raise FormatError(src, f"expected a whole number 0-5, got {v}", field)
    return v
