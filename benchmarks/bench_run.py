"""Recorded-run benchmark: real-time factor of a layup run and where the time goes.

First the machine in the run issue's own terms: the Panda stepping in free space (the
issue: "about 40 us" on the machine its targets were set on), so figures from
different machines can be compared.

A layup run (93 s of task time at 1 kHz) replayed from a recorded trace, with logs
(MCAP + RRD) and without, interleaved seven times (best of each: other load on the
machine only ever slows a run down); target >= 10x real time on one core. The split
per tick: input (trace + recording), executor, command (IK and limits), physics
(pybullet step), read + scoring, logging (in the run's process: the writers encode in
a child process, see csa_cli/logs/worker.py). Logging overhead: the
wall time with logs over the wall time without (target <= 10 %).

The loop itself is one thread; with logs the writer child runs beside it on another
core. Its CPU time (``RUSAGE_CHILDREN``, imports included) is reported per tick, and
more runs are pinned to a single core (``sched_setaffinity``), five of each
interleaved, the best of each shown: without logs (the loop alone on one core), with
logs as ``csa run`` writes them there (``--log-writer auto``: inline, in the run's own
process, since it may use one CPU only), and with a writer process sharing that core
(``--log-writer process``, the child inherits the affinity), for comparison. The whole
``run_task`` call there (set-up, loop, the logs finished) is printed beside the loop's
real-time factor. Last, the ceiling of the executor's share: the same run on one core,
no logs, with the executor's ticks replayed from a list of its recorded commands (the
physics follow the same path bit for bit, so the scores are the same): what the loop
would reach if the executor cost nothing. (``csa run`` ticks the compiled executor,
``csa_cli.accel.executor``; its cost, call and Command included, is the difference.)

Then the baseline conditions (docs/conditions.md): the layup's whole divisible and
manual runs with the simulated expert, logs as ``csa run`` writes them (MCAP + RRD, a
writer process), best of BASELINE_REPEATS: real-time factor and wall time. No target:
the figures show what an automated study's baseline runs cost.
"""

from __future__ import annotations

import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import row  # noqa: E402

from csa_cli.learn import learn_task  # noqa: E402
from csa_cli.run import RunOptions, run_task  # noqa: E402

#: interleaved runs of each condition; the machine only ever adds time (its speed moves by
#: 10-25 % between minutes here), so the best of more runs is the steadier figure
REPEATS = 7
#: interleaved runs of each condition pinned to one core
ONE_CORE_REPEATS = 5
#: runs of each baseline condition (the expert's whole layup run, with logs)
BASELINE_REPEATS = 2
#: the conditions pinned to one core: label -> (formats, log_writer, row text)
ONE_CORE = {
    "none": ((), "auto", "no logs"),
    "logs": (("mcap", "rrd"), "auto", "logs inline"),
    "logs_process": (("mcap", "rrd"), "process", "logs by process"),
}


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _free_space_step_us() -> float:
    """This machine's speed in the run issue's own terms ("a Panda in free space steps in
    about 40 us"): the cell's Panda (pad tool, arm held by its velocity motors, no
    contact) stepping, best of five blocks of 1000 steps, microseconds."""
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


#: runs of the ceiling (the executor's commands replayed), pinned to one core: the best
CEILING_REPEATS = 3


class _Replayed:
    """An executor that replays another's recorded commands: the run loop's tick with
    the executor's cost taken out (a list look-up). The physics follow the same path,
    bit for bit, so the commands fit the states they meet (the scores are checked)."""

    def __init__(self, executor, commands):
        self.plans, self.plan = executor.plans, executor.plan
        self._commands, self._i, self.done = commands, 0, False
        # the run ticks a trace's executor ahead of the cell while no force gates it
        # (run._ahead): the recorded commands need none
        self.onload_done = True

    def tick(self, u=None, force_measured=None, hold=False):
        cmd = self._commands[self._i]
        self._i += 1
        self.done = cmd.done
        return cmd

    def reset(self):  # the run peeks at the first command, then resets
        self._i, self.done = 1, False


