"""Output directories that never lose a user's file: a marker names what csa wrote.

A command that writes a directory (``csa run -o``, ``csa report -o``) leaves in it a
small marker file, ``.csa-output.json`` (format ``csa.output/1``, docs/formats.md),
naming the command and the entries it wrote. The rules, for every such command:

- a directory that does not exist, or is empty, is used;
- a directory whose marker names the same command is a previous output of it: the
  entries the marker lists may be replaced; anything else in it is kept;
- any other existing directory (no marker, another command's marker, a marker that
  cannot be read) is refused with exit 2, unless ``--force``; with ``--force`` the
  command writes its own entries there and touches nothing else.

Entries are names directly inside the directory, and the files of a folder the
command writes (a report's ``runs/r1.png``): a file the user put into such a folder is
not the command's, and the command refuses to replace the folder.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from ..errors import CsaError
from .atomic import exists, write_text
from .reading import read_text

#: The marker's name inside an output directory.
MARKER = ".csa-output.json"
#: The marker's format.
FORMAT = "csa.output/1"
#: The largest marker read (it lists a few dozen names).
MAX_MARKER_BYTES = 1 << 20


@dataclass(frozen=True)
class Claim:
    """What a command may do in an output directory.

    Attributes
    ----------
    out : Path
    ours : frozenset of str
        Entries a previous output of the same command wrote (its marker's list): the
        command may replace or remove them.
    previous : bool
        The directory holds a previous output of the same command.
    foreign : tuple of str
        Entries that are not the command's (kept as they are); non-empty only with
        ``--force`` or when a previous output's directory gained files since.
    """

    out: Path
    ours: frozenset
    previous: bool
    foreign: tuple


def read_marker(out: Path) -> dict | None:
    """The marker of ``out`` as ``{"command": str, "files": [str, ...]}``, or None when
    there is none or it is not a ``csa.output/1`` marker (then nothing in ``out`` counts
    as csa's)."""
    path = out / MARKER
    if not path.is_file():
        return None
    try:
        doc = json.loads(read_text(path, MAX_MARKER_BYTES))
    except (CsaError, ValueError):
        return None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        return None
    command, files = doc.get("command"), doc.get("files")
    if not isinstance(command, str) or not isinstance(files, list):
        return None
    names = [f for f in files if isinstance(f, str) and _plain_name(f)]
    return {"command": command, "files": names}


def claim(out: Path, command: str, force: bool = False, legacy=None) -> Claim:
    """Check that ``command`` may write into the directory ``out``.

    Parameters
    ----------
    out : Path
    command : str
        The command's name as the marker holds it (``"run"``, ``"report"``).
    force : bool
        Write into a directory that is not a previous output of ``command``.
    legacy : callable, optional
        ``legacy(out) -> frozenset | None``: the entries of an output written before
        markers existed (recognised by its own files), or None.

    Raises
    ------
    CsaError
        ``out`` exists and is not a directory, or is a non-empty directory that is not a
        previous output of ``command`` and ``force`` is false.
    """
    if exists(out) and not out.is_dir():
        raise CsaError(str(out), f"exists and is not a directory (csa {command} makes one here)")
    if not out.is_dir():
        return Claim(out, frozenset(), False, ())
    entries = sorted(p.name for p in out.iterdir() if p.name != MARKER)
    if not entries and not (out / MARKER).exists():
        return Claim(out, frozenset(), False, ())
    marker = read_marker(out)
    ours: frozenset = frozenset()
    if marker is not None and marker["command"] == command:
        ours = frozenset(marker["files"])
    elif marker is None and legacy is not None:
        ours = legacy(out) or frozenset()
    previous = bool(ours) or (marker is not None and marker["command"] == command)
    foreign = tuple(e for e in entries_of(out) if e not in ours)
    if not previous and not force:
        what = (
            f"holds the output of csa {marker['command']}"
            if marker is not None
            else "is a non-empty directory that csa did not write"
        )
        raise CsaError(
            str(out),
            f"{what} (no {MARKER} of csa {command}): choose a new directory, or --force "
            f"to write csa {command}'s files there (nothing else in it is touched)",
        )
    return Claim(out, ours, previous, foreign)


def write_marker(out: Path, command: str, files: Iterable[str]) -> None:
    """Write (atomically) the marker of ``out``: ``command`` wrote ``files``."""
    doc = {"format": FORMAT, "command": command, "files": sorted(set(files))}
    write_text(out / MARKER, json.dumps(doc, indent=1) + "\n")


def entries_of(out: Path) -> list[str]:
    """The entries of ``out`` as a marker names them (sorted): each name directly in
    it, and ``DIR/NAME`` for what a folder in it holds (one level)."""
    names = []
    for p in sorted(out.iterdir()):
        if p.name == MARKER:
            continue
        names.append(p.name)
        if p.is_dir() and not p.is_symlink():
            names.extend(f"{p.name}/{q.name}" for q in sorted(p.iterdir()))
    return names


def _plain_name(name: str) -> bool:
    """An entry as a marker may name it: ``NAME`` or ``DIR/NAME``, no empty, '.' or
    '..' part, not the marker."""
    parts = name.split("/")
    return (
        0 < len(parts) <= 2
        and "\\" not in name
        and all(p and p not in (".", "..") for p in parts)
        and name != MARKER
    )  # fmt: skip


#: How much of an existing output file is read to tell whether it is csa's.
SNIFF_BYTES = 4096


def check_replaceable(path, signature: bytes, what: str, option: str = "-o",
                      force: bool = False) -> None:  # fmt: skip
    """Refuse to replace an existing file at ``path`` that is not a ``what`` (its first
    :data:`SNIFF_BYTES` bytes hold no ``signature``, such as ``b"format: csa.model/"``),
    unless ``force``: ``csa learn -o thesis.tex`` never overwrites the thesis.

    Raises
    ------
    CsaError
        Naming ``path``: it exists, is a regular file, and is not a ``what``.
    """
    p = Path(path)
    if force or not p.is_file():
        return  # (a missing file is made; a directory or device: the writer says so)
    try:
        with open(p, "rb") as f:
            head = f.read(SNIFF_BYTES)
    except OSError:
        head = b""
    if signature not in head:
        raise CsaError(
            str(p),
            f"exists and is not a {what}: {option} would replace it; choose another "
            "path, or --force to replace it",
        )
