"""Recorded-run benchmark: real-time factor of whole runs and where the time goes.

First the machine in its own terms: the Panda stepping in free space, so that figures
from different machines can be compared.

Then the layup task (93 s of task time at 1 kHz), replayed from recorded traces of the
simulated expert, every run through ``run_task`` as ``csa run`` makes it:

- the corrective run with logs (MCAP + RRD, a writer process on the other core) and
  without, interleaved REPEATS times, best of each; the split per tick (input,
  condition, command and IK, physics, read and scoring, logging) and what the logs add;
- pinned to one core, interleaved ONE_CORE_REPEATS times, best of each: the corrective
  run without logs, with its logs inline (``--log-writer auto`` on one CPU; goal >= 8x
  real time), with a writer process sharing the core; the divisible and the manual run
  with their logs inline (they go through the same loop: goal >= 8x for divisible);
- the ceiling: the corrective run on one core, no logs, its executor's commands
  replayed from a list (the physics follow the same path bit for bit): what the loop
  would reach if the executor cost nothing;
- before and after: the same one-core runs (corrective and divisible, logs inline) of
  the code at BEFORE_REV (the run before the loop was made one, with its C-API cell),
  from a git worktree of that revision under build/, interleaved with today's; skipped
  where git or the revision is not at hand;
- a live run: ``--device sine`` (a local test signal), paced to the wall clock at 1 kHz
  for LIVE_SECONDS, with its logs in a writer process: the ticks' lateness (goal p99
  <= 1 ms) and overruns.

``--only PART,...`` makes a shorter run of some parts (:data:`PARTS`), e.g. ``--only
divisible,corrective`` for the one-core runs of those conditions with their logs inline.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import row  # noqa: E402

from csa_cli import conditions  # noqa: E402
from csa_cli.conditions.corrective import Corrective  # noqa: E402
from csa_cli.learn import learn_task  # noqa: E402
from csa_cli.run import RunOptions, run_task  # noqa: E402

#: interleaved runs of each kind; the machine only ever adds time, so the best of more
#: runs is the steadier figure
REPEATS = 5
ONE_CORE_REPEATS = 3
CEILING_REPEATS = 2
#: the revision "before": the last commit before the one run loop (issue 21)
BEFORE_REV = "6ad858c"
#: s of the live run
LIVE_SECONDS = 10.0
#: the goal of the one-core runs with logs inline, x real time
GOAL_ONE_CORE = 8.0
#: the parts ``--only`` can pick: the two-core runs, the one-core runs of each condition
#: (logs inline; corrective also without logs and with a writer process), the ceiling,
#: the code before, the live run
PARTS = ("two-core", "corrective", "divisible", "manual", "ceiling", "before", "live")

BEFORE_SCRIPT = """
import json, sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from csa_cli.learn import learn_task
from csa_cli.run import RunOptions, run_task
model = Path(sys.argv[2])
if not model.exists():  # the model of the task file at that revision, learned by its code
    learn_task(Path(sys.argv[1]) / "tasks" / (model.stem.removesuffix("_before") + ".yaml"), model)
s = run_task(model, sys.argv[3], RunOptions(condition=sys.argv[4], trace=sys.argv[5],
             formats=("mcap", "rrd"), log_writer="inline", until=float(sys.argv[6]) or None))
