"""The run's logger in a process of its own, so the logs are made beside the control loop.

A :class:`~csa_cli.logs.logger.RunLogger` made with ``background=True`` keeps only the
cheap part in the run's process: it pickles each tick's record as it is logged (or, from
a ``ticker``, packs its values into bytes: :mod:`csa_cli.logs.rowcodec`) and, every
BLOCK_S of run time, writes the block to the stdin of the log-writer process
(``python -m csa_cli.logs.child``, :mod:`csa_cli.logs.child`) without waiting: the pipe
holds PIPE_BYTES (two blocks or more) and what does not fit stays in the parent until
the next frame (``close`` waits for all of it). The parent has no thread of its own
(docs/decisions/0003-log-writer-process.md says why). The child holds an ordinary
(in-process) ``RunLogger`` and writes the same blocks, events and summary in the same
order, so it writes the same bytes; turning records into columns, encoding MCAP
(protobuf per tick, LZ4), RRD (Arrow) and ROS 2 CDR all happen there, on another core.

Protocol (private to this module and :mod:`csa_cli.logs.child`; parent and child are
the same installation): on the child's stdin, frames of an 8-byte little-endian length,
a pickle of a tuple ``(op, *args)``, another 8-byte length and that many raw bytes (the
payload, empty but for packed blocks): ``("open", run_dir, config, scene, formats,
options)`` first, then one frame per block, as the parent's logger cut it, and
``("event", t, name, detail)``, in call order, and finally ``("close", summary)``. A
block is ``("rows", keys, [row, ...], final)``: each row pickled by ``RunLogger.tick``
when it was logged, while its values are still in the CPU's caches; a row is ``(t,
values)`` with the field names ``keys``, or ``(t, fields)`` when its names differ; or
``("packed", names, changes, links, final)`` from a ticker, the packed records back to
back as the payload (written from the records themselves, no copy into one buffer),
with the rows where the segment names change and the link poses. ``final`` marks the
block ``close`` writes (it may be empty), so the child writes the blocks the inline
logger would, the last one included. The child turns each block into columns at once
(``RunLogger.rows_in``, ``RunLogger.packed_in``) and writes it. It answers on its
stdout with JSON lines: ``{"ready": true}`` once it has opened the logs (its writers
imported, the files begun), then, when it has finished, ``{"ok": true}``, or
``{"error": "...", "path": FILE}`` instead of either; an error ends the child early
with that line, and the parent raises it (:class:`WriterError`, a ``CsaError`` naming
the file) at its next call. ``csa run`` waits for the ready line before its loop
(:meth:`LoggerProcess.wait_ready`): a writer that cannot start fails the run before its
first tick, and the child's imports and the files' opening are not taken from the
loop's first second. The pickles come only from the parent process over a pipe;
nothing read from a file is ever unpickled.

What a run leaves when it dies: Ctrl-C never reaches the child (a session of its own,
SIGINT ignored); the run closes the logs with its summary as usual. If the run's
process is killed, the child reads end-of-file on its stdin and closes the logs as an
aborted run (MCAP with its summary section and footer, ``complete`` false) with every
row it had received; rows still waiting in the dead process are lost (a few seconds of
run time at most).
"""

from __future__ import annotations

import collections
import itertools
import json
import os
import pickle
import select
import struct
import subprocess
import sys
import time
from pathlib import Path

from ..errors import CsaError

try:
    import fcntl
except ImportError:  # not POSIX
    fcntl = None

