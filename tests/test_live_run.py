"""Live input in csa run: real-time pacing, watchdog, and replay of what was received."""

from __future__ import annotations

import socket
import threading
import time

import numpy as np
import pytest
from conftest import ROOT

from csa_cli.devices.udp import UdpSender
from csa_cli.learn import learn_task
from csa_cli.report.runs import read_run
from csa_cli.run import RunOptions, run_task


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stream(
    url: str,
    stop: threading.Event,
    dropout=(0.5, 0.9),
    seconds: float = 30.0,
    started: threading.Event | None = None,
):
    """Send a slow push at 1 kHz on loopback, silent during ``dropout`` (s), timed from
    ``started`` (the run's loop begins; the run's set-up takes 1-3 s, longer on a busy
    machine, and a dropout timed from the thread's start could fall before the loop)."""
    sender = UdpSender(url)
    t0 = time.perf_counter()
    k = 0
    waiting = started is not None
    try:
        while not stop.is_set():
            if waiting and started.is_set():  # the loop has begun: the schedule starts now
                waiting, t0, k = False, time.perf_counter(), 0
            t = time.perf_counter() - t0
            if t > seconds:
                break
            if waiting or not dropout[0] <= t < dropout[1]:
                sender.send((0.6 * np.sin(2.0 * t), -0.4, 0.2))
            k += 1
            time.sleep(max(0.0, t0 + k * 1e-3 - time.perf_counter()))
    finally:
        sender.close()


@pytest.mark.slow
def test_live_udp_run_is_paced_survives_a_dropout_and_replays_identically(tmp_path, monkeypatch):
    from csa_cli.devices import realtime

    model = tmp_path / "p.model"
    learn_task(ROOT / "tasks/polishing.yaml", model)
    url = f"udp://127.0.0.1:{free_port()}"
    stop, started = threading.Event(), threading.Event()

    class Pacer(realtime.Pacer):  # made just before the loop's first tick
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            started.set()

    monkeypatch.setattr(realtime, "Pacer", Pacer)
    th = threading.Thread(target=stream, args=(url, stop), kwargs={"started": started},
                          daemon=True)  # fmt: skip
    th.start()
    try:
        live = run_task(model, tmp_path / "live", RunOptions(device=url, until=2.2))
    finally:
        stop.set()
        th.join()
    rt = live["realtime"]
    assert rt["ticks"] == live["ticks"] == 2200
    events = [e["event"] for e in rt["watchdog_events"]]
    assert "stale" in events and "fresh" in events, events  # the dropout was seen
    data = read_run(tmp_path / "live")
    lat = data.ticks["lateness"]
    assert np.all(np.isfinite(lat)) and np.all(lat >= 0.0)
    # stale input is zero, and the correction decays through its own dynamics: no jump
    corr = data.ticks["correction"]
    assert np.abs(np.diff(corr, axis=0)).max() < 1e-4  # m per 1 ms tick
    stale = data.ticks["input_stale"]
    assert stale.any() and np.all(data.ticks["input"][stale] == 0.0)
    # replaying what was received reproduces the run, bit for bit (cut where it was: the
    # replay would go on to the task's end with zero input)
    trace = str(tmp_path / "live" / "input.csv")
    replay = run_task(model, tmp_path / "replay", RunOptions(trace=trace, until=2.2))
    r = read_run(tmp_path / "replay")
    assert replay["ticks"] == live["ticks"]
    for name in ("input", "correction", "nominal", "commanded", "q", "dq", "force_measured"):
        assert np.array_equal(data.ticks[name], r.ticks[name]), name
    assert live["input_sha256"] is not None


def test_unknown_device_exits_2(tmp_path, capsys):
    from csa_cli.cli import main

    model = tmp_path / "r.model"
    learn_task(ROOT / "tasks/rivets.yaml", model)
    rc = main(["run", str(model), "--device", "joystick9", "-o", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert rc == 2 and err.startswith("error: ") and len(err.strip().splitlines()) == 1, err


@pytest.mark.parametrize("condition", ["manual", "divisible"])
def test_a_device_with_a_baseline_condition_exits_2(tmp_path, capsys, condition):
    """The baselines replay recorded position traces; a live device is refused with one
    line naming --device, before anything is written."""
    from csa_cli.cli import main

    model = tmp_path / "r.model"
    learn_task(ROOT / "tasks/rivets.yaml", model)
    out = tmp_path / "x"
    rc = main(["run", str(model), "--condition", condition, "--device", "udp://127.0.0.1:9",
               "-o", str(out)])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1, err
    assert err.startswith("error: --device: a live device drives the corrective condition")
    assert "Traceback" not in err and not out.exists()
