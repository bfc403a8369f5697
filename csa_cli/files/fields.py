"""Field-by-field validation of parsed YAML/JSON documents.

Each ``check_*`` takes the value, the source file and the dotted field path, and
returns a clean Python/numpy value or raises :class:`~csa_cli.errors.FormatError`
naming the file and field.
"""

from __future__ import annotations

import hashlib
import math
import re
import unicodedata
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import FormatError, shown
from .reading import read_bytes, read_text


def sha256_file(path: str | Path) -> str:
    """Hex sha256 of a file's bytes (a file that cannot be read: ``FormatError``)."""
    return hashlib.sha256(read_bytes(path)).hexdigest()


def csv_lines(text: str) -> list[str]:
    """The lines of a CSV file's text, split at ``\n``, ``\r\n`` and ``\r`` only
    (``str.splitlines`` also splits at form feeds, ``\x1c``-``\x1e``, ``\x85`` and
    U+2028, which would make rows of one line and put row numbers off the file's)."""
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    return lines


def csv_number(text: str) -> float:
    """A CSV cell as a float: ASCII digits in decimal or exponent notation (``nan`` and
    ``inf`` pass, for the caller to refuse). Stricter than ``float()``, which also takes
    underscores between digits (``'1_0'`` is 10) and non-ASCII digits: a cell a
    spreadsheet would not read as that number is refused (ValueError)."""
    s = text.strip()
    if not s.isascii() or "_" in s:
        raise ValueError(f"not a plain number: {text!r}")
    return float(s)


def csv_whole(text: str) -> int:
    """A CSV cell as a non-negative whole number: ASCII digits only (``int()`` would
    also take ``'0_1'``, a sign and non-ASCII digits); ValueError otherwise."""
    s = text.strip()
    if not (s.isascii() and s.isdigit()):
        raise ValueError(f"not a whole number: {text!r}")
    return int(s)


def load_yaml(path: str | Path) -> Any:
    """Parse a YAML file with the safe loader (no tags that construct objects)."""
    path = Path(path)
    text = read_text(path, MAX_YAML_BYTES)
    try:
        doc = yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a safe loader
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise FormatError(str(path), f"not valid YAML{where}: {problem}") from None
    except ValueError as exc:  # an integer of more than 4300 digits (int's own limit)
        raise FormatError(str(path), f"not valid YAML: {exc}") from None
    if _too_many_values(doc, MAX_YAML_VALUES):
        raise FormatError(
            str(path),
            f"more than {MAX_YAML_VALUES:,} values once its aliases (*name) are expanded",
        )
    return doc


#: m: the workspace. Every coordinate a file gives (a task's positions, a surface's
#: control points, a mesh's vertices in metres) lies within this distance of its origin
#: on each axis; beyond it a value is a typo (and 1e308 would overflow what uses it).
WORKSPACE_M = 10.0

#: The largest YAML file read, bytes (a task, surface, profile or study file is far
#: smaller; beyond it the parsed document alone would take gigabytes).
MAX_YAML_BYTES = 64_000_000

#: The most values (scalars, lists, mappings) a YAML document may hold with its aliases
#: expanded: a few aliases nested can stand for billions of values (a "billion laughs"),
#: which every reader of the document, and the JSON model made from a task, would expand.
MAX_YAML_VALUES = 1_000_000


class _StrictLoader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
    """The safe loader, refusing a mapping that names a key twice (YAML keeps the last
    one silently: ``control_rate: 1000`` then ``control_rate: 10`` would learn at 10 Hz).
    Keys brought in by a merge (``<<: *base``) may still be overridden."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key_node, _value in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    twice = key in seen
                except TypeError:  # an unhashable key: the constructor says so below
                    continue
                if twice:
                    raise yaml.constructor.ConstructorError(
                        "while reading a mapping", node.start_mark,
                        f"the key '{key}' is given twice", key_node.start_mark,
                    )  # fmt: skip
                seen.add(key)
        return super().construct_mapping(node, deep=deep)


# YAML 1.2 reads ``1e3`` and ``1.0e308`` as numbers; YAML 1.1 (PyYAML) needs a dot and a
# signed exponent (``1.0e+3``) and reads the others as strings, which a number field
# would then refuse. The strict loader also reads a number with an exponent and without
# a dot or a sign as a float (1.2's core schema); all else stays as YAML 1.1 reads it.
_StrictLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+.0123456789"),
)


def _too_many_values(doc: Any, limit: int) -> bool:
    """Whether ``doc`` holds more than ``limit`` values counted as if written out (a
    list or mapping reached twice through aliases counts twice)."""
    n = 0
    stack = [doc]
    while stack:
        v = stack.pop()
        n += 1
        if n > limit:
            return True
        if isinstance(v, dict):
            stack.extend(v.keys())
            stack.extend(v.values())
        elif isinstance(v, list):
            stack.extend(v)
    return False


def join(path: str, key: str | int) -> str:
    """Extend a dotted field path: ``join('a', 'b') == 'a.b'``, ``join('a', 2) == 'a[2]'``."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def check_mapping(value: Any, src: str, field: str) -> Mapping:
    """A mapping. The whole document (``field`` empty) that is not one is not quoted: it
    may be a file that is not csa's (a task's ``surface: /etc/passwd``)."""
    if not isinstance(value, Mapping):
        kind = _kind(value) if field else _kind(value).split(" (")[0]
        what = "" if field else " (not a csa file?)"
        raise FormatError(src, f"expected a mapping, got {kind}{what}", field or None)
    return value