print(json.dumps({"rtf": s["real_time_factor"], "quality": s["quality"]}))
"""


def _free_space_step_us() -> float:
    """The cell's Panda (pad tool, arm held by its velocity motors, no contact)
    stepping, best of five blocks of 1000 steps, microseconds."""
    from csa_cli.sim import Cell

    with Cell.create("pad") as cell:
        for _ in range(200):
            cell.physics_step()
        best = float("inf")
        for _ in range(5):
            t0 = time.perf_counter()
            for _ in range(1000):
                cell.physics_step()
            best = min(best, (time.perf_counter() - t0) / 1000)
    return best * 1e6


class _Recording(Corrective):
    """The corrective condition, keeping every command it gives."""

    name = "bench-recording"
    commands: list = []

    def step(self, t, sample, hold):
        cmd = super().step(t, sample, hold)
        _Recording.commands.append(cmd)
        return cmd


class _Replayed(Corrective):
    """The corrective condition with its executor's cost taken out: the commands of a
    recorded run, replayed from a list (the physics follow the same path)."""

    name = "bench-replayed"

    def __init__(self, run):
        super().__init__(run)
        self._i = 0

    def step(self, t, sample, hold):
        cmd = _Recording.commands[self._i]
        self._i += 1
        return cmd

    def done(self, t):
        return "completed" if self._i >= len(_Recording.commands) else None


def _same(a, b) -> bool:
    """Equal, floats (at any depth) to 1e-9 of themselves."""
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


def _pinned(fn):
    """``fn()`` with this process (and its children) on one core."""
    cores = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {min(cores)})
    try:
        return fn()
    finally:
        os.sched_setaffinity(0, cores)


def _before_tree() -> Path | None:
    """A worktree of BEFORE_REV under build/ (made once), or None."""
    tree = ROOT / "build" / f"bench-before-{BEFORE_REV}"
    if (tree / "csa_cli").is_dir():
        return tree
    try:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(tree),
                        BEFORE_REV], check=True, capture_output=True)  # fmt: skip
    except (OSError, subprocess.CalledProcessError):
        return None
    return tree


def _before(tree: Path, model: Path, out: Path, condition: str, trace: str, until=0.0) -> dict:
    """A run of the code at BEFORE_REV, on its own model of the same task."""
    model = model.with_name(model.stem + "_before.model")
    proc = subprocess.run(
        [sys.executable, "-c", BEFORE_SCRIPT, str(tree), str(model), str(out), condition,
         trace, str(until)], capture_output=True, text=True, check=True,
    )  # fmt: skip
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _show_split(split: dict) -> str:
    parts = ", ".join(f"{k} {v:.0f}" for k, v in split.items())
    return f"      us per tick: {parts} (sum {sum(split.values()):.0f})"


def main(only=PARTS) -> dict:
    """Run the parts of the benchmark named in ``only`` (all by default); the figures."""
    out: dict = {}
    print("csa run: the layup task (93 s of task time at 1 kHz), from recorded traces")
    step = _free_space_step_us()
    out["free_space_step_us"] = step
    print(row("this machine: Panda free-space physics step", f"{step:.0f} us"))
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        model = tmp / "layup.model"
        learn_task(ROOT / "tasks/layup.yaml", model)
        traces, quality = {}, {}
        needed = [c for c in ("corrective", "divisible", "manual") if c in only]
        if {"two-core", "ceiling", "live"} & set(only) and "corrective" not in needed:
            needed.append("corrective")
        if "before" in only:
            needed += [c for c in ("corrective", "divisible") if c not in needed]
        for cond in needed:
            s = run_task(model, tmp / f"expert_{cond}",
                         RunOptions(condition=cond, operator="expert", formats=()))  # fmt: skip
            traces[cond] = str(tmp / f"expert_{cond}" / "input.csv")
            quality[cond] = s["quality"]

        def replay(cond, label, rep, **kw):
            s = run_task(model, tmp / f"{label}{rep}",
                         RunOptions(condition=cond, trace=traces[cond], **kw))  # fmt: skip
            assert s["quality"] == quality[cond], (label, s["quality"])
            return s

        if "two-core" in only:
            _two_core(out, replay)
        _one_core(out, only, model, tmp, traces, quality, replay)
        if "live" in only:
            _live(out, model, tmp)
    return out


def _two_core(out: dict, replay) -> None:
    """The corrective run with logs by a writer process and without, interleaved."""
    best: dict = {}
    walls: dict = {"logs": [], "none": []}
    for rep in range(REPEATS):
        for label, formats in (("none", ()), ("logs", ("mcap", "rrd"))):
            s = replay("corrective", label, rep, formats=formats, log_writer="process"
                       if formats else "auto")  # fmt: skip
            walls[label].append(s["wall_time_s"])
            if label not in best or s["wall_time_s"] < best[label]["wall_time_s"]:
                best[label] = s
    for label, text in (("logs", "corrective, logs by a writer process"),
                        ("none", "corrective, no logs")):  # fmt: skip
        s = best[label]
        out[label] = {"real_time_factor": s["real_time_factor"],
                      "split_us": s["timing_us_per_tick"]}  # fmt: skip
        print(row(f"real-time factor, {text}", f"{s['real_time_factor']:.1f}x"))
        print(_show_split(s["timing_us_per_tick"]))
    pairs = [b / a - 1.0 for a, b in zip(walls["none"], walls["logs"], strict=True)]
    over = min(walls["logs"]) / min(walls["none"]) - 1.0
    out["logging_overhead"], out["logging_overhead_pair_median"] = (
        over,
        statistics.median(pairs),
    )
    print(row("logging adds to the run time", f"{over * 100:+.1f} %",
              f"(median of the pairs {statistics.median(pairs) * 100:+.1f} %)"))  # fmt: skip


def _one_core(out: dict, only, model, tmp, traces, quality, replay) -> None:
    """Every condition of ``only`` through the one loop on one core, the ceiling, and
    the code before."""
    tree = _before_tree() if "before" in only else None
    one: dict = {}
    logs = ("mcap", "rrd")
    runs = {
        "corrective, no logs": ("corrective", {"formats": ()}),
        "corrective, logs inline": ("corrective", {"formats": logs}),
        "corrective, logs by a process": (
            "corrective",
            {"formats": logs, "log_writer": "process"},
        ),
        "divisible, logs inline": ("divisible", {"formats": logs}),
        "manual, logs inline": ("manual", {"formats": logs}),
    }
    runs = {label: r for label, r in runs.items() if r[0] in only}
    if not runs and "ceiling" not in only and tree is None:
        return

    def one_core():
        if tree is not None:  # (its first run compiles its kernels: not timed)
            _before(tree, model, tmp / "before_warm", "corrective", traces["corrective"], 1.0)
        for rep in range(ONE_CORE_REPEATS):
            for label, (cond, kw) in runs.items():
                s = replay(cond, "one_" + "".join(c for c in label if c.isalnum()), rep, **kw)
                one.setdefault(label, []).append(s)
            if tree is not None:
                for cond in ("corrective", "divisible"):
                    b = _before(tree, model, tmp / f"before_{cond}{rep}", cond, traces[cond])
                    # (the same run, but not bit for bit: the rate limiter of decision 0022
                    # moved the trajectory, so its scores are said, not asserted)
                    moved = sorted(k for k, v in b["quality"].items()
                                   if not _same(quality[cond][k], v))  # fmt: skip
                    if moved and rep == 0:
                        print(f"  (before, {cond}: scores that differ from today's: "
                              f"{', '.join(moved)})")  # fmt: skip
                    one.setdefault(f"before: {cond}, logs inline", []).append(b)
        if "ceiling" not in only:
            return
        _Recording.commands.clear()
        for cls in (_Recording, _Replayed):
            conditions.register(cls)
        try:
            run_task(
                model,
                tmp / "rec",
                RunOptions(condition=_Recording.name, trace=traces["corrective"], formats=()),
            )
            ceil = [run_task(model, tmp / f"ceil{r}", RunOptions(
                condition=_Replayed.name, trace=traces["corrective"], formats=()))
                for r in range(CEILING_REPEATS)]  # fmt: skip
        finally:
            for cls in (_Recording, _Replayed):
                conditions.unregister(cls.name)
        one["ceiling: corrective, executor replayed, no logs"] = ceil

    _pinned(one_core)
    out["one_core"] = {}
    for label, ss in one.items():
        rtf = max(s.get("real_time_factor", s.get("rtf")) for s in ss)
        out["one_core"][label] = rtf
        goal = ("corrective, logs inline", "divisible, logs inline")
        ok = rtf >= GOAL_ONE_CORE if label in goal else None
        target = f"goal >= {GOAL_ONE_CORE:g}x" if label in goal else ""
        print(row(f"one core: {label}", f"{rtf:.1f}x", target, ok))
        if "timing_us_per_tick" in ss[0]:
            bestrun = max(ss, key=lambda s: s["real_time_factor"])
            print(_show_split(bestrun["timing_us_per_tick"]))
    if tree is None and "before" in only:
        print(f"      (before: no git worktree of {BEFORE_REV} could be made here)")
    for cond in ("corrective", "divisible"):
        b = out["one_core"].get(f"before: {cond}, logs inline")
        a = out["one_core"].get(f"{cond}, logs inline")
        if a and b:
            out[f"{cond}_after_over_before"] = a / b
            print(row(f"  {cond}: after / before", f"{a / b:.2f}"))


def _live(out: dict, model, tmp) -> None:
    """A live run paced to the wall clock: the ticks' lateness."""
    s = run_task(model, tmp / "live", RunOptions(device="sine", until=LIVE_SECONDS))
    rt = s["realtime"]
    out["live"] = {"p99_ms": rt["lateness_p99_s"] * 1e3, "overruns": rt["overruns"]}
    print(row("live run (sine device, 1 kHz), tick lateness p99",
              f"{rt['lateness_p99_s'] * 1e3:.2f} ms", "goal <= 1 ms",
              rt["lateness_p99_s"] <= 1e-3))  # fmt: skip
    print(f"      overruns {rt['overruns']} of {rt['ticks']} ticks, max lateness "
          f"{rt['lateness_max_s'] * 1e3:.2f} ms")  # fmt: skip


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default=",".join(PARTS),
                    help=f"comma-separated parts to run, of {', '.join(PARTS)}")  # fmt: skip
    picked = tuple(x.strip() for x in ap.parse_args().only.split(",") if x.strip())
    bad = sorted(set(picked) - set(PARTS))
    if bad:
        ap.error(f"--only: unknown part(s) {', '.join(bad)}; expected some of {', '.join(PARTS)}")
    main(picked)
