"""The surface file, ``csa.surface/1`` (see docs/formats.md)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..core.surface import Surface
from ..errors import FormatError
from .atomic import write_text
from .fields import (
    WORKSPACE_M,
    check_array,
    check_float,
    check_format,
    check_int,
    check_keys,
    check_list,
    check_mapping,
    check_str,
    load_yaml,
)
from .yamlio import dump_yaml

FORMAT = "csa.surface/1"
_REQUIRED = ("format", "units", "degree", "knots_u", "knots_v", "control_points", "frame")
_OPTIONAL = ("fit", "name", "description")


def surface_to_doc(surf: Surface, fit: dict | None = None, name: str | None = None) -> dict:
    """The YAML document for a surface (plain Python types, deterministic)."""
    doc = {"format": FORMAT}
    if name:
        doc["name"] = name
    doc.update(
        units="m",
        degree=[int(surf.degree[0]), int(surf.degree[1])],
        knots_u=[float(x) for x in surf.knots_u],
        knots_v=[float(x) for x in surf.knots_v],
        control_points=surf.control_points.tolist(),
        frame=surf.frame.tolist(),
    )
    if fit is not None:
        doc["fit"] = fit
    return doc


def save_surface(path: str | Path, surf: Surface, fit: dict | None = None, name=None) -> None:
    """Write a surface file atomically."""
    write_text(path, dump_yaml(surface_to_doc(surf, fit, name)))


def load_surface(path: str | Path) -> tuple[Surface, dict]:
    """Read and validate a surface file.

    Returns
    -------
    surface : Surface
    doc : dict
        The parsed document (``fit`` and other metadata).

    Raises
    ------
    FormatError
        Naming the file and the offending field.
    """
    src = str(path)
    doc = load_yaml(path)
    return surface_from_doc(doc, src), doc


def surface_from_doc(doc, src: str) -> Surface:
    """Validate a parsed ``csa.surface/1`` document and build the Surface."""
    if doc is None:
        raise FormatError(src, "file is empty")
    check_mapping(doc, src, "")
    check_format(doc, src, FORMAT)
    check_keys(doc, src, "", _REQUIRED, _OPTIONAL)
    check_str(doc["units"], src, "units", choices=["m"])
    deg = check_list(doc["degree"], src, "degree")
    if len(deg) != 2:
        raise FormatError(src, f"expected [ku, kv], got {len(deg)} entries", "degree")
    ku = check_int(deg[0], src, "degree[0]", 1, 5)
    kv = check_int(deg[1], src, "degree[1]", 1, 5)
    tu = check_array(doc["knots_u"], src, "knots_u", (None,))
    tv = check_array(doc["knots_v"], src, "knots_v", (None,))
    ctrl = check_array(doc["control_points"], src, "control_points", (None, None, 3))
    big = np.abs(ctrl).max()
    if big > WORKSPACE_M:
        idx = [int(i) for i in np.unravel_index(np.argmax(np.abs(ctrl)), ctrl.shape)]
        raise FormatError(
            src, f"expected coordinates within {WORKSPACE_M:g} m (the workspace), got "
            f"{big:.3g} at index {idx}", "control_points",
        )  # fmt: skip
    nu, nv = ctrl.shape[:2]
    _check_knots(tu, ku, nu, src, "knots_u")
    _check_knots(tv, kv, nv, src, "knots_v")
    frame = check_array(doc["frame"], src, "frame", (3, 3))
    if not np.allclose(frame.T @ frame, np.eye(3), atol=1e-6) or np.linalg.det(frame) < 0:
        raise FormatError(src, "expected a proper rotation matrix (orthonormal, det +1)", "frame")
    if "fit" in doc:
        fit = check_mapping(doc["fit"], src, "fit")
        for key in ("rms_m", "max_m"):
            if key in fit:
                check_float(fit[key], src, f"fit.{key}", lo=0.0)
    return Surface((ku, kv), tu, tv, ctrl, frame)


def _check_knots(t: np.ndarray, k: int, n: int, src: str, field: str) -> None:
    if len(t) != n + k + 1:
        raise FormatError(
            src,
            f"expected {n + k + 1} knots for {n} control points of degree {k}, got {len(t)}",
            field,
        )
    if np.any(np.diff(t) < 0):
        raise FormatError(src, "knots must be non-decreasing", field)
    if not (np.all(t[: k + 1] == 0.0) and np.all(t[-(k + 1) :] == 1.0)):
        raise FormatError(
            src, f"expected a clamped knot vector on [0, 1] ({k + 1} zeros, {k + 1} ones)", field
        )
    inner = t[k + 1 : -(k + 1)]
    if len(inner) and not (inner[0] > 0.0 and inner[-1] < 1.0):
        # (a zero or one more would make basis functions of zero support)
        raise FormatError(
            src, f"expected exactly {k + 1} zeros and {k + 1} ones (interior knots in (0, 1))",
            field,
        )  # fmt: skip
    if len(inner):
        _, counts = np.unique(inner, return_counts=True)
        if counts.max() > k:
            raise FormatError(src, f"an interior knot repeats more than {k} times", field)
