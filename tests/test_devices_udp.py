"""The csa.input datagram and the UDP source over loopback: ordering, loss,
duplicates, late and malformed datagrams, staleness, restarts, port errors."""

from __future__ import annotations

import math
import socket
import struct
import threading

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from csa_cli.devices.profile import profile_from_doc
from csa_cli.devices.udp import (
    DATAGRAM_SIZE,
    BadDatagram,
    Datagram,
    UdpSender,
    UdpSource,
    decode_datagram,
    encode_datagram,
    encode_json_datagram,
    parse_udp_url,
)
from csa_cli.errors import CsaError

LOOP = "udp://127.0.0.1:0"


class FakeClock:
    def __init__(self, t=100.0):
        self.t = t

    def __call__(self):
        return self.t


def drain_until(src: UdpSource, n: int, limit: float = 5.0) -> None:
    """Handle datagrams until ``n`` were seen in total (bounded wait)."""
    waited = 0.0
    while src.counters["datagrams"] < n:
        assert waited < limit, f"only {src.counters['datagrams']} of {n} datagrams arrived"
        src.drain(wait=0.05)
        waited += 0.05


@pytest.fixture
def pair():
    src = UdpSource(LOOP, timeout=0.1, clock=FakeClock())
    snd = UdpSender(f"udp://127.0.0.1:{src.port}")
    yield src, snd
    snd.close()
    src.close()


def test_binary_layout_is_exactly_as_documented():
    data = encode_datagram(0x0102030405060708, 1.5, (0.25, -0.5, 1.0), 0b11)
    assert len(data) == DATAGRAM_SIZE == 52
    assert data[:4] == b"CSAI"
    assert struct.unpack_from("<H", data, 4) == (1,)
    assert struct.unpack_from("<H", data, 6) == (0,)
    assert struct.unpack_from("<Q", data, 8) == (0x0102030405060708,)
    assert struct.unpack_from("<d", data, 16) == (1.5,)
    assert struct.unpack_from("<3d", data, 24) == (0.25, -0.5, 1.0)
    assert struct.unpack_from("<I", data, 48) == (3,)
    assert decode_datagram(data) == Datagram(0x0102030405060708, 1.5, (0.25, -0.5, 1.0), 3)


def test_json_form_decodes_and_validates():
    d = decode_datagram(encode_json_datagram(7, 2.0, (0.1, 0.2, 0.3), 2))
    assert d == Datagram(7, 2.0, (0.1, 0.2, 0.3), 2)
    assert decode_datagram(b'{"seq": 1, "t": 0, "axes": [0, 0, 1]}').buttons == 0
    bad = [
        b'{"seq": 1, "t": 0, "axes": [0, 0]}',
        b'{"seq": -1, "t": 0, "axes": [0, 0, 0]}',
        b'{"seq": true, "t": 0, "axes": [0, 0, 0]}',
        b'{"seq": 1, "t": "now", "axes": [0, 0, 0]}',
        b'{"seq": 1, "t": 0, "axes": [0, NaN, 0]}',
        b'{"seq": 1, "t": 0, "axes": [0, 0, 0], "buttons": 4294967296}',
        b'{"seq": 1, "t": 0, "axes": [0, 0, 0], "v": 2}',
        b"[1, 2, 3]",
        b"{not json",
        b'{"seq": 1, "t": 0, "axes": [0, 0, 0]' + b"\xff}",
    ]
    for data in bad:
        with pytest.raises(BadDatagram):
            decode_datagram(data)


def test_binary_rejects_magic_version_size_and_non_finite():
    good = encode_datagram(1, 0.0, (0.0, 0.0, 0.0))
    with pytest.raises(BadDatagram, match="magic"):
        decode_datagram(b"XXXX" + good[4:])
    with pytest.raises(BadDatagram, match="version"):
        decode_datagram(good[:4] + struct.pack("<H", 2) + good[6:])
    with pytest.raises(BadDatagram, match="52 bytes"):
        decode_datagram(good + b"\0")
    with pytest.raises(BadDatagram, match="non-finite"):
        decode_datagram(encode_datagram(1, 0.0, (0.0, math.nan, 0.0)))
    with pytest.raises(BadDatagram, match="non-finite"):
        decode_datagram(encode_datagram(1, math.inf, (0.0, 0.0, 0.0)))


