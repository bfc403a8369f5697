"""How far a change moves the bundled runs: the golden runs' columns, before and after.

``tests/golden/runs.json`` pins each bundled run's per-tick columns by a digest, which
says *whether* a column moved, not by how much. This script says how much: it replays
every bundled trace (:func:`make_run_goldens.replay`) and keeps its pinned columns
whole, then compares two such recordings column by column. Use it before regenerating
the golden for a change that should move the numbers by round-off only::

    git stash; .venv/bin/python scripts/compare_goldens.py save /tmp/before; git stash pop
    .venv/bin/python scripts/compare_goldens.py save /tmp/after
    .venv/bin/python scripts/compare_goldens.py compare /tmp/before /tmp/after

``compare`` prints, per run and column, the largest absolute difference, the column's
scale (its largest absolute value before) and their ratio; and each value of the run's
pinned summary (status, ticks, times, quality, passed) that moved. It exits 0 when
nothing but floats moved in the summaries, each by less than ``--rtol`` (default 1e-9)
of its value, the tick counts agree and every column's difference is below ``--rtol``
of its scale; else 1.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import make_run_goldens as G  # noqa: E402

#: The default bound on a column's largest difference, relative to its scale.
RTOL = 1e-9


def save(folder: Path) -> None:
    """Replay every bundled run; write ``RUN.npz`` (its pinned columns) and
    ``summaries.json`` (its pinned summary fields) into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    summaries = {}
    with tempfile.TemporaryDirectory() as tmp:
        for task in G.TASKS:
            for cond in G.CONDITIONS:
                summary, data = G.replay(task, cond, Path(tmp))
                key = f"{task}_{cond}"
                summaries[key] = {k: summary.get(k) for k in G.SUMMARY}
                cols = {n: np.asarray(data.ticks[n], dtype=np.float64)
                        for n in G.COLUMNS if n in data.ticks}  # fmt: skip
                np.savez(folder / f"{key}.npz", **cols)
                print(f"{key}: {data.n_ticks} ticks")
    (folder / "summaries.json").write_text(json.dumps(summaries, indent=1, sort_keys=True))


def summary_moves(a, b, where: str = "") -> list[dict]:
    """The pinned summary's values that differ between two runs: each a dict of
    ``field``, ``before``, ``after`` and ``relative`` (|after - before| / |before| for two
    floats; infinite for anything else that differs: a status, a count, a pass)."""
    if isinstance(a, dict) and isinstance(b, dict):
        out = []
        for k in sorted(set(a) | set(b)):
            out += summary_moves(a.get(k), b.get(k), f"{where}.{k}" if where else k)
        return out
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        pairs = enumerate(zip(a, b, strict=True))
        return [m for i, (x, y) in pairs for m in summary_moves(x, y, f"{where}[{i}]")]
    if a == b:
        return []
    floats = isinstance(a, float) and isinstance(b, float)
    rel = abs(b - a) / abs(a) if floats and a != 0.0 else float("inf")
    return [{"field": where, "before": a, "after": b, "relative": rel}]


def compare(before: Path, after: Path, rtol: float = RTOL) -> tuple[bool, dict]:
    """Compare two :func:`save` folders; returns (all within bounds, report)."""
    sa = json.loads((before / "summaries.json").read_text())
    sb = json.loads((after / "summaries.json").read_text())
    ok, report = True, {}
    for key in sorted(sa):
        a, b = np.load(before / f"{key}.npz"), np.load(after / f"{key}.npz")
        moved = summary_moves(sa[key], sb.get(key))
        run = {"summary_identical": not moved, "summary_moves": moved, "columns": {}}
        ok &= all(m["relative"] < rtol for m in moved)
        for name in a.files:
            x, y = a[name], b[name]
            if x.shape != y.shape:
                run["columns"][name] = {"shapes": [list(x.shape), list(y.shape)]}
                ok = False
                continue
            both = np.isnan(x) & np.isnan(y)
            d = np.where(both, 0.0, np.abs(x - y))
            scale = float(np.nanmax(np.abs(x))) if np.isfinite(x).any() else 0.0
            worst = float(np.nanmax(d)) if d.size else 0.0
            if np.isnan(d).any():  # NaN on one side only
                worst = float("inf")
            rel = worst / scale if scale > 0 else (0.0 if worst == 0 else float("inf"))
            run["columns"][name] = {"max_abs": worst, "scale": scale, "relative": rel,
                                    "identical": bool(worst == 0.0)}  # fmt: skip
            ok &= rel < rtol
        report[key] = run
    return ok, report


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    sp = sub.add_parser("save", help="replay the bundled runs, keep their columns")
    sp.add_argument("folder", type=Path)
    cp = sub.add_parser("compare", help="compare two saved folders")
    cp.add_argument("before", type=Path)
    cp.add_argument("after", type=Path)
    cp.add_argument("--rtol", type=float, default=RTOL)
    cp.add_argument("--json", action="store_true", help="print the report as JSON")
    args = ap.parse_args(argv)
    if args.cmd == "save":
        save(args.folder)
        return 0
    ok, report = compare(args.before, args.after, args.rtol)
    if args.json:
        print(json.dumps(report, indent=1))
    else:
        for key, run in report.items():
            print(f"{key}: summary {'identical' if run['summary_identical'] else 'moved'}")
            for m in run["summary_moves"]:
                print(f"  summary {m['field']}: {m['before']!r} -> {m['after']!r} "
                      f"(relative {m['relative']:.3e})")  # fmt: skip
            for name, c in run["columns"].items():
                if "shapes" in c:
                    print(f"  {name:20s} shapes differ {c['shapes']}")
                else:
                    print(f"  {name:20s} max |diff| {c['max_abs']:.3e}  scale "
                          f"{c['scale']:.3e}  relative {c['relative']:.3e}")  # fmt: skip
    print("within round-off" if ok else f"NOT within round-off (rtol {args.rtol:g})")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
