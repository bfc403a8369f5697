"""Operator input over UDP: the ``csa.input`` datagram, a receiver and a sender.

Datagram, binary form (little-endian, 52 bytes, no padding; ``struct`` format
``<4sHHQd3dI``):

======  ======  =========  ===================================================
offset  size    type       field
======  ======  =========  ===================================================
0       4       bytes      magic ``b"CSAI"``
4       2       uint16     version, 1
6       2       uint16     flags, 0 (reserved; receivers ignore it)
8       8       uint64     seq: sequence number, +1 per datagram from a sender
16      8       float64    t: sender time, s (the sender's monotonic clock)
24      24      3 float64  ax, ay, az, each in [-1, 1] (clipped and counted if not)
48      4       uint32     buttons bitmask (bit 0 clutch, bit 1 dead-man)
======  ======  =========  ===================================================

Signed form, version 2 (92 bytes): the 60-byte body ``<4sHHQQd3dI`` (magic, version 2,
flags 0, session: a random uint64 a sender draws when it starts, then seq, t, axes,
buttons as above) followed by its 32-byte HMAC-SHA256 tag under the shared key
(:mod:`.udp_auth`). A receiver given a key (``?key=FILE``) takes only this form, and
checks the tag before it reads anything of the datagram.

JSON form (a datagram whose first byte is ``{``, UTF-8):
``{"seq": 17, "t": 12.5, "axes": [0.1, 0.0, -0.2], "buttons": 0}`` (``buttons``
optional, ``v`` optional and 1 if given).

The receiver keeps the newest datagram by sequence number: an older one that was
counted lost is counted ``late`` (and no longer lost), another older or equal one
``duplicate``; both are dropped. A sequence gap counts ``lost``. A jump of more than
SEQ_WINDOW either way is a restarted sender (``restarts``: accepted, nothing counted
lost), so one forged datagram never holds the stream. A datagram that is not one of
the forms, or has a non-finite value, is counted ``malformed`` and ignored. An older
sequence number while the stream is stale is taken as a restarted sender (unsigned
forms; a signed sender restarts with a new session, and a datagram of an earlier
session is ``replayed`` and dropped). A sender not on the allow-list is ``refused``, a
datagram without a valid tag ``unauthenticated``.
"""

from __future__ import annotations

import errno
import json
import math
import select
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

from ..errors import CsaError
from .base import BUTTONS_MAX, InputSample, InputSource, clip_unit, no_input
from .profile import Calibrator, DeviceProfile, profile_to_doc
from .udp_auth import TAG_BYTES, Access, access_from, load_key, normal_address, split_url, tag
from .udp_auth import tag_ok as _tag_ok

MAGIC = b"CSAI"
VERSION = 1
DATAGRAM = struct.Struct("<4sHHQd3dI")
DATAGRAM_SIZE = DATAGRAM.size  # 52
#: The signed datagram: version, its body (with the sender's session) and size.
SIGNED_VERSION = 2
SIGNED = struct.Struct("<4sHHQQd3dI")
SIGNED_BODY = SIGNED.size  # 60
SIGNED_SIZE = SIGNED_BODY + TAG_BYTES  # 92
SEQ_MAX = (1 << 64) - 1
#: A sequence number this far from the newest, either way, is a restarted sender.
SEQ_WINDOW = 4096
#: Earlier sessions of signed senders remembered (their datagrams are replays).
MAX_SESSIONS = 64
#: Default watchdog timeout of a UDP source, s.
DEFAULT_TIMEOUT = 0.1
#: How many missing sequence numbers are remembered to tell late from duplicate.
MISSING_WINDOW = 4096
#: Receive buffer requested for the socket, bytes.
RCVBUF = 1 << 20
#: Most datagrams handled in one read() (the rest wait for the next tick).
MAX_PER_READ = 4096


class BadDatagram(ValueError):
    """A datagram that is not a valid ``csa.input`` datagram."""


@dataclass(frozen=True, slots=True)
class Datagram:
    seq: int
    t: float
    axes: tuple[float, float, float]
    buttons: int = 0
    #: the signed form's sender session (None: an unsigned form)
    session: int | None = None


def encode_datagram(seq: int, t: float, axes, buttons: int = 0) -> bytes:
    """The 52-byte binary datagram."""
    return DATAGRAM.pack(
        MAGIC, VERSION, 0, seq, float(t), float(axes[0]), float(axes[1]), float(axes[2]), buttons
    )


