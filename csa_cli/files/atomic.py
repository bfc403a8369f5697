"""Write files so that a failure never leaves a partial output behind."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from ..errors import CsaError


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    On any exception (including KeyboardInterrupt) the temporary file is removed and
    ``path`` is left as it was. A path that cannot be written (its directory cannot be
    made, is read-only, the disk is full), or that exists as something other than a
    regular file (a directory, a device), is a :class:`~csa_cli.errors.CsaError`
    naming it; so is an OSError raised inside the ``with`` block (writing the
    temporary file).
    """
    if not os.fspath(path).strip():
        raise CsaError("-o", "expected a file path, got an empty path")
    path = Path(path)
    if not path.name or path.name in (".", ".."):
        raise CsaError(str(path), "expected a file path, got a directory")
    if path.exists() and not path.is_file():
        # (a rename would put the file in place of a device such as /dev/null)
        raise CsaError(str(path), "exists and is not a regular file: choose another path")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        raise CsaError(
            str(path), f"cannot make its directory {path.parent}: a file is in the way"
        ) from None
    except OSError as exc:
        raise CsaError(
            str(path), f"cannot make its directory {path.parent}: {os_reason(exc)}"
        ) from None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    except OSError as exc:
        raise CsaError(str(path), f"cannot write the file: {os_reason(exc)}") from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        os.chmod(tmp_path, 0o666 & ~current_umask())
        yield tmp_path
        os.replace(tmp_path, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp_path.unlink()
        if isinstance(exc, OSError):  # the temporary file or the rename: full disk, ...
            raise CsaError(str(path), f"cannot write the file: {os_reason(exc)}") from None
        raise


def os_reason(exc: OSError) -> str:
    """An OSError in a few words: its strerror (``Read-only file system``), else its
    type's name."""
    return exc.strerror or type(exc).__name__


def exists(path: Path) -> bool:
    """``path.exists()``, with a path the file system cannot take (a name too long) as a
    :class:`~csa_cli.errors.CsaError` naming it rather than an OSError."""
    try:
        return path.exists()
    except OSError as exc:
        raise CsaError(str(path), f"not a usable path: {exc.strerror}") from None


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` atomically (UTF-8)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def current_umask() -> int:
    """The process's umask (read by setting it and setting it back)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask
