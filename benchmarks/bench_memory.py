"""Memory and start-up with large inputs (issue 26's goals), each in a process of its own.

- ``csa learn`` on the largest bundled task (by samples: duration x control rate), its
  peak resident memory (the child's own ``VmHWM``, below): goal <= 300 MB;
- ``csa run --trace`` of a 10-million-row trace with ``--until 0.5 --no-logs``: wall
  time and peak memory of the whole command (imports, the cell, the run), beside the
  same command with a 10-row trace. The trace's own share is their difference. Goal: a
  start within 2 s and 200 MB. The start is the time to the run's first tick: the whole
  command's time less the run's own wall time (``wall_time_s`` of its summary, from the
  first tick on); the command's whole time is printed beside it. A run this short is
  interpreted (``--jit auto``, decision 0036); beside it the same command compiled
  (``--jit on``), after one such run that is not counted (numba's cache is made there
  if the sources changed since the last run).

What is measured: the peak resident set (``VmHWM`` of ``/proc/self/status``, the high
water mark of the process's own memory since its exec) of the one process that runs
``csa``. Not ``ru_maxrss``: Linux carries it over an exec from the memory the process
had before it, a copy of its parent's at the fork, so under ``make bench`` every child
reported the benchmark process's own 1.1 GB. With ``--no-logs`` there is no log-writer
process, and no other child. Its resident memory at the end is split as the kernel counts it
(``/proc/self/status``): *anonymous* (the process's own allocations: Python objects,
arrays, the compiled code numba loads) and *file-backed* (pages of the shared
libraries, mapped from their files: shared with every other process that maps them and
dropped first under memory pressure; libllvmlite, which numba needs to load its cached
code, is most of a compiled run's). Beside them the modules the (interpreted) run
imports, imported alone in a fresh interpreter: what the process costs before it reads
a byte of input. And the floor of the stack a compiled run stands on, with no csa code:
numpy and the parts of scipy a run imports, one small numba function loaded from its
cache (numba's and LLVM's start, as the compiled tick has it) and a pybullet DIRECT
connection (the physics server a cell opens). The compiled run's peak is to be read
against it (decision 0034).

Then the 10-row run with its logs (``log.mcap``, ``log.rrd``, written by the default
log-writer process): the run's process and the writer's process measured apart (the
writer's peak is ``ru_maxrss`` of RUSAGE_CHILDREN in the run's process, once it has
waited for the writer; it carries over what the run's process had when it started the
writer, early in the run, so it is an upper bound). The two peaks are not a sum: the
file-backed pages they share are counted in both.

Run as ``python benchmarks/bench_memory.py``; ``main()`` prints and returns the figures.
"""

from __future__ import annotations

import json
import os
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

#: What every child (:func:`_python`) starts with: ``memory_kb()``, the process's peak
#: resident set and its resident memory now by kind, kB, from ``/proc/self/status``.
_MEMORY = """
def memory_kb():
    status = dict(ln.split(":", 1) for ln in open("/proc/self/status") if ":" in ln)
    kb = lambda key: int(status[key].split()[0])
    return {"peak_kb": kb("VmHWM"), "anon_kb": kb("RssAnon"), "file_kb": kb("RssFile")}
"""

#: A child that runs a command's function and prints, as one JSON line, its wall time,
#: its peak RSS and its children's (kB on Linux), its resident memory at the end by
#: kind, and the modules it imported (top-level packages, and csa's own; not those
#: made at run time or under another name, such as Cython's runtime modules).
_CHILD = """
import json, resource, sys, time
t0 = time.perf_counter()
from csa_cli.cli import main
rc = main(sys.argv[1:])
wall = time.perf_counter() - t0
mods = sorted({m for m in sys.modules if m.startswith("csa_cli.")}
              | {m.split(".")[0] for m in sys.modules} - set(sys.stdlib_module_names))
mods = [m for m in mods
        if getattr(getattr(sys.modules.get(m), "__spec__", None), "name", "") == m]
print("RESULT", json.dumps({
    "wall_s": wall, "rc": rc, **memory_kb(),
    "children_peak_kb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss,
    "modules": mods}))
sys.exit(rc)
"""

