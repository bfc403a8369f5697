"""Where the live Rerun viewer of ``--rerun`` is, and whether it is there.

The standard library only (not ``rerun``): the run's own process reads it (the options'
check, the logger's front end) without importing the SDK, and the ``log.rrd`` writer
(:mod:`csa_cli.logs.rrd`) reads it where it connects.
"""

from __future__ import annotations

import shutil
import socket
from urllib.parse import urlsplit

#: s the start of a run gives a live viewer's port to accept a TCP connection
LIVE_PROBE_S = 1.0
#: the port of a viewer that ``rr.spawn`` starts, and of a URL that names none (rerun's)
VIEWER_PORT = 9876


def viewer_binary() -> str | None:
    """Path of the ``rerun`` viewer executable, or None."""
    return shutil.which("rerun")


def viewer_address(live: str) -> tuple[str | None, int]:
    """(host, port) of the live viewer ``live`` names: a spawned viewer's
    (127.0.0.1, VIEWER_PORT), or a ``rerun+http(s)://HOST[:PORT]/...`` URL's (VIEWER_PORT
    where it names none).

    Raises
    ------
    ValueError
        The URL's port is not a number in 1-65535.
    """
    if live == "spawn":
        return "127.0.0.1", VIEWER_PORT
    parts = urlsplit(live.removeprefix("rerun+"))
    port = parts.port  # (ValueError: not a number, or out of range)
    if port == 0:
        raise ValueError("port 0")
    return parts.hostname, port or VIEWER_PORT


def unreachable(address: tuple[str, int], timeout: float = LIVE_PROBE_S) -> str | None:
    """Why nothing accepts a TCP connection at ``address`` within ``timeout`` s, or None
    when something does."""
    try:
        with socket.create_connection(address, timeout=timeout):
            return None
    except OSError as exc:
        why = exc.strerror or str(exc) or type(exc).__name__
        return f"nothing accepts a connection at {address[0]}:{address[1]}: {why}"
