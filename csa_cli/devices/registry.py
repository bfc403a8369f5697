"""Open an input source from a device spec string.

============================  ==============================================
spec                          source
============================  ==============================================
``udp://HOST:PORT``           :class:`~.udp.UdpSource` (bind address)
``gamepad``, ``gamepad:N``    :class:`~.gamepad.GamepadSource` (pygame)
``spacemouse[:N]``            :class:`~.spacemouse.SpaceMouseSource`
``keyboard``                  :class:`~.keyboard.KeyboardSource` (needs ``poll_keys``)
``trace:FILE``                :class:`~.trace.TraceSource`
``sine``, ``sine:FREQ``       :class:`~.signals.SineSource` (test signal)
============================  ==============================================
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping
from typing import Any

from ..errors import CsaError, FormatError
from .base import InputSource
from .profile import DeviceProfile, builtin_profile, load_profile

SPEC_FORMS = (
    "udp://HOST:PORT, gamepad[:INDEX], spacemouse[:INDEX], keyboard, trace:FILE, sine[:FREQ]"
)


def device_kind(spec: str) -> str:
    """The kind named by a spec (udp, gamepad, spacemouse, keyboard, trace, sine)."""
    if spec.startswith("udp://"):
        return "udp"
    head = spec.split(":", 1)[0]
    if head in ("gamepad", "spacemouse", "keyboard", "trace", "sine"):
        return head
    raise CsaError(spec, f"unknown device; expected one of: {SPEC_FORMS}")


def resolve_profile(
    profile: str | os.PathLike | DeviceProfile | None, kind: str
) -> DeviceProfile | None:
    """A profile object for ``kind``: the one given (file or object), else the built-in.

    Trace and sine sources take no profile (None).
    """
    if kind in ("trace", "sine"):
        if profile is not None:
            raise CsaError("--profile", f"{kind} input takes no device profile")
        return None
    if profile is None:
        return builtin_profile(kind)
    if isinstance(profile, DeviceProfile):
        if profile.kind != kind:
            raise FormatError(
                profile.source, f"profile is for a {profile.kind} device, not {kind}", "kind"
            )
        return profile
    return load_profile(profile, kind=kind)


def open_device(
    spec: str,
    profile: str | os.PathLike | DeviceProfile | None = None,
    *,
    poll_keys: Callable[[], Mapping[int, int]] | None = None,
    timeout: float | None = None,
    strict: bool = False,
    **kwargs: Any,
) -> InputSource:
    """Open the input source named by ``spec`` (see the module docstring).

    Parameters
    ----------
    spec : str
    profile : path or DeviceProfile, optional
        Device profile (``csa.device/1``); default: the built-in one of the kind.
    poll_keys : callable, optional
        For ``keyboard``: returns pybullet-style ``{key: flags}``.
    timeout : float, optional
        For ``udp``: stale timeout, s.
    strict : bool
        For ``trace``: refuse axis values outside [-1, 1] instead of clipping.
    **kwargs
        Passed to the source class (e.g. ``backend=`` for a gamepad, ``device=`` for a
        SpaceMouse, ``clock=``).

    Raises
    ------
    CsaError
        Unknown spec or profile, a profile of another kind, a device absent at start
        (the message lists the devices found).
    """
    kind = device_kind(spec)
    prof = resolve_profile(profile, kind)
    if kind == "udp":
        from .udp import DEFAULT_TIMEOUT, UdpSource

        t_out = DEFAULT_TIMEOUT if timeout is None else timeout
        return UdpSource(spec, profile=prof, timeout=t_out, **kwargs)
    if kind == "gamepad":
        from .gamepad import GamepadSource

        return GamepadSource(spec, profile=prof, **kwargs)
    if kind == "spacemouse":
        from .spacemouse import SpaceMouseSource

        return SpaceMouseSource(spec, profile=prof, **kwargs)
    if kind == "keyboard":
        if spec != "keyboard":
            raise CsaError(spec, "expected 'keyboard'")
        if poll_keys is None:
            raise CsaError(
                spec, "keyboard input reads the simulator window's keys: use it with csa run --gui"
            )
        from .keyboard import KeyboardSource

        return KeyboardSource(poll_keys, profile=prof, **kwargs)
    if kind == "trace":
        path = spec.split(":", 1)[1]
        if not path:
            raise CsaError(spec, "expected trace:FILE (a csa.trace/1 CSV file)")
        from .trace import TraceSource

        return TraceSource(path, strict=strict)
    # sine
    from .signals import SineSource

    freq = 0.5
    if spec != "sine":
        text = spec.split(":", 1)[1]
        try:
            freq = float(text)
        except ValueError:
            freq = math.nan
        if not (math.isfinite(freq) and 0.0 < freq <= 100.0):
            raise CsaError(spec, f"expected sine:FREQ with FREQ in (0, 100] Hz, got '{text}'")
    return SineSource(frequency=freq)


def list_devices() -> dict[str, Any]:
    """The local devices that can be seen: joysticks (pygame) and SpaceMice
    (pyspacemouse), or why they cannot be listed."""
    out: dict[str, Any] = {}
    try:
        from .gamepad import PygameBackend

        out["gamepad"] = PygameBackend().names()
    except CsaError as exc:
        out["gamepad"] = f"unavailable: {exc.message}"
    try:
        import pyspacemouse

        try:
            out["spacemouse"] = pyspacemouse.get_connected_devices()
        except RuntimeError:
            out["spacemouse"] = "unavailable: the hidapi library was not found"
    except ImportError:
        out["spacemouse"] = "unavailable: pyspacemouse is not installed"
    return out
