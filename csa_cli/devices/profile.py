"""Device profiles (``csa.device/1``) and the calibration they describe.

A profile says which raw device axis drives each of the three input axes (ax, ay, az),
whether it is inverted, the dead zone, the gain per axis, how the neutral offset is
found, and which raw buttons are the clutch and the dead-man. See docs/devices.md.

Calibration of one raw reading, per output axis i (all in device units, [-1, 1]):

1. select and invert:   v = (-1 if invert else 1) * raw[axes[i].raw]
2. neutral offset:      v -= neutral[i]   (captured at start, or fixed, or 0)
3. dead zone, rescaled: 0 for |v| <= dz, else sign(v) (|v| - dz) / (1 - dz)
   (continuous: 0 at the dead-zone edge, 1 at full deflection)
4. gain:                v *= gain[i]
5. clip to [-1, 1].
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import FormatError
from ..files.fields import (
    check_float,
    check_format,
    check_int,
    check_keys,
    check_list,
    check_mapping,
    check_str,
    join,
    load_yaml,
)
from .base import BUTTON_CLUTCH, BUTTON_DEADMAN, clip_unit

FORMAT = "csa.device/1"
KINDS = ("gamepad", "spacemouse", "udp", "keyboard")
AXIS_NAMES = ("ax", "ay", "az")
#: Raw axis names of a SpaceMouse (pyspacemouse's state fields, HID z-up convention).
SPACEMOUSE_AXES = ("x", "y", "z", "roll", "pitch", "yaw")
#: Button roles a profile may map, and their bit in :attr:`InputSample.buttons`.
BUTTON_ROLES = {"clutch": BUTTON_CLUTCH, "deadman": BUTTON_DEADMAN}
#: Largest dead zone a profile may set (device units).
DEAD_ZONE_MAX = 0.5
#: Largest gain a profile may set.
GAIN_MAX = 100.0
#: Most samples the neutral capture may average.
NEUTRAL_SAMPLES_MAX = 10000
#: Highest raw joystick axis / button index a gamepad profile may name.
GAMEPAD_INDEX_MAX = 63

_REQUIRED = ("format", "kind", "axes")
_OPTIONAL = ("name", "description", "buttons", "dead_zone", "gain", "neutral", "neutral_samples")


@dataclass(frozen=True)
class AxisMap:
    """Which raw axis drives one output axis: an index (gamepad, udp, keyboard) or a
    SpaceMouse axis name, and whether it is inverted."""

    raw: int | str
    invert: bool = False


@dataclass(frozen=True)
class DeviceProfile:
    """A validated ``csa.device/1`` profile.

    Attributes
    ----------
    kind : str
        gamepad, spacemouse, udp or keyboard.
    axes : tuple of 3 AxisMap
        Mapping for ax, ay, az.
    buttons : dict or None
        Role (``clutch``, ``deadman``) -> raw button index; None: pass the raw bitmask
        through (udp) or report no buttons (other kinds).
    dead_zone : float
        In [0, 0.5], device units.
    gain : tuple of 3 float
    neutral : str or tuple of 3 float
        ``"capture"`` (average of the first ``neutral_samples`` readings), ``"zero"``
        (no offset) or fixed offsets (after inversion, device units).
    neutral_samples : int
    name, description : str
    source : str
        Where the profile came from (a file path, or ``builtin:KIND``).
    """

    kind: str
    axes: tuple[AxisMap, AxisMap, AxisMap]
    buttons: tuple[tuple[str, int], ...] | None = None
    dead_zone: float = 0.0
    gain: tuple[float, float, float] = (1.0, 1.0, 1.0)
    neutral: str | tuple[float, float, float] = "zero"
    neutral_samples: int = 20
    name: str = ""
    description: str = ""
    source: str = ""


# --- built-in profiles (the files in devices/ at the top of the repo equal these) ------

BUILTIN_DOCS: dict[str, dict[str, Any]] = {
    "gamepad": {
        "format": FORMAT,
        "name": "gamepad",
        "description": (
            "Xbox-style gamepad through SDL (pygame): left stick x/y -> ax/ay, right "
            "stick y -> az; stick up is positive. LB = clutch, RB = dead-man."
        ),
        "kind": "gamepad",
        "axes": {
            "ax": {"raw": 0, "invert": False},
            "ay": {"raw": 1, "invert": True},
            "az": {"raw": 4, "invert": True},
        },
        "buttons": {"clutch": 4, "deadman": 5},
        "dead_zone": 0.1,
        "gain": [1.0, 1.0, 1.0],
        "neutral": True,
        "neutral_samples": 20,
    },
    "spacemouse": {
        "format": FORMAT,
        "name": "spacemouse",
        "description": (
            "3Dconnexion SpaceMouse through pyspacemouse (HID z-up convention): "
            "translations x, y, z -> ax, ay, az; rotations unused. Left button = clutch, "
            "right button = dead-man."
        ),
        "kind": "spacemouse",
        "axes": {
            "ax": {"raw": "x", "invert": False},
            "ay": {"raw": "y", "invert": False},
            "az": {"raw": "z", "invert": False},
        },
        "buttons": {"clutch": 0, "deadman": 1},
        "dead_zone": 0.05,
        "gain": [1.0, 1.0, 1.0],
        "neutral": False,
    },
    "udp": {
        "format": FORMAT,
        "name": "udp",
        "description": (
            "A csa datagram stream (csa device send, or any sender of the documented "
            "layout): axes and buttons are used as sent."
        ),
        "kind": "udp",
        "axes": {
            "ax": {"raw": 0, "invert": False},
            "ay": {"raw": 1, "invert": False},
            "az": {"raw": 2, "invert": False},
        },
        "dead_zone": 0.0,
        "gain": [1.0, 1.0, 1.0],
        "neutral": False,
    },
    "keyboard": {
        "format": FORMAT,
        "name": "keyboard",
        "description": (
            "Keys of the simulator window (right/left or D/A: ax, up/down or W/S: ay, "
            "E/Q: az; space: dead-man, C: clutch); each held key is full deflection."
        ),
        "kind": "keyboard",
        "axes": {
            "ax": {"raw": 0, "invert": False},
            "ay": {"raw": 1, "invert": False},
            "az": {"raw": 2, "invert": False},
        },
        "buttons": {"clutch": 1, "deadman": 0},
        "dead_zone": 0.0,
        "gain": [1.0, 1.0, 1.0],
        "neutral": False,
    },
}


def builtin_profile(kind: str) -> DeviceProfile:
    """The built-in profile of a device kind (equal to ``devices/KIND.yaml``)."""
    return profile_from_doc(BUILTIN_DOCS[kind], f"builtin:{kind}")


def load_profile(path: str | Path, kind: str | None = None) -> DeviceProfile:
    """Read and validate a ``csa.device/1`` profile file.

    Parameters
    ----------
    path : str or Path
    kind : str, optional
        The device kind the profile is used for; a profile of another kind is refused.

    Raises
    ------
    FormatError
        Naming the file and the offending field.
    """
    src = str(path)
    doc = load_yaml(path)
    prof = profile_from_doc(doc, src)
    if kind is not None and prof.kind != kind:
        raise FormatError(
            src, f"profile is for a {prof.kind} device, the device is a {kind}", "kind"
        )
    return prof


def profile_from_doc(doc: Any, src: str) -> DeviceProfile:
    """Validate a parsed profile document."""
    if doc is None:
        raise FormatError(src, "file is empty")
    check_mapping(doc, src, "")
    check_format(doc, src, FORMAT)
    check_keys(doc, src, "", _REQUIRED, _OPTIONAL)
    kind = check_str(doc["kind"], src, "kind", choices=KINDS)
    axes_doc = check_mapping(doc["axes"], src, "axes")
    check_keys(axes_doc, src, "axes", AXIS_NAMES)
    axes = tuple(_axis_map(axes_doc[name], src, join("axes", name), kind) for name in AXIS_NAMES)
    buttons = None
    if doc.get("buttons") is not None:
        bdoc = check_mapping(doc["buttons"], src, "buttons")
        check_keys(bdoc, src, "buttons", (), tuple(BUTTON_ROLES))
        hi = {"keyboard": 1, "udp": 31}.get(kind, GAMEPAD_INDEX_MAX)
        buttons = tuple(
            (role, check_int(bdoc[role], src, join("buttons", role), 0, hi))
            for role in BUTTON_ROLES
            if role in bdoc
        )
    dead_zone = check_float(doc.get("dead_zone", 0.0), src, "dead_zone", 0.0, DEAD_ZONE_MAX)
    gain = _gain(doc.get("gain", 1.0), src)
    neutral = _neutral(doc.get("neutral", False), src)
    n_samples = check_int(
        doc.get("neutral_samples", 20), src, "neutral_samples", 1, NEUTRAL_SAMPLES_MAX
    )
    name = check_str(doc["name"], src, "name") if "name" in doc else Path(src).stem
    desc = doc.get("description", "")
    if not isinstance(desc, str):
        raise FormatError(src, "expected a string", "description")
    return DeviceProfile(
        kind=kind,
        axes=axes,  # type: ignore[arg-type]
        buttons=buttons,
        dead_zone=dead_zone,
        gain=gain,
        neutral=neutral,
        neutral_samples=n_samples,
        name=name,
        description=desc,
        source=src,
    )


def profile_to_doc(prof: DeviceProfile) -> dict[str, Any]:
    """The profile as a plain document (for run logs; loads back to an equal profile)."""
    doc: dict[str, Any] = {"format": FORMAT, "name": prof.name}
    if prof.description:
        doc["description"] = prof.description
    doc["kind"] = prof.kind
    doc["axes"] = {
        name: {"raw": m.raw, "invert": m.invert}
        for name, m in zip(AXIS_NAMES, prof.axes, strict=True)
    }
    if prof.buttons is not None:
        doc["buttons"] = dict(prof.buttons)
    doc["dead_zone"] = prof.dead_zone
    doc["gain"] = list(prof.gain)
    if prof.neutral == "capture":
        doc["neutral"] = True
        doc["neutral_samples"] = prof.neutral_samples
    elif prof.neutral == "zero":
        doc["neutral"] = False
    else:
        doc["neutral"] = list(prof.neutral)
    return doc


def _axis_map(value: Any, src: str, field: str, kind: str) -> AxisMap:
    m = check_mapping(value, src, field)
    check_keys(m, src, field, ("raw",), ("invert",))
    raw_field = join(field, "raw")
    if kind == "spacemouse":
        if not isinstance(m["raw"], str):
            raise FormatError(
                src, f"expected one of {', '.join(SPACEMOUSE_AXES)}; got {m['raw']!r}", raw_field
            )
        raw: int | str = check_str(m["raw"], src, raw_field, choices=SPACEMOUSE_AXES)
    elif kind == "gamepad":
        raw = check_int(m["raw"], src, raw_field, 0, GAMEPAD_INDEX_MAX)
    else:
        raw = check_int(m["raw"], src, raw_field, 0, 2)
    invert = m.get("invert", False)
    if not isinstance(invert, bool):
        raise FormatError(src, f"expected true or false, got {invert!r}", join(field, "invert"))
    return AxisMap(raw=raw, invert=invert)


def _gain(value: Any, src: str) -> tuple[float, float, float]:
    if isinstance(value, list):
        check_list(value, src, "gain")
        if len(value) != 3:
            raise FormatError(src, f"expected 3 gains (ax, ay, az), got {len(value)}", "gain")
        g = [check_float(v, src, f"gain[{i}]", 0.0, GAIN_MAX) for i, v in enumerate(value)]
        return (g[0], g[1], g[2])
    if isinstance(value, Mapping):
        check_keys(value, src, "gain", (), AXIS_NAMES)
        g = [
            check_float(value.get(n, 1.0), src, join("gain", n), 0.0, GAIN_MAX) for n in AXIS_NAMES
        ]
        return (g[0], g[1], g[2])
    g0 = check_float(value, src, "gain", 0.0, GAIN_MAX)
    return (g0, g0, g0)


def _neutral(value: Any, src: str) -> str | tuple[float, float, float]:
    if value is True:
        return "capture"
    if value is False or value is None:
        return "zero"
    if isinstance(value, list):
        if len(value) != 3:
            raise FormatError(
                src, f"expected true, false or 3 offsets [ax, ay, az], got {len(value)}", "neutral"
            )
        o = [check_float(v, src, f"neutral[{i}]", -1.0, 1.0) for i, v in enumerate(value)]
        return (o[0], o[1], o[2])
    raise FormatError(src, f"expected true (capture), false or 3 offsets, got {value!r}", "neutral")


# --- calibration ----------------------------------------------------------------------


def dead_zone_rescale(v: float, dead_zone: float) -> float:
    """Dead zone with rescaling: 0 on [-dz, dz], then linear to +-1 at +-1 (continuous)."""
    a = abs(v)
    if a <= dead_zone:
        return 0.0
    return math.copysign((a - dead_zone) / (1.0 - dead_zone), v)


class Calibrator:
    """Applies a profile to raw readings (steps 1-5 of the module docstring).

    Stateful only for the neutral capture: with ``neutral: true`` the first
    ``neutral_samples`` readings are averaged into the offset and read as zeros.

    Parameters
    ----------
    profile : DeviceProfile
    """

    def __init__(self, profile: DeviceProfile):
        self.profile = profile
        self._sign = tuple(-1.0 if m.invert else 1.0 for m in profile.axes)
        self._keys = tuple(m.raw for m in profile.axes)
        self._sum = [0.0, 0.0, 0.0]
        self._count = 0
        if profile.neutral == "capture":
            self.neutral: tuple[float, float, float] | None = None
        elif profile.neutral == "zero":
            self.neutral = (0.0, 0.0, 0.0)
        else:
            self.neutral = profile.neutral  # type: ignore[assignment]

    def select(self, raw: Sequence[float] | Mapping[str, float]) -> tuple[float, float, float]:
        """Step 1: the three mapped, inverted raw values."""
        k, s = self._keys, self._sign
        return (s[0] * raw[k[0]], s[1] * raw[k[1]], s[2] * raw[k[2]])  # type: ignore[index]

    def __call__(self, raw: Sequence[float] | Mapping[str, float]) -> tuple[float, float, float]:
        """Calibrated axes for one raw reading (indexable by the profile's raw keys)."""
        v = self.select(raw)
        if self.neutral is None:
            for i in range(3):
                self._sum[i] += v[i]
            self._count += 1
            if self._count >= self.profile.neutral_samples:
                n = float(self._count)
                self.neutral = (self._sum[0] / n, self._sum[1] / n, self._sum[2] / n)
            return (0.0, 0.0, 0.0)
        n0, dz, g = self.neutral, self.profile.dead_zone, self.profile.gain
        return (
            clip_unit(g[0] * dead_zone_rescale(v[0] - n0[0], dz)),
            clip_unit(g[1] * dead_zone_rescale(v[1] - n0[1], dz)),
            clip_unit(g[2] * dead_zone_rescale(v[2] - n0[2], dz)),
        )

    def buttons(self, pressed: Sequence[int] | None = None, raw_mask: int = 0) -> int:
        """The buttons bitmask: mapped roles from per-button states ``pressed``, or, for a
        profile without a ``buttons`` mapping, ``raw_mask`` passed through."""
        roles = self.profile.buttons
        if roles is None:
            return raw_mask
        out = 0
        if pressed is not None:
            for role, idx in roles:
                if idx < len(pressed) and pressed[idx]:
                    out |= BUTTON_ROLES[role]
        else:
            for role, idx in roles:
                if raw_mask >> idx & 1:
                    out |= BUTTON_ROLES[role]
        return out
