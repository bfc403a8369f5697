"""The one interface every operator-input source implements.

The executor calls ``source.read(t)`` once per control tick with the run time ``t``
(seconds from run start) and gets an :class:`InputSample`; it never knows whether the
sample came from a trace file, a UDP stream, a gamepad or a keyboard.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass
from typing import Any

#: Bit 0 of :attr:`InputSample.buttons`: the clutch (held: the operator repositions the
#: device without commanding; used by the divisible-control baseline).
BUTTON_CLUTCH = 1 << 0
#: Bit 1 of :attr:`InputSample.buttons`: the dead-man switch (held: input is live).
BUTTON_DEADMAN = 1 << 1
#: Bit 2: gripper closed while held (the divisible condition's operator-driven events).
BUTTON_GRIPPER = 1 << 2
#: Bit 3: tool (polishing pad) on while held (divisible condition).
BUTTON_TOOL = 1 << 3
#: Largest buttons bitmask a source may report (uint32, the datagram field).
BUTTONS_MAX = (1 << 32) - 1

ZERO_AXES: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class InputSample:
    """One reading of a 3-axis input device.

    Attributes
    ----------
    t : float
        Time of the sample on the source's own clock, s (trace: trace time; UDP: the
        sender's timestamp; local devices: the local clock at the read).
    axes : tuple of 3 float
        Device axes (ax, ay, az), each in [-1, 1]; zero is the device's neutral.
    buttons : int
        Bitmask: bit 0 (``BUTTON_CLUTCH``) clutch, bit 1 (``BUTTON_DEADMAN``) dead-man;
        higher bits are passed through for the application.
    seq : int
        Sequence number of the sample (-1: nothing received yet).
    stale : bool
        True when the sample is older than the source's timeout (or nothing came yet).
    age : float
        Seconds since the source received this sample, on the local clock, at the time
        of the read (0 for sources that are defined at every instant, e.g. a trace;
        ``inf`` when nothing was received yet). :class:`~.realtime.Watchdog` uses it.
    position : tuple of 3 float or None
        A position input's reading (a position device, m, in the device frame; or a
        tracked hand, m, in the world), for the conditions that take positions; None
        for a pure axes device.
    """

    t: float
    axes: tuple[float, float, float]
    buttons: int = 0
    seq: int = -1
    stale: bool = False
    age: float = 0.0
    position: tuple[float, float, float] | None = None


def no_input(t: float = 0.0) -> InputSample:
    """The sample of a source that has received nothing yet: zeros, stale."""
    return InputSample(t=t, axes=ZERO_AXES, buttons=0, seq=-1, stale=True, age=math.inf)


class InputSource(abc.ABC):
    """An operator-input source (see the module docstring).

    Subclasses implement :meth:`read`, :meth:`close` and :meth:`info`. Sources are
    context managers (``with open_device(...) as src:``).
    """

    @abc.abstractmethod
    def read(self, t_run: float) -> InputSample:
        """The current input at run time ``t_run`` (s from run start).

        Called once per control tick; must not block for longer than a fraction of
        a tick.
        """

    @abc.abstractmethod
    def close(self) -> None:
        """Release the device (idempotent)."""

    @abc.abstractmethod
    def info(self) -> dict[str, Any]:
        """A JSON-able description for the run log.

        Keys: ``kind`` (trace, udp, gamepad, spacemouse, keyboard, sine, ...), ``name``
        (the device spec or file), ``profile`` (the profile document or None) and
        ``counters`` (a dict of ints, e.g. packets received, lost, malformed).
        """

    #: Whether :meth:`observe` is wanted: a simulated operator that looks at the cell
    #: sets it (the run loop then builds an observation each tick).
    observes = False

    def observe(self, obs) -> None:  # noqa: B027 - only a simulated operator looks
        """What the operator sees at this tick (an ``Observation``), before :meth:`read`;
        a simulated operator acts on it (and sets :attr:`observes`), a device or a
        trace does not."""

    def active(self, t_run: float) -> bool:
        """Whether the input goes on at ``t_run`` (a recorded hand path ends; the
        conditions that follow positions end with it)."""
        return True

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def clip_unit(x: float) -> float:
    """Clip a float to [-1, 1] (NaN is not expected here: edges reject it)."""
    if x > 1.0:
        return 1.0
    if x < -1.0:
        return -1.0
    return x