#: A child that only imports the given modules and prints its time and memory.
_IMPORTS = """
import importlib, json, sys, time
t0 = time.perf_counter()
for m in sys.argv[1:]:
    importlib.import_module(m)
wall = time.perf_counter() - t0
print("RESULT", json.dumps({"wall_s": wall, **memory_kb()}))
"""


#: The floor of the stack a run stands on, with nothing of csa: a fresh interpreter that
#: imports numpy and the parts of scipy a run uses, calls one small numba function
#: loaded from its cache (numba's and LLVM's start, as a run's tick has), and opens a
#: pybullet DIRECT connection (the physics server a cell has), then prints its peak RSS.
_FLOOR = """
import json, sys
sys.path.insert(0, sys.argv[1])
import numpy, scipy.interpolate, scipy.spatial
from floor_tick import tick
tick(numpy.ones(7))
import pybullet
pybullet.connect(pybullet.DIRECT)
print("RESULT", json.dumps(memory_kb()))
"""

_FLOOR_TICK = """import numba


@numba.njit(cache=True)
def tick(x):
    return 2.0 * x.sum()
"""


def _floor(tmp: Path) -> dict:
    """The stack's floor (:data:`_FLOOR`), MB: the second of two runs, so that numba
    loads the function from the cache the first one made, beside it in ``tmp`` (not in
    csa's cache, which importing csa put in this process's ``NUMBA_CACHE_DIR``)."""
    (tmp / "floor_tick.py").write_text(_FLOOR_TICK)
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    _python(_FLOOR, [str(tmp)], env)
    return _python(_FLOOR, [str(tmp)], env)


def _python(code: str, args: list[str], env: dict | None = None) -> dict:
    """``code`` (:data:`_MEMORY` before it) in a fresh interpreter: the JSON of its
    ``RESULT`` line, with every ``*_kb`` figure as ``*_mb``."""
    res = subprocess.run([sys.executable, "-c", _MEMORY + code, *args], capture_output=True,
                         text=True, check=True, env=env)  # fmt: skip
    line = [ln for ln in res.stdout.splitlines() if ln.startswith("RESULT ")][-1]
    out = {}
    for k, v in json.loads(line.removeprefix("RESULT ")).items():
        if k.endswith("_kb"):
            k, v = k.removesuffix("_kb") + "_mb", v / 1024.0
        out[k] = v
    return out


def _child(args: list[str]) -> dict:
    """``csa ARGS`` in a fresh interpreter: wall s, peak and end-of-run RSS (MB), the
    log-writer child's peak (MB, 0 without one) and the modules imported."""
    return _python(_CHILD, args)


def _start(child: dict, run_dir: Path) -> tuple[float, dict]:
    """The start of a run (:func:`_child`'s) into ``run_dir``, s: the command's wall time
    less the run's own (``wall_time_s`` of its summary, from the first tick on); and the
    summary."""
    summary = json.loads((run_dir / "summary.json").read_text())
    return child["wall_s"] - summary["wall_time_s"], summary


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