def check_keys(
    doc: Mapping, src: str, field: str, required: Sequence[str], optional: Sequence[str] = ()
) -> None:
    """Every required key present, no key outside required + optional."""
    for key in required:
        if key not in doc:
            raise FormatError(src, "missing required field", join(field, key))
    allowed = set(required) | set(optional)
    for key in doc:
        if key not in allowed:
            hint = ", ".join(sorted(allowed))
            raise FormatError(
                src, f"unknown field (expected one of: {hint})", join(field, str(key))
            )


def check_format(doc: Mapping, src: str, expected: str | Sequence[str]) -> str:
    """``format:`` must be exactly one of the expected ``name/version`` strings (one
    string, or several versions of one format); returns the one found."""
    versions = (expected,) if isinstance(expected, str) else tuple(expected)
    reads = ", ".join(f"'{v}'" for v in versions)
    got = doc.get("format")
    if got is None:
        raise FormatError(src, f"missing required field (expected {reads})", "format")
    if got not in versions:
        name = versions[0].split("/")[0]
        if isinstance(got, str) and got.split("/")[0] == name:
            raise FormatError(
                src, f"unsupported version '{got}' (this csa reads {reads})", "format"
            )
        raise FormatError(
            src, f"expected {' or '.join(reads.split(', '))}, got {shown(repr(got))}", "format"
        )
    return got


def check_str(value: Any, src: str, field: str, choices: Sequence[str] | None = None) -> str:
    if not isinstance(value, str) or not value:
        raise FormatError(src, f"expected a non-empty string, got {_kind(value)}", field)
    if choices is not None and value not in choices:
        raise FormatError(src, f"expected one of {', '.join(choices)}; got '{shown(value)}'", field)
    return value


def check_name(value: Any, src: str, field: str, what: str = "name") -> str:
    """A name that can label a table row and a log's entity: a non-empty string without
    leading or trailing white space and without any character of Unicode category C
    (control characters such as NUL and line breaks, format characters such as the
    right-to-left override U+202E, unassigned and private-use code points) and without
    the line and paragraph separators U+2028, U+2029 (category Zl, Zp), so that two
    names cannot look alike and no name splits a line. The one rule for task and segment
    names, in ``csa learn`` and ``csa report`` alike."""
    if not isinstance(value, str) or not value.strip():
        raise FormatError(src, f"expected the {what}, a non-empty string, got {shown(repr(value))}",
                          field)  # fmt: skip
    if value != value.strip() or any(_unprintable(ch) for ch in value):
        raise FormatError(
            src, f"expected a {what} without leading or trailing white space or control "
            f"characters, got {shown(repr(value))}", field,
        )  # fmt: skip
    return value


def _unprintable(ch: str) -> bool:
    """Whether a character has no place in a name (see :func:`check_name`)."""
    cat = unicodedata.category(ch)
    return cat[0] == "C" or cat in ("Zl", "Zp")


