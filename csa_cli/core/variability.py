"""How the real cell differs from the model: declared variabilities, drawn per trial.

A task declares its variability as data (``variability:`` in a ``csa.task/2`` file,
docs/tasks.md): a list of :class:`Variability`, each of a kind of :data:`KINDS` with
its fields, any numeric one a value or a :class:`Distribution`. :func:`draw` draws
every distribution once per trial with ``numpy.random.default_rng([seed, trial])``,
the fields in the order of the file, so that the same (seed, trial) gives the same
values in every condition; :func:`world_of` turns the drawn values into the
:class:`World` that the simulated cell, the scores and the simulated operator read.

Kinds and their fields (units; the bounds a value or a distribution must keep within
are in :data:`KINDS`):

``target_offset``
    ``target`` (3,) m, world: the nominal target (a value, never drawn);
    ``offset`` (3,) m, world: true - nominal; ``segments``: the segments that work at it.
``region``
    ``center_uv`` (2,), ``radius_uv``, ``force`` N: a region of the surface that needs
    another normal force.
``path_offset``
    ``segments``; ``offset_uv`` (2,) surface units (surface segments) or ``offset``
    (3,) m, world (free segments): the real path minus the model's.
``part_pose``
    ``translation`` (3,) m and ``rotation`` (3,) rad (a rotation vector), world, about
    the work piece's origin: the real part's pose is this transform composed with the
    task's work piece pose.
``part_shape``
    ``bump`` {``center_uv`` (2,), ``radius_uv``, ``height`` m} or ``scale`` (3,): the
    real part's shape (:func:`csa_cli.core.part.bump_height`).

The real part's mesh and surface from a World: :mod:`csa_cli.core.part`. Pure: numpy
only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .frames import matrix_from_rotvec

# -- the declared data -----------------------------------------------------------------

#: Distribution kinds and their parameters.
DISTRIBUTIONS = {"normal": ("mean", "sd"), "uniform": ("low", "high")}
#: Rejection sampling of a truncated normal: at most this many rounds (each round
#: redraws only the values that fell outside ``within``).
MAX_DRAW_ROUNDS = 10_000
#: The smallest probability a truncated normal may give its ``within`` box (per value),
#: so that :data:`MAX_DRAW_ROUNDS` rounds never run out (a miss: 0.99^10000).
MIN_ACCEPTANCE = 0.01


@dataclass(frozen=True)
class Distribution:
    """A field's value drawn once per trial.

    Attributes
    ----------
    kind : {"normal", "uniform"}
    params : dict
        normal: ``mean``, ``sd`` (>= 0); uniform: ``low``, ``high`` (low <= high).
        Arrays of the field's shape (or floats for a scalar field).
    within : tuple of (array, array) or None
        Truncation bounds (lo, hi) of a normal, drawn by rejection.
    """

    kind: str
    params: dict
    within: tuple | None = None

    @property
    def shape(self) -> tuple:
        return np.shape(next(iter(self.params.values())))

    def support(self) -> tuple[np.ndarray, np.ndarray]:
        """The smallest and largest values it can draw (-inf/inf for an untruncated
        normal with sd > 0), each of the field's shape."""
        if self.kind == "uniform":
            return np.asarray(self.params["low"], float), np.asarray(self.params["high"], float)
        mean = np.asarray(self.params["mean"], float)
        sd = np.asarray(self.params["sd"], float)
        lo = np.where(sd > 0, -np.inf, mean)
        hi = np.where(sd > 0, np.inf, mean)
        if self.within is not None:
            lo = np.maximum(lo, self.within[0])
            hi = np.minimum(hi, self.within[1])
        return lo, hi

    def acceptance(self) -> float:
        """The smallest probability, over the values, that a normal draw falls within
        its truncation bounds (1 for a uniform or an untruncated normal)."""
        if self.kind == "uniform" or self.within is None:
            return 1.0
        mean = np.atleast_1d(np.asarray(self.params["mean"], float))
        sd = np.atleast_1d(np.asarray(self.params["sd"], float))
        lo = np.broadcast_to(np.asarray(self.within[0], float), mean.shape)
        hi = np.broadcast_to(np.asarray(self.within[1], float), mean.shape)
        worst = 1.0
        for m, s, a, b in zip(mean, sd, lo, hi, strict=True):
            if s == 0.0:
                p = 1.0 if a <= m <= b else 0.0
            else:
                p = 0.5 * (
                    math.erf((b - m) / (s * math.sqrt(2))) - math.erf((a - m) / (s * math.sqrt(2)))
                )
            worst = min(worst, p)
        return worst

    def sample(self, rng: np.random.Generator):
        """One draw: a float (scalar field) or an array of the field's shape."""
        if self.kind == "uniform":
            x = rng.uniform(self.params["low"], self.params["high"])
            return x
        mean = np.asarray(self.params["mean"], float)
        sd = np.asarray(self.params["sd"], float)
        x = np.array(rng.normal(mean, sd), dtype=float)
        if self.within is not None:
            lo, hi = (np.broadcast_to(np.asarray(b, float), x.shape) for b in self.within)
            bad = (x < lo) | (x > hi)
            for _ in range(MAX_DRAW_ROUNDS):
                if not bad.any():
                    break
                x[bad] = rng.normal(np.broadcast_to(mean, x.shape)[bad],
                                    np.broadcast_to(sd, x.shape)[bad])  # fmt: skip
                bad = (x < lo) | (x > hi)
            else:
                raise ValueError("a truncated normal drew outside its bounds every time")
        return x


