"""Keys as a 3-axis device (for the simulator window, ``csa run --gui``).

:class:`KeyboardSource` takes ``poll_keys``, a callable returning ``{key code: state
flags}`` like pybullet's ``getKeyboardEvents()`` (flags: 1 is down, 2 was pressed,
4 was released). A key that is down, or was pressed since the last poll, is held.

Default key map (pybullet key codes; letters in either case):

====  ==========================  ==========================
axis  +1                          -1
====  ==========================  ==========================
ax    right arrow, D              left arrow, A
ay    up arrow, W                 down arrow, S
az    E                           Q
====  ==========================  ==========================

Space is the dead-man (raw button 0), C the clutch (raw button 1). Opposite keys
cancel. pybullet's own shortcuts (W wireframe, S shadows, ...) should be switched off
with ``configureDebugVisualizer(COV_ENABLE_KEYBOARD_SHORTCUTS, 0)``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from .base import InputSample, InputSource
from .profile import Calibrator, DeviceProfile, builtin_profile, profile_to_doc

KEY_LEFT, KEY_RIGHT, KEY_UP, KEY_DOWN = 65295, 65296, 65297, 65298
KEY_SPACE = 32
KEY_IS_DOWN, KEY_WAS_TRIGGERED = 1, 2


def _letters(c: str) -> tuple[int, int]:
    return (ord(c.lower()), ord(c.upper()))


#: Axis index -> (keys for +1, keys for -1).
DEFAULT_KEYMAP: dict[int, tuple[tuple[int, ...], tuple[int, ...]]] = {
    0: ((KEY_RIGHT, *_letters("d")), (KEY_LEFT, *_letters("a"))),
    1: ((KEY_UP, *_letters("w")), (KEY_DOWN, *_letters("s"))),
    2: (_letters("e"), _letters("q")),
}
#: Raw button index -> keys.
DEFAULT_BUTTON_KEYS: dict[int, tuple[int, ...]] = {0: (KEY_SPACE,), 1: _letters("c")}


class KeyboardSource(InputSource):
    """Keys held -> axes in {-1, 0, 1} (times the profile gain).

    Parameters
    ----------
    poll_keys : callable
        Returns ``{key code: flags}`` (pybullet ``getKeyboardEvents``).
    profile : DeviceProfile, optional
        Default: the built-in ``keyboard`` profile.
    keymap, button_keys : dict, optional
        Override :data:`DEFAULT_KEYMAP` / :data:`DEFAULT_BUTTON_KEYS`.
    clock : callable
    """

    def __init__(
        self,
        poll_keys: Callable[[], Mapping[int, int]],
        profile: DeviceProfile | None = None,
        keymap: Mapping[int, tuple[Sequence[int], Sequence[int]]] | None = None,
        button_keys: Mapping[int, Sequence[int]] | None = None,
        clock: Callable[[], float] = time.perf_counter,
    ):
        self.poll_keys = poll_keys
        self.profile = profile or builtin_profile("keyboard")
        self.keymap = dict(keymap or DEFAULT_KEYMAP)
        self.button_keys = dict(button_keys or DEFAULT_BUTTON_KEYS)
        self._cal = Calibrator(self.profile)
        self.clock = clock
        self._seq = 0

    def raw(self, keys: Mapping[int, int]) -> tuple[list[float], list[int]]:
        """Raw axes (index 0..2) and raw buttons for one key-state dict."""

        def held(codes: Sequence[int]) -> bool:
            return any(keys.get(c, 0) & (KEY_IS_DOWN | KEY_WAS_TRIGGERED) for c in codes)

        axes = [0.0, 0.0, 0.0]
        for i, (plus, minus) in self.keymap.items():
            axes[i] = float(held(plus)) - float(held(minus))
        n_buttons = max(self.button_keys, default=-1) + 1
        buttons = [0] * n_buttons
        for i, codes in self.button_keys.items():
            buttons[i] = int(held(codes))
        return axes, buttons

    def read(self, t_run: float) -> InputSample:
        axes, buttons = self.raw(self.poll_keys())
        sample = InputSample(
            t=self.clock(), axes=self._cal(axes), buttons=self._cal.buttons(buttons), seq=self._seq
        )
        self._seq += 1
        return sample

    def close(self) -> None:
        pass

    def info(self) -> dict[str, Any]:
        return {
            "kind": "keyboard",
            "name": "keyboard",
            "profile": profile_to_doc(self.profile),
            "counters": {"reads": self._seq},
        }
