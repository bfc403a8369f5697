"""csa.device/1 profiles: validation, the shipped files, and calibration properties."""

from __future__ import annotations

import dataclasses

import pytest
import yaml
from conftest import ROOT
from hypothesis import given, settings
from hypothesis import strategies as st

from csa_cli.devices.base import BUTTON_CLUTCH, BUTTON_DEADMAN
from csa_cli.devices.profile import (
    BUILTIN_DOCS,
    KINDS,
    Calibrator,
    builtin_profile,
    dead_zone_rescale,
    load_profile,
    profile_from_doc,
    profile_to_doc,
)
from csa_cli.errors import FormatError


def doc(**over):
    d = {
        "format": "csa.device/1",
        "kind": "gamepad",
        "axes": {"ax": {"raw": 0}, "ay": {"raw": 1, "invert": True}, "az": {"raw": 3}},
    }
    d.update(over)
    return d


@pytest.mark.parametrize("kind", KINDS)
def test_shipped_profile_files_equal_the_builtin_profiles(kind):
    path = ROOT / "devices" / f"{kind}.yaml"
    shipped = load_profile(path, kind=kind)
    assert dataclasses.replace(shipped, source="") == dataclasses.replace(
        builtin_profile(kind), source=""
    )
    # and the document form round-trips
    again = profile_from_doc(profile_to_doc(shipped), "again")
    assert dataclasses.replace(again, source="") == dataclasses.replace(shipped, source="")


def test_defaults_when_optional_fields_are_absent():
    p = profile_from_doc(doc(), "p.yaml")
    assert p.dead_zone == 0.0 and p.gain == (1.0, 1.0, 1.0) and p.neutral == "zero"
    assert p.buttons is None and p.name == "p" and p.axes[1].invert is True
    assert profile_from_doc(doc(gain=2.0), "p").gain == (2.0, 2.0, 2.0)
    assert profile_from_doc(doc(gain={"az": 0.5}), "p").gain == (1.0, 1.0, 0.5)
    assert profile_from_doc(doc(neutral=[0.1, 0, -0.1]), "p").neutral == (0.1, 0.0, -0.1)
    assert profile_from_doc(doc(neutral=True), "p").neutral == "capture"


@pytest.mark.parametrize(
    "over, field, what",
    [
        ({"format": "csa.device/2"}, "format", "unsupported version"),
        ({"format": "csa.trace/1"}, "format", "expected 'csa.device/1'"),
        ({"kind": "omega"}, "kind", "expected one of gamepad"),
        ({"dead_zone": 0.6}, "dead_zone", "<= 0.5"),
        ({"dead_zone": -0.1}, "dead_zone", ">= 0"),
        ({"dead_zone": "big"}, "dead_zone", "expected a number"),
        ({"gain": [1, 2]}, "gain", "expected 3 gains"),
        ({"gain": [1, -1, 1]}, "gain[1]", ">= 0"),
        ({"gain": {"aw": 1}}, "gain.aw", "unknown field"),
        ({"neutral": "yes"}, "neutral", "expected true"),
        ({"neutral": [0, 0]}, "neutral", "3 offsets"),
        ({"neutral": [0, 2, 0]}, "neutral[1]", "<= 1"),
        ({"neutral_samples": 0}, "neutral_samples", ">= 1"),
        ({"buttons": {"fire": 1}}, "buttons.fire", "unknown field"),
        ({"buttons": {"deadman": -1}}, "buttons.deadman", ">= 0"),
        ({"axes": {"ax": {"raw": 0}, "ay": {"raw": 1}}}, "axes.az", "missing required"),
        ({"axes": {"ax": {"raw": 0}, "ay": {"raw": 1}, "az": {}}}, "axes.az.raw", "missing"),
        ({"axes": {"ax": {"raw": "x"}, "ay": {"raw": 1}, "az": {"raw": 2}}}, "axes.ax.raw", ""),
        (
            {"axes": {"ax": {"raw": 0, "invert": "no"}, "ay": {"raw": 1}, "az": {"raw": 2}}},
            "axes.ax.invert",
            "true or false",
        ),
        ({"colour": "red"}, "colour", "unknown field"),
    ],
)
def test_bad_profiles_name_the_field(over, field, what):
    with pytest.raises(FormatError) as exc:
        profile_from_doc(doc(**over), "bad.yaml")
    assert exc.value.source == "bad.yaml" and exc.value.field == field
    assert what in exc.value.message


def test_raw_axis_rules_depend_on_the_kind():
    sm = {"ax": {"raw": "x"}, "ay": {"raw": "yaw"}, "az": {"raw": "z"}}
    assert profile_from_doc(doc(kind="spacemouse", axes=sm), "p").axes[1].raw == "yaw"
    with pytest.raises(FormatError, match="expected one of x, y, z"):
        profile_from_doc(doc(kind="spacemouse"), "p")  # integer raw axes
    with pytest.raises(FormatError, match="<= 2") as exc:
        profile_from_doc(doc(kind="udp"), "p")  # raw 3 on a 3-axis stream
    assert exc.value.field == "axes.az.raw"


