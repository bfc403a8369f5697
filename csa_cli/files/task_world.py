"""The real cell in a task file: the ``variability:`` and ``fixtures:`` blocks
(``csa.task/2``), and the ``csa.task/1`` scenario converted into them.

:func:`check_variability` reads and validates the variability block against the schema
of :data:`csa_cli.core.variability.KINDS` (every field's shape, unit bounds, and every
value a declared distribution can draw), the segments it names, and what the task
has (a surface for (u, v) kinds, a work piece for the part's pose and shape).
:func:`check_fixtures` reads the fixtures block. :func:`from_scenario` converts a
``csa.task/1`` study scenario into the equivalent variabilities and fixtures
(docs/formats.md). :func:`variability_doc` writes variabilities back as a block.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from ..core.variability import (
    BUMP_FIELDS,
    DISTRIBUTIONS,
    KINDS,
    MIN_ACCEPTANCE,
    ONE_OF,
    SINGLE_KINDS,
    Distribution,
    FieldSpec,
    Variability,
)
from ..errors import FormatError
from .fields import check_array, check_keys, check_list, check_mapping, check_str, join

#: A variability's name.
NAME_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9_-]*\Z")
#: Fixture kinds.
FIXTURE_KINDS = ("part_holder",)
#: N: the force a ``csa.task/1`` marked region needs (the simulated expert's
#: ``marked_force`` default, with which the bundled traces were recorded).
V1_MARKED_FORCE_N = 18.0
#: Kinds whose fields are surface coordinates (they need the task's surface).
_UV_KINDS = ("region", "part_shape")


@dataclass(frozen=True)
class Fixture:
    """A fixture of the cell.

    Attributes
    ----------
    kind : str
        ``part_holder``: the parts a gripper task picks, standing upright with their
        heads at ``positions``, on a plate below them.
    positions : array, shape (n, 3)
        m, world.
    """

    kind: str
    positions: np.ndarray


# -- variability -----------------------------------------------------------------------


def check_variability(value, src: str, fld: str, segments, has_surface: bool,
                      has_part: bool) -> tuple[Variability, ...]:  # fmt: skip
    """The ``variability`` block: a list of variabilities.

    Parameters
    ----------
    value : list
        The parsed block.
    src, fld : str
        The file and the block's field, for messages.
    segments : sequence of Segment
        The task's segments (names and modes).
    has_surface, has_part : bool
        Whether the task has a surface, and a work piece (mesh or surface) to move.

    Raises
    ------
    FormatError
        ``FILE: variability[1].offset.normal.sd: ...`` for the first problem found.
    """
    modes = {s.name: s.mode for s in segments}
    items = check_list(value, src, fld)
    out, seen = [], {}
    for i, item in enumerate(items):
        f = join(fld, i)
        check_mapping(item, src, f)
        name = check_str(item.get("name"), src, join(f, "name")) if "name" in item else None
        if name is None:
            raise FormatError(src, "missing required field", join(f, "name"))
        if not NAME_PATTERN.match(name):
            raise FormatError(
                src, f"expected a name of letters, digits, '_' and '-' (starting with a "
                f"letter), got '{name}'", join(f, "name"),
            )  # fmt: skip
        if name in seen:
            raise FormatError(
                src, f"the name '{name}' is used by {join(fld, seen[name])} too", join(f, "name")
            )  # fmt: skip
        seen[name] = i
        if "kind" not in item:
            raise FormatError(src, "missing required field", join(f, "kind"))
        kind = check_str(item["kind"], src, join(f, "kind"), tuple(KINDS))
        specs = KINDS[kind]
        check_keys(item, src, f, ("name", "kind"), tuple(specs))
        for key, spec in specs.items():
            if spec.required and key not in item:
                raise FormatError(src, "missing required field", join(f, key))
        if kind in ONE_OF:
            given = [k for k in ONE_OF[kind] if k in item]
            if len(given) != 1:
                a, b = ONE_OF[kind]
                at = join(f, given[-1] if given else a)
                raise FormatError(src, f"a {kind} takes exactly one of '{a}' and '{b}'", at)
        if kind in SINGLE_KINDS and any(v.kind == kind for v in out):
            raise FormatError(src, f"a task has one {kind} at most", join(f, "kind"))
        needs_surface = kind in _UV_KINDS and (kind != "part_shape" or "bump" in item)
        needs_surface = needs_surface or (kind == "path_offset" and "offset_uv" in item)
        if needs_surface and not has_surface:
            raise FormatError(
                src, f"a {kind} in surface coordinates needs the task's 'surface' file",
                join(f, "kind"),
            )  # fmt: skip
        if kind.startswith("part_") and not has_part:
            raise FormatError(
                src, f"a {kind} needs a work piece (workpiece.mesh or surface)", join(f, "kind")
            )  # fmt: skip
        fields = {}
        for key in item:
            if key in ("name", "kind"):
                continue
            spec, kf = specs[key], join(f, key)
            if spec.shape is None:
                fields[key] = _segments(item[key], src, kf, modes, kind, item)
            elif spec.shape == "bump":
                bd = check_mapping(item[key], src, kf)
                check_keys(bd, src, kf, tuple(BUMP_FIELDS))
                fields[key] = {
                    k: number_field(bd[k], src, join(kf, k), s) for k, s in BUMP_FIELDS.items()
                }
            else:
                fields[key] = number_field(item[key], src, kf, spec)
        if kind == "part_pose":  # both written out, so the summary shows the pair
            for key in ("translation", "rotation"):
                fields.setdefault(key, np.zeros(3))
        out.append(Variability(name, kind, fields))
    return tuple(out)


def _segments(value, src: str, fld: str, modes: dict, kind: str, item) -> tuple[str, ...]:
    """The segment names a variability acts in: at least one, each a segment of the
    task, of the mode the variability's fields are in."""
    names = check_list(value, src, fld, min_len=1)
    want = None
    if kind == "path_offset":
        want = "surface" if "offset_uv" in item else "free"
    for k, n in enumerate(names):
        check_str(n, src, join(fld, k))
        if n not in modes:
            raise FormatError(
                src, f"no segment is named '{n}' (the task's: {', '.join(modes)})", join(fld, k)
            )  # fmt: skip
        if want is not None and modes[n] != want:
            unit = "offset_uv" if want == "surface" else "offset"
            raise FormatError(
                src, f"'{n}' is a {modes[n]} segment: a path offset given as '{unit}' "
                f"moves {want} segments only", join(fld, k),
            )  # fmt: skip
    if len(set(names)) != len(names):
        raise FormatError(src, "a segment is listed twice", fld)
    return tuple(names)