def _ceiling(model_path, trace: str, out: Path, quality) -> float:
    """Real-time factor of the recorded run, no logs, on one core, with the executor's
    ticks replayed from a list: the loop with the executor's cost taken out."""
    from csa_cli import run as R
    from csa_cli.files.model_file import load_model

    model = load_model(model_path)
    opts = RunOptions(trace=trace, formats=())
    loop = R.CorrectiveRun(model, out / "ceiling_rec", opts)
    commands = []
    tick = loop.executor.tick

    def recording(*a):
        cmd = tick(*a)
        commands.append(cmd)
        return cmd

    loop.executor.tick = recording
    loop.execute()
    # commands[0] is the run's peek at the start pose (a tick, then reset: _Replayed.reset
    # goes on from commands[1]), the loop's ticks follow
    best = 0.0
    for rep in range(CEILING_REPEATS):
        loop = R.CorrectiveRun(model, out / f"ceiling{rep}", opts)
        loop.executor = _Replayed(loop.executor, commands)
        s = loop.execute()
        assert s["quality"] == quality
        best = max(best, s["real_time_factor"])
    return best


def main() -> dict:
    out: dict = {}
    print("csa run: a recorded layup run (93 s of task time at 1 kHz)")
    step = _free_space_step_us()
    out["free_space_step_us"] = step
    print(row("this machine: Panda free-space physics step", f"{step:.0f} us",
              "(the issue's reference machine: about 40 us)"))  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        model = tmp / "layup.model"
        learn_task(ROOT / "tasks/layup.yaml", model)
        first = run_task(model, tmp / "expert", RunOptions(operator="expert", formats=()))
        trace = str(tmp / "expert" / "input.csv")
        # with and without logs, interleaved REPEATS times: the best of each condition
        walls: dict[str, list[float]] = {"logs": [], "none": []}
        child_us: list[float] = []
        for rep in range(REPEATS):
            for label, formats in (("none", ()), ("logs", ("mcap", "rrd"))):
                c0 = _child_cpu()
                s = run_task(model, tmp / f"{label}{rep}", RunOptions(trace=trace, formats=formats))
                assert s["quality"] == first["quality"]
                walls[label].append(s["wall_time_s"])
                if formats:
                    child_us.append((_child_cpu() - c0) / s["ticks"] * 1e6)
                if rep == 0 or s["wall_time_s"] <= min(walls[label]):
                    out[label] = {"real_time_factor": s["real_time_factor"],
                                  "wall_s": s["wall_time_s"],
                                  "split_us": s["timing_us_per_tick"]}  # fmt: skip
        # pinned to one core: without logs, with logs as csa run writes them there (auto:
        # inline) and with a writer process (the child inherits the affinity),
        # interleaved ONE_CORE_REPEATS times: the best of each
        one_core: dict[str, list[float]] = {k: [] for k in ONE_CORE}
        one_core_calls: dict[str, list[float]] = {k: [] for k in ONE_CORE}
        if hasattr(os, "sched_setaffinity"):
            cores = os.sched_getaffinity(0)
            os.sched_setaffinity(0, {min(cores)})
            try:
                for rep in range(ONE_CORE_REPEATS):
                    for label, (formats, where, _text) in ONE_CORE.items():
                        w0 = time.perf_counter()
                        s = run_task(
                            model,
                            tmp / f"one_{label}{rep}",
                            RunOptions(trace=trace, formats=formats, log_writer=where),
                        )
                        assert s["quality"] == first["quality"]
                        one_core[label].append(s["real_time_factor"])
                        one_core_calls[label].append(time.perf_counter() - w0)
                ceiling = _ceiling(model, trace, tmp, first["quality"])
            finally:
                os.sched_setaffinity(0, cores)
        for label, text in (("logs", "with logs (mcap+rrd)"), ("none", "no logs")):
            rtf = out[label]["real_time_factor"]
            print(row(f"real-time factor, {text}", f"{rtf:.1f}x", "target >= 10x", rtf >= 10))
            split = out[label]["split_us"]
            total = sum(split.values())
            parts = ", ".join(f"{k} {v:.0f}" for k, v in split.items())
            print(f"      us per tick: {parts} (sum {total:.0f})")
            task_s = out[label]["wall_s"] * rtf
            spread = [task_s / w for w in sorted(walls[label], reverse=True)]
            out[label]["real_time_factors"] = spread
            print(
                f"      all {len(spread)} runs: "
                + ", ".join(f"{x:.1f}x" for x in spread)
                + " (the spread is the machine's, not the run's: same inputs, same ticks)"
            )
        over = min(walls["logs"]) / min(walls["none"]) - 1.0
        out["logging_overhead"] = over
        print(row("logging adds to the run time", f"{over * 100:+.1f} %", "target <= 10 %",
                  over <= 0.10))  # fmt: skip
        split = out["logs"]["split_us"]
        share = split["logging"] / (sum(split.values()) - split["logging"])
        out["logging_share_of_loop"] = share
        print(f"      the loop's own logging (its split, with logs): {split['logging']:.1f} us a "
              f"tick, {share * 100:+.1f} % of the rest of the loop")  # fmt: skip
        pairs = [b / a - 1.0 for a, b in zip(walls["none"], walls["logs"], strict=True)]
        out["logging_overhead_pairs"] = pairs
        print("      each interleaved pair: " + ", ".join(f"{x * 100:+.1f} %" for x in pairs))
        # the pairs ran a minute apart at most, so the machine's drift (10-25 % between
        # minutes here) cancels within a pair more than between the two bests
        med = statistics.median(pairs)
        out["logging_overhead_pair_median"] = med
        print(f"      median of the pairs: {med * 100:+.1f} % (the same runs, paired)")
        out["logger_cpu_us_per_tick"] = min(child_us)
        print(row("log writer process, CPU per tick", f"{min(child_us):.0f} us",
                  "(another core; imports included)"))  # fmt: skip
        if one_core["none"]:
            out["one_core_real_time_factor"] = max(one_core["none"])
            out["logs_one_core_real_time_factor"] = max(one_core["logs"])
            out["logs_process_one_core_real_time_factor"] = max(one_core["logs_process"])
            for label, (_f, _w, text) in ONE_CORE.items():
                rtf = max(one_core[label])
                target = "(for comparison)" if label == "logs_process" else "target >= 10x"
                ok = None if label == "logs_process" else rtf >= 10
                print(row(f"real-time factor, {text}, one core", f"{rtf:.1f}x", target,
                          ok))  # fmt: skip
                runs = ", ".join(f"{x:.1f}x" for x in sorted(one_core[label]))
                print(f"      all {len(one_core[label])} runs: {runs}")
            out["ceiling_one_core_real_time_factor"] = ceiling
            print(row("  the same, executor ticks replayed (cost ~0)", f"{ceiling:.1f}x",
                      "(what the compiled executor still costs)"))  # fmt: skip
            # the whole call (set-up, loop, the logs finished): what a user waits for
            calls = {k: min(v) for k, v in one_core_calls.items()}
            out["one_core_run_task_s"] = calls
            print(
                f"      the whole run_task call on one core (set-up, loop, logs finished), "
                f"best: {calls['logs']:.2f} s with logs inline, {calls['logs_process']:.2f} s "
                f"with a writer process, {calls['none']:.2f} s without"
            )
        out["baselines"] = _baselines(model, tmp)
    return out


def _baselines(model: Path, tmp: Path) -> dict:
    """The expert's whole layup run in the divisible and manual conditions, with logs:
    best of BASELINE_REPEATS (real-time factor, wall s)."""
    out: dict = {}
    for cond in ("divisible", "manual"):
        best = None
        for rep in range(BASELINE_REPEATS):
            s = run_task(model, tmp / f"{cond}{rep}", RunOptions(condition=cond, operator="expert"))
            assert s["status"] == "completed", s["status"]
            if best is None or s["wall_time_s"] < best["wall_time_s"]:
                best = s
        out[cond] = {"real_time_factor": best["real_time_factor"], "wall_s": best["wall_time_s"],
                     "task_s": best["total_time_s"]}  # fmt: skip
        print(row(f"{cond} (expert, with logs), layup", f"{best['real_time_factor']:.1f}x",
                  f"({best['total_time_s']:.1f} s of task in {best['wall_time_s']:.1f} s; "
                  f"best of {BASELINE_REPEATS})"))  # fmt: skip
    return out


if __name__ == "__main__":
    main()