_LEN = struct.Struct("<Q")
#: Thread-pool sizes set to 1 in the child's environment (OpenBLAS, OpenMP, MKL).
_SINGLE_THREADED = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: Capacity asked for the pipe to the child (Linux allows up to fs.pipe-max-size, 1 MiB
#: by default): a block of packed ticks is ~0.45 MB a second of run time.
PIPE_BYTES = 1 << 20
_IOV_MAX = 512  # buffers a writev takes (Linux: 1024)
#: Parent-side bytes beyond which the run's thread waits for the child to read (the
#: writer is that far behind: ~2 min of run time at 0.45 MB/s).
MAX_PENDING_BYTES = 64 << 20
#: Seconds ``end``/``abort`` wait for the child to finish its files.
FINISH_TIMEOUT_S = 300.0
#: Seconds ``wait_ready`` waits for the child to open the logs (imports included).
READY_TIMEOUT_S = 120.0


class WriterError(CsaError):
    """The log-writer process failed: ``source`` is the file it was writing (or ``log
    writer``), the message the child's one-line report."""

    def __init__(self, source: str, message: str):
        super().__init__(source, f"log writer: {message}")


class LoggerProcess:
    """A :class:`~csa_cli.logs.logger.RunLogger` in a child process: the parent's
    logger hands it blocks of ticks, events and the final summary.

    ``LoggerProcess(formats)`` starts the child, which imports the writers of
    ``formats`` (numpy, the Foxglove and Rerun SDKs: most of a second of CPU) at once;
    :meth:`open` then starts the logs. ``csa run`` starts it before it loads the model
    and builds the cell, so the imports happen beside that, not beside the loop.
    :meth:`discard` ends a child that was never opened (the run failed first).
    """

    def __init__(self, formats: tuple):
        env = dict(os.environ)
        root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if "PYTHONPATH" in env else "")
        # the child's numpy work is a few small arrays a block: no BLAS thread pools,
        # whose idle threads would spin on the cores the run needs
        env.update({k: "1" for k in _SINGLE_THREADED})
        self._proc = subprocess.Popen(
            # -P: no current directory on sys.path, so the child imports this csa_cli
            # (PYTHONPATH above), never another one in the run's working directory
            [sys.executable, "-P", "-m", "csa_cli.logs.child", ",".join(formats)],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            env=env,
            # its own session: a terminal's Ctrl-C (and hang-up) reach only the run,
            # which then closes the logs through ``close``
            start_new_session=True,
        )
        # the run's thread writes the frames itself, without blocking: into a pipe of
        # PIPE_BYTES (two blocks or more), what does not fit waits for the next frame
        # (no feeder thread: see docs/decisions/0003-log-writer-process.md)
        self._fd = self._proc.stdin.fileno()
        try:
            fcntl.fcntl(self._fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)  # Linux
        except (AttributeError, NameError, OSError):  # not Linux, or a smaller limit
            pass  # (fs.pipe-max-size): frames wait longer for the child, no more
        try:
            os.set_blocking(self._fd, False)
        except OSError:  # pipes that cannot be non-blocking: the writes wait for the child
            pass
        self._pending: collections.deque = collections.deque()  # bytes, memoryviews
        self._feed_error: BaseException | None = None
        self._done = False
        self._opened = False
        self._ready = False
        self._error: WriterError | None = None
        self._last_answer: dict = {}

    def open(self, run_dir, config, scene, formats: tuple, options: dict) -> None:
        """Start the logs: ``run_dir``, ``config``, ``scene``, ``formats`` as for
        ``RunLogger``; ``options``: ``rerun_live``, ``start_time_ns``, ``block_s``."""
        if self._opened:
            raise WriterError("log writer", "already opened")
        self._opened = True
        self._put("open", str(run_dir), dict(config), scene, tuple(formats), dict(options))

    def wait_ready(self, timeout: float = READY_TIMEOUT_S) -> None:
        """Wait until the child has opened the logs (after :meth:`open`); raises
        :class:`WriterError` if it failed to, or did not within ``timeout`` s."""
        if self._error is not None:  # the first failure, again: it is what went wrong
            raise self._error
        if self._ready:
            return
        if self._done:
            raise WriterError("log writer", "already finished")
        if not self._opened:
            raise WriterError("log writer", "wait_ready before open")
        deadline = time.monotonic() + timeout
        out = self._proc.stdout
        # the open frame may still be waiting for the pipe; then the child's answer
        ready = (
            self._write(timeout=timeout)
            and select.select([out], [], [], max(0.0, deadline - time.monotonic()))[0]
        )
        if not ready:
            if self._feed_error is not None or self._proc.poll() is not None:
                self._fail(*self._report())  # it ended: its own error line says why
            self._proc.kill()  # hung: _fail would wait FINISH_TIMEOUT_S for it
            self._fail("log writer", f"did not open the logs within {timeout:g} s")
        answer = _parse_answer(out.readline())
        if not _is_ready(answer):  # an error line, or the child died
            self._fail(*self._report(answer if "error" in answer else None))
        self._ready = True

    def discard(self) -> None:
        """End the child if no logs were opened in it (nothing was written); else
        nothing: the logger that opened it closes it."""
        if not self._opened:
            self._finish(quiet=True)

    # --- what the parent's RunLogger calls ---------------------------------------------
    def rows(self, keys: tuple | None, rows: list[bytes], final: bool) -> None:
        """Hand over one block of rows as the parent's logger cut it, each row already
        pickled by ``RunLogger.tick`` (``(t, fields)``, or ``(t, values)`` with the field
        names ``keys``); ``final``: the block ``close`` writes."""
        self._put("rows", keys, rows, final)

    def packed(
        self, names: tuple, records: list[bytes], changes: list, links: list, final: bool
    ) -> None:
        """Hand over one block of a ticker's packed records (``rowcodec``): they go to
        the pipe as they are, after the frame's header (no copy into one buffer)."""
        self._put("packed", names, changes, links, final, payload=records)

    def event(self, t: float, name: str, detail) -> None:
        self._put("event", t, name, detail)

    def close(self, summary: dict | None) -> None:
        """Finish the logs with ``summary`` (None: ended without one) and wait for the
        child; raises :class:`WriterError` if it failed at any point."""
        if self._done:
            if self._error is not None:
                raise self._error
            return
        try:
            self._put("close", summary)
        finally:
            self._finish()

    # --- internals --------------------------------------------------------------------
    def _put(self, *item, payload: list[bytes] = ()) -> None:
        if self._error is not None:  # the first failure, again: it is what went wrong
            raise self._error
        if self._done:
            raise WriterError("log writer", "already finished")
        self._check()
        data = pickle.dumps(item, protocol=pickle.HIGHEST_PROTOCOL)
        size = sum(map(len, payload))
        self._pending.append(_LEN.pack(len(data)) + data + _LEN.pack(size))
        self._pending += payload
        if not self._write() and self._pending_bytes() > MAX_PENDING_BYTES:
            self._write(timeout=FINISH_TIMEOUT_S)  # the writer is far behind: wait for it
            self._check()

    def _pending_bytes(self) -> int:
        return sum(len(m) for m in self._pending)

    def _write(self, timeout: float | None = None) -> bool:
        """Write the pending frames, as much as the pipe takes now (``timeout`` None) or
        waiting up to ``timeout`` s for all of it; False if some is left."""
        pending = self._pending
        deadline = None if timeout is None else time.monotonic() + timeout
        while pending:
            try:
                n = os.writev(self._fd, list(itertools.islice(pending, _IOV_MAX)))
            except BlockingIOError:
                if deadline is None or time.monotonic() >= deadline:
                    return False
                select.select([], [self._fd], [], max(0.0, deadline - time.monotonic()))
                continue
            except OSError as exc:  # the child ended (BrokenPipeError): _check reports it
                self._feed_error = exc
                pending.clear()
                return False
            while n:
                head = pending[0]
                if n < len(head):
                    pending[0] = memoryview(head)[n:]
                    break
                n -= len(head)
                pending.popleft()
        return True

    def _check(self) -> None:
        """Raise the child's error if it has already ended (a writer failed)."""
        if self._feed_error is not None or self._proc.poll() is not None:
            self._fail(*self._report())

    def _fail(self, source: str, message: str) -> None:
        self._error = WriterError(source, message)
        self._finish(quiet=True)
        raise self._error

    def _finish(self, quiet: bool = False) -> None:
        if self._done:
            return
        self._done = True
        written = quiet or self._write(timeout=FINISH_TIMEOUT_S)
        self._pending.clear()
        try:
            self._proc.stdin.close()  # end of file: the child finishes (or aborts) the logs
        except OSError:
            pass
        if not written and self._feed_error is None:  # the child stopped reading
            self._proc.kill()
        try:
            self._proc.wait(FINISH_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
            if not quiet:
                self._fail("log writer", f"did not finish within {FINISH_TIMEOUT_S:.0f} s")
            return
        answer = self._answer()
        if not quiet and answer.get("ok") is not True:
            self._fail(*self._report(answer))

    def _answer(self) -> dict:
        if self._proc.stdout.closed:
            return self._last_answer
        answer: dict = {}
        try:
            for line in self._proc.stdout:  # the ready line (if not read yet), the answer
                answer = _parse_answer(line)
                if not _is_ready(answer):
                    break
                self._ready = True
                answer = {}
            self._proc.stdout.close()
        except OSError:
            pass
        self._last_answer = answer
        return answer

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


def _parse_answer(line: bytes) -> dict:
    """One JSON line of the child's answers ({} for none, or one that is not JSON)."""
    try:
        msg = json.loads(line) if line else {}
    except ValueError:
        return {}
    return msg if isinstance(msg, dict) else {}


def _is_ready(msg: dict) -> bool:
    return msg == {"ready": True}


# --- the protocol's reading side (used by csa_cli.logs.child) ------------------------
def read_frames(stream):
    """Yield ``(item, payload)`` for each frame of ``stream`` until end of file (a short
    frame too): the unpickled header and the raw bytes after it."""
    while True:
        head = stream.read(_LEN.size)
        if len(head) < _LEN.size:
            return
        (n,) = _LEN.unpack(head)
        data = stream.read(n + _LEN.size)
        if len(data) < n + _LEN.size:
            return
        (size,) = _LEN.unpack_from(data, n)
        payload = stream.read(size) if size else b""
        if len(payload) < size:
            return
        yield pickle.loads(data[:n]), payload  # noqa: S301 - frames come from our parent
