"""The study file's optional ``session:`` section: how ``csa study session`` runs a real
participant (docs/study.md, docs/formats.md).

It names the live device and the session's protocol (practice runs, NASA-TLX, when the
pairwise comparisons are asked). It is not part of what the simulated runs are: a study
directory's hash leaves it out, so the device's address can change between sessions.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..core.constants import MAX_WATCHDOG_S
from ..errors import FormatError
from ..files.fields import check_float, check_keys, check_mapping, check_path, check_str, join

_OPTIONAL = ("profile", "watchdog", "deadman", "practice", "tlx", "pairwise", "traces", "gui")


@dataclass(frozen=True)
class SessionSpec:
    """A validated ``session:`` section.

    Attributes
    ----------
    device : str
        The live device (``csa run --device``: ``udp://HOST:PORT``, ``gamepad[:N]``,
        ``spacemouse``, ``sine``, ``trace:FILE``) of the conditions a live device drives.
    profile : Path or None
        A ``csa.device/1`` profile.
    watchdog : float
        s, the stale-input timeout.
    deadman : bool
    gui : bool
        The runs in pybullet's window (``csa run --gui``; the ``keyboard`` device reads
        its keys there).
    practice : bool
        One practice run before each condition block (of the block's first task).
    tlx : bool
        NASA-TLX after each condition block, one page per task of the block.
    pairwise : str
        ``per_participant`` | ``per_condition`` | ``none``.
    traces : Path or None
        Folder of position traces, ``NAME.csv`` per run, for the conditions no live
        device drives (manual, divisible: a hand tracker's recording).
    """

    device: str
    profile: Path | None
    watchdog: float
    deadman: bool
    gui: bool
    practice: bool
    tlx: bool
    pairwise: str
    traces: Path | None


def load_session(doc, src: str, base: Path, conditions: tuple) -> SessionSpec:
    """Check the ``session:`` mapping (``conditions``: the study's)."""
    from .. import conditions as registry
    from ..tlx.form import PAIRWISE

    check_mapping(doc, src, "session")
    check_keys(doc, src, "session", ("device",), _OPTIONAL)
    device = check_str(doc["device"], src, "session.device")
    profile = doc.get("profile")
    if profile is not None:
        profile = base / check_path(profile, src, "session.profile")
        if not profile.is_file():
            raise FormatError(src, f"no such file: {profile}", "session.profile")
    watchdog = check_float(doc.get("watchdog", 0.1), src, "session.watchdog", 0.0,
                           MAX_WATCHDOG_S, lo_open=True)  # fmt: skip
    flags = {}
    for k, default in (("deadman", False), ("gui", False), ("practice", False), ("tlx", True)):
        v = doc.get(k, default)
        if not isinstance(v, bool):
            raise FormatError(src, f"expected true or false, got {v!r}", join("session", k))
        flags[k] = v
    pairwise = check_str(doc.get("pairwise", "per_participant"), src, "session.pairwise",
                         PAIRWISE)  # fmt: skip
    traces = doc.get("traces")
    if traces is not None:
        traces = base / check_path(traces, src, "session.traces")
        if not traces.is_dir():
            raise FormatError(src, f"no such folder: {traces}", "session.traces")
    offline = [c for c in conditions if not registry.condition_class(c).live]
    if offline and traces is None:
        raise FormatError(
            src, f"no live device drives the {', '.join(offline)} condition(s): give "
            "'traces:', a folder of their runs' position traces (NAME.csv)", "session",
        )  # fmt: skip
    if device == "keyboard" and not flags["gui"]:
        raise FormatError(src, "the keyboard device reads its keys in the --gui window: "
                          "set 'gui: true'", "session.device")  # fmt: skip
    return SessionSpec(device, profile, watchdog, flags["deadman"], flags["gui"],
                       flags["practice"], flags["tlx"], pairwise, traces)  # fmt: skip
