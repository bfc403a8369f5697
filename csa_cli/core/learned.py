"""Corrections learned from demonstrations: where a task varies, which way, how much.

Per segment, from ``n >= 2`` demonstrations time-normalised onto a common phase grid
``p in [0, 1]`` (``p = t / T`` of each demonstration's own duration ``T``):

1. the deviations from the mean at each phase, over the segment's learned variables,
   each divided by its scale (the task file's ``scale``: the operator's override and the
   upper bound), so that variables of different units can be compared;
2. their covariance ``C(p)`` (m x m), smoothed in phase by a Gaussian of standard
   deviation ``smooth`` (in phase units; the weights renormalised at the ends);
3. its eigen-decomposition ``C = E diag(lambda) E^T``: the principal directions (the
   columns of ``E``, ordered by decreasing variance) and their standard deviations
   ``sd = sqrt(lambda)``; each phase's basis is aligned to the previous one (the
   permutation and signs that match it best), so the stored directions do not flip;
4. the scale along each direction, ``sigma = clip(k_std * sd, floor, 1)`` in units of
   the variables' scales: at least ``floor`` of the operator's scale, at most all of it.

The executor's mapping at a phase (Eq. 1 with a phase-varying basis), in the correction
frame's components ``c`` (each in [-1, 1]) of the operator's input::

    target = clip(S E diag(sigma) E^T c, -s, s)          S = diag(s)

the input's component along each learned direction drives that direction, scaled by
its learned scale: where the demonstrations agree the input is scaled down, where they
vary it passes up to the full scale. ``E diag(sigma) E^T = g(C)`` with the continuous
``g(lambda) = clip(k_std sqrt(lambda), floor, 1)``, a continuous matrix function of the
smoothed covariance: it does not depend on the eigenvectors' signs or order, so the
mapping never jumps even where two variances cross. Variables of the segment that are
not learned keep the plain mapping (``s_j c_j``). :func:`mapping_table` gives the
(n_phase, 3, 3) table the tick interpolates linearly in phase (:func:`learned_target`).

Bound by construction: the target is clipped to the scale per variable and the
correction filter (Eq. 4) has a non-negative impulse response summing to one, so
``|dy_j| <= s_j`` for any input, as with hand-set scales.

Pure: numpy and the standard library only.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from .scalar import clip

#: Phase samples of a learned segment's tables (the grid the demonstrations are
#: resampled on).
N_PHASE = 101
#: Below this standard deviation (in units of the scale) a segment counts as not varying.
NO_VARIATION = 1e-9


@dataclass(frozen=True)
class Learned:
    """A segment's learned corrections.

    Attributes
    ----------
    variables : tuple of str
        The m learned variables (a subset of the segment's three, in its order).
    index : tuple of int
        Their places among the segment's variables.
    phase : array, shape (n,)
        Phase grid, 0 to 1.
    directions : array, shape (n, m, m)
        Principal directions, columns, in units of the variables' scales; aligned from
        phase to phase.
    sd : array, shape (n, m)
        Standard deviation along each direction (units of the scales), decreasing.
    scales : array, shape (n, m)
        ``clip(k_std * sd, floor, 1)``.
    k_std, floor, smooth : float
    """

    variables: tuple
    index: tuple
    phase: np.ndarray
    directions: np.ndarray
    sd: np.ndarray
    scales: np.ndarray
    k_std: float
    floor: float
    smooth: float

    @property
    def varies(self) -> bool:
        """Whether the demonstrations vary at all in this segment."""
        return bool(self.sd.max() > NO_VARIATION)


def resample(t: np.ndarray, y: np.ndarray, n: int = N_PHASE) -> np.ndarray:
    """A demonstration's samples on ``n`` equally spaced phases (time-normalised).

    Parameters
    ----------
    t : array, shape (k,), seconds, increasing from 0
    y : array, shape (k, d)
    n : int

    Returns
    -------
    array, shape (n, d)
        Linear interpolation at ``p * t[-1]``, ``p = linspace(0, 1, n)``.
    """
    p = np.linspace(0.0, 1.0, n) * t[-1]
    return np.stack([np.interp(p, t, y[:, j]) for j in range(y.shape[1])], axis=1)


def smooth_in_phase(a: np.ndarray, width: float) -> np.ndarray:
    """Gaussian smoothing along axis 0 (a phase grid over [0, 1]).

    Parameters
    ----------
    a : array, shape (n, ...)
    width : float
        Standard deviation of the kernel in phase units (0: unchanged).

    Returns
    -------
    array, shape (n, ...)
        Weights renormalised at each sample, so a constant stays the same.
    """
    n = len(a)
    if width <= 0.0 or n < 2:
        return a.copy()
    p = np.linspace(0.0, 1.0, n)
    w = np.exp(-0.5 * ((p[:, None] - p[None, :]) / width) ** 2)
    w /= w.sum(axis=1, keepdims=True)
    return np.tensordot(w, a, axes=(1, 0))


def align_bases(directions: np.ndarray, sd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each phase's basis permuted and signed to match the previous phase's best.

    Parameters
    ----------
    directions : array, shape (n, m, m)
        Orthonormal columns per phase.
    sd : array, shape (n, m)
        The value of each column (permuted with it).

    Returns
    -------
    directions, sd : arrays of the same shapes
        The first phase's columns signed so their largest component is positive; each
        next phase's columns in the permutation that maximises the sum of
        ``|e_prev . e|``, each signed so that ``e_prev . e >= 0``.
    """
    n, m, _ = directions.shape
    e_out = directions.copy()
    s_out = sd.copy()
    first = e_out[0]
    for k in range(m):
        if first[np.argmax(np.abs(first[:, k])), k] < 0.0:
            first[:, k] = -first[:, k]
    perms = np.array(list(itertools.permutations(range(m))))  # (m!, m)
    rows = np.arange(m)
    for i in range(1, n):
        prev, cur = e_out[i - 1], e_out[i]
        dots = np.abs(prev.T @ cur)  # dots[a, b] = |e_prev_a . e_cur_b|
        best = perms[int(np.argmax(dots[rows, perms].sum(axis=1)))]  # (ties: the first)
        cur = cur[:, best]
        signs = np.where(np.einsum("ij,ij->j", prev, cur) < 0.0, -1.0, 1.0)
        e_out[i] = cur * signs
        s_out[i] = s_out[i][best]
    return e_out, s_out


def learn_corrections(
    runs: list,
    index: tuple,
    variables: tuple,
    scale: np.ndarray,
    k_std: float,
    floor: float,
    smooth: float,
    n_phase: int = N_PHASE,
) -> Learned:
    """A segment's learned corrections from its demonstrations (the module's steps 1-4).

    Parameters
    ----------
    runs : list of (t, y)
        n >= 2 demonstrations of the segment: times (k,) s from 0, values (k, 3) in the
        segment's variables.
    index : tuple of int
        The places of the learned variables among the three.
    variables : tuple of str
        Their names.
    scale : array, shape (3,)
        The segment's scales (> 0 at ``index``).
    k_std : float
        Multiple of the standard deviation, > 0.
    floor : float
        Lowest scale along a direction, a fraction of the scale in [0, 1].
    smooth : float
        Phase smoothing width (standard deviation, phase units), >= 0.
    n_phase : int

    Returns
    -------
    Learned
    """
    if len(runs) < 2:
        raise ValueError(f"expected 2 demonstrations or more, got {len(runs)}")
    idx = list(index)
    s = np.asarray(scale, dtype=float)[idx]
    ys = np.stack([resample(np.asarray(t), np.asarray(y)[:, idx], n_phase) for t, y in runs])
    ys = ys / s  # (n_demo, n_phase, m), units of the scales
    dev = ys - ys.mean(axis=0)
    cov = np.einsum("dpi,dpj->pij", dev, dev) / (len(runs) - 1)
    cov = smooth_in_phase(cov, smooth)
    cov = 0.5 * (cov + np.transpose(cov, (0, 2, 1)))
    lam, vec = np.linalg.eigh(cov)  # ascending
    lam, vec = lam[:, ::-1], vec[:, :, ::-1]
    sd = np.sqrt(np.maximum(lam, 0.0))
    vec, sd = align_bases(vec, sd)
    scales = np.clip(k_std * sd, floor, 1.0)
    return Learned(
        tuple(variables), tuple(index), np.linspace(0.0, 1.0, n_phase), vec, sd, scales,
        float(k_std), float(floor), float(smooth),
    )  # fmt: skip


def mapping_table(learned: Learned, scale) -> np.ndarray:
    """The executor's input mapping per phase sample, physical units.

    Parameters
    ----------
    learned : Learned
    scale : sequence of 3 floats
        The segment's scales.

    Returns
    -------
    array, shape (n, 3, 3)
        ``M[k] @ c`` is the (unclipped) correction target at phase sample k for the
        correction-frame input ``c``: ``S E diag(sigma) E^T`` on the learned variables,
        ``diag(s)`` on the others.
    """
    s = np.asarray(scale, dtype=float)
    n = len(learned.phase)
    table = np.zeros((n, 3, 3))
    for j in range(3):
        table[:, j, j] = s[j]
    idx = list(learned.index)
    e = learned.directions
    block = np.einsum("pik,pk,pjk->pij", e, learned.scales, e)  # E diag(sigma) E^T
    block = 0.5 * (block + np.transpose(block, (0, 2, 1)))
    for a, ja in enumerate(idx):
        for b, jb in enumerate(idx):
            table[:, ja, jb] = s[ja] * block[:, a, b]
    return table


def learned_target(mapping, frac: float, c0: float, c1: float, c2: float, scale):
    """The correction targets of a learned segment at a point of its path (Eq. 1 with a
    phase-varying basis, the target of Eq. 4).

    Plain Python that numba compiles as it is (the executor's tick calls it).

    Parameters
    ----------
    mapping : array, shape (n, 3, 3)
        :func:`mapping_table`.
    frac : float
        Path time over the segment's duration (clipped to [0, 1]).
    c0, c1, c2 : float
        Input in the correction frame (each clipped to [-1, 1]).
    scale : array, shape (3,)
        The segment's scales: each target is clipped to +-its scale.

    Returns
    -------
    tuple of 3 floats
        The targets, the mapping interpolated linearly between the two phase samples
        around ``frac``.
    """
    c0 = clip(c0, -1.0, 1.0)
    c1 = clip(c1, -1.0, 1.0)
    c2 = clip(c2, -1.0, 1.0)
    n = mapping.shape[0]
    p = clip(frac, 0.0, 1.0) * (n - 1)
    i = int(math.floor(p))
    if i > n - 2:
        i = n - 2
    if i < 0:
        i = 0
    w = p - i
    a = mapping[i]
    b = mapping[i + 1]
    out0 = 0.0
    out1 = 0.0
    out2 = 0.0
    for j in range(3):
        m0 = a[j, 0] + w * (b[j, 0] - a[j, 0])
        m1 = a[j, 1] + w * (b[j, 1] - a[j, 1])
        m2 = a[j, 2] + w * (b[j, 2] - a[j, 2])
        v = clip(m0 * c0 + m1 * c1 + m2 * c2, -scale[j], scale[j])
        if j == 0:
            out0 = v
        elif j == 1:
            out1 = v
        else:
            out2 = v
    return out0, out1, out2


def learned_to_dict(learned: Learned) -> dict:
    """The model file's ``learned`` entry of a segment (docs/formats.md)."""
    return {
        "variables": list(learned.variables),
        "k_std": learned.k_std,
        "floor": learned.floor,
        "smooth": learned.smooth,
        "phase": learned.phase.tolist(),
        "directions": learned.directions.tolist(),
        "sd": learned.sd.tolist(),
        "scales": learned.scales.tolist(),
    }


__all__ = [
    "N_PHASE",
    "NO_VARIATION",
    "Learned",
    "align_bases",
    "learn_corrections",
    "learned_target",
    "learned_to_dict",
    "mapping_table",
    "resample",
    "smooth_in_phase",
]
