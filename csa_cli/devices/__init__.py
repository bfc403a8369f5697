"""Operator input: trace replay, UDP stream, gamepad, SpaceMouse, keyboard; one interface.

Every source implements :class:`InputSource` (``read(t_run) -> InputSample``,
``close()``, ``info()``); :func:`open_device` makes one from a spec string such as
``udp://127.0.0.1:5005``, ``gamepad:1`` or ``trace:run.csv``. The real-time helpers
(:class:`Pacer`, :class:`Watchdog`, :class:`RecordingSource`) are in
:mod:`.realtime`. Optional libraries (pygame, pyspacemouse) are imported only when
their device is opened, and the names below load their module on first use, so
importing the command-line group stays cheap. See docs/devices.md.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "BUTTON_CLUTCH": "base",
    "BUTTON_DEADMAN": "base",
    "InputSample": "base",
    "InputSource": "base",
    "DeviceProfile": "profile",
    "builtin_profile": "profile",
    "load_profile": "profile",
    "Pacer": "realtime",
    "RecordingSource": "realtime",
    "Watchdog": "realtime",
    "list_devices": "registry",
    "open_device": "registry",
    "Trace": "trace",
    "TraceSource": "trace",
    "TraceWriter": "trace",
    "read_trace": "trace",
    "write_trace": "trace",
    "UdpSender": "udp",
    "UdpSource": "udp",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
