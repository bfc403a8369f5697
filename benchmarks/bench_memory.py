"""Memory and start-up with large inputs (issue 26's goals), each in a process of its own.

- ``csa learn`` on the largest bundled task (by samples: duration x control rate), its
  peak resident memory (the child's own ``ru_maxrss``): goal <= 300 MB;
- ``csa run --trace`` of a 10-million-row trace with ``--until 0.5``: wall time and peak
  memory of the whole command (imports, the cell, the run), beside the same command with
  a 10-row trace. The trace's own share is their difference: goal a start within 2 s
  and 200 MB (the whole command here includes numba's cached code and pybullet).

Run as ``python benchmarks/bench_memory.py``; ``main()`` prints and returns the figures.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import row  # noqa: E402

LEARN_GOAL_MB = 300.0
TRACE_ROWS = 10_000_000
START_GOAL_S, START_GOAL_MB = 2.0, 200.0

#: A child that runs a command's function and prints its own peak RSS (kB on Linux).
_CHILD = """
import resource, sys, time
t0 = time.perf_counter()
from csa_cli.cli import main
rc = main(sys.argv[1:])
print("WALL", time.perf_counter() - t0)
print("MAXRSS", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
sys.exit(rc)
"""


def _child(args: list[str]) -> tuple[float, float]:
    """(wall s, peak RSS MB) of ``csa ARGS`` in a fresh interpreter."""
    res = subprocess.run([sys.executable, "-c", _CHILD, *args], capture_output=True,
                         text=True, check=True)  # fmt: skip
    vals = dict(ln.split() for ln in res.stdout.splitlines() if ln.startswith(("WALL", "MAX")))
    return float(vals["WALL"]), float(vals["MAXRSS"]) / 1024.0


def _largest_task() -> Path:
    from csa_cli.files.task_file import load_task

    def samples(p):
        t = load_task(p)
        return sum(s.duration for s in t.segments) * t.control_rate

    return max(sorted((ROOT / "tasks").glob("*.yaml")), key=samples)


def _write_trace(path: Path, rows: int) -> None:
    with open(path, "w") as f:
        f.write("# format: csa.trace/1\n# task: rivets\nt,ax,ay,az,buttons\n")
        block = 100_000
        for start in range(0, rows, block):
            f.write("".join(f"{i / 1000:.3f},0.01,0,0,0\n"
                            for i in range(start, min(start + block, rows))))  # fmt: skip


def main() -> dict:
    out = {}
    task = _largest_task()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        print(f"csa learn {task.name} (the largest bundled task): peak memory")
        wall, mb = _child(["learn", "--allow-outside", str(task), "-o", str(tmp / "t.model")])
        out["learn_peak_mb"], out["learn_wall_s"] = mb, wall
        print(row("peak resident memory", f"{mb:.0f} MB", f"goal <= {LEARN_GOAL_MB:.0f} MB",
                  mb <= LEARN_GOAL_MB))  # fmt: skip
        print(row("wall time (imports included)", f"{wall:.2f} s"))

        print(f"csa run --trace, --until 0.5: {TRACE_ROWS:,} rows against 10")
        model = tmp / "r.model"
        subprocess.run([sys.executable, "-m", "csa_cli", "learn", "--allow-outside",
                        str(ROOT / "tasks" / "rivets.yaml"), "-o", str(model)],
                       check=True, capture_output=True)  # fmt: skip
        t0 = time.perf_counter()
        _write_trace(tmp / "big.csv", TRACE_ROWS)
        print(row("writing the trace (not counted)", f"{time.perf_counter() - t0:.1f} s"))
        _write_trace(tmp / "small.csv", 10)
        run = ["run", str(model), "--until", "0.5", "--no-logs"]
        small = _child([*run, "--trace", str(tmp / "small.csv"), "-o", str(tmp / "a")])
        big = _child([*run, "--trace", str(tmp / "big.csv"), "-o", str(tmp / "b")])
        share_s, share_mb = big[0] - small[0], big[1] - small[1]
        out.update(trace_small_s=small[0], trace_small_mb=small[1], trace_big_s=big[0],
                   trace_big_mb=big[1], trace_share_s=share_s, trace_share_mb=share_mb)  # fmt: skip
        print(row("10 rows: the whole command", f"{small[0]:.2f} s, {small[1]:.0f} MB"))
        print(row("10 M rows: the whole command", f"{big[0]:.2f} s, {big[1]:.0f} MB",
                  f"goal <= {START_GOAL_S:g} s, {START_GOAL_MB:.0f} MB",
                  big[0] <= START_GOAL_S and big[1] <= START_GOAL_MB))  # fmt: skip
        print(row("the 10 M rows' own share", f"{share_s:+.2f} s, {share_mb:+.0f} MB"))
    return out


if __name__ == "__main__":
    main()
