"""Who may send ``csa.input`` datagrams: shared keys (``csa.key/1``), the signed
datagram's tag (HMAC-SHA256), sender allow-lists and the receiver's URL options.

A key file is text: the line ``# format: csa.key/1``, then the 32-byte key as 64 hex
digits. :func:`write_key` makes it with mode 0600 (``csa device keygen -o FILE``);
:func:`load_key` refuses one that others may read. The key never appears on a command
line or in a log: URLs name the key *file* (``?key=FILE``), and a source's ``info()``
says only that a key is used.

Receiver URL options (the query of ``udp://HOST:PORT?...``):

``allow=HOST[,HOST...]``  accept datagrams only from these addresses (names resolved
                          once, at start)
``key=FILE``              accept only signed datagrams with a valid tag
``insecure=1``            bind a non-loopback address with neither (``--insecure``)

A sender takes ``key=FILE`` (it then sends signed datagrams).
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import os
import secrets
import socket
import stat
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from ..errors import CsaError
from ..files.atomic import os_reason

KEY_FORMAT = "csa.key/1"
KEY_MAGIC = f"# format: {KEY_FORMAT}"
KEY_BYTES = 32
TAG_BYTES = 32  # HMAC-SHA256
#: Receiver URL options (``?name=value``).
RECEIVER_OPTIONS = ("allow", "key", "insecure")


def tag(key: bytes, body: bytes) -> bytes:
    """HMAC-SHA256 of ``body`` under ``key`` (32 bytes)."""
    return hmac.new(key, body, hashlib.sha256).digest()


def tag_ok(key: bytes, body: bytes, got: bytes) -> bool:
    """Whether ``got`` is ``body``'s tag (constant-time comparison)."""
    return hmac.compare_digest(tag(key, body), got)


def write_key(path: str | os.PathLike, force: bool = False) -> Path:
    """Write a new random key to ``path`` (mode 0600, made so: never readable by others,
    not even for a moment); an existing file is refused unless ``force``."""
    path = Path(path)
    text = f"{KEY_MAGIC}\n{secrets.token_bytes(KEY_BYTES).hex()}\n".encode()
    if path.exists() and not force:
        raise CsaError(str(path), "exists: a key file is never replaced without --force")
    if path.exists() and not path.is_file():
        raise CsaError(str(path), "exists and is not a regular file")
    tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}.tmp")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
        try:
            os.fchmod(fd, 0o600)  # (whatever the umask)
            os.write(fd, text)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise CsaError(str(path), f"cannot write the key file: {os_reason(exc)}") from None
    return path


def load_key(path: str | os.PathLike) -> bytes:
    """The key of a ``csa.key/1`` file; CsaError naming the file for a missing file, a
    file group or others may read (``chmod 600`` it), or a bad content."""
    src = str(path)
    try:
        st = os.stat(path)
        if not stat.S_ISREG(st.st_mode):
            raise CsaError(src, "not a regular file, expected a key file (csa device keygen)")
        if st.st_mode & 0o077:
            raise CsaError(
                src,
                f"the key file may be read by others (mode {stat.S_IMODE(st.st_mode):04o}): "
                "chmod 600 it",
            )
        with open(path, encoding="ascii") as f:
            lines = f.read(4096).splitlines()
    except FileNotFoundError:
        raise CsaError(
            src, "key file not found (make one with csa device keygen -o FILE)"
        ) from None
    except (OSError, UnicodeDecodeError) as exc:
        why = os_reason(exc) if isinstance(exc, OSError) else "not a text file"
        raise CsaError(src, f"cannot read the key file: {why}") from None
    if len(lines) != 2 or lines[0].strip() != KEY_MAGIC:
        raise CsaError(src, f"expected '{KEY_MAGIC}' and one line of {2 * KEY_BYTES} hex digits")
    try:
        key = bytes.fromhex(lines[1].strip())
    except ValueError:
        key = b""
    if len(key) != KEY_BYTES:
        raise CsaError(src, f"expected a key of {2 * KEY_BYTES} hex digits")
    return key