@dataclass(frozen=True)
class Variability:
    """One declared way in which the real cell differs from the model.

    Attributes
    ----------
    name : str
        Unique among the task's variabilities.
    kind : str
        A key of :data:`KINDS`.
    fields : dict
        Field name -> float, array, :class:`Distribution`, tuple of str (segments) or,
        for ``bump``, a dict of those; in the order of the file.
    """

    name: str
    kind: str
    fields: dict


@dataclass(frozen=True)
class FieldSpec:
    """What a kind's field holds.

    Attributes
    ----------
    shape : tuple
        () for a number, (n,) for a vector; None: a list of segment names; "bump": the
        nested bump mapping.
    lo, hi : float
        Bounds every value (and every value a distribution can draw) keeps within.
    unit : str
    required : bool
    drawn : bool
        Whether it may be a distribution.
    norm : bool
        The bound applies to the vector's length (a rotation vector).
    """

    shape: Any
    lo: float = -math.inf
    hi: float = math.inf
    unit: str = ""
    required: bool = True
    drawn: bool = True
    norm: bool = False


#: m: the largest offset of a target or a free path, and of a part's translation
MAX_OFFSET_M = 0.1
#: rad: the largest rotation of a part (a small rigid transform)
MAX_ROTATION_RAD = 0.5
#: m: the largest bump height (either way along the normal)
MAX_BUMP_M = 0.05
#: N: the largest force a region may need
MAX_REGION_FORCE_N = 500.0
#: the range of a part's scale factors
SCALE_RANGE = (0.5, 2.0)

_SEGMENTS = FieldSpec(None, unit="segment names")
#: Each kind's fields (in the order the docs give them).
KINDS: dict[str, dict[str, FieldSpec]] = {
    "target_offset": {
        "target": FieldSpec((3,), -10.0, 10.0, "m", drawn=False),
        "offset": FieldSpec((3,), -MAX_OFFSET_M, MAX_OFFSET_M, "m"),
        "segments": _SEGMENTS,
    },
    "region": {
        "center_uv": FieldSpec((2,), 0.0, 1.0),
        "radius_uv": FieldSpec((), 1e-6, 1.0),
        "force": FieldSpec((), 0.0, MAX_REGION_FORCE_N, "N"),
    },
    "path_offset": {
        "segments": _SEGMENTS,
        "offset_uv": FieldSpec((2,), -1.0, 1.0, required=False),
        "offset": FieldSpec((3,), -MAX_OFFSET_M, MAX_OFFSET_M, "m", required=False),
    },
    "part_pose": {
        "translation": FieldSpec((3,), -MAX_OFFSET_M, MAX_OFFSET_M, "m", required=False),
        "rotation": FieldSpec(
            (3,), -MAX_ROTATION_RAD, MAX_ROTATION_RAD, "rad", required=False, norm=True
        ),  # fmt: skip
    },
    "part_shape": {
        "bump": FieldSpec("bump", required=False),
        "scale": FieldSpec((3,), *SCALE_RANGE, required=False),
    },
}
#: The fields of a part_shape's bump.
BUMP_FIELDS: dict[str, FieldSpec] = {
    "center_uv": FieldSpec((2,), 0.0, 1.0),
    "radius_uv": FieldSpec((), 1e-6, 1.0),
    "height": FieldSpec((), -MAX_BUMP_M, MAX_BUMP_M, "m"),
}
#: Kinds a task may declare once at most.
SINGLE_KINDS = ("part_pose", "part_shape")
#: Of these fields, a kind takes exactly one.
ONE_OF = {"path_offset": ("offset_uv", "offset"), "part_shape": ("bump", "scale")}


