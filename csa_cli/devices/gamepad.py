"""Gamepads and joysticks through SDL2 (pygame), behind a thin seam.

:class:`GamepadSource` talks to a :class:`JoystickBackend`; :class:`PygameBackend` is
the only code here that touches pygame (imported when first used, so csa runs without
it). Tests inject a fake backend, or use the real one with SDL's virtual joystick
(:mod:`.sdl_virtual`).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import Any, Protocol

from ..errors import CsaError
from .base import InputSample, InputSource
from .profile import Calibrator, DeviceProfile, builtin_profile, profile_to_doc

INSTALL_HINT = (
    "gamepad input needs pygame: pip install 'csa[devices]' (or pip install 'pygame>=2.6')"
)


class Joystick(Protocol):
    """What :class:`GamepadSource` needs of a joystick (pygame.joystick.Joystick)."""

    def get_name(self) -> str: ...
    def get_numaxes(self) -> int: ...
    def get_numbuttons(self) -> int: ...
    def get_axis(self, i: int) -> float: ...
    def get_button(self, i: int) -> int: ...


class JoystickBackend(Protocol):
    """The seam to the joystick library."""

    def pump(self) -> None:
        """Let the library update joystick states (once per read)."""

    def names(self) -> list[str]:
        """Names of the joysticks present, by index."""

    def open(self, index: int) -> Joystick:
        """Open joystick ``index`` (0 <= index < len(names()))."""


def _import_pygame():
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    # Joystick events reach a process without a focused window (csa run, csa device).
    os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")
    try:
        import pygame
    except ImportError:
        raise CsaError("gamepad", INSTALL_HINT) from None
    return pygame


class PygameBackend:
    """pygame's joystick module. Initialises SDL's video subsystem (needed for event
    pumping) with the ``dummy`` driver when there is no display."""

    def __init__(self):
        pg = _import_pygame()
        if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
            os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        try:
            if not pg.display.get_init():
                pg.display.init()
        except pg.error:
            os.environ["SDL_VIDEODRIVER"] = "dummy"
            pg.display.init()
        pg.joystick.init()
        self.pg = pg

    def pump(self) -> None:
        self.pg.event.pump()

    def names(self) -> list[str]:
        self.pump()
        out = []
        for i in range(self.pg.joystick.get_count()):
            try:
                out.append(self.pg.joystick.Joystick(i).get_name())
            except self.pg.error:
                out.append("?")
        return out

    def open(self, index: int) -> Joystick:
        js = self.pg.joystick.Joystick(index)
        js.init()
        return js


def describe_joysticks(names: list[str]) -> str:
    if not names:
        return "no joystick found"
    return "joysticks found: " + ", ".join(f"{i}: {n}" for i, n in enumerate(names))


class GamepadSource(InputSource):
    """A joystick's axes through a device profile (``kind: gamepad``).

    Parameters
    ----------
    spec : str
        ``gamepad`` (joystick 0) or ``gamepad:INDEX``.
    profile : DeviceProfile, optional
        Default: the built-in ``gamepad`` profile (devices/gamepad.yaml).
    backend : JoystickBackend, optional
        Default: :class:`PygameBackend`.
    clock : callable
        Local clock for the samples' ``t``, s.

    Raises
    ------
    CsaError
        pygame missing; no joystick at INDEX (the message lists those found); the
        profile names an axis or button the joystick does not have.
    """

    def __init__(
        self,
        spec: str = "gamepad",
        profile: DeviceProfile | None = None,
        backend: JoystickBackend | None = None,
        clock: Callable[[], float] = time.perf_counter,
    ):
        self.spec = spec
        index = parse_index(spec, "gamepad")
        self.profile = profile or builtin_profile("gamepad")
        self.backend = backend if backend is not None else PygameBackend()
        names = self.backend.names()
        if index >= len(names):
            raise CsaError(spec, f"no joystick {index}; {describe_joysticks(names)}")
        self.js = self.backend.open(index)
        self.name = self.js.get_name()
        n_axes, n_buttons = self.js.get_numaxes(), self.js.get_numbuttons()
        for axis_name, m in zip(("ax", "ay", "az"), self.profile.axes, strict=True):
            if m.raw >= n_axes:  # type: ignore[operator]
                raise CsaError(
                    self.profile.source,
                    f"axis {m.raw} does not exist: '{self.name}' has {n_axes} axes "
                    f"(0 to {n_axes - 1})",
                    f"axes.{axis_name}.raw",
                )
        for role, idx in self.profile.buttons or ():
            if idx >= n_buttons:
                raise CsaError(
                    self.profile.source,
                    f"button {idx} does not exist: '{self.name}' has {n_buttons} buttons",
                    f"buttons.{role}",
                )
        self._n_axes, self._n_buttons = n_axes, n_buttons
        self._axis_ids = sorted({int(m.raw) for m in self.profile.axes})
        self._button_ids = sorted({idx for _, idx in self.profile.buttons or ()})
        self._cal = Calibrator(self.profile)
        self.clock = clock
        self._seq = 0
        self.errors = 0
        self._last: InputSample | None = None

    def read(self, t_run: float) -> InputSample:
        try:
            self.backend.pump()
            raw = [0.0] * self._n_axes
            for i in self._axis_ids:
                raw[i] = float(self.js.get_axis(i))
            pressed = [0] * self._n_buttons
            for i in self._button_ids:
                pressed[i] = int(self.js.get_button(i))
        except Exception:  # noqa: BLE001 - a device unplugged mid-run: go stale, never crash
            self.errors += 1
            last = self._last
            axes = last.axes if last else (0.0, 0.0, 0.0)
            return InputSample(t=self.clock(), axes=axes, seq=self._seq - 1, stale=True)
        sample = InputSample(
            t=self.clock(), axes=self._cal(raw), buttons=self._cal.buttons(pressed), seq=self._seq
        )
        self._seq += 1
        self._last = sample
        return sample

    def close(self) -> None:
        quit_fn = getattr(self.js, "quit", None)
        if quit_fn is not None:
            try:
                quit_fn()
            except Exception:  # noqa: BLE001 - closing a vanished device
                pass

    def info(self) -> dict[str, Any]:
        return {
            "kind": "gamepad",
            "name": self.spec,
            "device": self.name,
            "profile": profile_to_doc(self.profile),
            "neutral": list(self._cal.neutral) if self._cal.neutral else None,
            "counters": {"reads": self._seq, "errors": self.errors},
        }


def parse_index(spec: str, kind: str) -> int:
    """``KIND`` -> 0, ``KIND:N`` -> N; CsaError otherwise."""
    if spec == kind:
        return 0
    head, _, tail = spec.partition(":")
    if head != kind or not tail.isdigit():
        raise CsaError(spec, f"expected '{kind}' or '{kind}:INDEX' (e.g. {kind}:1)")
    return int(tail)
