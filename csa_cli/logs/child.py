"""The log-writer process: ``python -m csa_cli.logs.child FORMATS``.

:class:`~csa_cli.logs.worker.LoggerProcess` starts it for a ``RunLogger`` made with
``background=True``. It imports the writers of ``FORMATS`` (comma-separated ``mcap``,
``rrd``, ``ros2``) at once, then reads the parent's frames from its stdin
(:func:`~csa_cli.logs.worker.read_frames`; the protocol is described in
:mod:`csa_cli.logs.worker`), feeds them to an ordinary in-process
:class:`~csa_cli.logs.logger.RunLogger` and answers on its stdout with JSON lines:
``{"ready": true}`` once the logs are open, then ``{"ok": true}`` or ``{"error": ...,
"path": ...}``. SIGINT is ignored: the parent decides when the logs end; end of file on
stdin without a ``close`` frame closes the logs as an aborted run.
"""

from __future__ import annotations

import json
import signal
import sys

from ..errors import CsaError
from .logger import RunLogger
from .worker import read_frames
from .writers import import_writers


def serve(stdin, stdout) -> int:
    """The child's loop: a RunLogger fed with the parent's rows, events and summary.

    Parameters
    ----------
    stdin, stdout : binary streams
        The parent's frames (:func:`~csa_cli.logs.worker.read_frames`) in; the JSON
        answer lines out.

    Returns
    -------
    int
        0 when the logs were closed by a ``close`` frame, else 1 (an error, or end of
        file first: the logs are then closed as an aborted run).
    """
    logger = None
    answer: dict = {"error": "the parent ended before opening the logs"}
    try:
        for (op, *args), payload in read_frames(stdin):
            if op == "packed":
                names, changes, links, final = args
                logger.packed_in(names, payload, changes, links, final)
            elif op == "rows":
                logger.rows_in(*args)
            elif op == "event":
                logger.event(*args)
            elif op == "open":
                run_dir, config, scene, formats, options = args
                logger = RunLogger(run_dir, config, scene, formats, **options)
                stdout.write(b'{"ready": true}\n')
                stdout.flush()
            elif op == "close":
                logger.close(args[0])
                answer = {"ok": True}
                break
        else:  # end of file without close: the run's process died
            answer = {"error": "the run's process ended without closing the logs"}
            if logger is not None:
                logger.close(None)
    except BaseException as exc:  # noqa: BLE001 - reported to the parent as one line
        if isinstance(exc, CsaError):
            answer = {"error": exc.message, "path": exc.source}
        else:
            answer = {"error": f"{type(exc).__name__}: {exc}", "path": _path_of(exc)}
        if logger is not None:
            try:
                logger.close(None)
            except BaseException:  # noqa: BLE001 - keep the first error
                pass
    try:
        stdout.write((json.dumps(answer) + "\n").encode())
        stdout.flush()
    except BrokenPipeError:  # the run's process is gone: nobody to tell (files are closed)
        return 1
    return 0 if answer.get("ok") else 1


def _path_of(exc: BaseException) -> str | None:
    """The file an error is about, where the error says (OSError, CsaError)."""
    name = getattr(exc, "filename", None) or getattr(exc, "source", None)
    return str(name) if name else None


def main() -> int:
    """The process's entry point: ``sys.argv[1]`` the comma-separated formats; returns
    the exit code (0 when the logs were closed with the parent's ``close``)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides when to stop
    formats = sys.argv[1].split(",") if len(sys.argv) > 1 else []
    import_writers(formats)  # now, while the run sets up: opening the logs is then quick
    return serve(sys.stdin.buffer, sys.stdout.buffer)


if __name__ == "__main__":
    sys.exit(main())
