"""The log writers by format name: one place that knows which module writes which file.

Each writer module imports a heavy SDK (Foxglove's MCAP, Rerun), so it is imported only
when a log of its format is opened. Used by :class:`~csa_cli.logs.logger.RunLogger`
(inline) and, through it, by the log-writer process (:mod:`csa_cli.logs.child`).
"""

from __future__ import annotations

import importlib

#: Format name -> the module that writes it (imported by :func:`import_writers`).
WRITER_MODULES = {"mcap": "mcap_write", "rrd": "rrd", "ros2": "ros2"}


def open_writer(kind: str, kw: dict):
    """A writer of one format from its spec.

    Parameters
    ----------
    kind : str
        ``mcap``, ``rrd`` or ``ros2``.
    kw : dict
        ``path`` (the file), ``start_time_ns`` (mcap, ros2: wall-clock start, ns),
        ``recording_id`` and optionally ``live`` (rrd).

    Returns
    -------
    McapLogWriter, RrdLogWriter or Ros2LogWriter
    """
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


def import_writers(formats) -> None:
    """Import the writer modules of ``formats`` now (so opening the logs later is quick)."""
    for kind in formats:
        importlib.import_module(f"{__package__}.{WRITER_MODULES[kind]}")