@settings(max_examples=300, deadline=None, derandomize=True)
@given(st.binary(max_size=80))
def test_arbitrary_bytes_decode_or_raise_bad_datagram_only(data):
    try:
        d = decode_datagram(data)
    except BadDatagram:
        return
    assert all(math.isfinite(v) for v in d.axes) and math.isfinite(d.t)


def test_parse_url():
    assert parse_udp_url("udp://127.0.0.1:5005") == ("127.0.0.1", 5005)
    assert parse_udp_url("udp://[::1]:7") == ("::1", 7)
    for bad in [
        "tcp://1.2.3.4:5",
        "udp://127.0.0.1",
        "udp://:5005",
        "udp://h:99999",
        "udp://h:5/x",
    ]:
        with pytest.raises(CsaError) as exc:
            parse_udp_url(bad)
        assert exc.value.source == bad


def test_in_order_stream_keeps_the_newest_sample(pair):
    src, snd = pair
    assert src.read(0.0).stale and src.read(0.0).seq == -1 and src.read(0.0).age == math.inf
    for k in range(20):
        snd.send((k / 20, -k / 20, 0.5), buttons=k % 4, t=10.0 + k)
    drain_until(src, 20)
    s = src.read(0.0)
    assert (s.seq, s.t, s.axes, s.buttons, s.stale) == (19, 29.0, (0.95, -0.95, 0.5), 3, False)
    c = src.counters
    assert c["accepted"] == 20 and c["lost"] == c["late"] == c["duplicate"] == 0


def test_reordering_loss_duplicates_and_late_packets_are_counted_and_dropped(pair):
    src, snd = pair
    order = [0, 1, 2, 5, 3, 3, 4, 9, 6, 9, 1]
    for s in order:
        snd.send((s / 10, 0.0, 0.0), t=float(s), seq=s)
    drain_until(src, len(order))
    c = src.counters
    # accepted 0 1 2 5 9; gap 3,4 at 5 (lost 2), 3 late, 3 dup, 4 late; gap 6,7,8 at 9
    # (lost 3), 6 late, 9 dup, 1 dup -> lost 2 (7 and 8 never came)
    assert c["accepted"] == 5 and c["late"] == 3 and c["duplicate"] == 3 and c["lost"] == 2
    s = src.read(0.0)
    assert s.seq == 9 and s.axes == (0.9, 0.0, 0.0) and s.t == 9.0


def test_malformed_datagrams_are_ignored_and_counted_never_a_crash(pair):
    src, snd = pair
    snd.send((0.5, 0.5, 0.5), seq=0)
    junk = [
        b"",
        b"\x00",
        b"CSAI",
        b"{",
        b'{"seq": 1}',
        encode_datagram(1, 0.0, (math.nan, 0, 0)),
        b"X" * 52,
        bytes(range(256)) * 4,
    ]
    for j in junk:
        snd.send_raw(j)
    snd.send((0.25, 0.0, 0.0), seq=1)
    drain_until(src, 2 + len(junk))
    assert src.counters["malformed"] == len(junk)
    assert src.counters["accepted"] == 2 and src.read(0.0).axes == (0.25, 0.0, 0.0)


def test_out_of_range_axes_are_clipped_and_counted(pair):
    src, snd = pair
    snd.send((1.5, -7.0, 0.5), seq=0)
    drain_until(src, 1)
    assert src.read(0.0).axes == (1.0, -1.0, 0.5) and src.counters["clipped"] == 1


def test_stale_after_the_timeout_on_the_local_clock_and_fresh_again(pair):
    src, snd = pair
    clock = src.clock
    snd.send((0.3, 0.0, 0.0), seq=0)
    drain_until(src, 1)
    clock.t += 0.05
    s = src.read(0.0)
    assert not s.stale and s.age == pytest.approx(0.05) and s.axes == (0.3, 0.0, 0.0)
    clock.t += 0.06
    s = src.read(0.0)
    assert s.stale and s.axes == (0.3, 0.0, 0.0)  # the source flags; the watchdog zeros
    snd.send((0.4, 0.0, 0.0), seq=1)
    drain_until(src, 2)
    assert not src.read(0.0).stale and src.read(0.0).axes == (0.4, 0.0, 0.0)


