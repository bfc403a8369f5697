"""Print ``NAME==FLOOR`` for each dependency that pyproject.toml marks "floor tested"
(the comment line just above it), for ``make test-floors``: one source for the floors."""

from __future__ import annotations

import re
import sys
from pathlib import Path

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"


def floors(text: str) -> list[str]:
    """``NAME==FLOOR`` of every ``"NAME>=FLOOR..."`` entry whose comment block says
    ``floor tested``."""
    out, marked = [], False
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("#"):
            marked = marked or "floor tested" in s
            continue
        m = re.match(r'"([A-Za-z0-9_.-]+)>=([0-9][0-9A-Za-z.]*)', s)
        if m and marked:
            out.append(f"{m.group(1)}=={m.group(2)}")
        marked = False
    return out


if __name__ == "__main__":
    names = floors(PYPROJECT.read_text(encoding="utf-8"))
    if not names:
        sys.exit("no dependency is marked 'floor tested' in pyproject.toml")
    print(" ".join(names))
