"""Who may steer the robot over UDP: sequence jumps are restarts (one forged datagram
never holds the stream), allow-lists, signed datagrams (HMAC-SHA256 under a key from
``csa device keygen``) checked before anything else, and a non-loopback receiver
refused without either. All over loopback."""

from __future__ import annotations

import json
import os
import socket
import stat

import pytest

from csa_cli.cli import main
from csa_cli.devices.udp import (
    SEQ_MAX,
    SEQ_WINDOW,
    SIGNED_SIZE,
    UdpSender,
    UdpSource,
    encode_datagram,
    encode_signed_datagram,
)
from csa_cli.devices.udp_auth import load_key
from csa_cli.errors import CsaError

LOOP = "udp://127.0.0.1:0"


def take(src: UdpSource) -> None:
    """Drain what was sent (loopback delivers at once; wait for the first)."""
    src.drain(wait=1.0)
    src.drain()


@pytest.fixture
def key_file(tmp_path):
    path = tmp_path / "udp.key"
    assert main(["device", "keygen", "-o", str(path)]) == 0
    return path


def test_a_forged_last_sequence_number_does_not_hold_the_real_stream():
    with UdpSource(LOOP, timeout=10.0) as src, UdpSender(f"udp://127.0.0.1:{src.port}") as snd:
        for _ in range(10):
            snd.send((0.1, 0.0, 0.0))
            take(src)
        snd.send_raw(encode_datagram(SEQ_MAX, 0.0, (1.0, 1.0, 1.0)))  # forged
        take(src)
        for i in range(10):
            snd.send((0.2 + i / 100, 0.0, 0.0))
            take(src)
            s = src.read(0.0)
            assert s.axes == (0.2 + i / 100, 0.0, 0.0) and s.seq == 10 + i
        c = src.counters
        assert c["restarts"] == 2 and c["lost"] == 0 and c["accepted"] == 21, c


def test_jumps_within_the_window_are_losses_beyond_it_restarts():
    with UdpSource(LOOP, timeout=10.0) as src, UdpSender(f"udp://127.0.0.1:{src.port}") as snd:
        for seq in (0, 1, 5, 5 + SEQ_WINDOW, 6 + 2 * SEQ_WINDOW + 10, 3):
            snd.send((0.0, 0.0, 0.0), seq=seq)
            take(src)
        c = src.counters
        # 2..4 and 6..4100 lost (within the window); the next jump and the fall back to 3
        # are restarts, counted nothing lost
        assert c["lost"] == 3 + SEQ_WINDOW - 1 and c["restarts"] == 2, c
        assert src.read(0.0).seq == 3


def test_keygen_writes_a_private_key_and_never_replaces_one(key_file, capsys):
    assert stat.S_IMODE(os.stat(key_file).st_mode) == 0o600
    key = load_key(key_file)
    assert len(key) == 32 and key.hex() not in capsys.readouterr().out
    assert main(["device", "keygen", "-o", str(key_file)]) == 2
    assert "--force" in capsys.readouterr().err
    assert load_key(key_file) == key
    assert main(["device", "keygen", "-o", str(key_file), "--force"]) == 0
    assert load_key(key_file) != key
    os.chmod(key_file, 0o644)
    with pytest.raises(CsaError, match="chmod 600"):
        load_key(key_file)


def test_a_keyed_receiver_takes_only_signed_datagrams(key_file, tmp_path):
    key = load_key(key_file)
    url = f"{LOOP}?key={key_file}"
    with UdpSource(url, timeout=10.0) as src:
        dest = f"udp://127.0.0.1:{src.port}"
        with UdpSender(f"{dest}?key={key_file}") as snd, UdpSender(dest) as raw:
            snd.send((0.5, 0.0, 0.0))
            take(src)
            assert src.read(0.0).axes == (0.5, 0.0, 0.0)
            raw.send((-1.0, 0.0, 0.0), seq=1)  # unsigned binary
            raw.send_raw(b'{"seq": 2, "t": 0, "axes": [-1, 0, 0]}')  # unsigned JSON
            other = bytes(32)  # a forged tag under another key
            raw.send_raw(encode_signed_datagram(other, snd.session, 3, 0.0, (-1.0, 0.0, 0.0)))
            good = encode_signed_datagram(key, snd.session, 4, 0.0, (-1.0, 0.0, 0.0))
            raw.send_raw(good[:-1] + bytes([good[-1] ^ 1]))  # one bit of the tag flipped
            raw.send_raw(good[:20] + bytes([good[20] ^ 1]) + good[21:])  # of the body
            take(src)
            assert src.read(0.0).axes == (0.5, 0.0, 0.0)
            assert src.counters["unauthenticated"] == 5 and src.counters["accepted"] == 1
            # replayed: an old sequence number with a valid tag
            old = encode_signed_datagram(key, snd.session, 0, 0.0, (-1.0, 0.0, 0.0))
            snd.send((0.6, 0.0, 0.0))
            take(src)
            raw.send_raw(old)
            take(src)
            assert src.read(0.0).axes == (0.6, 0.0, 0.0)
            assert src.counters["duplicate"] == 1
        with UdpSender(f"{dest}?key={key_file}") as again:  # a restarted sender
            again.send((0.7, 0.0, 0.0))
            take(src)
            assert src.read(0.0).axes == (0.7, 0.0, 0.0) and src.counters["restarts"] == 1
            with UdpSender(dest) as raw:  # the earlier session's datagrams: replays
                raw.send_raw(encode_signed_datagram(key, snd.session, 99, 0.0, (-1.0, 0, 0)))
                take(src)
            assert src.read(0.0).axes == (0.7, 0.0, 0.0) and src.counters["replayed"] == 1
        info = json.dumps(src.info())
        assert key.hex() not in info and src.info()["access"]["signed"] is True
    assert len(good) == SIGNED_SIZE