def test_an_older_sequence_on_a_stale_stream_is_a_restarted_sender(pair):
    src, snd = pair
    for s in range(5):
        snd.send((0.1, 0.0, 0.0), seq=100 + s)
    drain_until(src, 5)
    snd.send((0.2, 0.0, 0.0), seq=0)  # fresh stream: a plain old packet
    drain_until(src, 6)
    assert src.counters["duplicate"] == 1 and src.read(0.0).seq == 104
    src.clock.t += 1.0  # now stale
    snd.send((0.3, 0.0, 0.0), seq=0)
    drain_until(src, 7)
    assert src.counters["restarts"] == 1 and src.read(0.0).seq == 0
    assert src.read(0.0).axes == (0.3, 0.0, 0.0)


def test_json_datagrams_over_the_socket():
    with UdpSource(LOOP) as src, UdpSender(f"udp://127.0.0.1:{src.port}", json_form=True) as snd:
        snd.send((0.1, 0.2, 0.3), buttons=2)
        drain_until(src, 1)
        s = src.read(0.0)
        assert s.axes == (0.1, 0.2, 0.3) and s.buttons == 2 and s.seq == 0


def test_a_profile_is_applied_to_received_axes_and_buttons():
    prof = profile_from_doc(
        {
            "format": "csa.device/1",
            "kind": "udp",
            "axes": {"ax": {"raw": 2}, "ay": {"raw": 0, "invert": True}, "az": {"raw": 1}},
            "gain": [0.5, 1, 1],
            "buttons": {"deadman": 3},
        },
        "p.yaml",
    )
    with UdpSource(LOOP, profile=prof) as src, UdpSender(f"udp://127.0.0.1:{src.port}") as snd:
        snd.send((0.2, 0.4, 0.8), buttons=0b1000)
        drain_until(src, 1)
        s = src.read(0.0)
        assert s.axes == pytest.approx((0.4, -0.2, 0.4)) and s.buttons == 2
        assert src.info()["profile"]["gain"] == [0.5, 1.0, 1.0]


def test_port_in_use_names_the_port():
    with UdpSource(LOOP) as first:
        url = f"udp://127.0.0.1:{first.port}"
        with pytest.raises(CsaError) as exc:
            UdpSource(url)
        assert exc.value.source == url and f"port {first.port} is in use" in exc.value.message


def test_sender_needs_a_port_and_info_reports_counters():
    with pytest.raises(CsaError, match="not 0"):
        UdpSender("udp://127.0.0.1:0")
    with UdpSource(LOOP) as src:
        info = src.info()
        assert info["kind"] == "udp" and info["port"] == src.port
        assert set(info["counters"]) >= {"accepted", "lost", "late", "duplicate", "malformed"}


def test_a_sender_thread_with_random_loss_and_reordering_is_accounted_exactly():
    """A thread sends 0..N-1 with a deterministic pattern of drops, swaps and repeats."""
    n = 2000
    plan: list[int] = []
    k = 0
    while k < n:
        if k % 97 == 13:  # drop one
            k += 1
            continue
        if k % 53 == 7 and k + 1 < n:  # swap a pair
            plan += [k + 1, k]
            k += 2
            continue
        plan.append(k)
        if k % 71 == 3:  # duplicate
            plan.append(k)
        k += 1
    src = UdpSource(LOOP)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def run():
        for i, s in enumerate(plan):
            raw.sendto(encode_datagram(s, float(s), (0.0, 0.0, s / n)), ("127.0.0.1", src.port))
            if i % 100 == 99:  # keep at most ~100 datagrams in the socket buffer
                done.wait(0.0)
                for _ in range(2000):
                    if src.counters["datagrams"] > i - 20:
                        break
                    done.wait(0.001)

    done = threading.Event()

    th = threading.Thread(target=run)
    th.start()
    reads = 0
    while src.counters["datagrams"] < len(plan) and reads < 200000:
        src.read(0.0)
        src.drain(wait=0.01)
        reads += 1
    th.join()
    raw.close()
    c = src.counters
    sent = set(plan)
    assert c["datagrams"] == len(plan)
    assert c["lost"] == n - len(sent)  # exactly the dropped sequence numbers
    assert c["accepted"] + c["late"] == len(sent)
    assert c["accepted"] + c["late"] + c["duplicate"] == len(plan)
    assert src.read(0.0).seq == n - 1
    src.close()
