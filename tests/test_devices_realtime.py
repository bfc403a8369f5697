"""Pacer (simulated clock), Watchdog (dropouts, dead-man) and RecordingSource
(live UDP -> recorded trace -> replay, bit for bit)."""

from __future__ import annotations

import math
import struct
import threading
import time

import pytest

from csa_cli.devices.base import BUTTON_DEADMAN, InputSample, InputSource
from csa_cli.devices.realtime import Pacer, RecordingSource, Watchdog
from csa_cli.devices.signals import SineSource
from csa_cli.devices.trace import TraceSource, TraceWriter, read_trace
from csa_cli.devices.udp import UdpSender, UdpSource

DT = 1e-3


class SimClock:
    """Simulated time: each clock() call costs ``cost`` s; sleep() oversleeps by ``over``."""

    def __init__(self, cost=1e-6, over=5e-5):
        self.t, self.cost, self.over = 10.0, cost, over
        self.sleeps: list[float] = []

    def clock(self):
        self.t += self.cost
        return self.t

    def sleep(self, d):
        self.sleeps.append(d)
        self.t += d + self.over


def test_pacer_keeps_the_schedule_with_sleep_then_spin():
    sim = SimClock()
    p = Pacer(1000.0, clock=sim.clock, sleep=sim.sleep, spin=4e-4)
    times = []
    for _ in range(100):
        lat = p.wait()
        times.append(sim.t)
        assert 0.0 <= lat < 1e-5
        sim.t += 2e-4  # the tick's work
    assert p.ticks == 100 and p.overruns == 0
    assert p.t == pytest.approx(99 * DT, abs=1e-12)
    assert times[-1] - times[0] == pytest.approx(99 * DT, abs=2e-5)
    # hybrid: each sleep stops `spin` before the due time, the rest is spun
    assert all(d == pytest.approx(DT - 2e-4 - 4e-4, abs=1e-5) for d in sim.sleeps[1:])


def test_an_overrun_is_counted_and_re_anchors_without_a_catch_up_burst():
    sim = SimClock()
    p = Pacer(1000.0, clock=sim.clock, sleep=sim.sleep)
    stamps = []
    for k in range(30):
        p.wait()
        stamps.append(sim.t)
        if k == 10:
            sim.t += 3.5 * DT  # a stall of 3.5 periods
    s = p.summary()
    assert s["ticks"] == 30 and s["overruns"] == 1 and s["skipped"] == 2
    assert s["lateness_max_s"] == pytest.approx(2.5 * DT, abs=1e-5)
    gaps = [b - a for a, b in zip(stamps, stamps[1:], strict=False)]
    assert min(gaps) > 0.99 * DT  # never two ticks back to back to catch up
    assert gaps[10] == pytest.approx(3.5 * DT, abs=1e-5)
    assert s["lateness_median_s"] < 1e-5 and 0 <= s["lateness_p99_s"] <= s["lateness_max_s"]


def test_pacer_rejects_bad_rates():
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError):
            Pacer(bad)


class Scripted(InputSource):
    """Constant input ``u`` received every tick, except during ``gaps`` [(t0, t1)], where
    nothing arrives and the held sample ages; buttons from ``buttons(t)``."""

    def __init__(self, u, gaps=(), buttons=lambda t: 0):
        self.u, self.gaps, self.buttons = u, gaps, buttons
        self.t_recv = None

    def read(self, t):
        if not any(a <= t < b for a, b in self.gaps):
            self.t_recv = t
        return InputSample(
            t=self.t_recv, axes=self.u, buttons=self.buttons(t), seq=0, age=t - self.t_recv
        )

    def close(self):
        self.closed = True

    def info(self):
        return {"kind": "scripted", "name": "s", "profile": None, "counters": {"n": 1}}


def critically_damped(u_seq, omega):
    """y'' + 2 w y' + w^2 y = w^2 u, semi-implicit Euler at DT."""
    y = v = 0.0
    out = []
    for u in u_seq:
        v += DT * (omega**2 * (u - y) - 2 * omega * v)
        y += DT * v
        out.append(y)
    return out