def test_an_unkeyed_receiver_drops_signed_datagrams_as_malformed(key_file):
    with UdpSource(LOOP) as src, UdpSender(f"udp://127.0.0.1:{src.port}?key={key_file}") as s:
        s.send((0.5, 0.0, 0.0))
        take(src)
        assert src.counters["malformed"] == 1 and src.counters["accepted"] == 0


def test_the_allow_list_refuses_other_senders():
    with UdpSource(f"{LOOP}?allow=127.0.0.2", timeout=10.0) as src:
        with UdpSender(f"udp://127.0.0.1:{src.port}") as snd:  # from 127.0.0.1
            snd.send((0.5, 0.0, 0.0))
            take(src)
        assert src.counters["refused"] == 1 and src.read(0.0).seq == -1
        other = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            other.bind(("127.0.0.2", 0))
            other.sendto(encode_datagram(0, 0.0, (0.25, 0.0, 0.0)), ("127.0.0.1", src.port))
            take(src)
        finally:
            other.close()
        assert src.read(0.0).axes == (0.25, 0.0, 0.0) and src.counters["accepted"] == 1
        assert src.info()["access"]["allow"] == ["127.0.0.2"]


def test_a_non_loopback_receiver_needs_an_allow_list_a_key_or_insecure(key_file, capsys):
    with pytest.raises(CsaError, match="no allow-list and no key: any host"):
        UdpSource("udp://0.0.0.0:0")
    for opts in ("?allow=127.0.0.1", f"?key={key_file}", "?insecure=1"):
        UdpSource(f"udp://0.0.0.0:0{opts}").close()
    UdpSource("udp://0.0.0.0:0", insecure=True).close()
    args = ["device", "check", "udp://0.0.0.0:0", "--seconds", "0.05", "--json"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--insecure" in err and "steer the robot" in err
    assert main([*args, "--insecure"]) == 0
    assert json.loads(capsys.readouterr().out)["source"]["access"]["insecure"] is True
    assert main(["device", "check", "sine", "--insecure", "--seconds", "0.01"]) == 2
    assert "udp:// device only" in capsys.readouterr().err


@pytest.mark.parametrize(
    "url, words",
    [
        ("udp://127.0.0.1:0?color=red", "unknown option 'color'"),
        ("udp://127.0.0.1:0?allow=a&allow=b", "more than once"),
        ("udp://127.0.0.1:0?key=", "key= needs a key file"),
        ("udp://127.0.0.1:0?key=/nonexistent/k", "key file not found"),
        ("udp://127.0.0.1:0?allow=", "allow= needs host names"),
    ],
)
def test_bad_receiver_options_are_one_error_naming_the_url(url, words):
    with pytest.raises(CsaError, match=words) as exc:
        UdpSource(url)
    named = "/nonexistent/k" if "nonexistent" in url else url  # (the key file, or the URL)
    assert exc.value.format().startswith(f"{named}: ")


def test_csa_device_send_signs_with_the_key_file(key_file, capsys):
    with UdpSource(f"{LOOP}?key={key_file}", timeout=10.0) as src:
        url = f"udp://127.0.0.1:{src.port}?key={key_file}"
        code = main(["device", "send", url, "--from", "sine", "--seconds", "0.1", "--rate", "100"])
        assert code == 0, capsys.readouterr().err
        take(src)
        c = src.counters
        assert c["accepted"] >= 5 and c["unauthenticated"] == 0 and c["malformed"] == 0, c


@pytest.mark.slow
def test_csa_run_refuses_an_open_receiver_before_its_first_tick(tmp_path, capsys):
    from pathlib import Path

    from csa_cli.learn import learn_task

    model = tmp_path / "m.model"
    learn_task(Path(__file__).resolve().parents[1] / "tasks" / "polishing.yaml", model)
    out = tmp_path / "run"
    args = ["run", str(model), "-o", str(out), "--no-logs"]
    assert main([*args, "--device", "udp://0.0.0.0:0"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: udp://0.0.0.0:0: refusing to listen on 0.0.0.0"), err
    assert not out.exists()
    assert main([*args, "--operator", "expert", "--insecure"]) == 2
    assert "--insecure: applies to a udp:// device only" in capsys.readouterr().err