# -- the draw --------------------------------------------------------------------------


def _plain(x):
    """A drawn value as JSON-able float or tuple of floats (nested tuples for arrays)."""
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    if isinstance(x, tuple) and all(isinstance(s, str) for s in x):
        return x
    a = np.asarray(x, dtype=float)
    return float(a) if a.ndim == 0 else tuple(a.tolist())


def _draw_value(x, rng):
    if isinstance(x, Distribution):
        return _plain(x.sample(rng))
    if isinstance(x, dict):
        return {k: _draw_value(v, rng) for k, v in x.items()}
    return _plain(x)


def draw(variabilities, seed: int = 0, trial: int = 1) -> dict[str, dict[str, Any]]:
    """Every field's value for one trial.

    Parameters
    ----------
    variabilities : sequence of Variability
    seed, trial : int
        The draw's generator is ``numpy.random.default_rng([seed, trial])``; the
        distributions are drawn in the order of the variabilities and of their fields.

    Returns
    -------
    dict
        {name: {field: value}}: floats, tuples of floats, a dict for a bump; segment
        lists as tuples of str.
    """
    rng = np.random.default_rng([int(seed), int(trial)])
    return {v.name: {k: _draw_value(x, rng) for k, x in v.fields.items()} for v in variabilities}


# -- the world, as everything reads it -------------------------------------------------


def _vec(x, n: int) -> np.ndarray:
    a = np.array(x, dtype=float).reshape(n)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Target:
    """A target: where the model aims (``nominal``, m, world (3,)), where it really is
    (``true``, (3,)), and the segments that work at it."""

    nominal: np.ndarray
    true: np.ndarray
    segments: tuple[str, ...]


@dataclass(frozen=True)
class Region:
    """A region of the surface: centre (u, v) (2,), radius (surface units), force N."""

    center_uv: np.ndarray
    radius_uv: float
    force: float


@dataclass(frozen=True)
class PathOffset:
    """A path offset of ``segments``: ``offset_uv`` (2,) surface units (surface
    segments) or ``offset`` (3,) m, world (free segments); the other is None."""

    segments: tuple[str, ...]
    offset_uv: np.ndarray | None
    offset: np.ndarray | None


@dataclass(frozen=True)
class PartPose:
    """The real part's pose error, about the work piece's origin, world axes:
    ``translation`` (3,) m, ``rotation`` (3,) rad (a rotation vector)."""

    translation: np.ndarray
    rotation: np.ndarray

    def transform(self, origin) -> tuple[np.ndarray, np.ndarray]:
        """(R (3, 3), t (3,)) with x_real = R x + t for a world point x of the nominal
        part: the rotation about ``origin`` (3,) m (the work piece's position), then the
        translation."""
        r = matrix_from_rotvec(self.rotation)
        o = np.asarray(origin, dtype=float)
        return r, o - r @ o + self.translation


@dataclass(frozen=True)
class PartShape:
    """The real part's shape: a ``bump`` ({"center_uv": (2,), "radius_uv": float,
    "height": float m}) or a ``scale`` (3,) about the work piece's origin, its own axes;
    the other is None."""

    bump: dict | None
    scale: np.ndarray | None


@dataclass(frozen=True)
class World:
    """The drawn variability of one trial, by kind (what the cell, the scores and the
    simulated operator read).

    Attributes
    ----------
    targets, regions, path_offsets : dict
        By variability name, in file order.
    part_pose : PartPose or None
    part_shape : PartShape or None
    drawn : dict
        {name: {field: value}}, JSON-able (the summary's ``variability``).
    """

    targets: dict = field(default_factory=dict)
    regions: dict = field(default_factory=dict)
    path_offsets: dict = field(default_factory=dict)
    part_pose: PartPose | None = None
    part_shape: PartShape | None = None
    drawn: dict = field(default_factory=dict)

    def nominal(self) -> World:
        """What the model believes: every target where it is aimed at, every path
        offset zero, the part as modelled (no pose error, no shape change), no region
        (the model knows none)."""
        zero = np.zeros(3)
        zero.setflags(write=False)
        return World(
            targets={k: Target(t.nominal, t.nominal, t.segments) for k, t in self.targets.items()},
            path_offsets={
                k: PathOffset(
                    p.segments,
                    None if p.offset_uv is None else _vec(np.zeros(2), 2),
                    None if p.offset is None else zero,
                )
                for k, p in self.path_offsets.items()
            },
        )

    @property
    def part_moved(self) -> bool:
        """Whether the real part differs from its model (pose or shape)."""
        return self.part_pose is not None or self.part_shape is not None