def check_float(
    value: Any,
    src: str,
    field: str,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
) -> float:
    """A finite real number within [lo, hi] (or (lo, hi] with ``lo_open``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise FormatError(src, f"expected a number, got {_kind(value)}", field)
    try:
        x = float(value)
    except OverflowError:  # an integer beyond float's range
        x = math.inf
    if not math.isfinite(x):
        raise FormatError(src, f"expected a finite number, got {x}", field)
    if lo is not None and (x < lo or (lo_open and x == lo)):
        op = ">" if lo_open else ">="
        raise FormatError(src, f"expected a value {op} {lo:g}, got {x:g}", field)
    if hi is not None and x > hi:
        raise FormatError(src, f"expected a value <= {hi:g}, got {x:g}", field)
    return x


def check_path(value: Any, src: str, field: str) -> str:
    """A file path given in a document: a non-empty string without NUL characters."""
    p = check_str(value, src, field)
    if not p.strip() or "\0" in p:
        raise FormatError(src, f"expected a file path, got {shown(repr(p))}", field)
    return p


def check_plain(value: Any, src: str, field: str) -> None:
    """Refuse what JSON cannot hold: the value must be nested mappings with string keys,
    lists, strings, booleans, nothing and finite numbers (YAML also reads dates and
    ``.nan``, which a task embedded in a model file could not be written with)."""
    stack: list[tuple[str, Any]] = [(field, value)]
    while stack:
        where, v = stack.pop()
        if isinstance(v, dict):
            for k, x in v.items():
                if not isinstance(k, str):
                    raise FormatError(src, f"expected text keys, got {_kind(k)}", where or None)
                stack.append((join(where, k), x))
        elif isinstance(v, list):
            stack.extend((join(where, i), x) for i, x in enumerate(v))
        elif isinstance(v, float):
            if not math.isfinite(v):
                raise FormatError(src, f"expected a finite number, got {v}", where or None)
        elif isinstance(v, int) and not isinstance(v, bool):
            if not -(2**63) <= v < 2**63:
                raise FormatError(src, "expected a number within 64-bit range", where or None)
        elif not (v is None or isinstance(v, (str, bool))):
            raise FormatError(
                src, f"expected text, a number, a list or a mapping, got {_kind(v)}",
                where or None,
            )  # fmt: skip


def check_int(
    value: Any, src: str, field: str, lo: int | None = None, hi: int | None = None
) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise FormatError(src, f"expected an integer, got {_kind(value)}", field)
    if lo is not None and value < lo:
        raise FormatError(src, f"expected an integer >= {lo}, got {shown(value)}", field)
    if hi is not None and value > hi:
        raise FormatError(src, f"expected an integer <= {hi}, got {shown(value)}", field)
    return value


def check_list(value: Any, src: str, field: str, min_len: int = 0) -> list:
    if not isinstance(value, list):
        raise FormatError(src, f"expected a list, got {_kind(value)}", field)
    if len(value) < min_len:
        raise FormatError(src, f"expected at least {min_len} entries, got {len(value)}", field)
    return value


def check_array(value: Any, src: str, field: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """A nested list of finite numbers of the given shape (None: any length)."""
    bad = _first_non_number(value)
    if bad is not None:
        where, v = bad
        raise FormatError(
            src, f"expected numbers, got {_kind(v)} at index {where}", field
        )  # fmt: skip
    try:
        arr = np.asarray(value, dtype=float)
    except OverflowError:  # an integer beyond float's range
        raise FormatError(
            src, "expected finite numbers, got one beyond float range", field
        ) from None
    except (TypeError, ValueError):
        raise FormatError(
            src,
            f"expected a numeric array of shape {_shape_text(shape)} "
            "(found ragged rows or a non-number)",
            field,
        ) from None
    if arr.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(arr.shape, shape, strict=True)
    ):
        raise FormatError(
            src,
            f"expected shape {_shape_text(shape)}, got {_shape_text(arr.shape)}",
            field,
        )
    if not np.all(np.isfinite(arr)):
        idx = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise FormatError(src, f"non-finite value at index {list(idx)}", field)
    return arr


def _first_non_number(value: Any) -> tuple[list[int], Any] | None:
    """The index and value of the first entry of nested lists that is not a real number
    (a string, a boolean, nothing, a mapping); None when all are numbers. numpy would
    turn ``"0.4"`` and ``true`` into 0.4 and 1.0, which no field means."""
    stack: list[tuple[list[int], Any]] = [([], value)]
    while stack:
        where, v = stack.pop()
        if isinstance(v, (list, tuple)):
            stack.extend((where + [i], x) for i, x in reversed(list(enumerate(v))))
        elif isinstance(v, np.ndarray):
            if v.dtype.kind not in "fiu":
                return where, v
        elif isinstance(v, bool) or not isinstance(v, (int, float, np.number)):
            return where, v
    return None


def _shape_text(shape: Sequence[int | None]) -> str:
    return "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"


def _kind(value: Any) -> str:
    if value is None:
        return "nothing"
    if isinstance(value, bool):
        return f"a boolean ({value})"
    if isinstance(value, str):
        return f"a string ('{value[:40]}')"
    if isinstance(value, Mapping):
        return "a mapping"
    if isinstance(value, list):
        return "a list"
    return f"{type(value).__name__} ({shown(value)})"