def test_watchdog_zeros_stale_input_and_the_filtered_correction_decays_then_resumes():
    gaps = [(0.5, 0.52), (1.0, 1.15), (1.5, 1.9)]  # 20 ms, 150 ms, 400 ms dropouts
    src = Scripted((0.8, -0.4, 0.0), gaps)
    wd = Watchdog(src, timeout=0.1)
    ticks = [k * DT for k in range(2500)]
    out = [wd.read(t) for t in ticks]
    ev = [(e["event"], round(e["t"], 6)) for e in wd.events]
    # the 20 ms dropout never goes stale; the others do, once each, 100 ms after the last
    # receipt (at 0.999 s and 1.499 s)
    assert ev == [
        ("fresh", 0.0),
        ("stale", 1.1),
        ("fresh", 1.15),
        ("stale", 1.6),
        ("fresh", 1.9),
    ]
    for k, s in enumerate(out):
        stale = 1100 <= k < 1150 or 1600 <= k < 1900
        assert s.stale == stale
        assert s.axes == ((0.0, 0.0, 0.0) if stale else (0.8, -0.4, 0.0))
    assert wd.stale_ticks == 50 + 300
    omega = 2 * math.pi * 3
    y = critically_damped([s.axes[0] for s in out], omega)
    k = {t: i for i, t in enumerate(round(t, 6) for t in ticks)}
    assert max(abs(b - a) for a, b in zip(y, y[1:], strict=False)) < 0.8 * omega * DT
    assert abs(y[k[0.52]] - 0.8) < 1e-3  # held through the short dropout
    decay = y[k[1.6] : k[1.9]]
    assert all(b <= a for a, b in zip(decay, decay[1:], strict=False))  # monotone decay
    assert 0.0 <= decay[-1] < 0.05 * 0.8
    assert abs(y[-1] - 0.8) < 0.01  # resumed
    info = wd.info()
    assert info["counters"]["stale_ticks"] == 350 and info["counters"]["n"] == 1
    assert info["events"][1]["age"] == pytest.approx(0.101)


def test_deadman_zeros_axes_unless_held_and_reports_paused():
    held = lambda t: BUTTON_DEADMAN if 0.1 <= t < 0.2 else 0  # noqa: E731
    wd = Watchdog(Scripted((0.5, 0.5, 0.5), buttons=held), deadman=True)
    a = wd.read(0.05)
    assert a.axes == (0.0, 0.0, 0.0) and wd.paused and a.buttons == 0
    b = wd.read(0.15)
    assert b.axes == (0.5, 0.5, 0.5) and not wd.paused and b.buttons == BUTTON_DEADMAN
    c = wd.read(0.25)
    assert c.axes == (0.0, 0.0, 0.0) and wd.paused
    assert wd.paused_ticks == 2
    wd.close()
    assert wd.source.closed


def test_watchdog_without_deadman_passes_fresh_samples_unchanged():
    src = Scripted((0.1, 0.2, 0.3), buttons=lambda t: 1)
    wd = Watchdog(src)
    assert wd.read(0.0) is not None and wd.read(0.001) == src.read(0.001)
    assert not wd.paused


def test_recording_then_replay_of_a_deterministic_source_is_identical(tmp_path):
    path = tmp_path / "sine.csv"
    ticks = [k * DT for k in range(500)]
    with RecordingSource(SineSource(2.0, 0.9), TraceWriter(path, comments={"src": "sine"})) as rec:
        live = [rec.read(t) for t in ticks]
        assert rec.info()["recording"]["rows"] == 500
    replay = TraceSource(path)
    for t, s in zip(ticks, live, strict=True):
        r = replay.read(t)
        assert r.axes == s.axes and r.buttons == s.buttons


def bits(v):
    return struct.unpack("<3q", struct.pack("<3d", *v))


def test_live_udp_recorded_then_replayed_is_bit_identical_including_dropouts(tmp_path):
    """A sender thread streams a sine (with a pause); the run loop reads through a
    watchdog and records; replaying the trace at the same tick times gives the same
    axes and buttons, bit for bit."""
    src = UdpSource("udp://127.0.0.1:0", timeout=0.05)
    url = f"udp://127.0.0.1:{src.port}"
    stop = threading.Event()
    sine = SineSource(3.0, 0.7)

    def send():
        with UdpSender(url) as snd:
            t0 = time.perf_counter()
            while not stop.is_set():
                t = time.perf_counter() - t0
                if not 0.15 < t < 0.3:  # a 150 ms pause: the watchdog goes stale
                    snd.send(sine.value(t), buttons=int(t * 10) % 4)
                time.sleep(0.0005)

    th = threading.Thread(target=send, daemon=True)
    th.start()
    path = tmp_path / "live.csv"
    wd = Watchdog(src, timeout=0.05)
    rec = RecordingSource(wd, TraceWriter(path))
    pacer = Pacer(1000.0, spin=0.0)
    got, ticks = [], []
    try:
        for _ in range(500):
            pacer.wait()
            ticks.append(pacer.t)
            got.append(rec.read(pacer.t))
    finally:
        stop.set()
        th.join(5)
        rec.close()
    assert sum(s.stale for s in got) > 0 and sum(not s.stale for s in got) > 0
    assert any(s.buttons for s in got) and any(s.axes[0] != 0.0 for s in got)
    tr = read_trace(path, strict=True)
    assert tr.t.tolist() == ticks
    replay = TraceSource(tr)
    for t, s in zip(ticks, got, strict=True):
        r = replay.read(t)
        assert bits(r.axes) == bits(s.axes) and r.buttons == s.buttons
