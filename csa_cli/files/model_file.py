"""The model file, ``csa.model/2``: everything ``csa run`` needs (docs/formats.md).

JSON (floats written with ``repr``, so a model round-trips bit for bit and the same
task gives a byte-identical file). It embeds the task file's content and sha256, and
references the surface (and mesh) by a path relative to the model file plus its sha256,
so ``run`` refuses a surface that changed after learning. Its ``content_sha256`` covers
everything else it holds (the embedded task, the DMP weights), so ``run`` refuses a model
edited after learning too (``csa.model/1`` had no such hash).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.dmp import DMP
from ..core.learned import Learned
from ..errors import FormatError
from .atomic import write_text
from .fields import (
    check_array,
    check_float,
    check_format,
    check_int,
    check_keys,
    check_list,
    check_mapping,
    check_path,
    join,
    sha256_file,
)
from .reading import check_file, read_bytes, resolve
from .task_file import MAX_SEGMENT_S, Segment, Task, task_from_doc

FORMAT = "csa.model/2"
#: The largest model file read, bytes (an hour's segment at 10 kHz learns to far less).
MAX_MODEL_BYTES = 256_000_000
_REQUIRED = (
    "format", "csa_version", "task_name", "task_file", "task_sha256", "task", "surface",
    "mesh", "control_rate", "source", "demos", "segments", "content_sha256",
)  # fmt: skip
_SEG_REQUIRED = ("index", "name", "mode", "variables", "duration", "forward", "backward")
_SEG_OPTIONAL = ("orientation", "demo_std", "learned")
#: Keys of a segment's ``learned`` entry (:func:`csa_cli.core.learned.learned_to_dict`).
_LEARNED_KEYS = ("variables", "k_std", "floor", "smooth", "phase", "directions", "sd", "scales")
#: Largest deviation of a learned basis from orthonormal, and of a scale from its range.
LEARNED_TOL = 1e-6


@dataclass(frozen=True)
class ModelSegment:
    """One learned segment.

    Attributes
    ----------
    spec : Segment
        The task file's segment (corrections, events, orientation mode...).
    forward, backward : DMP
    orient_t : array, shape (k,) or None
    orient_q : array, shape (k, 4) or None
        Free space: orientation waypoints (times from the segment start, quaternions
        [x, y, z, w]), interpolated by nlerp with the min-jerk timing.
    learned : Learned or None
        Corrections learned from demonstrations (the task's ``corrections.learned``).
    """

    spec: Segment
    forward: DMP
    backward: DMP
    orient_t: np.ndarray | None
    orient_q: np.ndarray | None
    learned: Learned | None = None

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def mode(self) -> str:
        return self.spec.mode

    @property
    def duration(self) -> float:
        return self.forward.duration


@dataclass(frozen=True)
class Model:
    """A validated model file."""

    path: Path
    doc: dict
    task: Task
    segments: tuple
    surface_path: Path | None
    mesh_path: Path | None
    sha256: str


def content_sha256(doc: dict) -> str:
    """Hex sha256 of a model document without its ``content_sha256`` key: its canonical
    JSON (keys sorted, compact, floats by repr), so it does not depend on how the file
    is laid out, only on what it holds. An integrity check against a model edited after
    learning (by hand or by a tool), not a signature: whoever edits the file can also
    recompute it."""
    body = {k: v for k, v in doc.items() if k != "content_sha256"}
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def save_model(path: str | Path, doc: dict) -> None:
    """Write a model document atomically (compact JSON, deterministic), with its
    :func:`content_sha256`."""
    doc = {**doc, "content_sha256": content_sha256(doc)}
    write_text(path, json.dumps(doc, separators=(",", ":"), allow_nan=False) + "\n")


#: Ranges of a model's DMP parameters that ``csa learn`` writes (it learns with alpha up
#: to 1000, beta = alpha / 4, a_s ~4.6; positions in metres, (u, v) in [0, 1], forces in
#: newtons); beyond them a hand-edited file would overflow the integration.
DMP_RANGES = {
    "alpha": 1000.0, "beta": 1000.0, "a_s": 100.0,
    "x0": 1e3, "goal": 1e3, "weights": 1e12, "widths": 1e15, "centers": 1.0,
}  # fmt: skip


def _check_dmp_range(dmp: DMP, src: str, field: str, rate: float) -> None:
    """A DMP's parameters inside the ranges ``csa learn`` produces (DMP_RANGES)."""
    if not 2.0 / rate <= dmp.duration <= MAX_SEGMENT_S:
        raise FormatError(
            src, f"expected a duration from {2.0 / rate:g} to {MAX_SEGMENT_S:g} s, "
            f"got {dmp.duration:g}", join(field, "duration"),
        )  # fmt: skip
    for name, top in DMP_RANGES.items():
        v = np.abs(np.asarray(getattr(dmp, name), dtype=float)).max()
        if not v <= top:
            raise FormatError(
                src, f"expected magnitudes up to {top:g}, got {v:g}", join(field, name)
            )  # fmt: skip


def _check_learned(sd: dict, spec: Segment, src: str, f: str) -> Learned | None:
    """A segment's ``learned`` entry, validated against the embedded task's choice."""
    choice = spec.corrections.learned
    fl = join(f, "learned")
    if choice is None:
        if "learned" in sd:
            raise FormatError(src, "the embedded task's segment learns no corrections", fl)
        return None
    if "learned" not in sd:
        raise FormatError(src, "missing required field (the task's corrections.learned)", fl)
    ld = check_mapping(sd["learned"], src, fl)
    check_keys(ld, src, fl, _LEARNED_KEYS, ())
    if ld["variables"] != list(choice.variables):
        raise FormatError(
            src, f"expected the embedded task's {list(choice.variables)}", join(fl, "variables")
        )
    for k in ("k_std", "floor", "smooth"):
        if check_float(ld[k], src, join(fl, k)) != getattr(choice, k):
            raise FormatError(src, f"expected the embedded task's {getattr(choice, k)!r}",
                              join(fl, k))  # fmt: skip
    m = len(choice.variables)
    phase = check_array(ld["phase"], src, join(fl, "phase"), (None,))
    n = len(phase)
    if n < 2 or phase[0] != 0.0 or phase[-1] != 1.0 or not np.all(np.diff(phase) > 0):
        raise FormatError(src, "expected increasing phases from 0 to 1 (2 or more)",
                          join(fl, "phase"))  # fmt: skip
    e = check_array(ld["directions"], src, join(fl, "directions"), (n, m, m))
    sdv = check_array(ld["sd"], src, join(fl, "sd"), (n, m))
    scales = check_array(ld["scales"], src, join(fl, "scales"), (n, m))
    gram = np.einsum("pki,pkj->pij", e, e) - np.eye(m)
    if not np.abs(gram).max() <= LEARNED_TOL:
        raise FormatError(src, "expected orthonormal directions", join(fl, "directions"))
    if not sdv.min() >= 0.0:
        raise FormatError(src, "expected standard deviations >= 0", join(fl, "sd"))
    if not (scales.min() >= choice.floor - LEARNED_TOL and scales.max() <= 1.0 + LEARNED_TOL):
        raise FormatError(
            src, f"expected scales in [{choice.floor:g}, 1]", join(fl, "scales")
        )  # fmt: skip
    index = tuple(spec.variables.index(v) for v in choice.variables)
    return Learned(choice.variables, index, phase, e, sdv, scales, choice.k_std, choice.floor,
                   choice.smooth)  # fmt: skip


def load_model(path: str | Path, check_files: bool = True) -> Model:
    """Read and validate a model file.

    With ``check_files`` the referenced surface (and mesh) must exist and have the
    sha256 they had when the model was learned.
    """
    path = Path(path)
    src = str(path)
    data = read_bytes(path, MAX_MODEL_BYTES)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise FormatError(src, "not a model file (expected JSON text)") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FormatError(src, f"not valid JSON (line {exc.lineno}): {exc.msg}") from None
    except ValueError as exc:  # an integer of more than 4300 digits (int's own limit)
        raise FormatError(src, f"not valid JSON: {exc}") from None
    except RecursionError:
        raise FormatError(src, "not valid JSON: nested too deeply") from None
    check_mapping(doc, src, "")
    if doc.get("format") == "csa.model/1":
        raise FormatError(
            src, "a csa.model/1 file (it has no content_sha256 to check it by): learn it "
            "again with this csa", "format",
        )  # fmt: skip
    check_format(doc, src, FORMAT)
    check_keys(doc, src, "", _REQUIRED, ())
    try:
        edited = content_sha256(doc) != doc["content_sha256"]
    except (ValueError, TypeError):  # (a value JSON cannot hold: not one csa wrote)
        edited = True
    if edited:
        raise FormatError(
            src, "the model was edited after learning (its content no longer matches its "
            "sha256): run `csa learn` again", "content_sha256",
        )  # fmt: skip
    base = resolve(path, src).parent
    refs = {}
    for key in ("surface", "mesh"):
        r = doc[key]
        if r is None:
            refs[key] = None
            continue
        check_mapping(r, src, key)
        check_keys(r, src, key, ("path", "sha256"), ())
        p = resolve(base / check_path(r["path"], src, join(key, "path")), src, join(key, "path"))
        if check_files:
            if not p.exists():
                raise FormatError(
                    src,
                    f"the {key} file is missing: {p} (the model names it by a path relative "
                    "to itself: move the two together, or run `csa learn` again)",
                    join(key, "path"),
                )
            check_file(p, src, join(key, "path"), f"{key} file")
            if sha256_file(p) != r["sha256"]:
                raise FormatError(
                    src,
                    f"the {key} file {p} changed after learning (sha256 differs); "
                    "run `csa learn` again",
                    join(key, "sha256"),
                )
        refs[key] = p
    task = task_from_doc(doc["task"], Path(src + "#task"), check_files=False)
    rate = check_float(doc["control_rate"], src, "control_rate", 0.0, lo_open=True)
    if rate != task.control_rate:
        raise FormatError(
            src, f"{rate:g} Hz, but the embedded task's is {task.control_rate:g} Hz",
            "control_rate",
        )  # fmt: skip
    sha = doc["task_sha256"]
    if not (isinstance(sha, str) and len(sha) == 64 and all(c in "0123456789abcdef" for c in sha)):
        raise FormatError(src, "expected a sha256 (64 hex digits)", "task_sha256")
    if refs["surface"] is None and any(s.mode == "surface" for s in task.segments):
        raise FormatError(src, "the task has surface segments: a surface is required", "surface")
    segs = check_list(doc["segments"], src, "segments", min_len=1)
    if len(segs) != len(task.segments):
        raise FormatError(
            src, f"{len(segs)} segments, but the task has {len(task.segments)}", "segments"
        )
    out = []
    for i, (sd, spec) in enumerate(zip(segs, task.segments, strict=True)):
        f = f"segments[{i}]"
        check_mapping(sd, src, f)
        check_keys(sd, src, f, _SEG_REQUIRED, _SEG_OPTIONAL)
        if sd["name"] != spec.name or sd["mode"] != spec.mode:
            raise FormatError(src, "does not match the embedded task's segment", join(f, "name"))
        if check_int(sd["index"], src, join(f, "index")) != i:
            raise FormatError(src, f"expected {i} (the segment's place)", join(f, "index"))
        duration = check_float(sd["duration"], src, join(f, "duration"), 2.0 / rate, MAX_SEGMENT_S)
        variables = check_list(sd["variables"], src, join(f, "variables"))
        if variables != list(spec.variables):
            raise FormatError(
                src, f"expected the embedded task's {list(spec.variables)}", join(f, "variables")
            )  # fmt: skip
        dmps = []
        for key in ("forward", "backward"):
            dd = check_mapping(sd[key], src, join(f, key))
            for k in ("duration", "alpha", "beta", "a_s"):  # (numpy would take "2.0", true)
                if k in dd:
                    check_float(dd[k], src, join(join(f, key), k))
            for k, shape in (("x0", (None,)), ("goal", (None,)), ("centers", (None,)),
                             ("widths", (None,)), ("weights", (None, None))):  # fmt: skip
                if k in dd:
                    check_array(dd[k], src, join(join(f, key), k), shape)
            try:
                dmps.append(DMP.from_dict(dd))
            except (ValueError, TypeError, KeyError, OverflowError) as exc:
                raise FormatError(src, f"invalid DMP: {exc}", join(f, key)) from None
            _check_dmp_range(dmps[-1], src, join(f, key), rate)
        fwd, bwd = dmps
        if not (fwd.duration == bwd.duration == duration):
            raise FormatError(
                src, f"{duration:g} s, but the DMPs last {fwd.duration:g} s (forward) and "
                f"{bwd.duration:g} s (backward)", join(f, "duration"),
            )  # fmt: skip
        if fwd.n_vars != 3 or bwd.n_vars != 3:
            raise FormatError(src, "expected DMPs of 3 variables", join(f, "forward"))
        ot = oq = None
        if spec.mode == "free":
            if "orientation" not in sd:
                raise FormatError(src, "missing required field", join(f, "orientation"))
            od = check_mapping(sd["orientation"], src, join(f, "orientation"))
            ot = check_array(od.get("t"), src, join(f, "orientation.t"), (None,))
            if len(ot) < 2:
                raise FormatError(
                    src, f"expected 2 orientation waypoints or more, got {len(ot)}",
                    join(f, "orientation.t"),
                )  # fmt: skip
            oq = check_array(od.get("q"), src, join(f, "orientation.q"), (len(ot), 4))
            if len(ot) and not np.all(np.diff(ot) > 0):
                raise FormatError(
                    src, "expected strictly increasing times", join(f, "orientation.t")
                )
            norms = np.linalg.norm(oq, axis=1)
            if not np.all(np.abs(norms - 1.0) < 1e-6):
                k = int(np.argmax(np.abs(norms - 1.0)))
                raise FormatError(
                    src, f"expected unit quaternions, row {k} has norm {norms[k]:g}",
                    join(f, "orientation.q"),
                )  # fmt: skip
        learned = _check_learned(sd, spec, src, f)
        out.append(ModelSegment(spec, fwd, bwd, ot, oq, learned))
    return Model(
        path=resolve(path, src),
        doc=doc,
        task=task,
        segments=tuple(out),
        surface_path=refs["surface"],
        mesh_path=refs["mesh"],
        sha256=hashlib.sha256(data).hexdigest(),
    )
