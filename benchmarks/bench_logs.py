"""Logging and report benchmark.

Figures:
- logging cost per tick: a 20 s synthetic run at 1 kHz (every tick field, 9 links)
  through ``RunLogger.tick`` + ``close``, records prepared beforehand (the run has them);
  us per tick with the writers in the process (MCAP only, RRD only, both; ROS 2,
  ``log.ros2.mcap``, alone at its rate ros2.RATE_HZ and at every tick), and with the
  writers in a child process as ``csa run`` has them (values through
  ``RunLogger.ticker``, the link poses at their 50 Hz, ``schema.POSE_RATE_HZ``;
  ``tick(t, record)`` beside it, the poses every tick): the loop's share (target <= 10
  us, 10 % of a 100 us tick) at a run's pace, one tick every 100 us with the loop
  spinning in between and only the ticker's calls timed, and how long ``close`` then
  waits for the child; beside it the same with the ticks back to back, where the child
  is handed 20 s of ticks in well under a second, falls behind and its frames wait in
  the loop's process (no run does that: its loop is busy with physics between ticks);
  bench_run.py measures the overhead on a real run's wall time;
- export: ``write_logs`` of a two-minute 1 kHz run (120 000 ticks) to both files, three
  times, median and slowest, s (target <= 2 s); and ``read_mcap`` of it back, s;
- report: ``make_report`` over 81 runs (3 tasks x 3 conditions x 9 participants) of
  20 s each at 1 kHz (real-sized: the paper's trials took 6 to 120 s), with and without
  the per-run figures, s (target <= 10 s for the full report, figures included). Each
  report runs in a fresh process, as ``csa report`` does (its imports of matplotlib and
  scipy count), three times, interleaved; the median wall time is the figure, with the
  CPU time of all its processes (workers included) and the load average before it, since
  other work on the machine stretches the wall time.

Run as ``python benchmarks/bench_logs.py``; ``main()`` prints and returns the figures.
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

from csa_cli.logs.logger import RunLogger, write_logs  # noqa: E402
from csa_cli.logs.mcap_read import read_mcap  # noqa: E402
from csa_cli.logs.ros2 import RATE_HZ as ROS2_RATE_HZ  # noqa: E402
from csa_cli.logs.ros2 import Ros2LogWriter  # noqa: E402
from csa_cli.logs.schema import POSE_RATE_HZ  # noqa: E402
from csa_cli.logs.synthetic import Window, synthetic_run, tick_records  # noqa: E402

TICK_US = 100.0


def _row(name: str, value: str, target: str = "", ok: bool | None = None) -> str:
    mark = "" if ok is None else ("  ok" if ok else "  MISSED")
    return f"  {name:<44s} {value:>14s}   {target}{mark}"


def _plain(v):
    """A record value as csa run passes it: Python numbers, tuples and lists."""
    return v.tolist() if hasattr(v, "tolist") else v


def logging_cost(
    tmp: pathlib.Path,
    formats,
    seconds: float = 20.0,
    background=False,
    ros2_rate=None,
    ticker=False,
    pace_us=None,
):
    """us per tick in the caller's loop, and s the close waits (the child catching up).
    ``ticker``: the values positionally through ``RunLogger.ticker``, as csa run has them;
    else ``tick(t, record)``. ``pace_us``: one tick every this many microseconds, the
    loop spinning in between (as a run's loop is busy with its physics), and only the
    ticker's calls timed; without it the ticks come back to back, far faster than the
    child encodes them."""
    run = synthetic_run(seconds, windows=[Window(2.0, 5.0, (0.3, 0, 0), (0.05, 0, 0))])
    records = list(tick_records(run))
    if background:  # csa run hands the child plain floats and tuples, not numpy values
        records = [(t, {k: _plain(v) for k, v in rec.items()}) for t, rec in records]
    tag = f"log-{'-'.join(formats)}-{'bg' if background else 'inline'}-{ros2_rate}-{ticker}"
    logger = RunLogger(tmp / tag, run.config, run.scene, formats, background=background)
    for w in logger.writers:
        if ros2_rate is not None and isinstance(w, Ros2LogWriter):
            w.rate = ros2_rate
    if ticker:
        names = tuple(records[0][1])
        tick = logger.ticker(names)
        records = [(t, tuple(rec.values())) for t, rec in records]
        if "links" in names:  # the link poses at their own rate, as csa run gives them
            i_links = names.index("links")
            last, paced = None, []
            for t, values in records:
                k = math.floor(t * POSE_RATE_HZ + 1e-9)
                if k == last:
                    values = values[:i_links] + (None,) + values[i_links + 1 :]
                last = k
                paced.append((t, values))
            records = paced
        if pace_us is not None:
            clock, spent, step = time.perf_counter, 0.0, pace_us * 1e-6
            t_next = clock()
            for t, values in records:
                while clock() < t_next:  # the rest of a run's tick
                    pass
                c0 = clock()
                tick(t, *values)
                c1 = clock()
                spent += c1 - c0
                t_next = c0 + step
            t1 = clock()
            logger.close(run.summary)
            return spent / len(records) * 1e6, clock() - t1
        t0 = time.perf_counter()
        for t, values in records:
            tick(t, *values)
    else:
        tick = logger.tick
        t0 = time.perf_counter()
        for t, rec in records:
            tick(t, rec)
    t1 = time.perf_counter()
    logger.close(run.summary)
    t2 = time.perf_counter()
    if not background:  # in-process writers: all of it is the loop's
        return (t2 - t0) / len(records) * 1e6, 0.0
    return (t1 - t0) / len(records) * 1e6, t2 - t1


_REPORT = """
import json, resource, sys, time
t0 = time.perf_counter()
from csa_cli.report.build import ReportOptions, make_report
out, figs, dirs = sys.argv[1], sys.argv[2] == "1", sys.argv[3:]
make_report(dirs, out, options=ReportOptions(paired_tests="t", run_figures=figs))
wall = time.perf_counter() - t0
cpu = sum(getattr(resource.getrusage(w), f) for w in (resource.RUSAGE_SELF,
          resource.RUSAGE_CHILDREN) for f in ("ru_utime", "ru_stime"))
print(json.dumps({"wall": wall, "cpu": cpu}))
"""


def report_once(dirs, out: pathlib.Path, figs: bool) -> dict:
    """One ``make_report`` in a fresh process: wall and CPU seconds, load before it."""
    load = os.getloadavg()[0]
    proc = subprocess.run(
        [sys.executable, "-c", _REPORT, str(out), "1" if figs else "0", *map(str, dirs)],
        capture_output=True,
        text=True,
        check=True,
        cwd=pathlib.Path(__file__).resolve().parents[1],
    )
    return json.loads(proc.stdout.splitlines()[-1]) | {"load": load}


def main() -> dict:
    out: dict = {}
    with tempfile.TemporaryDirectory() as d:
        tmp = pathlib.Path(d)
        logging_cost(tmp, ("mcap", "rrd"), 2.0)  # warm up imports and caches
        for formats in (("mcap",), ("rrd",), ("mcap", "rrd"), ("ros2",)):
            out[f"tick_us_{'+'.join(formats)}"] = logging_cost(tmp, formats)[0]
        out["tick_us_ros2_every_tick"] = logging_cost(tmp, ("ros2",), ros2_rate=1000.0)[0]
        # at a run's pace (a tick every TICK_US, the child keeping up): the target
        bg, wait = logging_cost(tmp, ("mcap", "rrd"), background=True, ticker=True, pace_us=TICK_US)
        out["tick_us_background"] = bg
        out["background_close_wait_s"] = wait
        out["tick_fraction"] = bg / TICK_US
        # back to back (20 s of ticks in a fraction of a second: the child falls behind
        # and the frames wait in the run's process)
        bg_fast, wait_fast = logging_cost(tmp, ("mcap", "rrd"), background=True, ticker=True)
        out["tick_us_background_back_to_back"] = bg_fast
        out["background_back_to_back_close_wait_s"] = wait_fast
        out["tick_us_background_tick"] = logging_cost(tmp, ("mcap", "rrd"), background=True)[0]

        run = synthetic_run(120.0, windows=[Window(10.0, 40.0, (0.3, 0, 0), (0.05, 0, 0))])
        exports = []  # three times: the machine's speed varies from one second to the next
        for k in range(3):
            t0 = time.perf_counter()
            write_logs(
                tmp / f"two-min-{k}", run.config, run.scene, run.ticks, run.events, run.summary
            )
            exports.append(time.perf_counter() - t0)
        out["export_2min_s"] = statistics.median(exports)
        out["export_2min_s_max"] = max(exports)
        out["mcap_MB"] = (tmp / "two-min-0" / "log.mcap").stat().st_size / 1e6
        out["rrd_MB"] = (tmp / "two-min-0" / "log.rrd").stat().st_size / 1e6
        t0 = time.perf_counter()
        read_mcap(tmp / "two-min-0" / "log.mcap")
        out["read_2min_s"] = time.perf_counter() - t0

        dirs = []
        t0 = time.perf_counter()
        for task in ("fasteners", "polishing", "layup"):
            for cond in ("manual", "divisible", "corrective"):
                for p in range(9):
                    w = [Window(2.0 + p * 0.3, 6.0 + p * 0.5, (0.2, 0.1, 0), (0.03, 0, 0))]
                    r = synthetic_run(
                        20.0, windows=w, condition=cond, task=task, participant=f"P{p:02d}", seed=p
                    )
                    dd = tmp / "study" / f"{task}-{cond}-P{p:02d}"
                    write_logs(
                        dd, r.config, r.scene, r.ticks, r.events, r.summary, formats=("mcap",)
                    )
                    dirs.append(dd)
        out["setup_81_runs_s"] = time.perf_counter() - t0
        runs: dict[bool, list[dict]] = {False: [], True: []}
        for k in range(3):
            for figs in (False, True):
                runs[figs].append(report_once(dirs, tmp / f"report-{figs}-{k}", figs))
        for figs, rs in runs.items():
            key = f"report_81_s{'_with_run_figures' if figs else ''}"
            out[key] = statistics.median(r["wall"] for r in rs)
            out[key + "_cpu"] = statistics.median(r["cpu"] for r in rs)
            out[key + "_load"] = statistics.median(r["load"] for r in rs)

    print("logs and report (synthetic runs, 1 kHz)")
    for k in ("mcap", "rrd", "mcap+rrd"):
        v = out[f"tick_us_{k}"]
        print(_row(f"logging per tick, writers in process, {k}", f"{v:.2f} us"))
    v = out["tick_us_background"]
    print(_row("logging per tick, ticker, child, run's pace",
               f"{v:.2f} us", "<= 10 us", v <= 10))  # fmt: skip
    print(_row("  (ticks back to back, child behind)",
               f"{out['tick_us_background_back_to_back']:.2f} us"))  # fmt: skip
    print(_row("  (tick(t, record), back to back)",
               f"{out['tick_us_background_tick']:.2f} us"))  # fmt: skip
    print(
        _row(
            "  as a fraction of a 100 us tick",
            f"{100 * out['tick_fraction']:.1f} %",
            "<= 10 %",
            out["tick_fraction"] <= 0.10,
        )
    )
    print(
        _row(
            "  close waits for the child, paced / not",
            f"{out['background_close_wait_s']:.2f} / "
            f"{out['background_back_to_back_close_wait_s']:.2f} s",
        )
    )
    print(_row(f"logging per tick, ros2 at {ROS2_RATE_HZ:g} Hz", f"{out['tick_us_ros2']:.2f} us"))
    print(_row("  ros2 at every tick (1 kHz)", f"{out['tick_us_ros2_every_tick']:.2f} us"))
    print(
        _row(
            "export 2-min run (mcap + rrd), median of 3",
            f"{out['export_2min_s']:.2f} s",
            "<= 2 s",
            out["export_2min_s"] <= 2.0,
        )
    )
    print(_row("  slowest of the 3", f"{out['export_2min_s_max']:.2f} s", "<= 2 s",
               out["export_2min_s_max"] <= 2.0))  # fmt: skip
    print(_row("  file sizes mcap / rrd", f"{out['mcap_MB']:.1f} / {out['rrd_MB']:.1f} MB"))
    print(_row("read_mcap of the 2-min run", f"{out['read_2min_s']:.2f} s"))
    for figs in (False, True):
        key = f"report_81_s{'_with_run_figures' if figs else ''}"
        print(
            _row(
                f"report, 81 runs x 20 s, {'with' if figs else 'no'} run figures",
                f"{out[key]:.2f} s",
                "<= 10 s" if figs else "",
                out[key] <= 10 if figs else None,
            )
        )
        print(
            _row(
                "  CPU, all processes / load average before",
                f"{out[key + '_cpu']:.1f} s / {out[key + '_load']:.1f}",
            )
        )
    return out


if __name__ == "__main__":
    main()
