"""Learn time of each bundled task (``csa learn`` without file I/O); the paper's one-time
learning took 9 to 133 s. Target: the layup task (the largest) <= 50 ms."""

from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import row  # noqa: E402

from csa_cli.core import dmp as D  # noqa: E402
from csa_cli.files.task_file import load_task  # noqa: E402
from csa_cli.learn import learn_segments  # noqa: E402


def main() -> dict:
    out = {}
    print("csa learn: learn time per bundled task (median of 7, design cache cleared)")
    for name in ("rivets", "polishing", "layup"):
        task = load_task(ROOT / "tasks" / f"{name}.yaml")
        learn_segments(task)  # warm-up (imports, first-call costs)
        times = []
        for _ in range(7):
            D._DESIGNS.clear()  # no help from an earlier run
            t0 = time.perf_counter()
            learn_segments(task)
            times.append(time.perf_counter() - t0)
        ms = sorted(times)[3] * 1e3
        out[name] = ms
        samples = sum(round(s.duration * task.control_rate) + 1 for s in task.segments)
        target = "target <= 50 ms" if name == "layup" else ""
        print(row(f"{name} ({len(task.segments)} segments, {samples:,} samples)", f"{ms:.1f} ms",
                  target, ms <= 50 if name == "layup" else None))  # fmt: skip
    return out


if __name__ == "__main__":
    main()
