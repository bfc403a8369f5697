"""Surface-relative free-space waypoints of ``csa.task/2`` (docs/formats.md).

A free segment's waypoint may place the tool relative to the task's surface instead of
giving a world position and quaternion::

    - t: 1.2
      on_surface: {uv: [0.48, 0.5], standoff: 0.05}    # r(u, v) + 0.05 m * n(u, v)
      orientation: {along_normal: true, heading: [1, 0, 0]}

:func:`check_on_surface` and :func:`check_along_normal` validate the two forms (each
field named in its message); :func:`resolve_position` and :func:`resolve_orientation`
turn them into a world position and a quaternion with the surface in world
coordinates (the work piece's pose applied). :func:`surface_point` is the one place that
composes the surface library (:func:`~csa_cli.core.surface.point_frame`) and the
frames library (:func:`~csa_cli.core.frames.frame_from_normal_heading`) into a tool
pose; ``csa surface eval`` and ``csa learn``'s orientation warnings use it too.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.frames import frame_from_normal_heading, matrix_from_quat, quat_from_matrix
from ..core.surface import Surface, closest_point, point_frame, transformed
from ..errors import FormatError
from .fields import check_array, check_float, check_keys, check_mapping, join
from .reading import check_file

#: Largest stand-off (m) along the normal a surface-relative waypoint may give.
MAX_STANDOFF_M = 2.0
#: Smallest tangent part (sine of the angle to the normal) a heading must have.
MIN_HEADING_SINE = 1e-6


@dataclass(frozen=True)
class OnSurface:
    """A position given as ``on_surface``: r(u, v) + standoff * n(u, v).

    Attributes
    ----------
    uv : array, shape (2,)
        Surface coordinates in [0, 1].
    standoff : float
        Distance along the outward unit normal, m (>= 0).
    """

    uv: np.ndarray
    standoff: float


@dataclass(frozen=True)
class AlongNormal:
    """An orientation given as ``{along_normal: true}``: tool z into the surface.

    Attributes
    ----------
    heading : array, shape (3,) or None
        World direction the tool x axis points to, projected into the tangent plane;
        None: the surface's u direction r_u.
    """

    heading: np.ndarray | None


@dataclass(frozen=True)
class SurfacePoint:
    """Point, derivatives, normal and tool pose of a surface at one (u, v).

    Attributes
    ----------
    uv : array, shape (2,)
    point : array, shape (3,)
        r(u, v), metres.
    r_u, r_v : arrays, shape (3,)
        Partial derivatives, metres per parameter unit.
    normal : array, shape (3,)
        Unit normal r_u x r_v / |r_u x r_v| (the outside of the part).
    heading : array, shape (3,)
        The tool x axis: the requested heading projected into the tangent plane, unit.
    orientation : array, shape (4,)
        Tool quaternion [x, y, z, w] (w >= 0): z along -normal, x along ``heading``.
    """

    uv: np.ndarray
    point: np.ndarray
    r_u: np.ndarray
    r_v: np.ndarray
    normal: np.ndarray
    heading: np.ndarray
    orientation: np.ndarray


def surface_point(surf: Surface, u: float, v: float, heading=None) -> SurfacePoint:
    """The surface and the tool pose at (u, v) (clamped to [0, 1]).

    Parameters
    ----------
    surf : Surface
    u, v : float
    heading : array_like, shape (3,), optional
        Desired tool x direction; default the surface's u direction r_u.

    Raises
    ------
    ValueError
        When ``heading`` has no part in the tangent plane (it is along the normal).
    """
    r, ru, rv, n = point_frame(surf, u, v)
    h = ru if heading is None else np.asarray(heading, dtype=float)
    hn = np.linalg.norm(h)
    if hn == 0.0 or np.linalg.norm(np.cross(h / hn, n)) < MIN_HEADING_SINE:
        raise ValueError(
            f"the heading {np.round(h, 6).tolist()} is along the surface normal "
            f"{np.round(n, 6).tolist()}"
        )
    rot = frame_from_normal_heading(n, h)
    return SurfacePoint(
        np.array([u, v], dtype=float), r, ru, rv, n, rot[:, 0], quat_from_matrix(rot)
    )


def world_surface(surf: Surface, position, orientation) -> Surface:
    """``surf`` (part coordinates) placed in the world by a work piece pose.

    Parameters
    ----------
    position : array, shape (3,), metres
    orientation : array, shape (4,)
        Unit quaternion [x, y, z, w].
    """
    return transformed(surf, matrix_from_quat(orientation), position)


def check_uv(value, src: str, fld: str) -> np.ndarray:
    """Surface coordinates [u, v], each in [0, 1]; the field of a bad one is named."""
    uv = check_array(value, src, fld, (2,))
    for k, c in enumerate(uv):
        if not 0.0 <= c <= 1.0:
            raise FormatError(
                src, f"surface coordinates must be in [0, 1], got {c:g}", join(fld, k)
            )  # fmt: skip
    return uv


def check_on_surface(value, src: str, fld: str) -> OnSurface:
    """``on_surface: {uv: [u, v], standoff: metres}`` (standoff optional, default 0)."""
    d = check_mapping(value, src, fld)
    check_keys(d, src, fld, ("uv",), ("standoff",))
    uv = check_uv(d["uv"], src, join(fld, "uv"))
    standoff = check_float(d.get("standoff", 0.0), src, join(fld, "standoff"), 0.0, MAX_STANDOFF_M)
    return OnSurface(uv, standoff)


def check_along_normal(value, src: str, fld: str) -> AlongNormal:
    """``orientation: {along_normal: true, heading: [hx, hy, hz]}`` (heading optional)."""
    d = check_mapping(value, src, fld)
    check_keys(d, src, fld, ("along_normal",), ("heading",))
    if d["along_normal"] is not True:
        raise FormatError(
            src, f"expected true (the tool z axis into the surface), got {d['along_normal']!r}",
            join(fld, "along_normal"),
        )  # fmt: skip
    heading = None
    if "heading" in d:
        heading = check_array(d["heading"], src, join(fld, "heading"), (3,))
        if np.linalg.norm(heading) < 1e-9:
            raise FormatError(src, "heading of zero length", join(fld, "heading"))
    return AlongNormal(heading)


def resolve_position(surf: Surface, spec: OnSurface) -> np.ndarray:
    """World position of an ``on_surface`` waypoint: r(u, v) + standoff * n, shape (3,)."""
    r, _, _, n = point_frame(surf, *spec.uv)
    return r + spec.standoff * n


def resolve_orientation(
    surf: Surface, spec: AlongNormal, position, uv, src: str, fld: str
) -> np.ndarray:
    """Quaternion [x, y, z, w] of an ``along_normal`` orientation, shape (4,).

    The normal is taken at ``uv`` (the waypoint's ``on_surface``) or, when None, at the
    surface point closest to ``position``.
    """
    if uv is None:
        u, v, _ = closest_point(surf, position)
        uv = (u, v)
    try:
        return surface_point(surf, uv[0], uv[1], spec.heading).orientation
    except ValueError as exc:
        raise FormatError(src, f"{exc}: expected a direction with a tangent part", fld) from None


def load_world_surface(path: Path, position, orientation, src: str, fld: str) -> Surface:
    """The task's surface file read and placed in the world (for resolving waypoints)."""
    from .surface_file import load_surface

    check_file(path, src, fld, "surface file")
    surf, _ = load_surface(path)
    return world_surface(surf, position, orientation)


class SurfaceRef:
    """The task's surface in the world, read on first use by a surface-relative waypoint
    (a task without them never reads it here); collects the waypoints it resolved."""

    def __init__(self, version, path, position, orientation, src):
        self.version, self.path, self.src = version, path, src
        self.pose = (position, orientation)
        self.surface = None
        self.resolved: dict[int, dict] = {}  # waypoint index -> its resolved fields

    def get(self, fld: str):
        if self.path is None:
            raise FormatError(
                self.src, "a surface-relative waypoint needs the task's 'surface' file", fld
            )  # fmt: skip
        if self.surface is None:
            self.surface = load_world_surface(self.path, *self.pose, self.src, fld)
        return self.surface


def resolved_doc(doc: dict, resolved: dict) -> dict:
    """``doc`` with each surface-relative waypoint's forms replaced by what they resolved
    to (``doc`` itself when there are none)."""
    if not resolved:
        return doc
    out = copy.deepcopy(doc)
    for (i, j), fields in resolved.items():
        out["segments"][i]["waypoints"][j].update(fields)
        out["segments"][i]["waypoints"][j].pop("on_surface", None)
    return out
