"""Errors that reach the user.

Every error raised for bad input is a :class:`CsaError`. The command line maps it to
exit code 2 and a single line ``error: FILE: FIELD: what is wrong`` on stderr. Inner
code trusts its inputs; only the edges (file readers, CLI option parsers) raise these.
"""

from __future__ import annotations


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
        if self.field:
            return f"{self.source}: {self.field}: {self.message}"
        return f"{self.source}: {self.message}"


class FormatError(CsaError):
    """A file is not of the expected format or version, or a field is invalid."""


class GeometryError(CsaError):
    """A mesh or point set cannot be turned into the requested surface model."""


class ExecutionError(CsaError):
    """A run had to stop (unreachable waypoint, limit that cannot be met)."""

    exit_code = 3