def _bounds_text(spec: FieldSpec) -> str:
    unit = f" {spec.unit}" if spec.unit and spec.unit != "rad" else (" rad" if spec.unit else "")
    what = "a length" if spec.norm else "values"
    return f"{what} in [{spec.lo:g}, {spec.hi:g}]{unit}"


def _check_bounds(lo: np.ndarray, hi: np.ndarray, src: str, fld: str, spec: FieldSpec,
                  what: str) -> None:  # fmt: skip
    """``lo`` .. ``hi`` (the smallest and largest values a field can take) within the
    field's physical bounds."""
    if spec.norm:
        reach = float(np.linalg.norm(np.maximum(np.abs(lo), np.abs(hi))))
        ok = reach <= spec.hi
    else:
        ok = bool(np.all(lo >= spec.lo) and np.all(hi <= spec.hi))
    if not ok:
        shown = lo.tolist() if np.array_equal(lo, hi) else f"{lo.tolist()} .. {hi.tolist()}"
        raise FormatError(src, f"{what} {shown}: expected {_bounds_text(spec)}", fld)


def number_field(value, src: str, fld: str, spec: FieldSpec):
    """A numeric field: a value of the field's shape within its bounds, or a
    distribution all of whose draws are."""
    if not isinstance(value, dict):
        a = check_array(value, src, fld, spec.shape)
        _check_bounds(a, a, src, fld, spec, "got")
        return float(a) if a.ndim == 0 else a
    if not spec.drawn:
        raise FormatError(
            src, "expected a value, not a distribution (the model's nominal is fixed: "
            "draw the offset instead)", fld,
        )  # fmt: skip
    d = value
    given = [k for k in DISTRIBUTIONS if k in d]
    if len(given) != 1:
        raise FormatError(
            src, "expected a value or a distribution {normal: {mean, sd}, within: [lo, hi]} "
            "or {uniform: {low, high}}", fld,
        )  # fmt: skip
    kind = given[0]
    check_keys(d, src, fld, (kind,), ("within",) if kind == "normal" else ())
    pf = join(fld, kind)
    pd = check_mapping(d[kind], src, pf)
    check_keys(pd, src, pf, DISTRIBUTIONS[kind])
    params = {k: check_array(pd[k], src, join(pf, k), spec.shape) for k in DISTRIBUTIONS[kind]}
    within = None
    if kind == "normal":
        sd = params["sd"]
        if np.any(sd < 0):
            raise FormatError(src, f"expected sd >= 0, got {sd.tolist()}", join(pf, "sd"))
        if "within" in d:
            wf = join(fld, "within")
            w = check_array(d["within"], src, wf, (2, *spec.shape))
            if np.any(w[0] > w[1]):
                raise FormatError(src, "expected [lo, hi] with lo <= hi", wf)
            _check_bounds(w[0], w[1], src, wf, spec, "bounds")
            within = (w[0], w[1])
        elif np.any(sd > 0):
            raise FormatError(
                src, f"a normal can draw any value: give 'within' (truncation bounds, "
                f"{_bounds_text(spec)})", fld,
            )  # fmt: skip
    else:
        if np.any(params["low"] > params["high"]):
            raise FormatError(src, "expected low <= high", join(pf, "high"))
    if spec.shape == ():
        params = {k: float(v) for k, v in params.items()}
        if within is not None:
            within = (float(within[0]), float(within[1]))
    dist = Distribution(kind, params, within)
    lo, hi = (np.asarray(b, float) for b in dist.support())
    _check_bounds(lo, hi, src, fld, spec, "can draw")
    if dist.acceptance() < MIN_ACCEPTANCE:
        raise FormatError(
            src, f"the normal falls within its bounds with probability "
            f"{dist.acceptance():.2g} for some value: expected at least {MIN_ACCEPTANCE:g} "
            "(move 'within' or the mean)", join(fld, "within"),
        )  # fmt: skip
    return dist


