"""JSON for log payloads: numpy values become plain numbers and lists."""

from __future__ import annotations

import json
from typing import Any

import numpy as np


def json_default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (set, tuple)):
        return list(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def json_bytes(value: Any) -> bytes:
    """Compact UTF-8 JSON (NaN and inf are written as NaN / Infinity, as Python does)."""
    return json.dumps(value, default=json_default, separators=(",", ":")).encode()


def json_text(value: Any) -> str:
    return json.dumps(value, default=json_default, indent=2)