def test_load_profile_file_errors_and_kind_mismatch(tmp_path):
    path = tmp_path / "pad.yaml"
    path.write_text(yaml.safe_dump(doc()))
    assert load_profile(path).kind == "gamepad"
    with pytest.raises(FormatError, match="for a gamepad device, the device is a udp"):
        load_profile(path, kind="udp")
    (tmp_path / "empty.yaml").write_text("")
    with pytest.raises(FormatError, match="file is empty"):
        load_profile(tmp_path / "empty.yaml")
    with pytest.raises(FormatError, match="file not found"):
        load_profile(tmp_path / "nope.yaml")


def test_calibration_order_invert_neutral_dead_zone_gain_clip():
    p = profile_from_doc(doc(dead_zone=0.2, gain=[1, 2, 1], neutral=[0.1, 0, 0]), "p")
    cal = Calibrator(p)
    # ax: 0.6 - 0.1 = 0.5 -> (0.5 - 0.2) / 0.8 = 0.375
    # ay: raw 1 inverted: -(-0.6) = 0.6 -> 0.5, gain 2 -> 1.0
    # az: raw 3 = 0.15 -> inside the dead zone -> 0
    out = cal([0.6, -0.6, 9.0, 0.15])
    assert out == pytest.approx((0.375, 1.0, 0.0), abs=1e-15)
    assert cal([1.0, -1.0, 0.0, -1.0])[1] == 1.0  # 2 * 1.0 clipped to 1


def test_neutral_capture_averages_the_first_samples_and_reads_zero_meanwhile():
    p = profile_from_doc(doc(neutral=True, neutral_samples=4), "p")
    cal = Calibrator(p)
    raws = [[0.1, -0.2, 0, 0.0], [0.3, -0.2, 0, 0.2], [0.1, -0.2, 0, 0.0], [0.3, -0.2, 0, 0.2]]
    for r in raws:
        assert cal(r) == (0.0, 0.0, 0.0)
        assert (cal.neutral is None) == (r is not raws[-1])
    assert cal.neutral == pytest.approx((0.2, 0.2, 0.1))
    assert cal([0.2, -0.2, 0, 0.1]) == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)
    assert cal([0.7, -0.2, 0, 0.1])[0] == pytest.approx(0.5)


def test_buttons_map_roles_to_bits_or_pass_the_raw_mask_through():
    cal = Calibrator(profile_from_doc(doc(buttons={"clutch": 4, "deadman": 5}), "p"))
    assert cal.buttons([0, 0, 0, 0, 1, 0]) == BUTTON_CLUTCH
    assert cal.buttons([0, 0, 0, 0, 1, 1]) == BUTTON_CLUTCH | BUTTON_DEADMAN
    assert cal.buttons([1, 1]) == 0  # too few buttons reported: nothing pressed
    assert cal.buttons(raw_mask=1 << 5) == BUTTON_DEADMAN
    passthrough = Calibrator(builtin_profile("udp"))
    assert passthrough.buttons(raw_mask=0b1011) == 0b1011


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.floats(-3, 3), st.floats(0.0, 0.5))
def test_dead_zone_is_odd_monotone_continuous_and_exact_at_edge_and_full(v, dz):
    out = dead_zone_rescale(v, dz)
    assert out == -dead_zone_rescale(-v, dz)
    assert dead_zone_rescale(dz, dz) == 0.0 and dead_zone_rescale(1.0, dz) == 1.0
    if abs(v) <= dz:
        assert out == 0.0
    # Lipschitz with constant 1 / (1 - dz): continuous at the edge
    eps = 1e-6
    assert abs(dead_zone_rescale(v + eps, dz) - out) <= eps / (1 - dz) + 1e-12
    assert dead_zone_rescale(v + eps, dz) >= out


@settings(max_examples=200, deadline=None, derandomize=True)
@given(
    st.lists(st.floats(-5, 5), min_size=4, max_size=4),
    st.floats(0, 0.5),
    st.lists(st.floats(0, 100), min_size=3, max_size=3),
    st.lists(st.floats(-1, 1), min_size=3, max_size=3),
)
def test_calibrated_output_is_always_within_unit_range(raw, dz, gain, neutral):
    cal = Calibrator(profile_from_doc(doc(dead_zone=dz, gain=gain, neutral=neutral), "p"))
    assert all(-1.0 <= v <= 1.0 for v in cal(raw))


def test_builtin_docs_are_valid_for_every_kind():
    assert set(BUILTIN_DOCS) == set(KINDS)
