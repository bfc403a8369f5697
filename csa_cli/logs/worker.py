"""Log writers in a process of their own, so encoding the logs runs beside the control loop.

:class:`RunLogger` turns every BLOCK_S of buffered ticks into numpy columns (a
:class:`~csa_cli.logs.logger.Block`); encoding a block into MCAP (protobuf per tick,
zstd) and RRD (Arrow, the Rerun SDK's own threads) costs about twice as much again,
and in the run's process it also competes with the loop for the GIL. With
``background=True`` the logger hands each block to :class:`WriterProcess` instead: the
block is pickled in the loop (a few hundred microseconds per second of run time) and a
feeder thread writes it to the stdin of a child ``python -m csa_cli.logs.worker``,
which owns the MCAP and RRD writers and does the rest on another core.

Protocol (private to this module, parent and child are the same installation): on the
child's stdin, frames of an 8-byte little-endian length and a pickle of a tuple
``(op, *args)``: ``("open", specs)`` first, then ``("begin", header, scene, t0)``,
``("block", blk)``, and finally ``("end", summary_msg, t_end)`` or ``("abort",)``. The
child answers on its stdout with one JSON line once it has finished, ``{"ok": true}``
or ``{"error": "..."}``; a writer error ends the child early with that line, and the
parent raises it at its next call. The pickles come only from the parent process over
a pipe; nothing read from a file is ever unpickled.

What a run leaves when it dies: Ctrl-C reaches the child too, which ignores it and
waits for the parent's ``end`` (the run then writes its summary into the logs as
usual). If the parent is killed, the child reads end-of-file on its stdin and closes
both files as an aborted run (MCAP with its summary section, ``complete`` false), with
every block it was handed.
"""

from __future__ import annotations

import json
import os
import pickle
import queue
import signal
import struct
import subprocess
import sys
import threading
from pathlib import Path

from ..errors import CsaError

_LEN = struct.Struct("<Q")
#: Seconds ``end``/``abort`` wait for the child to finish its files.
FINISH_TIMEOUT_S = 300.0


class WriterError(CsaError):
    """The log-writer process failed: ``source`` is the file it was writing (or ``log
    writer``), the message the child's one-line report."""

    def __init__(self, source: str, message: str):
        super().__init__(source, f"log writer: {message}")


