"""A note on stderr when a run is slow to start: numba compiling csa's per-tick code.

The first run on a machine compiles the controller, the spatial look-ups and the tick
with numba (:mod:`csa_cli.accel`); numba caches the machine code, so later runs load it
in a fraction of a second. Without a word, that first start looks like a hang.
:class:`SlowStart` says what is happening once the start has taken
:data:`AFTER_S` seconds, and how long it took once the first tick has run.
"""

from __future__ import annotations

import sys
import threading
import time

#: Seconds of start-up (model loaded to first tick) after which the note is shown.
AFTER_S = 3.0

MESSAGE = (
    "note: compiling csa's per-tick code with numba: once per machine (from about 20 s "
    "to a few minutes, by the CPU); later runs load it from numba's cache"
)


class SlowStart:
    """Show :data:`MESSAGE` on ``stream`` if :meth:`done` is not called within
    ``after_s`` seconds; :meth:`done` then says how long the start took.

    Parameters
    ----------
    enabled : bool
        False: nothing is ever shown (no terminal to show it on, or no compiled code).
    after_s : float
        s.
    stream : file-like, optional
        Default ``sys.stderr``.
    """

    def __init__(self, enabled: bool, after_s: float = AFTER_S, stream=None):
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.perf_counter()
        self.shown = False
        self._lock = threading.Lock()
        self._timer = None
        if enabled:
            self._timer = threading.Timer(after_s, self._show)
            self._timer.daemon = True
            self._timer.start()

    def _show(self) -> None:
        with self._lock:
            if self._timer is None:
                return
            self.stream.write(MESSAGE + "\n")
            self.stream.flush()
            self.shown = True

    def done(self) -> None:
        """The first tick has run: cancel the note, or close it with the time taken."""
        if self.cancel() and self.shown:
            self.stream.write(f"note: ready after {time.perf_counter() - self.t0:.0f} s\n")
            self.stream.flush()

    def cancel(self) -> bool:
        """Never show the note from now on; whether it was still pending or shown."""
        with self._lock:
            if self._timer is None:
                return False
            self._timer.cancel()
            self._timer = None
            return True
