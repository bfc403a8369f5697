"""Errors that reach the user.

Every error raised for bad input is a :class:`CsaError`. The command line maps it to
exit code 2 and a single line ``error: FILE: FIELD: what is wrong`` on stderr. Inner
code trusts its inputs; only the edges (file readers, CLI option parsers) raise these.
"""

from __future__ import annotations

#: What would break an error line: control characters and Unicode line separators
#: (an option or a cell may carry them), and the bidirectional controls that would
#: reorder what a terminal shows of it (U+202E turns the rest of a line around), as
#: escapes.
_LINE_BREAKERS = {
    **{c: f"\\x{c:02x}" for c in range(0x20) if c != 0x09},
    0x0A: "\\n", 0x0D: "\\r", 0x7F: "\\x7f", 0x85: "\\x85",
    0x2028: "\\u2028", 0x2029: "\\u2029",
    **{c: f"\\u{c:04x}" for c in (0x061C, 0x200E, 0x200F, *range(0x202A, 0x202F),
                                   *range(0x2066, 0x206A))},
}  # fmt: skip


#: The most characters of a value an error message quotes (then ``...``).
MAX_SHOWN = 200
#: The most characters of an error's file, field and message (a path or a message may
#: carry a long value that was not cut with :func:`shown`; a path of up to MAX_SOURCE
#: characters, as long as any a user types, is shown whole).
MAX_SOURCE, MAX_FIELD, MAX_MESSAGE = 1100, 200, 600


def shown(value, limit: int = MAX_SHOWN) -> str:
    """A value as an error message quotes it: a string as it is, anything else as its
    ``repr``, cut to ``limit`` characters followed by ``...`` (a 10 MB cell or an
    integer of 4000 digits is not echoed whole)."""
    text = value if isinstance(value, str) else repr(value)
    return text if len(text) <= limit else text[:limit] + "..."


def one_line(text: str) -> str:
    """``text`` on one line: a line break or other control character inside it (from a
    file name, an option or a CSV cell the message quotes) written as an escape."""
    return text.translate(_LINE_BREAKERS)


class CsaError(Exception):
    """Bad input, described for the user.

    Parameters
    ----------
    source : str
        The file (or option, e.g. ``--control-points``) the problem is in.
    message : str
        What is wrong: what was expected and what came.
    field : str, optional
        Dotted path of the offending field, e.g. ``segments[2].waypoints[1].t``.
    """

    exit_code = 2

    def __init__(self, source: str, message: str, field: str | None = None):
        self.source = str(source)
        self.field = field
        self.message = message
        super().__init__(self.format())

    def format(self) -> str:
        """``FILE: FIELD: message``, each part bounded (:data:`MAX_SOURCE`, ...)."""
        source, message = shown(self.source, MAX_SOURCE), shown(self.message, MAX_MESSAGE)
        if self.field:
            return f"{source}: {shown(self.field, MAX_FIELD)}: {message}"
        return f"{source}: {message}"


class FormatError(CsaError):
    """A file is not of the expected format or version, or a field is invalid."""


class GeometryError(CsaError):
    """A mesh or point set cannot be turned into the requested surface model."""


class ExecutionError(CsaError):
    """A run had to stop (unreachable waypoint, limit that cannot be met)."""

    exit_code = 3
