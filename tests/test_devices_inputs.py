"""Local devices: gamepad (fake seam and SDL's virtual joystick through real pygame),
SpaceMouse (pyspacemouse's parser with a fake HID device), keyboard, open_device."""

from __future__ import annotations

import sys

import pytest

from csa_cli.devices.base import BUTTON_CLUTCH, BUTTON_DEADMAN
from csa_cli.devices.gamepad import GamepadSource, parse_index
from csa_cli.devices.keyboard import KEY_LEFT, KEY_RIGHT, KEY_SPACE, KeyboardSource
from csa_cli.devices.profile import builtin_profile, profile_from_doc
from csa_cli.devices.registry import device_kind, open_device
from csa_cli.devices.signals import SineSource
from csa_cli.devices.spacemouse import SpaceMouseSource
from csa_cli.devices.trace import MAGIC_LINE, TraceSource
from csa_cli.devices.udp import UdpSource
from csa_cli.errors import CsaError, FormatError


class FakeJoystick:
    def __init__(self, n_axes=6, n_buttons=12, name="Fake Pad"):
        self.axes = [0.0] * n_axes
        self.pressed = [0] * n_buttons
        self.name = name
        self.unplugged = False

    def get_name(self):
        return self.name

    def get_numaxes(self):
        return len(self.axes)

    def get_numbuttons(self):
        return len(self.pressed)

    def get_axis(self, i):
        if self.unplugged:
            raise RuntimeError("Joystick not initialized")
        return self.axes[i]

    def get_button(self, i):
        return self.pressed[i]


class FakeBackend:
    def __init__(self, *joysticks):
        self.joysticks = list(joysticks)
        self.pumps = 0

    def pump(self):
        self.pumps += 1

    def names(self):
        return [j.name for j in self.joysticks]

    def open(self, index):
        return self.joysticks[index]


def pad_profile(**over):
    d = {
        "format": "csa.device/1",
        "kind": "gamepad",
        "axes": {"ax": {"raw": 0}, "ay": {"raw": 1, "invert": True}, "az": {"raw": 4}},
        "buttons": {"clutch": 4, "deadman": 5},
    }
    d.update(over)
    return profile_from_doc(d, "pad.yaml")


def test_gamepad_maps_inverts_and_reads_buttons_through_the_seam():
    js = FakeJoystick()
    be = FakeBackend(FakeJoystick(name="Other"), js)
    src = GamepadSource("gamepad:1", pad_profile(dead_zone=0.2), backend=be)
    js.axes[:5] = [0.6, 0.6, 0.9, 0.0, -1.0]
    js.pressed[5] = 1
    s = src.read(0.0)
    assert s.axes == pytest.approx((0.5, -0.5, -1.0)) and s.buttons == BUTTON_DEADMAN
    assert s.seq == 0 and not s.stale and be.pumps >= 1
    js.axes[0] = 0.1  # inside the dead zone
    js.pressed[4], js.pressed[5] = 1, 0
    s = src.read(0.001)
    assert s.axes[0] == 0.0 and s.buttons == BUTTON_CLUTCH and s.seq == 1
    info = src.info()
    assert info["kind"] == "gamepad" and info["device"] == "Fake Pad"
    assert info["profile"]["dead_zone"] == 0.2 and info["counters"]["reads"] == 2


def test_gamepad_neutral_capture_with_the_builtin_profile():
    js = FakeJoystick()
    src = GamepadSource("gamepad", backend=FakeBackend(js))
    js.axes[0], js.axes[1], js.axes[4] = 0.04, -0.02, 0.0
    for k in range(20):
        assert src.read(k * 1e-3).axes == (0.0, 0.0, 0.0)
    assert src.info()["neutral"] == pytest.approx([0.04, 0.02, 0.0])
    js.axes[0] = 1.0
    assert src.read(0.1).axes[0] == pytest.approx((0.96 - 0.1) / 0.9)


def test_gamepad_absent_index_lists_the_joysticks_found():
    with pytest.raises(CsaError) as exc:
        GamepadSource("gamepad:2", backend=FakeBackend(FakeJoystick(name="Pad A")))
    assert exc.value.source == "gamepad:2" and "joysticks found: 0: Pad A" in exc.value.message
    with pytest.raises(CsaError, match="no joystick found"):
        GamepadSource("gamepad", backend=FakeBackend())
    with pytest.raises(CsaError, match="gamepad:INDEX"):
        parse_index("gamepad:x", "gamepad")


def test_gamepad_profile_naming_a_missing_axis_or_button_is_refused():
    with pytest.raises(CsaError) as exc:
        GamepadSource("gamepad", pad_profile(), backend=FakeBackend(FakeJoystick(n_axes=4)))
    assert exc.value.field == "axes.az.raw" and "has 4 axes" in exc.value.message
    with pytest.raises(CsaError) as exc:
        GamepadSource("gamepad", pad_profile(), backend=FakeBackend(FakeJoystick(n_buttons=5)))
    assert exc.value.field == "buttons.deadman"


def test_gamepad_unplugged_mid_run_goes_stale_and_never_raises():
    js = FakeJoystick()
    src = GamepadSource("gamepad", pad_profile(), backend=FakeBackend(js))
    js.axes[0] = 0.5
    assert src.read(0.0).axes[0] == 0.5
    js.unplugged = True
    s = src.read(0.001)
    assert s.stale and src.info()["counters"]["errors"] == 1


def test_missing_pygame_gives_an_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)
    with pytest.raises(CsaError) as exc:
        GamepadSource("gamepad")
    assert "pip install 'csa[devices]'" in exc.value.message


@pytest.fixture
def virtual_pad(monkeypatch):
    pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_AUDIODRIVER", "dummy")
    from csa_cli.devices.gamepad import PygameBackend
    from csa_cli.devices.sdl_virtual import VirtualJoystick

    backend = PygameBackend()
    vj = VirtualJoystick(n_axes=6, n_buttons=12)
    yield backend, vj
    vj.close()


def q(v):
    """The value pygame reports for an axis set to v (int16 / 32768)."""
    return max(-32768, min(32767, round(v * 32768))) / 32768


def test_real_pygame_path_with_sdl_virtual_joystick(virtual_pad):
    backend, vj = virtual_pad
    assert "Virtual" in backend.names()[vj.index]
    src = GamepadSource(f"gamepad:{vj.index}", builtin_profile("gamepad"), backend=backend)
    vj.set_axis(0, 0.05)  # the stick rests a little off centre
    vj.set_axis(1, -0.03)
    vj.set_axis(4, 0.0)  # axis 4 is the right stick's y in the profile (Linux evdev order)
    for k in range(20):  # neutral capture
        assert src.read(k * 1e-3).axes == (0.0, 0.0, 0.0)
    assert src.info()["neutral"] == pytest.approx([q(0.05), -q(-0.03), 0.0])
    vj.set_axis(0, 0.6)
    vj.set_axis(1, -1.0)  # stick fully up -> +ay
    vj.set_axis(4, 0.5)  # right stick down -> -az
    vj.set_button(5, True)  # RB: dead-man
    s = src.read(0.1)
    assert s.axes[0] == pytest.approx(((q(0.6) - q(0.05)) - 0.1) / 0.9, abs=1e-12)
    assert s.axes[1] == pytest.approx(min(1.0, ((1.0 + q(-0.03)) - 0.1) / 0.9), abs=1e-12)
    assert s.axes[2] == pytest.approx(-((q(0.5) - 0.1) / 0.9), abs=1e-12)
    assert s.buttons == BUTTON_DEADMAN
    vj.set_button(5, False)
    vj.set_button(4, True)
    vj.set_axis(0, 0.0)
    s = src.read(0.2)
    assert s.buttons == BUTTON_CLUTCH and s.axes[0] == 0.0
    with pytest.raises(CsaError, match="Virtual"):
        GamepadSource(f"gamepad:{vj.index + 5}", backend=backend)
    src.close()


