"""Field-by-field validation of parsed YAML/JSON documents.

Each ``check_*`` takes the value, the source file and the dotted field path, and
returns a clean Python/numpy value or raises :class:`~csa_cli.errors.FormatError`
naming the file and field.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from ..errors import FormatError


def sha256_file(path: str | Path) -> str:
    """Hex sha256 of a file's bytes."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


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
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FormatError(str(path), "file not found") from None
    except IsADirectoryError:
        raise FormatError(str(path), "is a directory, expected a file") from None
    except UnicodeDecodeError:
        raise FormatError(str(path), "not a UTF-8 text file") from None
    try:
        loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
        return yaml.load(text, Loader=loader)  # noqa: S506 - safe loader
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise FormatError(str(path), f"not valid YAML{where}: {problem}") from None


def join(path: str, key: str | int) -> str:
    """Extend a dotted field path: ``join('a', 'b') == 'a.b'``, ``join('a', 2) == 'a[2]'``."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def check_mapping(value: Any, src: str, field: str) -> Mapping:
    if not isinstance(value, Mapping):
        raise FormatError(src, f"expected a mapping, got {_kind(value)}", field or None)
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


def check_format(doc: Mapping, src: str, expected: str) -> None:
    """``format:`` must be exactly the expected ``name/version``."""
    got = doc.get("format")
    if got is None:
        raise FormatError(src, f"missing required field (expected '{expected}')", "format")
    if got != expected:
        name = expected.split("/")[0]
        if isinstance(got, str) and got.split("/")[0] == name:
            raise FormatError(
                src, f"unsupported version '{got}' (this csa reads '{expected}')", "format"
            )
        raise FormatError(src, f"expected '{expected}', got {got!r}", "format")


def check_str(value: Any, src: str, field: str, choices: Sequence[str] | None = None) -> str:
    if not isinstance(value, str) or not value:
        raise FormatError(src, f"expected a non-empty string, got {_kind(value)}", field)
    if choices is not None and value not in choices:
        raise FormatError(src, f"expected one of {', '.join(choices)}; got '{value}'", field)
    return value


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
    x = float(value)
    if not math.isfinite(x):
        raise FormatError(src, f"expected a finite number, got {x}", field)
    if lo is not None and (x < lo or (lo_open and x == lo)):
        op = ">" if lo_open else ">="
        raise FormatError(src, f"expected a value {op} {lo:g}, got {x:g}", field)
    if hi is not None and x > hi:
        raise FormatError(src, f"expected a value <= {hi:g}, got {x:g}", field)
    return x


def check_int(
    value: Any, src: str, field: str, lo: int | None = None, hi: int | None = None
) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise FormatError(src, f"expected an integer, got {_kind(value)}", field)
    if lo is not None and value < lo:
        raise FormatError(src, f"expected an integer >= {lo}, got {value}", field)
    if hi is not None and value > hi:
        raise FormatError(src, f"expected an integer <= {hi}, got {value}", field)
    return value


def check_list(value: Any, src: str, field: str, min_len: int = 0) -> list:
    if not isinstance(value, list):
        raise FormatError(src, f"expected a list, got {_kind(value)}", field)
    if len(value) < min_len:
        raise FormatError(src, f"expected at least {min_len} entries, got {len(value)}", field)
    return value


def check_array(value: Any, src: str, field: str, shape: tuple[int | None, ...]) -> np.ndarray:
    """A nested list of finite numbers of the given shape (None: any length)."""
    try:
        arr = np.asarray(value, dtype=float)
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
    return f"{type(value).__name__} ({value!r})"
