"""How a run is made: :class:`RunOptions` (everything goes into the run's logs) and
:func:`check_options`, the checks ``csa run`` makes before anything is read or written.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field

from ..core.constants import MAX_WATCHDOG_S
from ..errors import CsaError, shown
from ..logs.viewer import viewer_address
from ..operators.baseline import BaselineExpertConfig
from ..operators.expert import ExpertConfig

#: Where a run writes its logs (RunOptions.log_writer, ``csa run --log-writer``).
LOG_WRITERS = ("auto", "process", "inline")


@dataclass(frozen=True)
class RunOptions:
    """How a run is made (all of it goes into the logs).

    Attributes
    ----------
    condition : str
        corrective | divisible | manual.
    trace : str or None
        A ``csa.trace/1`` input file (replayed at the control rate).
    operator : str or None
        ``expert``: the simulated expert (writes its input as a trace).
    expert : ExpertConfig
    baseline : BaselineExpertConfig
        The divisible and manual conditions' simulated operators beyond ``expert``
        (their motor models, waits and device handling).
    strict : bool
        Refuse (rather than clip) trace values outside [-1, 1].
    gui : bool
        pybullet GUI instead of DIRECT.
    formats : tuple
        Logs to write ("mcap", "rrd", "ros2"); empty for none.
    participant : str, optional
        A label for the report.
    trial : int
        The trial (>= 1): a label for the report, and with ``variability_seed`` what
        draws the task's declared variability (:func:`csa_cli.core.variability.draw`).
    variability_seed : int
        The variability draw's seed (>= 0).
    progress : bool
        A progress line on stderr.
    until : float, optional
        Stop after this much run time (s); the summary's status says ``cut``.
    device : str, optional
        A live device (``udp://HOST:PORT``, ``gamepad[:N]``, ``spacemouse``,
        ``keyboard``): the loop is paced to wall-clock time at the control rate, input
        older than ``watchdog`` seconds counts as zero, and everything received is
        written to ``input.csv`` (replayable with ``--trace``).
    profile : str, optional
        Device profile (``csa.device/1``).
    watchdog : float
        s: stale-input timeout of a live device.
    deadman : bool
        Live device: no correction, and a paused phase, unless the dead-man button
        (bit 1) is held.
    rerun : str, optional
        Also stream the run to a Rerun viewer: ``spawn`` (start one, where the viewer
        is installed) or a ``rerun+http://HOST:PORT/proxy`` URL to connect to.
    log_writer : str
        Where the logs are encoded and written (:data:`LOG_WRITERS`, see
        :func:`logs_inline`): ``process``, a writer process of their own beside the
        loop; ``inline``, the loop's own process, a block at a time (recorded runs
        only); ``auto`` (default), inline when this process may use one CPU only,
        else a process. The logs are the same bytes either way.
    jit : str
        Whether the tick runs compiled (:data:`JIT_CHOICES`, see :func:`jit_wanted`):
        ``on``, compiled by numba (loaded from its cache); ``off``, interpreted (numba
        is not imported: a smaller, quicker start, ticks 5 to 10 times slower; refused
        with a live device);
        ``auto`` (default), off for a short recorded run (:data:`SHORT_RUN_TICKS`),
        else on. The commands, scores and logs are the same bits either way.
    """

    condition: str = "corrective"
    trace: str | None = None
    operator: str | None = None
    expert: ExpertConfig = field(default_factory=ExpertConfig)
    baseline: BaselineExpertConfig = field(default_factory=BaselineExpertConfig)
    strict: bool = False
    gui: bool = False
    formats: tuple = ("mcap", "rrd")
    participant: str | None = None
    trial: int = 1
    variability_seed: int = 0
    progress: bool = False
    until: float | None = None
    device: str | None = None
    profile: str | None = None
    watchdog: float = 0.1
    deadman: bool = False
    rerun: str | None = None
    log_writer: str = "auto"
    jit: str = "auto"


#: The values of ``RunOptions.jit`` (``--jit``).
JIT_CHOICES = ("auto", "on", "off")
#: The longest run (ticks: ``--until`` times the control rate) that ``--jit auto`` runs
#: interpreted: compiling costs a run 0.2 to 0.7 s and about 105 MB at its start and saves
#: 0.6 to 1.0 ms a tick, so it pays from 280 to 1190 ticks on (median about 600), by task
#: and condition (decision 0036).
SHORT_RUN_TICKS = 500


def jit_wanted(opts: RunOptions, control_rate: float) -> bool:
    """Whether a run asks for its tick compiled (``RunOptions.jit``): ``on`` and
    ``off`` as given; ``auto``, compiled unless the run is recorded (no live device),
    headless and cut by ``--until`` to at most :data:`SHORT_RUN_TICKS` ticks. (A process
    that has compiled already keeps its compiled code: :func:`csa_cli.accel.choose`.)"""
    if opts.jit != "auto":
        return opts.jit == "on"
    if opts.device is not None or opts.gui or opts.until is None:
        return True
    return opts.until * control_rate > SHORT_RUN_TICKS


def logs_inline(opts: RunOptions) -> bool:
    """Whether a run writes its logs in its own process (see ``RunOptions.log_writer``).

    A writer process costs the loop only the packing of each tick when it has a CPU of
    its own. On the loop's one CPU the writing costs about the same wherever it runs,
    and the process's start (a second interpreter, its imports) competes with the
    run's set-up: 40 s layup replays pinned to one CPU took 4.49 s inline against 4.85 s
    with a writer process (median of six; docs/run.md). A live run never writes
    inline: a block's write (several ms) would make its ticks late.
    """
    if opts.log_writer != "auto":
        return opts.log_writer == "inline"
    if opts.device is not None:
        return False
    return usable_cpus() < 2


def usable_cpus() -> int:
    """The CPUs this process may run on (its affinity where the OS tells it)."""
    affinity = getattr(os, "sched_getaffinity", None)
    return len(affinity(0)) if affinity is not None else (os.cpu_count() or 1)


#: s, the largest --reaction-delay of the simulated expert (its delay line holds that
#: many ticks of observations)
MAX_REACTION_DELAY_S = 10.0
#: The largest --noise (standard deviation, device units: the axes span [-1, 1]) and
#: --gain of the simulated expert; beyond, its input is only ever clipped to the limits.
MAX_NOISE = 1.0
MAX_GAIN = 100.0


def check_options(opts: RunOptions) -> None:
    """Refuse options that cannot make a run (CsaError naming the option)."""
    from .. import conditions

    if opts.condition not in conditions.names():
        raise CsaError("--condition", f"expected one of {', '.join(conditions.names())}")
    given = [x for x in (opts.trace, opts.operator, opts.device) if x is not None]
    if len(given) != 1:
        raise CsaError(
            "csa run", "give exactly one of --trace FILE, --operator expert or --device DEV"
        )
    if opts.operator not in (None, "expert"):
        raise CsaError("--operator", f"expected 'expert', got '{opts.operator}'")
    live = [n for n in conditions.names() if conditions.condition_class(n).live]
    if opts.device is not None and opts.condition not in live:
        raise CsaError(
            "--device",
            f"a live device drives the {', '.join(live)} condition only, not "
            f"'{opts.condition}' (the baselines replay recorded position traces: --trace FILE)",
        )
    if opts.log_writer not in LOG_WRITERS:
        raise CsaError(
            "--log-writer", f"expected one of {', '.join(LOG_WRITERS)}, got '{opts.log_writer}'"
        )
    if opts.log_writer == "inline" and opts.device is not None:
        raise CsaError(
            "--log-writer",
            "a live run writes its logs in a writer process: a block written inline "
            "(several ms) would make its ticks late",
        )
    if opts.jit not in JIT_CHOICES:
        raise CsaError("--jit", f"expected one of {', '.join(JIT_CHOICES)}, got '{opts.jit}'")
    if opts.jit == "off" and opts.device is not None:
        raise CsaError(
            "--jit",
            "a live run needs the compiled tick: interpreted, a tick takes most of the "
            "1 kHz period or more, and the ticks would be late",
        )
    if opts.gui and sys.platform.startswith("linux"):
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
            # (pybullet's GUI ends the process itself when it cannot reach a display)
            raise CsaError(
                "--gui", "no display (DISPLAY is not set): runs are headless without --gui"
            )
    if not (isinstance(opts.trial, int) and opts.trial >= 1):
        raise CsaError("--trial", f"expected an integer >= 1, got {opts.trial}")
    if not (isinstance(opts.variability_seed, int) and opts.variability_seed >= 0):
        raise CsaError(
            "--variability-seed", f"expected an integer >= 0, got {opts.variability_seed}"
        )
    if opts.until is not None and not (0.0 < opts.until < math.inf):
        raise CsaError("--until", f"expected a run time > 0 s, got {opts.until}")
    if opts.operator == "expert":
        e = opts.expert
        if not (isinstance(e.seed, int) and e.seed >= 0):
            raise CsaError("--seed", f"expected an integer >= 0, got {e.seed}")
        if not (0.0 <= e.reaction_delay <= MAX_REACTION_DELAY_S):
            raise CsaError(
                "--reaction-delay",
                f"expected a delay in [0, {MAX_REACTION_DELAY_S:g}] s, got {e.reaction_delay}",
            )
        for name, value, top in (("--noise", e.noise, MAX_NOISE), ("--gain", e.gain, MAX_GAIN)):
            if not 0.0 <= value <= top:
                raise CsaError(name, f"expected a value in [0, {top:g}], got {value}")
    if opts.device is not None and not 0.0 < opts.watchdog <= MAX_WATCHDOG_S:
        raise CsaError(
            "--watchdog", f"expected seconds in (0, {MAX_WATCHDOG_S:g}], got {opts.watchdog}"
        )
    if opts.rerun is not None and not (
        opts.rerun == "spawn" or opts.rerun.startswith(("rerun+http://", "rerun+https://"))
    ):
        raise CsaError(
            "--rerun", f"expected 'spawn' or a rerun+http://HOST:PORT/proxy URL, got '{opts.rerun}'"
        )
    if opts.rerun is not None and opts.rerun != "spawn":
        try:  # (the log writer connects to that address)
            viewer_address(opts.rerun)
        except ValueError:
            raise CsaError("--rerun", f"expected a port in 1-65535 in the URL, got "
                           f"'{shown(opts.rerun)}'") from None  # fmt: skip