def encode_signed_datagram(key: bytes, session: int, seq: int, t: float, axes,
                           buttons: int = 0) -> bytes:  # fmt: skip
    """The 92-byte signed datagram (version 2): body and its HMAC-SHA256 tag."""
    body = SIGNED.pack(MAGIC, SIGNED_VERSION, 0, session, seq, float(t), float(axes[0]),
                       float(axes[1]), float(axes[2]), buttons)  # fmt: skip
    return body + tag(key, body)


def decode_signed(body: bytes) -> Datagram:
    """Parse a signed datagram's body (its tag already checked)."""
    magic, version, _flags, session, seq, t, ax, ay, az, buttons = SIGNED.unpack(body)
    if magic != MAGIC or version != SIGNED_VERSION:
        raise BadDatagram("not a signed csa.input datagram")
    if not (math.isfinite(t) and math.isfinite(ax) and math.isfinite(ay) and math.isfinite(az)):
        raise BadDatagram("non-finite value")
    return Datagram(seq, t, (ax, ay, az), buttons, session)


def encode_json_datagram(seq: int, t: float, axes, buttons: int = 0) -> bytes:
    """The JSON datagram."""
    doc = {"seq": seq, "t": float(t), "axes": [float(a) for a in axes], "buttons": buttons}
    return json.dumps(doc).encode()


def decode_datagram(data: bytes) -> Datagram:
    """Parse either form; raises :class:`BadDatagram` for anything else.

    Axis values are returned as sent (may be outside [-1, 1]; the receiver clips).
    """
    if data[:1] == b"{":
        return _decode_json(data)
    if len(data) == SIGNED_SIZE and data[:4] == MAGIC:
        raise BadDatagram("a signed datagram, and this receiver has no key")
    if len(data) != DATAGRAM_SIZE:
        raise BadDatagram(f"expected {DATAGRAM_SIZE} bytes, got {len(data)}")
    magic, version, _flags, seq, t, ax, ay, az, buttons = DATAGRAM.unpack(data)
    if magic != MAGIC:
        raise BadDatagram(f"bad magic {magic!r}")
    if version != VERSION:
        raise BadDatagram(f"unsupported version {version}")
    if not (math.isfinite(t) and math.isfinite(ax) and math.isfinite(ay) and math.isfinite(az)):
        raise BadDatagram("non-finite value")
    return Datagram(seq, t, (ax, ay, az), buttons)


