"""``make bench``: every benchmark, peers measured in the same run; figures as JSON too.

Writes build/bench.json with all figures (timings are never asserted in tests).
"""

from __future__ import annotations

import importlib
import json
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

BENCHES = [
    "bench_surface",
    "bench_learn",
    "bench_dmp",
    "bench_executor",
    "bench_sim",
    "bench_limits",
    "bench_run",
    "bench_task",
    "bench_study",
    "bench_logs",
    "bench_viewers",
    "bench_report",
    "bench_devices",
    "bench_tlx",
    "bench_learned",
    "bench_memory",
]


def main() -> int:
    figures = {"python": platform.python_version(), "machine": platform.machine()}
    for name in BENCHES:
        if not (HERE / f"{name}.py").exists():
            continue
        print()
        t0 = time.perf_counter()
        mod = importlib.import_module(name)
        figures[name] = mod.main()
        print(f"  ({name}: {time.perf_counter() - t0:.1f} s)")
    out = HERE.parent / "build" / "bench.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(figures, indent=1, default=float) + "\n")
    print(f"\nfigures written to {out.relative_to(HERE.parent)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
