"""Where a report goes: the output directory's checks and the swap that puts a built
report in place without touching a file of the user's (:mod:`csa_cli.files.outdir`)."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from ..errors import CsaError
from ..files.outdir import MARKER, Claim, claim, entries_of, write_marker


def check_out(out: Path, force: bool) -> Claim:
    here = Path.cwd().resolve()
    target = out.resolve()
    if target == here or target in here.parents:
        raise CsaError(
            "-o", f"'{out}' is the current directory or one of its parents: name a new one"
        )
    if out.exists() and not out.is_dir():
        raise CsaError("-o", f"'{out}' exists and is not a directory")
    return claim(out, "report", force, legacy=legacy_report)


#: What a report directory holds (a file of another name there is the user's).
REPORT_FILES = frozenset({
    "report.md", "table.csv", "table.tex", "measures.csv", "runs.csv", "tlx.csv",
    "tests.csv", "comparison.csv", "runs",
    *(f"{fig}.{fmt}" for fig in ("times", "tlx") for fmt in ("png", "svg", "pdf")),
})  # fmt: skip


def legacy_report(out: Path) -> frozenset | None:
    """The entries of a report written before output markers, or None: a report.md
    beside only a report's own files (:data:`REPORT_FILES`, figures in ``runs/``)."""
    if not (out / "report.md").is_file():
        return None
    ours = entries_of(out)
    for e in ours:
        top, _, inner = e.partition("/")
        if top not in REPORT_FILES or (top == "runs") != (out / top).is_dir():
            return None
        if inner and not (inner.endswith((".png", ".svg", ".pdf")) and (out / e).is_file()):
            return None
    return frozenset(ours)


def swap(tmp: Path, out: Path, claimed: Claim) -> None:
    """Put the report built in ``tmp`` in place of ``out``: the whole directory renamed
    onto it when ``out`` holds only an earlier report's entries; else entry by entry,
    replacing only the earlier report's entries and keeping everything else."""
    made = sorted(p.name for p in tmp.iterdir() if p.name != MARKER)
    clash = sorted(f for f in claimed.foreign if f.split("/")[0] in made)
    if clash:
        raise CsaError(
            str(out / clash[0]),
            "is not a file of an earlier csa report here, and the report writes this "
            "name: move it or choose another -o",
        )
    write_marker(tmp, "report", entries_of(tmp))
    if not claimed.foreign:
        _rename_onto(tmp, out)
        return
    for name in made:
        _rename_onto(tmp / name, out / name)
    for name in sorted(e for e in claimed.ours - set(made) if "/" not in e):  # (earlier)
        old = out / name
        if any(f.startswith(f"{name}/") for f in claimed.foreign):
            continue  # (a folder of an earlier report now holding the user's files: kept)
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old)
        elif old.exists() or old.is_symlink():
            old.unlink()
    os.replace(tmp / MARKER, out / MARKER)
    tmp.rmdir()


def _rename_onto(new: Path, target: Path) -> None:
    """Rename ``new`` onto ``target`` (a file or a directory): an existing directory is
    moved aside first and removed once ``new`` is in place."""
    if target.is_dir() and not target.is_symlink():
        old = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".old", dir=target.parent))
        old.rmdir()
        os.replace(target, old)
        try:
            os.replace(new, target)
        except BaseException:
            os.replace(old, target)
            raise
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(new, target)