@dataclass(frozen=True)
class Access:
    """Who a receiver accepts: ``allow`` (addresses, None: any), ``key`` (None: no
    signature needed), ``insecure`` (a non-loopback bind without either was asked
    for)."""

    allow: frozenset[str] | None = None
    key: bytes | None = None
    insecure: bool = False

    def info(self) -> dict:
        return {
            "allow": sorted(self.allow) if self.allow is not None else None,
            "signed": self.key is not None,
            "insecure": self.insecure,
        }


def split_url(url: str, allowed=RECEIVER_OPTIONS) -> tuple[str, dict[str, str]]:
    """``udp://HOST:PORT?a=b`` -> (``udp://HOST:PORT``, ``{"a": "b"}``); an unknown or
    repeated option is a CsaError naming the URL."""
    parts = urlsplit(url)
    base = parts._replace(query="").geturl()
    if not parts.query:
        return base, {}
    try:
        q = parse_qs(parts.query, keep_blank_values=True, strict_parsing=True)
    except ValueError:
        raise CsaError(url, "bad options after '?': expected name=value&...") from None
    for name, values in q.items():
        if name not in allowed:
            raise CsaError(url, f"unknown option '{name[:40]}' (expected: {', '.join(allowed)})")
        if len(values) != 1:
            raise CsaError(url, f"option '{name}' given more than once")
    return base, {k: v[0] for k, v in q.items()}


def access_from(url: str, opts: dict[str, str], bind_host: str) -> Access:
    """The receiver's :class:`Access` from its URL options; refuses a non-loopback bind
    address with no allow-list and no key unless ``insecure``."""
    allow = None
    if "allow" in opts:
        allow = frozenset(a for h in opts["allow"].split(",") for a in _addresses(url, h))
    key = load_key(opts["key"]) if opts.get("key") else None
    if "key" in opts and not opts["key"]:
        raise CsaError(url, "key= needs a key file (csa device keygen -o FILE)")
    insecure = opts.get("insecure", "0") not in ("0", "", "false")
    if allow is None and key is None and not insecure and not is_loopback(bind_host):
        raise CsaError(
            url,
            f"refusing to listen on {bind_host} with no allow-list and no key: any host "
            "that reaches this port could steer the robot; give ?allow=HOST,... and/or "
            "?key=FILE (csa device keygen), or --insecure to accept it",
        )
    return Access(allow, key, insecure)


def insecure_url(spec: str | None, option: str) -> str:
    """``spec`` with ``insecure=1`` among its options (``--insecure``); a spec that is
    not a ``udp://`` URL is refused (the option means nothing there)."""
    if not spec or not spec.startswith("udp://"):
        raise CsaError(option, "applies to a udp:// device only")
    return f"{spec}{'&' if '?' in spec else '?'}insecure=1"


def _addresses(url: str, host: str) -> list[str]:
    host = host.strip()
    if not host:
        raise CsaError(url, "allow= needs host names or addresses, comma-separated")
    try:
        infos = socket.getaddrinfo(host, None, type=socket.SOCK_DGRAM)
    except socket.gaierror as exc:
        raise CsaError(url, f"allow: cannot resolve host '{host[:80]}': {exc.strerror}") from None
    return [normal_address(info[4][0]) for info in infos]


def normal_address(addr: str) -> str:
    """An IP address in one spelling (an IPv4-mapped IPv6 address as IPv4)."""
    try:
        ip = ipaddress.ip_address(addr.split("%", 1)[0])
    except ValueError:
        return addr
    mapped = getattr(ip, "ipv4_mapped", None)
    return str(mapped or ip)


def is_loopback(host: str) -> bool:
    """Whether a bind address only takes datagrams from this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.split("%", 1)[0]).is_loopback
    except ValueError:
        try:
            addrs = {i[4][0] for i in socket.getaddrinfo(host, None, type=socket.SOCK_DGRAM)}
        except socket.gaierror:
            return False
        return all(ipaddress.ip_address(a.split("%", 1)[0]).is_loopback for a in addrs)
