"""SDL's virtual joystick, reached through ctypes in the SDL library pygame loaded.

SDL >= 2.0.14 can attach a software joystick (``SDL_JoystickAttachVirtual``) that the
rest of SDL, and so pygame, sees like a real one. csa uses it to test the real pygame
path of :class:`~.gamepad.GamepadSource` headless, and ``csa device check gamepad``
can be tried on a machine without a gamepad the same way.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

from ..errors import CsaError

SDL_JOYSTICK_TYPE_GAMECONTROLLER = 1
#: pygame reports axis values as raw / 32768.
AXIS_SCALE = 32768.0


def find_sdl_library() -> str:
    """Path of the SDL2 shared library loaded in this process (pygame's own on Linux)."""
    import pygame  # noqa: F401 - loads SDL

    maps = Path("/proc/self/maps")
    if maps.exists():
        for line in maps.read_text().splitlines():
            path = line.split()[-1] if line.split() else ""
            name = Path(path).name
            if name.startswith("libSDL2-2") or name.startswith("libSDL2.so"):
                return path
    import ctypes.util

    found = ctypes.util.find_library("SDL2")
    if not found:
        raise CsaError("sdl", "cannot find the SDL2 library pygame uses")
    return found


class VirtualJoystick:
    """A virtual joystick; construct after ``pygame.joystick.init()``.

    Parameters
    ----------
    n_axes, n_buttons : int
    """

    def __init__(self, n_axes: int = 6, n_buttons: int = 12):
        sdl = ctypes.CDLL(find_sdl_library())
        sdl.SDL_JoystickAttachVirtual.restype = ctypes.c_int
        sdl.SDL_JoystickAttachVirtual.argtypes = [ctypes.c_int] * 4
        sdl.SDL_JoystickDetachVirtual.argtypes = [ctypes.c_int]
        sdl.SDL_JoystickOpen.restype = ctypes.c_void_p
        sdl.SDL_JoystickOpen.argtypes = [ctypes.c_int]
        sdl.SDL_JoystickClose.argtypes = [ctypes.c_void_p]
        sdl.SDL_JoystickSetVirtualAxis.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int16]
        sdl.SDL_JoystickSetVirtualButton.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
        sdl.SDL_GetError.restype = ctypes.c_char_p
        self._sdl = sdl
        idx = sdl.SDL_JoystickAttachVirtual(SDL_JOYSTICK_TYPE_GAMECONTROLLER, n_axes, n_buttons, 0)
        if idx < 0:
            raise CsaError("sdl", f"cannot attach a virtual joystick: {sdl.SDL_GetError()!r}")
        self.index = idx
        self._handle = sdl.SDL_JoystickOpen(idx)
        if not self._handle:
            sdl.SDL_JoystickDetachVirtual(idx)
            raise CsaError("sdl", f"cannot open the virtual joystick: {sdl.SDL_GetError()!r}")
        self.n_axes, self.n_buttons = n_axes, n_buttons

    def set_axis(self, axis: int, value: float) -> None:
        """Set an axis to ``value`` in [-1, 1] (stored as int16 = round(value * 32768),
        clamped to [-32768, 32767])."""
        raw = max(-32768, min(32767, round(value * AXIS_SCALE)))
        self._sdl.SDL_JoystickSetVirtualAxis(self._handle, axis, raw)

    def set_button(self, button: int, pressed: bool) -> None:
        self._sdl.SDL_JoystickSetVirtualButton(self._handle, button, 1 if pressed else 0)

    def close(self) -> None:
        if self._handle:
            self._sdl.SDL_JoystickClose(self._handle)
            self._handle = None
            self._sdl.SDL_JoystickDetachVirtual(self.index)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
