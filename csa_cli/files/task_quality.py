"""The task file's ``quality`` block (``csa.task/2``), and the measures of a
``csa.task/1`` scenario.

:func:`check_quality` validates the block against the measure kinds'
declared fields (:data:`csa_cli.core.quality.MEASURES`, each kind's ``FIELDS`` and
``CRITERIA``) and returns :class:`~csa_cli.core.quality.Measure` s;
:func:`quality_of_scenario` gives the measures a ``csa.task/1`` scenario's keys stand
for (docs/formats.md), so a /1 file is scored as its /2 form would be.
"""

from __future__ import annotations

import re

from ..core.quality import MEASURES, RESERVED_KEYS, Field, Measure
from ..errors import FormatError
from .fields import (
    check_array,
    check_float,
    check_keys,
    check_list,
    check_mapping,
    check_str,
    join,
)

#: A measure's (or a variability's) name: a key of the quality block.
NAME = re.compile(r"[A-Za-z][A-Za-z0-9_-]*\Z")


def check_name(value, src: str, fld: str) -> str:
    """A name of the form ``[A-Za-z][A-Za-z0-9_-]*``."""
    s = check_str(value, src, fld)
    if not NAME.match(s):
        raise FormatError(
            src, f"expected a name of letters, digits, '_' and '-' starting with a letter, "
            f"got '{s}'", fld,
        )  # fmt: skip
    return s


def check_quality(value, src: str, fld: str, events, segment_names, variabilities=None):
    """The ``quality`` block: a list of measures, each ``{name, kind, pass?, fields}``.

    Parameters
    ----------
    events : sequence of str
        The task events a measure may name.
    segment_names : sequence of str
    variabilities : sequence or None
        The task's variabilities (objects with ``name`` and ``kind``) the measures'
        references are checked against; None: not checked (a converted ``csa.task/1``
        scenario, whose references are made with its variabilities).

    Returns
    -------
    tuple of Measure
    """
    items = check_list(value, src, fld)
    kinds = None if variabilities is None else {v.name: v.kind for v in variabilities}
    out, keys = [], {}
    for i, md in enumerate(items):
        mf = join(fld, i)
        check_mapping(md, src, mf)
        for req in ("name", "kind"):
            if req not in md:
                raise FormatError(src, "missing required field", join(mf, req))
        name = check_name(md["name"], src, join(mf, "name"))
        kind = check_str(md["kind"], src, join(mf, "kind"), tuple(MEASURES))
        cls = MEASURES[kind]
        check_keys(md, src, mf, ("name", "kind"), ("pass", *cls.FIELDS))
        fields = {
            k: _field(md.get(k, _ABSENT), f, src, join(mf, k), events, segment_names, kinds)
            for k, f in cls.FIELDS.items()
        }
        for k, f in cls.FIELDS.items():
            if f.type == "measure":
                _check_measure_ref(fields[k], f.refers, items, src, join(mf, k))
        criterion = None
        if "pass" in md:
            criterion = _criterion(md["pass"], cls.CRITERIA, src, join(mf, "pass"))
        m = Measure(name, kind, fields, criterion)
        for key in cls.keys(m):
            if key in RESERVED_KEYS:
                raise FormatError(src, f"'{key}' is a key of the quality block itself", mf)
            if key in keys:
                raise FormatError(
                    src, f"writes the key '{key}' that {keys[key]} writes", mf
                )  # fmt: skip
            keys[key] = mf
        out.append(m)
    return tuple(out)


#: A field the measure does not give (its default applies; an explicit null is refused).
_ABSENT = object()


def _field(value, f: Field, src, fld, events, segment_names, kinds):
    if value is _ABSENT:
        if f.default is None:
            raise FormatError(src, "missing required field", fld)
        value = f.default
    t = f.type
    if t == "float":
        return check_float(value, src, fld, f.lo, f.hi, f.lo_open)
    if t in ("names", "segments"):
        names = check_list(value, src, fld, min_len=1 if t == "segments" else 0)
        for k, n in enumerate(names):
            if t == "segments":
                check_str(n, src, join(fld, k), segment_names)
            else:
                _check_ref(n, f.refers, kinds, src, join(fld, k))
        return tuple(names)
    if t == "name":
        return _check_ref(value, f.refers, kinds, src, fld)
    if t == "measure":
        return check_name(value, src, fld)
    if t == "uv_box":
        a = check_array(value, src, fld, (2, 2))
        if (a < 0.0).any() or (a > 1.0).any() or not (a[0] < a[1]).all():
            raise FormatError(
                src, "expected [[u0, v0], [u1, v1]] in [0, 1] with u0 < u1 and v0 < v1", fld
            )  # fmt: skip
        return tuple(tuple(r) for r in a.tolist())
    if t == "widths":
        a = check_array(value, src, fld, (2,))
        if (a <= 0.0).any() or (a > 1.0).any():
            raise FormatError(src, "expected two widths in (0, 1] m", fld)
        return tuple(a.tolist())
    if t == "event":
        return check_str(value, src, fld, events)
    if t == "key":
        name = check_name(value, src, fld)
        if name in RESERVED_KEYS:
            raise FormatError(src, f"'{name}' is a key of the quality block itself", fld)
        return name
    if t == "choice":
        return check_str(value, src, fld, f.choices)
    raise AssertionError(f"unknown field type {t}")  # (a kind's FIELDS: a bug)


