"""``csa surface eval`` and ``csa surface info``: what a surface model says, for authoring.

``eval`` gives, at each (u, v) in [0, 1]^2, the point r(u, v), the partial derivatives
r_u and r_v, the unit normal and the tool orientation that puts the tool z axis into
the surface (along -normal) with x along a heading (default: the surface's u direction
r_u) - the values a ``csa.task/2`` waypoint ``on_surface`` / ``along_normal`` resolves
to. ``info`` gives the B-spline's degrees and control net, its bounding box and the
correction frame of Eq. 6. Both work in the surface file's own coordinates, or in the
world of a task (``task``: its work-piece pose applied, as ``csa learn`` does).

The maths is the surface library's (:func:`csa_cli.files.task_surface.surface_point`);
this module parses the command's values and lays out the answer.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .errors import CsaError
from .files.fields import csv_number

#: Grid (per parameter) on which ``info`` samples the surface for its bounding box.
INFO_GRID = 101


def parse_uv(values) -> np.ndarray:
    """``U V [U V ...]`` from the command line as an array, shape (n, 2), in [0, 1].

    Raises
    ------
    CsaError
        ``U: ...`` or ``V: ...`` naming the bad value and its pair.
    """
    for text in values:  # (unknown options reach here: the command takes "-0.1")
        if text.startswith("--"):
            raise CsaError(text, "no such option (see 'csa surface eval --help')")
    if not values:
        raise CsaError("U V", "expected at least one pair of surface coordinates u v")
    if len(values) % 2:
        raise CsaError(
            "U V", f"expected pairs of numbers u v, got {len(values)} numbers (the last has no v)"
        )  # fmt: skip
    out = np.empty((len(values) // 2, 2))
    for k, text in enumerate(values):
        name, pair = ("U", "V")[k % 2], k // 2 + 1
        try:
            x = csv_number(text)
        except ValueError:
            raise CsaError(name, f"expected a number, got '{text}' (pair {pair})") from None
        if not (math.isfinite(x) and 0.0 <= x <= 1.0):
            raise CsaError(name, f"expected a value in [0, 1], got {text} (pair {pair})")
        out[pair - 1, k % 2] = x
    return out


def check_heading(heading) -> np.ndarray | None:
    """``--heading HX HY HZ``: a finite direction of non-zero length, or None."""
    if heading is None:
        return None
    h = np.asarray(heading, dtype=float)
    if not np.all(np.isfinite(h)) or np.linalg.norm(h) < 1e-9:
        raise CsaError(
            "--heading", f"expected a finite direction of non-zero length, got {h.tolist()}"
        )
    return h


def load_placed(surface_file, task_file=None):
    """The surface of ``surface_file``, in the world of ``task_file`` when given.

    Returns
    -------
    surface : Surface
    doc : dict
        The surface file's document.
    coordinates : str
        ``"part"`` or ``"world"``.
    """
    from .files.surface_file import load_surface
    from .files.task_surface import world_surface

    surf, doc = load_surface(surface_file)
    if task_file is None:
        return surf, doc, "part"
    from .files.task_file import load_task

    task = load_task(task_file)
    if task.surface_path != Path(surface_file).resolve():
        raise CsaError(
            "--task", f"{task_file} works on the surface {task.surface_path}, not {surface_file}"
        )  # fmt: skip
    return world_surface(surf, task.workpiece_position, task.workpiece_orientation), doc, "world"


def evaluate_points(surface_file, values, heading=None, task_file=None) -> dict:
    """``csa surface eval``: the surface and the tool pose at each (u, v).

    Parameters
    ----------
    surface_file : path
    values : sequence of str
        ``U V [U V ...]`` as given on the command line.
    heading : sequence of 3 floats, optional
        Tool x direction (projected into the tangent plane); default r_u.
    task_file : path, optional
        Evaluate in this task's world (its work-piece pose).

    Returns
    -------
    dict
        ``surface``, ``coordinates`` (``part`` or ``world``), ``task`` and ``points``:
        one mapping per (u, v) of ``uv``, ``point`` (m), ``normal`` (unit), ``r_u``,
        ``r_v`` (m per parameter unit), ``heading`` (unit) and ``orientation``
        (quaternion [x, y, z, w]).
    """
    from .files.task_surface import surface_point

    uvs = parse_uv(values)
    h = check_heading(heading)
    surf, _, coordinates = load_placed(surface_file, task_file)
    points = []
    for u, v in uvs:
        try:
            sp = surface_point(surf, u, v, h)
        except ValueError as exc:
            raise CsaError("--heading", f"{exc} at uv [{u:g}, {v:g}]") from None
        points.append(
            {
                "uv": [float(u), float(v)],
                "point": sp.point.tolist(),
                "normal": sp.normal.tolist(),
                "r_u": sp.r_u.tolist(),
                "r_v": sp.r_v.tolist(),
                "heading": sp.heading.tolist(),
                "orientation": sp.orientation.tolist(),
            }
        )
    return {
        "surface": str(surface_file),
        "coordinates": coordinates,
        "task": None if task_file is None else str(task_file),
        "points": points,
    }


def surface_info(surface_file, task_file=None) -> dict:
    """``csa surface info``: degrees, control net, bounding box and Eq. 6 frame.

    Returns
    -------
    dict
        ``surface``, ``coordinates``, ``task``, ``name`` (or None), ``degree`` [ku, kv],
        ``control_net`` [n_u, n_v], ``knots`` [len(knots_u), len(knots_v)],
        ``bounding_box`` {``min``, ``max``} (m, the surface sampled on an
        :data:`INFO_GRID` grid), ``frame`` {``e_u``, ``e_v``, ``n``} (the columns of
        the correction frame), ``center`` {``point``, ``normal``} at (0.5, 0.5), and
        ``fit`` (the file's fit record, or None).
    """
    from .core.surface import point_frame, to_mesh

    surf, doc, coordinates = load_placed(surface_file, task_file)
    verts, _ = to_mesh(surf, INFO_GRID, INFO_GRID)
    r, _, _, n = point_frame(surf, 0.5, 0.5)
    f = surf.frame
    return {
        "surface": str(surface_file),
        "coordinates": coordinates,
        "task": None if task_file is None else str(task_file),
        "name": doc.get("name"),
        "degree": list(surf.degree),
        "control_net": list(surf.shape),
        "knots": [len(surf.knots_u), len(surf.knots_v)],
        "bounding_box": {"min": verts.min(axis=0).tolist(), "max": verts.max(axis=0).tolist()},
        "frame": {"e_u": f[:, 0].tolist(), "e_v": f[:, 1].tolist(), "n": f[:, 2].tolist()},
        "center": {"point": r.tolist(), "normal": n.tolist()},
        "fit": doc.get("fit"),
    }


def _vec(a, digits: int = 6) -> str:
    return "[" + ", ".join(f"{round(float(x), digits) + 0.0:.{digits}f}" for x in a) + "]"


def _where(res: dict) -> str:
    if res["coordinates"] == "world":
        return f"world coordinates (work-piece pose of {res['task']})"
    return "the surface file's coordinates"


def eval_text(res: dict) -> str:
    """The human-readable table of :func:`evaluate_points`."""
    lines = [f"{res['surface']}: {_where(res)}; metres; quaternions [x, y, z, w]"]
    rows = (
        ("point", "point"), ("normal", "normal"), ("r_u", "r_u"), ("r_v", "r_v"),
        ("heading", "heading (tool x)"), ("orientation", "orientation (tool z = -normal)"),
    )  # fmt: skip
    width = max(len(label) for _, label in rows)
    for p in res["points"]:
        lines.append(f"uv [{p['uv'][0]:g}, {p['uv'][1]:g}]")
        lines += [f"  {label:<{width}}  {_vec(p[key])}" for key, label in rows]
    return "\n".join(lines)


def info_text(res: dict) -> str:
    """The human-readable summary of :func:`surface_info`."""
    bb, fr, c = res["bounding_box"], res["frame"], res["center"]
    size = np.subtract(bb["max"], bb["min"])
    lines = [
        f"{res['surface']}: {_where(res)}; metres",
        f"  name            {res['name'] or '-'}",
        f"  degree          {res['degree'][0]} x {res['degree'][1]} (u x v)",
        f"  control net     {res['control_net'][0]} x {res['control_net'][1]}"
        f" ({res['knots'][0]} + {res['knots'][1]} knots)",
        f"  bounding box    min {_vec(bb['min'], 4)}",
        f"                  max {_vec(bb['max'], 4)}  (size {_vec(size, 4)})",
        f"  frame (Eq. 6)   e_u {_vec(fr['e_u'], 4)}",
        f"                  e_v {_vec(fr['e_v'], 4)}",
        f"                  n   {_vec(fr['n'], 4)}",
        f"  centre          uv [0.5, 0.5]: point {_vec(c['point'], 4)}",
        f"                  normal {_vec(c['normal'], 4)}",
    ]
    fit = res["fit"]
    if isinstance(fit, dict) and "rms_m" in fit:
        extra = f", max {fit['max_m'] * 1e3:.3g} mm" if "max_m" in fit else ""
        lines.append(f"  fit             RMS {fit['rms_m'] * 1e3:.3g} mm{extra}")
    return "\n".join(lines)