# -- fixtures --------------------------------------------------------------------------


def check_fixtures(value, src: str, fld: str) -> tuple[Fixture, ...]:
    """The ``fixtures`` block: ``[{kind: part_holder, positions: [[x, y, z], ...]}]``."""
    out = []
    for i, item in enumerate(check_list(value, src, fld)):
        f = join(fld, i)
        check_mapping(item, src, f)
        check_keys(item, src, f, ("kind", "positions"))
        kind = check_str(item["kind"], src, join(f, "kind"), FIXTURE_KINDS)
        pts = check_array(item["positions"], src, join(f, "positions"), (None, 3))
        if len(pts) == 0 or np.abs(pts).max() > 10.0:
            raise FormatError(
                src, "expected at least one position within 10 m of the robot's base",
                join(f, "positions"),
            )  # fmt: skip
        out.append(Fixture(kind, pts))
    return tuple(out)


# -- csa.task/1 ------------------------------------------------------------------------


def from_scenario(scn: dict, segments) -> tuple[tuple[Variability, ...], tuple[Fixture, ...]]:
    """The variabilities and fixtures equivalent to a (validated) ``csa.task/1``
    scenario, by the keys it has: ``holes`` + ``hole_errors`` -> a target_offset
    ``hole_K`` per hole (worked at by the segment ending in ``gripper_open`` nearest
    to it); ``marked_region`` -> a region ``marked`` needing :data:`V1_MARKED_FORCE_N`;
    ``misaligned_segment`` + ``misalignment_uv`` -> a path_offset ``misaligned`` (the
    real path is the model's minus the misalignment); ``holder`` -> a part_holder."""
    out, fixtures = [], []
    if "holes" in scn:
        holes = np.asarray(scn["holes"], dtype=float)
        errs = np.asarray(scn.get("hole_errors", np.zeros_like(holes)), dtype=float)
        free = [s for s in segments if s.mode == "free"]
        releasing = [s for s in free if "gripper_open" in s.end_events] or free
        for k, (hole, err) in enumerate(zip(holes, errs, strict=True)):
            near = min(releasing, key=lambda s: float(np.hypot(*(s.values[-1][:2] - hole[:2]))))
            fields = {"target": hole, "offset": err, "segments": (near.name,)}
            out.append(Variability(f"hole_{k + 1}", "target_offset", fields))
    if "marked_region" in scn:
        m = scn["marked_region"]
        fields = {"center_uv": np.asarray(m["center_uv"], dtype=float),
                  "radius_uv": float(m["radius_uv"]), "force": V1_MARKED_FORCE_N}  # fmt: skip
        out.append(Variability("marked", "region", fields))
    if scn.get("misaligned_segment"):
        d = np.asarray(scn.get("misalignment_uv", [0.0, 0.0]), dtype=float)
        fields = {"segments": (scn["misaligned_segment"],), "offset_uv": 0.0 - d}
        out.append(Variability("misaligned", "path_offset", fields))
    if "holder" in scn:
        fixtures.append(Fixture("part_holder", np.asarray(scn["holder"], dtype=float)))
    return tuple(out), tuple(fixtures)


def _doc_value(x):
    if isinstance(x, Distribution):
        d = {x.kind: {k: _doc_value(v) for k, v in x.params.items()}}
        if x.within is not None:
            d["within"] = [_doc_value(x.within[0]), _doc_value(x.within[1])]
        return d
    if isinstance(x, dict):
        return {k: _doc_value(v) for k, v in x.items()}
    if isinstance(x, tuple) and all(isinstance(s, str) for s in x):
        return list(x)
    a = np.asarray(x, dtype=float)
    return float(a) if a.ndim == 0 else a.tolist()


def variability_doc(variabilities) -> list:
    """Variabilities as a ``variability:`` block (plain lists and numbers), for
    ``csa migrate``; :func:`check_variability` reads it back to the same values."""
    return [
        {"name": v.name, "kind": v.kind, **{k: _doc_value(x) for k, x in v.fields.items()}}
        for v in variabilities
    ]


def fixtures_doc(fixtures) -> list:
    """Fixtures as a ``fixtures:`` block."""
    return [{"kind": f.kind, "positions": np.asarray(f.positions).tolist()} for f in fixtures]


__all__ = [
    "FIXTURE_KINDS",
    "Fixture",
    "check_fixtures",
    "check_variability",
    "fixtures_doc",
    "from_scenario",
    "variability_doc",
]