def test_open_device_gamepad_with_the_real_backend(virtual_pad):
    backend, vj = virtual_pad
    with open_device(f"gamepad:{vj.index}", backend=backend) as src:
        assert src.info()["device"].startswith("Virtual")


# --- SpaceMouse -----------------------------------------------------------------------


class FakeHID:
    """A HID device that returns queued reports, then nothing (non-blocking)."""

    def __init__(self):
        self.reports: list[bytes] = []
        self.closed = False

    def read(self, size):
        return self.reports.pop(0)[:size] if self.reports else b""

    def close(self):
        self.closed = True


def le16(v):
    return [v & 0xFF, (v >> 8) & 0xFF]


def navigator():
    pyspacemouse = pytest.importorskip("pyspacemouse")
    spec = pyspacemouse.apply_axis_convention(
        pyspacemouse.get_device_specs()["SpaceNavigator"], pyspacemouse.AxisConvention.HID_Z_UP
    )
    hid = FakeHID()
    return pyspacemouse.SpaceMouseDevice(info=spec, device=hid), hid


def test_spacemouse_parses_hid_reports_through_pyspacemouse():
    dev, hid = navigator()
    src = SpaceMouseSource("spacemouse", device=dev)
    assert src.read(0.0).axes == (0.0, 0.0, 0.0)
    # channel 1: x, y, z (HID: +y toward the user, +z down; z-up convention flips them)
    hid.reports.append(bytes([1, *le16(175), *le16(-350 & 0xFFFF), *le16(700)]))
    hid.reports.append(bytes([2, *le16(350), *le16(350), *le16(350)]))  # rotations: unused
    hid.reports.append(bytes([3, 0b10]))  # right button: dead-man
    s = src.read(0.001)
    dz = 0.05
    assert s.axes == pytest.approx(((0.5 - dz) / (1 - dz), 1.0, -1.0))
    assert s.buttons == BUTTON_DEADMAN and src.reports == 3
    s2 = src.read(0.002)  # no new report: the device has not moved
    assert s2.axes == s.axes and src.reports == 3
    hid.reports += [bytes([1, *le16(0), *le16(0), *le16(35)]), bytes([3, 0b01])]
    s3 = src.read(0.003)
    assert s3.axes == pytest.approx((0.0, 0.0, -(0.1 - dz) / (1 - dz)))
    assert s3.buttons == BUTTON_CLUTCH
    src.close()
    assert hid.closed


class FakeState:
    def __init__(self):
        self.t, self.x, self.y, self.z = -1.0, 0.0, 0.0, 0.0
        self.roll = self.pitch = self.yaw = 0.0
        self.buttons = [0, 0]


class FakeMouse:
    """A look-alike of pyspacemouse's device (no pyspacemouse needed)."""

    def __init__(self):
        self.state = FakeState()
        self.queue: list[dict] = []

    def read(self):
        if self.queue:
            for k, v in self.queue.pop(0).items():
                setattr(self.state, k, v)
            self.state.t += 1.0
        return self.state

    def close(self):
        pass


def test_spacemouse_maps_only_the_profile_axes_and_survives_errors():
    mouse = FakeMouse()
    prof = profile_from_doc(
        {
            "format": "csa.device/1",
            "kind": "spacemouse",
            "axes": {"ax": {"raw": "yaw"}, "ay": {"raw": "x", "invert": True}, "az": {"raw": "z"}},
        },
        "sm.yaml",
    )
    src = SpaceMouseSource("spacemouse:0", prof, device=mouse)
    mouse.queue += [{"x": 0.3, "yaw": 0.2, "roll": 0.9}, {"z": -0.4}]
    assert src.read(0.0).axes == pytest.approx((0.2, -0.3, -0.4))
    assert src.info()["counters"]["reports"] == 2
    mouse.read = None  # the device vanished
    assert src.read(0.1).stale and src.info()["counters"]["errors"] == 1


