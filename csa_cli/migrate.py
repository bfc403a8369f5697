"""``csa migrate``: a ``csa.task/1`` file rewritten as ``csa.task/2``.

The ``scenario`` of a version-1 file is replaced by the blocks it stands for, as
:func:`csa_cli.files.task_file.load_task` converts it at load: ``variability``
(targets off their nominal positions, a region that needs more force, a misaligned
segment), ``fixtures`` (a part holder) and ``quality`` (the measures, every field
written out, defaults too). Everything else is kept as it was. The new file loads to
the same task: the same segments, variabilities, fixtures and measures.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import CsaError
from .files.atomic import exists, write_text
from .files.fields import load_yaml
from .files.reading import resolve
from .files.task_file import FORMAT_V2, load_task
from .files.task_world import fixtures_doc, variability_doc
from .files.yamlio import dump_yaml


def _plain(x):
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, tuple | list):
        if all(isinstance(s, str) for s in x):
            return list(x)
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, bool | str) or x is None:
        return x
    if isinstance(x, int | float | np.integer | np.floating):
        return float(x) if isinstance(x, float | np.floating) else int(x)
    return x


def quality_doc(measures) -> list:
    """Measures as a ``quality:`` block (every field written out)."""
    out = []
    for m in measures:
        d = {"name": m.name, "kind": m.kind, **{k: _plain(v) for k, v in m.fields.items()}}
        if m.criterion is not None:
            d["pass"] = _plain(m.criterion)
        out.append(d)
    return out


def migrate_task(source: str | Path, output: str | Path, force: bool = False) -> dict:
    """Write ``source`` (``csa.task/1``) as a ``csa.task/2`` file at ``output``.

    Refuses an ``output`` that exists (unless ``force``) or is ``source`` itself, and a
    source that is not version 1. Returns a summary.
    """
    source, output = Path(source), Path(output)
    task = load_task(source)
    if task.format != "csa.task/1":
        raise CsaError(str(source), f"format: already {task.format}, nothing to migrate")
    if exists(output) and resolve(output, str(output)) == resolve(source, str(source)):
        raise CsaError(str(output), "is the source file: write the new version elsewhere")
    if exists(output) and not force:
        raise CsaError(str(output), "exists: remove it or give --force to replace it")
    doc = dict(load_yaml(source))
    doc.pop("scenario", None)
    out = {"format": FORMAT_V2}
    out.update({k: v for k, v in doc.items() if k != "format"})
    if task.variability:
        out["variability"] = variability_doc(task.variability)
    if task.fixtures:
        out["fixtures"] = fixtures_doc(task.fixtures)
    if task.quality:
        out["quality"] = quality_doc(task.quality)
    # relative paths in the file are relative to its folder: keep them valid
    base_in = resolve(source, str(source)).parent
    base_out = resolve(output, str(output)).parent
    for key in ("surface",):
        if key in out and base_in != base_out:
            out[key] = _relative(base_in / out[key], base_out)
    if "workpiece" in out and "mesh" in out["workpiece"] and base_in != base_out:
        mesh = _relative(base_in / out["workpiece"]["mesh"], base_out)
        out["workpiece"] = {**out["workpiece"], "mesh": mesh}
    write_text(output, dump_yaml(out))
    check = load_task(output)
    return {"source": str(source), "output": str(output), "format": check.format,
            "variabilities": len(check.variability), "measures": len(check.quality)}  # fmt: skip


def _relative(path: Path, base: Path) -> str:
    import os

    return os.path.relpath(path.resolve(), base)


__all__ = ["migrate_task", "quality_doc"]