class WriterProcess:
    """The writers of one run in a child process, with the writers' interface
    (``begin``, ``block``, ``end``, ``abort``).

    Parameters
    ----------
    specs : list of (kind, kwargs)
        ``("mcap", {"path", "start_time_ns"})``, ``("rrd", {"path", "recording_id",
        "live"})``, ``("ros2", {"path", "start_time_ns"})``: the writers the child
        opens, in this order.
    """

    def __init__(self, specs: list[tuple[str, dict]]):
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if "PYTHONPATH" in env else "")
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "csa_cli.logs.worker"],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
            # its own session: a terminal's Ctrl-C (and hang-up) reach only the run,
            # which then closes the logs through ``end``
            start_new_session=True,
        )
        self._frames: queue.SimpleQueue = queue.SimpleQueue()
        self._feed_error: BaseException | None = None
        self._feeder = threading.Thread(target=self._feed, name="csa-log-feed", daemon=True)
        self._feeder.start()
        self._done = False
        self._error: WriterError | None = None
        self._put("open", specs)

    # --- the writers' interface ----------------------------------------------------------
    def begin(self, header: dict, scene, t0: float) -> None:
        self._put("begin", header, scene, t0)

    def block(self, blk) -> None:
        self._put("block", blk)

    def end(self, summary_msg: dict, t_end: float) -> None:
        self._put("end", summary_msg, t_end)
        self._finish()

    def abort(self) -> None:
        if self._done:
            return
        try:
            self._put("abort")
        except WriterError:
            pass
        try:
            self._finish()
        except WriterError:
            pass

    # --- internals --------------------------------------------------------------------
    def _put(self, *item) -> None:
        if self._error is not None:  # the first failure, again: it is what went wrong
            raise self._error
        if self._done:
            raise WriterError("log writer", "already finished")
        self._check()
        data = pickle.dumps(item, protocol=pickle.HIGHEST_PROTOCOL)
        self._frames.put(_LEN.pack(len(data)) + data)

    def _check(self) -> None:
        """Raise the child's error if it has already ended (a writer failed)."""
        if self._feed_error is not None or self._proc.poll() is not None:
            self._done = True
            self._error = WriterError(*self._report())
            raise self._error

    def _feed(self) -> None:
        stdin = self._proc.stdin
        while True:
            frame = self._frames.get()
            if frame is None:
                break
            try:
                stdin.write(frame)
                stdin.flush()
            except (BrokenPipeError, OSError) as exc:  # the child ended: _check reports it
                self._feed_error = exc
                break
        try:
            stdin.close()
        except OSError:
            pass

    def _finish(self) -> None:
        self._done = True
        self._frames.put(None)
        self._feeder.join(FINISH_TIMEOUT_S)
        try:
            self._proc.wait(FINISH_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
            raise WriterError(
                "log writer", f"did not finish within {FINISH_TIMEOUT_S:.0f} s"
            ) from None
        answer = self._answer()
        if answer.get("ok") is not True:
            self._error = WriterError(*self._report(answer))
            raise self._error

    def _answer(self) -> dict:
        try:
            line = self._proc.stdout.readline()
            self._proc.stdout.close()
            return json.loads(line) if line else {}
        except (OSError, ValueError):
            return {}

    def _report(self, answer: dict | None = None) -> tuple[str, str]:
        if answer is None:
            try:
                self._proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
            answer = self._answer()
        if "error" in answer:
            return answer.get("path") or "log writer", answer["error"]
        code = self._proc.returncode
        return "log writer", f"the writer process ended unexpectedly (exit {code})"


# --- the child ------------------------------------------------------------------------
def open_writer(kind: str, kw: dict):
    """A writer of one format (``mcap``, ``rrd`` or ``ros2``) from its spec."""
    if kind == "mcap":
        from .mcap_write import McapLogWriter

        return McapLogWriter(kw["path"], kw["start_time_ns"])
    if kind == "rrd":
        from .rrd import RrdLogWriter

        return RrdLogWriter(kw["path"], kw["recording_id"], kw.get("live"))
    if kind == "ros2":
        from .ros2 import Ros2LogWriter

        return Ros2LogWriter(kw["path"], kw["start_time_ns"])
    raise ValueError(f"unknown log format {kind!r}")


def _frames(stream):
    """Yield the unpickled frames of ``stream`` until end of file (a short frame too)."""
    while True:
        head = stream.read(_LEN.size)
        if len(head) < _LEN.size:
            return
        (n,) = _LEN.unpack(head)
        data = stream.read(n)
        if len(data) < n:
            return
        yield pickle.loads(data)  # noqa: S301 - frames come from our parent over a pipe


def serve(stdin, stdout) -> int:
    """The child's loop: open the writers, apply every frame, answer once."""
    writers: list = []  # (path, writer)
    answer: dict = {"error": "the parent ended before opening the logs"}
    path = None
    try:
        for op, *args in _frames(stdin):
            if op == "open":
                for kind, kw in args[0]:
                    path = kw["path"]
                    writers.append((path, open_writer(kind, kw)))
                continue
            for where, w in writers:
                path = where  # named in the error if this writer fails
                getattr(w, op)(*args)
            if op in ("end", "abort"):
                writers = []
                answer = {"ok": True}
                break
        else:  # end of file without end/abort: the run's process died
            for where, w in writers:
                path = where
                w.abort()
            writers = []
            answer = {"error": "the run's process ended without closing the logs"}
    except BaseException as exc:  # noqa: BLE001 - reported to the parent as one line
        answer = {"error": f"{type(exc).__name__}: {exc}", "path": path}
        for _path, w in writers:
            try:
                w.abort()
            except Exception:  # noqa: BLE001 - keep the first error
                pass
    stdout.write((json.dumps(answer) + "\n").encode())
    stdout.flush()
    return 0 if answer.get("ok") else 1


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when to stop
    return serve(sys.stdin.buffer, sys.stdout.buffer)


if __name__ == "__main__":
    sys.exit(main())