def main(trace_rows: int = TRACE_ROWS) -> dict:
    out = {}
    task = _largest_task()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        print(f"csa learn {task.name} (the largest bundled task): peak memory")
        r = _child(["learn", "--allow-outside", str(task), "-o", str(tmp / "t.model")])
        out["learn_peak_mb"], out["learn_wall_s"] = r["peak_mb"], r["wall_s"]
        print(row("peak resident memory", f"{r['peak_mb']:.0f} MB",
                  f"goal <= {LEARN_GOAL_MB:.0f} MB", r["peak_mb"] <= LEARN_GOAL_MB))  # fmt: skip
        print(row("wall time (imports included)", f"{r['wall_s']:.2f} s"))

        print(f"csa run --trace, --until 0.5 --no-logs: {trace_rows:,} rows against 10 "
              "(the csa process alone: no log writer, no other child)")  # fmt: skip
        model = tmp / "r.model"
        subprocess.run([sys.executable, "-m", "csa_cli", "learn", "--allow-outside",
                        str(ROOT / "tasks" / "rivets.yaml"), "-o", str(model)],
                       check=True, capture_output=True)  # fmt: skip
        t0 = time.perf_counter()
        _write_trace(tmp / "big.csv", trace_rows)
        print(row("writing the trace (not counted)", f"{time.perf_counter() - t0:.1f} s"))
        _write_trace(tmp / "small.csv", 10)
        run = ["run", str(model), "--until", "0.5"]
        # once, not counted: numba compiles (or loads) the tick's code into its cache here
        # if no run has since the sources changed, and every compiled run then loads it
        _child([*run, "--no-logs", "--jit", "on", "--trace", str(tmp / "small.csv"), "-o",
                str(tmp / "w")])  # fmt: skip
        small = _child([*run, "--no-logs", "--trace", str(tmp / "small.csv"), "-o",
                        str(tmp / "a")])  # fmt: skip
        big = _child([*run, "--no-logs", "--trace", str(tmp / "big.csv"), "-o", str(tmp / "b")])
        on = _child([*run, "--no-logs", "--jit", "on", "--trace", str(tmp / "big.csv"), "-o",
                     str(tmp / "bc")])  # fmt: skip
        imports = _python(_IMPORTS, small["modules"])
        share_s, share_mb = big["wall_s"] - small["wall_s"], big["peak_mb"] - small["peak_mb"]
        (start_s, summary), (on_start_s, _) = _start(big, tmp / "b"), _start(on, tmp / "bc")
        out.update(
            trace_small_s=small["wall_s"], trace_small_mb=small["peak_mb"],
            trace_big_s=big["wall_s"], trace_big_mb=big["peak_mb"], trace_big_start_s=start_s,
            trace_big_tick=summary["tick"], trace_share_s=share_s, trace_share_mb=share_mb,
            run_anon_mb=big["anon_mb"], run_file_mb=big["file_mb"],
            imports_s=imports["wall_s"], imports_mb=imports["peak_mb"],
            compiled_start_s=on_start_s, compiled_mb=on["peak_mb"],
        )  # fmt: skip
        print(row("10 rows: the whole command", f"{small['wall_s']:.2f} s, "
                  f"{small['peak_mb']:.0f} MB"))  # fmt: skip
        print(row(f"{trace_rows / 1e6:g} M rows: the whole command",
                  f"{big['wall_s']:.2f} s, {big['peak_mb']:.0f} MB"))  # fmt: skip
        print(row(f"  its start (to the first tick), peak; {summary['tick']}",
                  f"{start_s:.2f} s, {big['peak_mb']:.0f} MB",
                  f"goal <= {START_GOAL_S:g} s, {START_GOAL_MB:.0f} MB",
                  start_s <= START_GOAL_S and big["peak_mb"] <= START_GOAL_MB))  # fmt: skip
        print(row("  the same compiled (--jit on): start, peak",
                  f"{on_start_s:.2f} s, {on['peak_mb']:.0f} MB"))  # fmt: skip
        print(row("  at its end: anonymous, file-backed",
                  f"{big['anon_mb']:.0f} + {big['file_mb']:.0f} MB"))  # fmt: skip
        print(row(f"  the {len(small['modules'])} modules a run imports, alone",
                  f"{imports['wall_s']:.2f} s, {imports['peak_mb']:.0f} MB"))  # fmt: skip
        print(row(f"the {trace_rows / 1e6:g} M rows' own share",
                  f"{share_s:+.2f} s, {share_mb:+.0f} MB"))  # fmt: skip
        floor = _floor(tmp)
        out.update(floor_mb=floor["peak_mb"])
        print(row("a compiled run's floor, no csa (decision 0034)",
                  f"{floor['peak_mb']:.0f} MB"))  # fmt: skip
        print(row("  at its end: anonymous, file-backed",
                  f"{floor['anon_mb']:.0f} + {floor['file_mb']:.0f} MB"))  # fmt: skip

        print("the 10-row run with its logs (mcap, rrd; the default log-writer process)")
        logged = _child([*run, "--trace", str(tmp / "small.csv"), "-o", str(tmp / "c")])
        out.update(logged_run_s=logged["wall_s"], logged_run_mb=logged["peak_mb"],
                   logged_writer_mb=logged["children_peak_mb"])  # fmt: skip
        print(row("the run's process", f"{logged['wall_s']:.2f} s, {logged['peak_mb']:.0f} MB"))
        print(row("the log writer's process (its own peak)",
                  f"{logged['children_peak_mb']:.0f} MB"))  # fmt: skip
    return out


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else TRACE_ROWS)
