"""3Dconnexion SpaceMouse through pyspacemouse (HID), translations only.

pyspacemouse (optional extra, needs the system hidapi library) is imported only when a
device is opened. :class:`SpaceMouseSource` accepts any object with pyspacemouse's
device interface (``read() -> state`` with ``t, x, y, z, roll, pitch, yaw, buttons``;
``close()``), so tests drive the real pyspacemouse parser with a fake HID device.
"""

from __future__ import annotations

import contextlib
import io
import time
from collections.abc import Callable
from typing import Any

from ..errors import CsaError
from .base import InputSample, InputSource
from .gamepad import parse_index
from .profile import SPACEMOUSE_AXES, Calibrator, DeviceProfile, builtin_profile, profile_to_doc

INSTALL_HINT = (
    "SpaceMouse input needs pyspacemouse and the system hidapi library: "
    "pip install 'csa[devices]' and apt-get install libhidapi-hidraw0 "
    "(plus a udev rule giving your user access to /dev/hidraw*)"
)
#: Most HID reports handled per read() (a report is one channel: translation, rotation
#: or buttons).
MAX_REPORTS_PER_READ = 32


def open_pyspacemouse(index: int = 0):
    """Open the ``index``-th connected SpaceMouse with pyspacemouse (HID z-up axes)."""
    try:
        import pyspacemouse
    except ImportError:
        raise CsaError("spacemouse", INSTALL_HINT) from None
    try:
        found = pyspacemouse.get_connected_devices()
    except RuntimeError:
        raise CsaError("spacemouse", "the hidapi library was not found; " + INSTALL_HINT) from None
    if index >= len(found):
        seen = ", ".join(f"{i}: {n}" for i, n in enumerate(found)) or "no SpaceMouse found"
        raise CsaError(f"spacemouse:{index}", f"no SpaceMouse {index}; {seen}")
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # it prints "NAME found"
            return pyspacemouse.open(
                device=found[index],
                device_index=0,
                nonblocking=True,
                axis_convention=pyspacemouse.AxisConvention.HID_Z_UP,
            )
    except (RuntimeError, OSError, ValueError) as exc:
        raise CsaError(f"spacemouse:{index}", f"cannot open {found[index]}: {exc}") from None


class SpaceMouseSource(InputSource):
    """A SpaceMouse's translations through a profile (``kind: spacemouse``).

    Each read drains the waiting HID reports (up to ``MAX_REPORTS_PER_READ``) and maps
    the latest state.

    Parameters
    ----------
    spec : str
        ``spacemouse`` or ``spacemouse:INDEX``.
    profile : DeviceProfile, optional
        Default: the built-in ``spacemouse`` profile.
    device : object, optional
        An open pyspacemouse device (or a look-alike); default: open one.
    clock : callable
    """

    def __init__(
        self,
        spec: str = "spacemouse",
        profile: DeviceProfile | None = None,
        device: Any = None,
        clock: Callable[[], float] = time.perf_counter,
    ):
        self.spec = spec
        index = parse_index(spec, "spacemouse")
        self.profile = profile or builtin_profile("spacemouse")
        self.device = device if device is not None else open_pyspacemouse(index)
        self._cal = Calibrator(self.profile)
        self.clock = clock
        self._seq = 0
        self.reports = 0
        self.errors = 0
        # state.t of the last report handled (pyspacemouse's state has t = -1 before any)
        self._t_report = -1.0

    def read(self, t_run: float) -> InputSample:
        dev = self.device
        try:
            for _ in range(MAX_REPORTS_PER_READ):
                state = dev.read()
                if state.t == self._t_report:
                    break  # no new report
                self.reports += 1
                self._t_report = state.t
            raw = {name: float(getattr(state, name)) for name in SPACEMOUSE_AXES}
            pressed = list(state.buttons)
        except Exception:  # noqa: BLE001 - unplugged mid-run: go stale, never crash
            self.errors += 1
            return InputSample(t=self.clock(), axes=(0.0, 0.0, 0.0), seq=self._seq - 1, stale=True)
        sample = InputSample(
            t=self.clock(), axes=self._cal(raw), buttons=self._cal.buttons(pressed), seq=self._seq
        )
        self._seq += 1
        return sample

    def close(self) -> None:
        if self.device is not None:
            with contextlib.suppress(Exception):
                self.device.close()
            self.device = None

    def info(self) -> dict[str, Any]:
        return {
            "kind": "spacemouse",
            "name": self.spec,
            "device": getattr(self.device, "name", None),
            "profile": profile_to_doc(self.profile),
            "counters": {"reads": self._seq, "reports": self.reports, "errors": self.errors},
        }
