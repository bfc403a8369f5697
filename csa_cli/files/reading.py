"""Opening and reading the files csa is given, every failure as one :class:`FormatError`.

Every reader of an input file (task, surface, model, demonstration, mesh, device
profile) opens it here: :func:`read_bytes` and :func:`read_text` map each ``OSError``
(a missing file, a symbolic link loop, no permission, a directory, a device or FIFO
where a file is expected) to an error naming the file and the reason, and refuse what
is not a regular file before reading a byte of it (``/dev/zero`` would never end, a
FIFO would block). :func:`check_file` says the same of a file a document names, without
reading it, and :func:`resolve` makes such a path absolute without following a link
loop forever.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from ..errors import FormatError

#: What an ``OSError``'s errno means for a file csa was asked to read.
_REASONS = {
    errno.ENOENT: "file not found",
    errno.ELOOP: "a symbolic link loop (or too many links) in the path",
    errno.EACCES: "permission denied",
    errno.EPERM: "permission denied",
    errno.EISDIR: "is a directory, expected a file",
    errno.ENOTDIR: "a part of the path is not a directory",
    errno.ENAMETOOLONG: "the path is too long",
    errno.ENXIO: "is not a regular file (no such device or address)",
    errno.EINVAL: "not a valid path",
}


def read_reason(exc: OSError) -> str:
    """What an ``OSError`` raised on opening or reading a file means, in a few words
    (for a file csa reads; :func:`csa_cli.files.atomic.os_reason` is for one it writes)."""
    if exc.errno in _REASONS:
        return _REASONS[exc.errno]
    if exc.errno is not None:
        return f"cannot be read ({os.strerror(exc.errno).lower()})"
    return f"cannot be read ({type(exc).__name__})"


def _kind_error(mode: int) -> str | None:
    """Why a file of this ``st_mode`` is not one to read, or None for a regular file."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "is a directory, expected a file"
    if stat.S_ISFIFO(mode):
        what = "a FIFO"
    elif stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        what = "a device"
    elif stat.S_ISSOCK(mode):
        what = "a socket"
    else:
        what = "a special file"
    return f"is not a regular file ({what})"


def read_bytes(path: str | Path, max_bytes: int | None = None) -> bytes:
    """The bytes of a regular file.

    Parameters
    ----------
    path : str or Path
    max_bytes : int, optional
        Refuse a file larger than this (bytes).

    Raises
    ------
    FormatError
        ``PATH: reason``: not found, a link loop, permission denied, a directory, not a
        regular file (checked on the open file, before reading), too large.
    """
    src = str(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except (OSError, ValueError) as exc:  # (ValueError: a NUL in the path)
        reason = read_reason(exc) if isinstance(exc, OSError) else "not a valid path"
        raise FormatError(src, reason) from None
    with os.fdopen(fd, "rb") as f:
        try:
            st = os.fstat(fd)
            bad = _kind_error(st.st_mode)
            if bad:
                raise FormatError(src, bad)
            if max_bytes is not None and st.st_size > max_bytes:
                raise FormatError(
                    src, f"is {st.st_size / 1e6:.0f} MB, more than the {max_bytes / 1e6:.0f} "
                    "MB such a file may have",
                )  # fmt: skip
            return f.read()
        except OSError as exc:
            raise FormatError(src, read_reason(exc)) from None


def read_text(path: str | Path, max_bytes: int | None = None, encoding: str = "utf-8") -> str:
    """The text of a regular UTF-8 file (:func:`read_bytes`); ``FormatError`` when it is
    not UTF-8."""
    data = read_bytes(path, max_bytes)
    try:
        return data.decode(encoding)
    except UnicodeDecodeError:
        raise FormatError(str(path), "not a UTF-8 text file") from None


def check_file(path: Path, src: str, field: str, what: str = "file") -> None:
    """A file named by a document exists and is a regular file, or ``FormatError``
    ``SRC: FIELD: the WHAT PATH: reason`` (the document's file and field)."""
    try:
        st = os.stat(path)
    except (OSError, ValueError) as exc:
        reason = read_reason(exc) if isinstance(exc, OSError) else "not a valid path"
        if reason == "file not found":
            raise FormatError(src, f"{what} not found: {path}", field) from None
        raise FormatError(src, f"the {what} {path}: {reason}", field) from None
    bad = _kind_error(st.st_mode)
    if bad:
        raise FormatError(src, f"the {what} {path} {bad}", field)


def resolve(path: Path, src: str, field: str | None = None) -> Path:
    """``path`` made absolute with its links followed; a link loop is a ``FormatError``
    (``Path.resolve`` raises RuntimeError or OSError on one)."""
    try:
        return path.resolve()
    except (RuntimeError, OSError):
        where = "" if str(path) == src else f" {path}"
        raise FormatError(
            src, f"a symbolic link loop (or too many links) in the path{where}", field
        ) from None


#: What a refused path outside the task's folder tells the user to do.
OUTSIDE_HINT = "give --allow-outside to read it"


def check_inside(path: Path, folder: Path, src: str, field: str, given: str) -> None:
    """``path`` (resolved) lies inside ``folder`` (resolved) or below it; otherwise
    ``FormatError`` ``SRC: FIELD: 'GIVEN' is outside the task's folder FOLDER``.

    Only the paths are named, never anything the file holds (it is not read)."""
    if not path.is_relative_to(folder):
        raise FormatError(
            src, f"'{given}' is outside the task's folder {folder} (it resolves to {path}): "
            f"{OUTSIDE_HINT}", field,
        )  # fmt: skip
