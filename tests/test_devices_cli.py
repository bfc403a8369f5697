"""csa device check / send / list through click's CliRunner and a real subprocess."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import threading
import time

import click
import pytest
from click.testing import CliRunner
from conftest import ROOT

from csa_cli.devices.base import InputSample
from csa_cli.devices.cli import bar, device, render
from csa_cli.devices.trace import MAGIC_LINE
from csa_cli.devices.udp import UdpSender, UdpSource
from csa_cli.errors import CsaError

DEVICE_MAIN = "from csa_cli.devices.cli import device; device()"


@click.group()
def cli():
    """A local group, as csa's own adds ``device``."""


cli.add_command(device)


def trace_file(tmp_path, name="in.csv"):
    path = tmp_path / name
    path.write_text(
        f"{MAGIC_LINE}\nt,ax,ay,az,buttons\n0,0.5,-0.25,0,0\n0.05,-0.25,0.75,1,2\n0.1,0,0,0,0\n"
    )
    return path


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_bars_are_centred_and_proportional():
    assert bar(0.0) == "[" + " " * 20 + "|" + " " * 20 + "]"
    assert bar(1.0) == "[" + " " * 20 + "|" + "#" * 20 + "]"
    assert bar(-0.5) == "[" + " " * 10 + "#" * 10 + "|" + " " * 20 + "]"
    assert bar(7.0) == bar(1.0)
    lines = render(InputSample(0.0, (0.25, 0.0, -1.0), buttons=3, seq=4, stale=True))
    assert lines[0].startswith("ax  +0.250 [") and "clutch dead-man STALE" in lines[3]


def test_check_a_trace_reports_what_it_saw(tmp_path):
    path = trace_file(tmp_path)
    args = ["device", "check", f"trace:{path}", "--seconds", "0.2", "--rate", "100", "--json"]
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == 0, res.output
    s = json.loads(res.output)
    assert s["min"] == [-0.25, -0.25, 0.0] and s["max"] == [0.5, 0.75, 1.0]
    assert s["last"] == [0.0, 0.0, 0.0] and s["reads"] >= 10 and s["stale_reads"] == 0
    assert s["source"]["kind"] == "trace" and s["pacing"]["ticks"] == s["reads"]


def test_check_draws_bars_without_a_terminal(tmp_path):
    res = CliRunner().invoke(cli, ["device", "check", "sine", "--seconds", "0.05"])
    assert res.exit_code == 0, res.output
    assert res.output.count("ax  ") == 1 and "reads in" in res.output
    assert "\x1b[" not in res.output  # no cursor control when not a terminal


def test_check_a_live_udp_stream_from_a_sender_thread():
    port = free_port()
    stop = threading.Event()

    def run():
        with UdpSender(f"udp://127.0.0.1:{port}") as snd:
            while not stop.is_set():
                snd.send((0.3, -0.6, 0.0), buttons=2)
                time.sleep(0.001)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    try:
        args = ["device", "check", f"udp://127.0.0.1:{port}", "--seconds", "0.3", "--json"]
        res = CliRunner().invoke(cli, args)
    finally:
        stop.set()
        th.join(5)
    assert res.exit_code == 0, res.output
    s = json.loads(res.output)
    assert s["source"]["counters"]["accepted"] > 0 and s["source"]["counters"]["malformed"] == 0
    assert s["max"][:2] == [0.3, -0.6] and s["min"][:2] == [0.3, -0.6]


def test_send_streams_a_trace_to_a_receiver(tmp_path):
    path = trace_file(tmp_path)
    with UdpSource("udp://127.0.0.1:0") as src:
        url = f"udp://127.0.0.1:{src.port}"
        res = CliRunner().invoke(
            cli, ["device", "send", url, "--from", f"trace:{path}", "--rate", "500", "--json"]
        )
        assert res.exit_code == 0, res.output
        s = json.loads(res.output)
        assert s["sent"] > 10 and s["send_errors"] == 0
        while src.drain(wait=0.2):
            pass
        assert src.counters["accepted"] == s["sent"] and src.counters["lost"] == 0
        assert src.read(0.0).axes == (0.0, 0.0, 0.0)  # the trace's last row


@pytest.mark.parametrize(
    "args, line",
    [
        (["check", "bogus"], "error: bogus: unknown device; expected one of: udp://HOST:PORT"),
        (["check", "sine", "--seconds", "-1"], "error: --seconds: expected a number in (0,"),
        (["check", "sine", "--profile", "devices/udp.yaml"], "error: --profile: sine input"),
        (["send", "udp://127.0.0.1:0", "--from", "sine"], "error: udp://127.0.0.1:0: a sender"),
        (["send", "udp://127.0.0.1:9", "--from", "keyboard"], "error: --from: cannot send from"),
        (["send", "tcp://h:1", "--from", "sine"], "error: tcp://h:1: expected a URL udp://"),
    ],
)
def test_bad_input_exits_2_with_one_error_line(args, line, monkeypatch):
    monkeypatch.chdir(ROOT)
    res = CliRunner().invoke(device, args)
    assert res.exit_code == 2
    assert res.stderr.startswith(line) and res.stderr.count("\n") == 1
    # through a parent group the CsaError reaches the parent's handler (csa's main)
    res = CliRunner().invoke(cli, ["device", *args])
    assert isinstance(res.exception, CsaError)


def test_check_a_bad_trace_names_file_row_and_column(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text(f"{MAGIC_LINE}\nt,ax,ay,az\n0,0,0,0\n0.1,0,oops,0\n")
    res = CliRunner().invoke(device, ["check", f"trace:{bad}", "--seconds", "0.1"])
    assert res.exit_code == 2
    assert res.stderr == f"error: {bad}: row 4, column ay: expected a number, got 'oops'\n"


def test_list_reports_devices_or_why_not():
    res = CliRunner().invoke(cli, ["device", "list", "--json"])
    assert res.exit_code == 0, res.output
    found = json.loads(res.output)
    assert set(found) == {"gamepad", "spacemouse"}


def test_subprocess_send_sine_to_a_receiver():
    with UdpSource("udp://127.0.0.1:0") as src:
        url = f"udp://127.0.0.1:{src.port}"
        proc = subprocess.run(
            [sys.executable, "-c", DEVICE_MAIN, "send", url, "--from", "sine:2"]
            + ["--rate", "200", "--seconds", "0.3", "--json"],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert proc.returncode == 0, proc.stderr
        s = json.loads(proc.stdout)
        while src.drain(wait=0.2):
            pass
        assert src.counters["accepted"] == s["sent"] > 20
        assert src.counters["malformed"] == src.counters["lost"] == 0
        assert 0.0 < abs(src.read(0.0).axes[0]) <= 0.5  # sine amplitude 0.5


def test_subprocess_bad_device_exits_2_with_one_line():
    proc = subprocess.run(
        [sys.executable, "-c", DEVICE_MAIN, "check", "udp://127.0.0.1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr == (
        "error: udp://127.0.0.1: expected a URL udp://HOST:PORT with a host and a port\n"
    )