# --- keyboard -------------------------------------------------------------------------


def test_keyboard_keys_drive_axes_opposites_cancel_and_space_is_the_deadman():
    keys: dict[int, int] = {}
    src = KeyboardSource(lambda: keys)
    assert src.read(0.0).axes == (0.0, 0.0, 0.0)
    keys.update({KEY_RIGHT: 1, ord("w"): 1, ord("Q"): 3, KEY_SPACE: 1})
    s = src.read(0.001)
    assert s.axes == (1.0, 1.0, -1.0) and s.buttons == BUTTON_DEADMAN
    keys.clear()
    keys.update({KEY_RIGHT: 1, KEY_LEFT: 1, ord("c"): 2})  # 2: pressed since the last poll
    s = src.read(0.002)
    assert s.axes == (0.0, 0.0, 0.0) and s.buttons == BUTTON_CLUTCH
    keys.clear()
    keys.update({ord("a"): 4})  # released: not held
    assert src.read(0.003).axes == (0.0, 0.0, 0.0)
    half = profile_from_doc(
        {
            "format": "csa.device/1",
            "kind": "keyboard",
            "axes": {"ax": {"raw": 0}, "ay": {"raw": 1}, "az": {"raw": 2}},
            "gain": 0.25,
        },
        "kb.yaml",
    )
    keys.update({ord("d"): 1})
    assert KeyboardSource(lambda: keys, half).read(0.0).axes == (0.25, 0.0, 0.0)


# --- open_device ----------------------------------------------------------------------


def test_open_device_parses_every_spec_form(tmp_path):
    trace = tmp_path / "in.csv"
    trace.write_text(f"{MAGIC_LINE}\nt,ax,ay,az\n0,0.5,0,0\n")
    with open_device(f"trace:{trace}") as src:
        assert isinstance(src, TraceSource) and src.read(0.0).axes == (0.5, 0.0, 0.0)
    with open_device("udp://127.0.0.1:0", timeout=0.25) as src:
        assert isinstance(src, UdpSource) and src.timeout == 0.25
        assert src.info()["profile"]["name"] == "udp"
    with open_device("sine:2") as src:
        assert isinstance(src, SineSource) and src.frequency == 2.0
    kb = open_device("keyboard", poll_keys=lambda: {KEY_RIGHT: 1})
    assert kb.read(0.0).axes == (1.0, 0.0, 0.0)
    pad = open_device("gamepad", backend=FakeBackend(FakeJoystick()))
    assert pad.info()["profile"]["name"] == "gamepad"
    assert device_kind("spacemouse:3") == "spacemouse"


def test_open_device_errors(tmp_path):
    with pytest.raises(CsaError) as exc:
        open_device("omega3")
    assert exc.value.source == "omega3" and "udp://HOST:PORT" in exc.value.message
    with pytest.raises(CsaError, match="csa run --gui"):
        open_device("keyboard")
    with pytest.raises(CsaError, match="trace:FILE"):
        open_device("trace:")
    with pytest.raises(FormatError, match="file not found"):
        open_device(f"trace:{tmp_path / 'none.csv'}")
    with pytest.raises(CsaError, match="sine:FREQ"):
        open_device("sine:fast")
    with pytest.raises(CsaError, match="takes no device profile"):
        open_device("sine", profile="devices/udp.yaml")
    with pytest.raises(FormatError, match="not udp"):
        open_device("udp://127.0.0.1:0", profile=builtin_profile("gamepad"))
    pad = tmp_path / "pad.yaml"
    pad.write_text("format: csa.device/1\nkind: gamepad\naxes: {ax: {raw: 0}}\n")
    with pytest.raises(FormatError) as exc:
        open_device("gamepad", profile=pad, backend=FakeBackend(FakeJoystick()))
    assert exc.value.source == str(pad) and exc.value.field == "axes.ay"
