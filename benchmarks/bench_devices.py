"""Operator-input benchmark: a 1 kHz run loop fed by a 1 kHz UDP stream on loopback.

A separate process runs ``UdpSender`` paced by ``Pacer`` at 1 kHz, stamping each
datagram with its ``time.perf_counter()`` (CLOCK_MONOTONIC on Linux: one clock for all
processes of the host). This process runs the receiving loop: ``Pacer`` at 1 kHz for
``SECONDS`` s, one ``UdpSource.read`` per tick, behind a ``Watchdog``.

Figures:
- tick lateness of the receiving loop (median, p99, max; target p99 <= 1 ms) and its
  overruns (ticks more than one period late);
- input-to-command latency: from the sender's timestamp to the tick that first sees the
  datagram (median, p99, max; target p99 <= 2 ms);
- datagrams lost / late / duplicate / malformed as counted by the source, ticks stale;
- per-call cost of ``UdpSource.read`` with one datagram waiting, ``TraceSource.read``
  and ``TraceWriter.write`` (median and p99, us).

Run as ``python benchmarks/bench_devices.py``; ``main()`` prints and returns the figures.
"""

from __future__ import annotations

import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import distribution_us, row  # noqa: E402

from csa_cli.devices.realtime import Pacer, Watchdog  # noqa: E402
from csa_cli.devices.signals import SineSource  # noqa: E402
from csa_cli.devices.trace import TraceSource, TraceWriter  # noqa: E402
from csa_cli.devices.udp import UdpSender, UdpSource  # noqa: E402

RATE = 1000.0
SECONDS = 3.0

SENDER = """
import sys, time
sys.path.insert(0, sys.argv[3])
from csa_cli.devices.realtime import Pacer
from csa_cli.devices.signals import SineSource
from csa_cli.devices.udp import UdpSender
snd = UdpSender(sys.argv[1])
sine = SineSource(1.0, 0.8)
pacer = Pacer(1000.0)
end = float(sys.argv[2])
while pacer.t < end:
    pacer.wait()
    snd.send(sine.value(pacer.t))
print(snd.sent, pacer.summary()["overruns"], pacer.summary()["lateness_p99_s"])
"""


def _percentiles_ms(xs: list[float]) -> dict:
    xs = sorted(xs)
    n = len(xs)
    if not n:
        return {"median_ms": math.nan, "p99_ms": math.nan, "max_ms": math.nan}
    return {
        "median_ms": xs[n // 2] * 1e3,
        "p99_ms": xs[min(n - 1, math.ceil(0.99 * n) - 1)] * 1e3,
        "max_ms": xs[-1] * 1e3,
    }


def loop_with_sender() -> dict:
    src = UdpSource("udp://127.0.0.1:0", timeout=0.1)
    url = f"udp://127.0.0.1:{src.port}"
    proc = subprocess.Popen(
        [sys.executable, "-c", SENDER, url, str(SECONDS + 1.0), str(ROOT)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        if not src.drain(wait=10.0):  # the sender is up
            raise RuntimeError("no datagram from the sender process")
        wd = Watchdog(src, timeout=0.1)
        pacer = Pacer(RATE)
        clock = time.perf_counter
        latency = []
        last_seq = -1
        n_ticks = int(SECONDS * RATE)
        for _ in range(n_ticks):
            pacer.wait()
            s = wd.read(pacer.t)
            if s.seq != last_seq and not s.stale:
                latency.append(clock() - s.t)
                last_seq = s.seq
        out_sender = proc.communicate(timeout=30)[0].split()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        src.close()
    c = src.counters
    return {
        "loop": pacer.summary(),
        "latency": _percentiles_ms(latency),
        "samples_seen": len(latency),
        "counters": dict(c),
        "stale_ticks": wd.stale_ticks,
        "sender_sent": int(out_sender[0]),
        "sender_overruns": int(out_sender[1]),
        "sender_p99_lateness_ms": float(out_sender[2]) * 1e3,
    }


def per_call_costs() -> dict:
    clock = time.perf_counter
    res = {}
    with UdpSource("udp://127.0.0.1:0") as src, UdpSender(f"udp://127.0.0.1:{src.port}") as snd:
        times = []
        for k in range(3000):
            snd.send((0.1, 0.2, 0.3), seq=k)
            t0 = clock()
            src.read(0.0)
            times.append(clock() - t0)
        res["udp_read_us"] = distribution_us(times)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "t.csv"
        sine = SineSource(1.0, 0.8)
        times = []
        with TraceWriter(path) as w:
            for k in range(20000):
                a = sine.value(k * 1e-3)
                t0 = clock()
                w.write(k * 1e-3, a, 0)
                times.append(clock() - t0)
        res["trace_write_us"] = distribution_us(times)
        tr = TraceSource(path)
        times = []
        for k in range(20000):
            t0 = clock()
            tr.read(k * 1e-3)
            times.append(clock() - t0)
        res["trace_read_us"] = distribution_us(times)
    return res


def main() -> dict:
    """Run the benchmark, print a table, return the figures."""
    res = loop_with_sender()
    res["per_call"] = per_call_costs()
    lp, lat, c = res["loop"], res["latency"], res["counters"]
    print(f"Devices benchmark: {SECONDS:g} s run loop at {RATE:g} Hz, UDP sender process at 1 kHz")
    print(
        row(
            "tick lateness median / p99",
            f"{lp['lateness_median_s'] * 1e3:.3f} / {lp['lateness_p99_s'] * 1e3:.3f} ms",
            "p99 <= 1 ms",
            lp["lateness_p99_s"] <= 1e-3,
        )
    )
    print(row("tick lateness max", f"{lp['lateness_max_s'] * 1e3:.3f} ms"))
    print(row("overruns (ticks > 1 period late)", f"{lp['overruns']} of {lp['ticks']}"))
    print(
        row(
            "input-to-command latency median / p99",
            f"{lat['median_ms']:.3f} / {lat['p99_ms']:.3f} ms",
            "p99 <= 2 ms",
            lat["p99_ms"] <= 2.0,
        )
    )
    print(row("input-to-command latency max", f"{lat['max_ms']:.3f} ms"))
    print(
        row(
            "datagrams lost / late / dup / malformed",
            f"{c['lost']} / {c['late']} / {c['duplicate']} / {c['malformed']}",
        )
    )
    print(
        row("received in the loop / sender sent (+1 s)", f"{c['datagrams']} / {res['sender_sent']}")
    )
    print(row("ticks stale (watchdog 100 ms)", f"{res['stale_ticks']}"))
    print(
        row(
            "sender overruns / p99 lateness",
            f"{res['sender_overruns']} / {res['sender_p99_lateness_ms']:.3f} ms",
        )
    )
    for name, d in res["per_call"].items():
        print(
            row(
                f"{name[:-3]} per call median / p99", f"{d['median_us']:.2f} / {d['p99_us']:.2f} us"
            )
        )
    return res


if __name__ == "__main__":
    main()