def world_of(variabilities, seed: int = 0, trial: int = 1) -> World:
    """The :class:`World` of one trial: :func:`draw`, then the values by kind."""
    values = draw(variabilities, seed, trial)
    targets, regions, paths = {}, {}, {}
    pose = shape = None
    for v in variabilities:
        d = values[v.name]
        if v.kind == "target_offset":
            nominal = _vec(d["target"], 3)
            true = _vec(nominal + np.asarray(d["offset"], float), 3)
            targets[v.name] = Target(nominal, true, tuple(d["segments"]))
        elif v.kind == "region":
            regions[v.name] = Region(_vec(d["center_uv"], 2), float(d["radius_uv"]),
                                     float(d["force"]))  # fmt: skip
        elif v.kind == "path_offset":
            paths[v.name] = PathOffset(
                tuple(d["segments"]),
                _vec(d["offset_uv"], 2) if "offset_uv" in d else None,
                _vec(d["offset"], 3) if "offset" in d else None,
            )
        elif v.kind == "part_pose":
            pose = PartPose(_vec(d.get("translation", (0.0,) * 3), 3),
                            _vec(d.get("rotation", (0.0,) * 3), 3))  # fmt: skip
        elif v.kind == "part_shape":
            bump = None
            if "bump" in d:
                b = d["bump"]
                bump = {"center_uv": _vec(b["center_uv"], 2), "radius_uv": float(b["radius_uv"]),
                        "height": float(b["height"])}  # fmt: skip
            shape = PartShape(bump, _vec(d["scale"], 3) if "scale" in d else None)
        else:
            raise ValueError(f"unknown variability kind '{v.kind}'")
    drawn = {k: {f: (list(x) if isinstance(x, tuple) else x) for f, x in d.items()}
             for k, d in values.items()}  # fmt: skip
    return World(targets, regions, paths, pose, shape, _json(drawn))


def perceived(world: World, sigma: float, rng: np.random.Generator, surface=None) -> World:
    """The world as an operator perceives it: each declared deviation seen with a
    Gaussian error of standard deviation ``sigma`` m per component, drawn from ``rng``
    (the operator's own stream) in the order targets, path offsets, regions, pose.

    Perturbed: targets' true positions (3,); path offsets (``offset`` (3,) m, or
    ``offset_uv`` (2,) by ``sigma`` m in surface units at the surface's centre);
    regions' centres (2,) (in surface units there); the part pose's translation (3,).
    Kept: nominal positions, radii, forces, the pose's rotation, the part's shape and
    ``drawn`` (the true draw, as the run records it). ``sigma`` 0 returns ``world``
    itself (no draw); without a ``surface`` the (u, v) quantities are kept.
    """
    if not (math.isfinite(sigma) and sigma >= 0.0):
        raise ValueError(f"perception noise: expected a standard deviation >= 0 m, got {sigma}")
    if sigma == 0.0:
        return world

    def uv(x, at):
        if surface is None:
            return x
        from .surface import point_frame

        _, ru, rv, _ = point_frame(surface, *map(float, np.clip(at, 0.0, 1.0)))
        m = np.array([np.linalg.norm(ru), np.linalg.norm(rv)])  # m per unit u, v there
        return _vec(np.asarray(x, float) + rng.normal(0.0, sigma, 2) / np.maximum(m, 1e-9), 2)

    def m3(x):
        return _vec(np.asarray(x, float) + rng.normal(0.0, sigma, 3), 3)

    targets = {k: Target(t.nominal, m3(t.true), t.segments) for k, t in world.targets.items()}
    paths = {k: PathOffset(p.segments, None if p.offset_uv is None else uv(p.offset_uv, (0.5,) * 2),
                           None if p.offset is None else m3(p.offset))
             for k, p in world.path_offsets.items()}  # fmt: skip
    regions = {k: Region(uv(r.center_uv, r.center_uv), r.radius_uv, r.force)
               for k, r in world.regions.items()}  # fmt: skip
    pose = world.part_pose and PartPose(m3(world.part_pose.translation), world.part_pose.rotation)
    return World(targets, regions, paths, pose, world.part_shape, world.drawn)


def _json(x):
    if isinstance(x, dict):
        return {k: _json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json(v) for v in x]
    return x


__all__ = [
    "BUMP_FIELDS",
    "DISTRIBUTIONS",
    "KINDS",
    "Distribution",
    "FieldSpec",
    "PartPose",
    "PartShape",
    "PathOffset",
    "Region",
    "Target",
    "Variability",
    "World",
    "draw",
    "perceived",
    "world_of",
]