def _decode_json(data: bytes) -> Datagram:
    try:
        doc = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise BadDatagram(f"invalid JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise BadDatagram("JSON datagram must be an object")
    if doc.get("v", 1) != 1:
        raise BadDatagram(f"unsupported version {doc.get('v')!r}")
    seq, t, axes, buttons = doc.get("seq"), doc.get("t"), doc.get("axes"), doc.get("buttons", 0)
    if isinstance(seq, bool) or not isinstance(seq, int) or not 0 <= seq <= SEQ_MAX:
        raise BadDatagram("seq must be an integer in [0, 2^64)")
    if isinstance(buttons, bool) or not isinstance(buttons, int) or not 0 <= buttons <= BUTTONS_MAX:
        raise BadDatagram("buttons must be an integer in [0, 2^32)")
    if not isinstance(axes, list) or len(axes) != 3:
        raise BadDatagram("axes must be a list of 3 numbers")
    vals = []
    for v in [t, *axes]:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise BadDatagram("t and axes must be finite numbers")
        vals.append(float(v))
    return Datagram(seq, vals[0], (vals[1], vals[2], vals[3]), buttons)


def parse_udp_url(url: str) -> tuple[str, int]:
    """``udp://HOST:PORT`` -> (host, port); CsaError naming the URL otherwise (options
    after ``?`` are :func:`~.udp_auth.split_url`'s)."""
    parts = urlsplit(url)
    if parts.scheme != "udp" or not parts.netloc or parts.path not in ("", "/"):
        raise CsaError(url, "expected a URL udp://HOST:PORT (e.g. udp://127.0.0.1:5005)")
    try:
        port = parts.port
    except ValueError:
        raise CsaError(url, "the port must be a number from 0 to 65535") from None
    host = parts.hostname
    if port is None or not host:
        raise CsaError(url, "expected a URL udp://HOST:PORT with a host and a port")
    return host, port


class UdpSource(InputSource):
    """Receive ``csa.input`` datagrams on ``udp://HOST:PORT`` (bind address; port 0
    picks a free port, see :attr:`port`).

    The socket is non-blocking and drained in :meth:`read` (no thread): each read takes
    every datagram waiting and keeps the newest. Receive times are the local ``clock``
    at that drain, so they are late by at most one tick.

    Parameters
    ----------
    url : str
    profile : DeviceProfile, optional
        Applied to the received axes (the built-in ``udp`` profile is the identity).
    timeout : float
        A sample older than this (local receive time) is returned with ``stale=True``.
    clock : callable
        Local clock, s (``time.perf_counter``); injectable for tests.
    insecure : bool
        Bind a non-loopback address with neither an allow-list nor a key (else
        refused), as ``?insecure=1``.

    The URL's options (``?allow=HOST,...&key=FILE&insecure=1``, :mod:`.udp_auth`) say
    who may send; they are checked before the socket is bound.
    """

    def __init__(
        self,
        url: str,
        profile: DeviceProfile | None = None,
        timeout: float = DEFAULT_TIMEOUT,
        clock: Callable[[], float] = time.perf_counter,
        insecure: bool = False,
    ):
        self.url = url
        base, options = split_url(url)
        host, port = parse_udp_url(base)
        if insecure:
            options["insecure"] = "1"
        self.access: Access = access_from(url, options, host)
        self.timeout = float(timeout)
        self.clock = clock
        self.profile = profile
        self._cal = Calibrator(profile) if profile is not None else None
        try:
            infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
        except socket.gaierror as exc:
            raise CsaError(url, f"cannot resolve host '{host}': {exc.strerror}") from None
        family, _, _, _, addr = infos[0]
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
            sock.bind(addr)
        except OSError as exc:
            sock.close()
            if exc.errno == errno.EADDRINUSE:
                raise CsaError(
                    url, f"UDP port {port} is in use (another csa or program is bound to it)"
                ) from None
            raise CsaError(url, f"cannot bind UDP {host}:{port}: {exc.strerror}") from None
        sock.setblocking(False)
        self._sock = sock
        self.port: int = sock.getsockname()[1]
        self._buf = bytearray(65536)
        self._latest: Datagram | None = None
        self._t_recv = -math.inf
        self._axes = (0.0, 0.0, 0.0)
        self._buttons = 0
        self._missing: dict[int, None] = {}  # insertion-ordered set, bounded
        self._sessions: dict[int, None] = {}  # earlier signed sessions, bounded
        self.counters = {
            "datagrams": 0,
            "accepted": 0,
            "lost": 0,
            "late": 0,
            "duplicate": 0,
            "malformed": 0,
            "clipped": 0,
            "restarts": 0,
            "refused": 0,
            "unauthenticated": 0,
            "replayed": 0,
        }

    def drain(self, wait: float = 0.0) -> int:
        """Handle every waiting datagram (after waiting up to ``wait`` s for the first).

        Returns the number of datagrams handled.
        """
        sock = self._sock
        if sock is None:
            return 0
        if wait > 0.0:
            ready, _, _ = select.select([sock], [], [], wait)
            if not ready:
                return 0
        n = 0
        now = None
        while n < MAX_PER_READ:
            try:
                size, addr = sock.recvfrom_into(self._buf)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP errors reported on the socket
                self.counters["malformed"] += 1
                n += 1
                continue
            n += 1
            if now is None:
                now = self.clock()
            self._handle(bytes(self._buf[:size]), now, addr)
        return n

    def _handle(self, data: bytes, now: float, addr=None) -> None:
        c = self.counters
        c["datagrams"] += 1
        acc = self.access
        if acc.allow is not None and (addr is None or normal_address(addr[0]) not in acc.allow):
            c["refused"] += 1
            return
        try:
            if acc.key is not None:  # the tag first: nothing of an unsigned datagram is read
                if len(data) != SIGNED_SIZE or not _tag_ok(
                    acc.key, data[:SIGNED_BODY], data[SIGNED_BODY:]
                ):
                    c["unauthenticated"] += 1
                    return
                d = decode_signed(data[:SIGNED_BODY])
            else:
                d = decode_datagram(data)
        except (BadDatagram, struct.error):
            c["malformed"] += 1
            return
        last = self._latest
        if last is not None and d.session != last.session:  # (signed senders only)
            if d.session in self._sessions:
                c["replayed"] += 1  # a datagram of an earlier session
                return
            self._sessions[last.session] = None
            while len(self._sessions) > MAX_SESSIONS:
                del self._sessions[next(iter(self._sessions))]
            c["restarts"] += 1  # a new session: the sender restarted
            self._missing.clear()
        elif last is not None and d.seq > last.seq + SEQ_WINDOW:
            c["restarts"] += 1  # a jump ahead: a restarted sender (or a forged datagram)
            self._missing.clear()
        elif last is not None and d.seq <= last.seq:
            stale = now - self._t_recv > self.timeout
            if d.session is None and (
                last.seq - d.seq > SEQ_WINDOW or (stale and d.seq < last.seq)
            ):
                c["restarts"] += 1  # far back, or back on a stale stream: a restart
                self._missing.clear()
            elif d.seq in self._missing:
                del self._missing[d.seq]
                c["late"] += 1
                c["lost"] -= 1
                return
            else:
                c["duplicate"] += 1
                return
        elif last is not None and d.seq > last.seq + 1:
            gap = d.seq - last.seq - 1
            c["lost"] += gap
            for s in range(max(last.seq + 1, d.seq - MISSING_WINDOW), d.seq):
                self._missing[s] = None
            while len(self._missing) > MISSING_WINDOW:
                del self._missing[next(iter(self._missing))]
        c["accepted"] += 1
        self._latest = d
        self._t_recv = now
        raw = d.axes
        if not (-1.0 <= raw[0] <= 1.0 and -1.0 <= raw[1] <= 1.0 and -1.0 <= raw[2] <= 1.0):
            c["clipped"] += 1
            raw = (clip_unit(raw[0]), clip_unit(raw[1]), clip_unit(raw[2]))
        if self._cal is not None:
            self._axes = self._cal(raw)
            self._buttons = self._cal.buttons(raw_mask=d.buttons)
        else:
            self._axes = raw
            self._buttons = d.buttons

    def read(self, t_run: float) -> InputSample:
        self.drain()
        d = self._latest
        if d is None:
            return no_input(t_run)
        age = self.clock() - self._t_recv
        return InputSample(
            t=d.t,
            axes=self._axes,
            buttons=self._buttons,
            seq=d.seq,
            stale=age > self.timeout,
            age=age,
        )

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def info(self) -> dict[str, Any]:
        return {
            "kind": "udp",
            "name": self.url,
            "port": self.port,
            "access": self.access.info(),
            "timeout_s": self.timeout,
            "profile": profile_to_doc(self.profile) if self.profile else None,
            "counters": dict(self.counters),
        }


class UdpSender:
    """Send ``csa.input`` datagrams to ``udp://HOST:PORT``.

    Parameters
    ----------
    url : str
    json_form : bool
        Send the JSON form instead of the binary one.
    clock : callable
        Sender clock for the ``t`` field (``time.perf_counter``: on one host the
        receiver can compare it with its own to measure latency).

    ``udp://HOST:PORT?key=FILE``: send signed datagrams (version 2) under the key of
    FILE (``csa device keygen``), in a session drawn at random now.
    """

    def __init__(
        self, url: str, json_form: bool = False, clock: Callable[[], float] = time.perf_counter
    ):
        import secrets

        self.url = url
        base, options = split_url(url, allowed=("key",))
        host, port = parse_udp_url(base)
        self.key = load_key(options["key"]) if options.get("key") else None
        if self.key is not None and json_form:
            raise CsaError(url, "signed datagrams are binary: the JSON form has no signature")
        self.session = secrets.randbits(64)
        if port == 0:
            raise CsaError(url, "a sender needs the receiver's port (not 0)")
        try:
            infos = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)
        except socket.gaierror as exc:
            raise CsaError(url, f"cannot resolve host '{host}': {exc.strerror}") from None
        family, _, _, _, self.addr = infos[0]
        self._sock: socket.socket | None = socket.socket(family, socket.SOCK_DGRAM)
        self.json_form = json_form
        self.clock = clock
        self.seq = 0
        self.sent = 0
        self.errors = 0

    def send(self, axes, buttons: int = 0, t: float | None = None, seq: int | None = None) -> int:
        """Send one sample; returns its sequence number (auto-incremented unless given)."""
        s = self.seq if seq is None else seq
        self.seq = max(self.seq, s + 1)
        stamp = self.clock() if t is None else t
        if self.key is not None:
            data = encode_signed_datagram(self.key, self.session, s, stamp, axes, buttons)
        elif self.json_form:
            data = encode_json_datagram(s, stamp, axes, buttons)
        else:
            data = encode_datagram(s, stamp, axes, buttons)
        self.send_raw(data)
        return s

    def send_raw(self, data: bytes) -> None:
        """Send arbitrary bytes (tests use it for malformed datagrams)."""
        assert self._sock is not None, "sender is closed"
        try:
            self._sock.sendto(data, self.addr)
            self.sent += 1
        except OSError:  # receiver not up yet (ICMP port unreachable), buffer full, ...
            self.errors += 1

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