def _check_ref(value, refers: str, kinds, src: str, fld: str) -> str:
    name = check_name(value, src, fld)
    if kinds is None:
        return name
    if name not in kinds:
        raise FormatError(src, f"no variability named '{name}' (expected a {refers})", fld)
    if kinds[name] != refers:
        raise FormatError(
            src, f"'{name}' is a {kinds[name]} variability: expected a {refers}", fld
        )  # fmt: skip
    return name


def _check_measure_ref(name: str, refers: str, items, src: str, fld: str) -> None:
    kinds = {md.get("name"): md.get("kind") for md in items if isinstance(md, dict)}
    if name not in kinds:
        raise FormatError(src, f"no measure named '{name}' (expected a {refers})", fld)
    if kinds[name] != refers:
        raise FormatError(src, f"'{name}' is a {kinds[name]} measure: expected a {refers}", fld)


def _criterion(value, criteria, src: str, fld: str) -> dict:
    c = check_mapping(value, src, fld)
    if len(c) != 1 or next(iter(c)) not in criteria:
        raise FormatError(
            src, f"expected one criterion: {' or '.join(criteria)}", fld
        )  # fmt: skip
    (op, limit), = c.items()  # fmt: skip
    cf = join(fld, op)
    if op == "all":
        if limit is not True:
            raise FormatError(src, "expected true", cf)
        return {op: True}
    if op == "min_fraction":
        return {op: check_float(limit, src, cf, 0.0, 1.0)}
    return {op: check_float(limit, src, cf)}


def quality_of_scenario(scn: dict, src: str, events, segment_names, variabilities=None) -> tuple:
    """The measures a ``csa.task/1`` scenario stands for, by the keys it has:

    - ``holes`` (+ ``insert_tolerance``): ``inserted``, a targets_reached of the holes'
      target variabilities ``hole_1``, ``hole_2``, ... (the per-hole list under
      ``rivets``, each with its ``hole`` number);
    - ``marked_region`` (+ ``work_to_clear_marked``, ``work_to_clear_normal``,
      ``pad_radius``): ``marked_cleared`` (region_work of the region variability
      ``marked``), ``rest_polished`` (path_work excluding it), ``peak_force_n``;
    - ``layup_area_uv`` (+ ``roller_width``, ``min_pressure``): ``coverage``
      (footprint roller width x 4 mm), ``largest_gap_mm``, ``peak_force_n``.

    The criteria are the ones the study tasks were scored by. Checked as a quality
    block, against ``variabilities`` (the scenario's converted,
    :func:`csa_cli.files.task_world.from_scenario`) when given.
    """
    doc: list[dict] = []
    if "holes" in scn:
        n = len(check_list(scn["holes"], src, "scenario.holes"))
        doc.append({
            "name": "inserted", "kind": "targets_reached",
            "targets": [f"hole_{k + 1}" for k in range(n)], "event": "gripper_open",
            "tolerance": scn.get("insert_tolerance", 0.001), "list_key": "rivets",
            "index_key": "hole", "pass": {"all": True},
        })  # fmt: skip
    if "marked_region" in scn:
        r = scn.get("pad_radius", 0.015)
        doc += [
            {"name": "marked_cleared", "kind": "region_work", "region": "marked",
             "work": scn.get("work_to_clear_marked", 0.3), "tool_radius": r,
             "pass": {"min_fraction": 0.95}},
            {"name": "rest_polished", "kind": "path_work",
             "work": scn.get("work_to_clear_normal", 0.1), "tool_radius": r, "core": 0.7,
             "exclude": ["marked"], "pass": {"min_fraction": 0.90}},
        ]  # fmt: skip
    if "layup_area_uv" in scn:
        doc += [
            {"name": "coverage", "kind": "coverage", "area_uv": scn["layup_area_uv"],
             "min_force": scn.get("min_pressure", 10.0),
             "footprint": [scn.get("roller_width", 0.08), 0.004],
             "pass": {"min_fraction": 0.98}},
            {"name": "largest_gap_mm", "kind": "largest_gap", "of": "coverage",
             "pass": {"max": 5.0}},
        ]  # fmt: skip
    if "marked_region" in scn or "layup_area_uv" in scn:
        doc.append({"name": "peak_force_n", "kind": "peak_force"})
    return check_quality(doc, src, "scenario", events, segment_names, variabilities)
