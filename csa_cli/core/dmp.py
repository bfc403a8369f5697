"""Discrete dynamic movement primitives: the nominal model of a segment (METHOD.md Eq. 2-3).

One DMP per state variable, all variables of a segment sharing one phase ``s``::

    tau ds/dt = -a_s s                                   (s: 1 -> 0)
    tau dx/dt = z
    tau dz/dt = alpha (beta (g - x) - z) + f(s)
    f(s) = s * sum_i psi_i(s) w_i / sum_i psi_i(s),      psi_i(s) = exp(-h_i (s - c_i)^2)
    f(s) = 0  past the end of the segment (s < s_end)

with ``tau`` the segment duration ``T`` (seconds), so that at execution rate 1 the phase
goes from 1 to ``s_end = exp(-a_s)`` in exactly ``T`` seconds.

Choices (and why)
-----------------
* **Forcing term multiplied by s, not scaled by (g - x0).** The factor ``s`` makes the
  forcing vanish as the phase decays, so every rollout converges to ``g`` (critically
  damped spring-damper). No ``(g - x0)`` factor: it degenerates when start ~= goal, the
  usual case for a force or for (u, v) on a closed polishing pattern.
* **Forcing switched off past the end** (``s < s_end``, time > T). The data never
  constrain the basis there (the last Gaussian is centred at ``s_end``, half outside)
  and the end weights are large (they carry the 1/s of the s factor): left on, their
  extrapolation pushed a 10 s polishing pass 13x the tolerance off the goal between T
  and 2T before the s factor killed it. A rest-to-rest demonstration has
  ``f(s_end) ~= 0``, so the cut is (nearly) continuous; past T the DMP is the plain
  critically damped spring-damper, converging from wherever it ended.
* **a_s = ln(100) ~= 4.605** (:data:`DEFAULT_A_S`): ``s(T) = 0.01``, the common choice
  (movement_primitives uses the same end phase). ``alpha = 25``, ``beta = alpha / 4``
  (critically damped).
* **Basis**: centres evenly spaced in *time*, ``c_i = exp(-a_s i / (N - 1))``; widths from
  the neighbour spacing so that neighbouring Gaussians cross at :data:`DEFAULT_OVERLAP`
  (``h_i = ln(1 / overlap) / (c_{i+1} - c_i)^2``, the last width repeats the previous).
  The normalisation is evaluated stably (largest exponent subtracted), so many basis
  functions do not underflow to 0/0 near the end of the phase.
* **Weights by regularised least squares** on the normalised-basis design matrix (all
  basis functions jointly; a tiny ridge ``reg`` relative to the mean diagonal), which
  reproduces the demonstrations far more closely than classic per-basis LWR.
  Velocities and accelerations come from second-order finite differences, so sensor
  noise is amplified: smooth noisy demonstrations before learning.
* **Default n_basis = 100** (:data:`DEFAULT_N_BASIS`): enough for the learning
  tolerances (0.5 mm, 0.1 N, 1e-3 in (u, v)) on polishing patterns with a waypoint
  every second or so and a force changing at each; rule of thumb, 7 basis functions
  per waypoint-to-waypoint stretch. The step's cost does not depend on ``n_basis``.
* **Integrator**: the linear spring-damper is discretised exactly (2x2 matrix
  exponential, closed form, :func:`step_coeffs`) with the forcing term held at its
  mid-step phase value: second order in the forcing, unconditionally stable, exact
  when ``f = 0`` (a constant trajectory stays bit-exactly constant) and exactly frozen
  at rate 0.
* **Forcing lookup in step()**: :func:`step` interpolates the normalised weight sum
  ``sum psi w / sum psi`` linearly in a table over the time fraction ``-ln(s) / a_s``
  in [0, 1] (``TABLE_NODES_PER_BASIS`` nodes per basis spacing), built once per DMP
  object from the exact :func:`forcing` (:func:`prepare`). The table's deviation from
  the exact f moves a rollout by a small fraction of the learning tolerances (a test
  bounds it). :func:`rollout` is a loop of :func:`step`, and :func:`step` is
  :func:`advance_on`, plain Python that numba compiles as it is (the executor's
  compiled tick runs it).

API, as a split of parameters and functions
-------------------------------------------
:class:`DMP` is a frozen record of parameters (``to_dict`` / ``from_dict`` for the model
file); the work is module functions:

* learning: :func:`imitate`, :func:`imitate_many`, :func:`backward`, :func:`basis`;
* phase: :func:`phase_of_time`, :func:`time_of_phase`, :func:`mirror_phase`;
* evaluation: :func:`forcing` (exact f(s));
* execution: :class:`DMPState`, :func:`start_state`, :func:`step`, :func:`velocity`,
  :func:`prepare`, :func:`advance` (a step on plain values) and the compilable
  :func:`step_coeffs`, :func:`advance_on`, :func:`mirror_of`, :func:`forcing_table`
  with the :data:`STEP` record;
* offline: :func:`rollout`.

Running backward: a spring-damper DMP is not time-reversible, so a segment has a
*backward* DMP, learned on the time-reversed path (:func:`backward`). To switch from the
forward DMP at phase ``s_f`` (state ``x``, ``z``) to the backward one, start the backward
DMP at ``mirror_phase(dmp, s_f)`` with the same ``x`` and velocity ``-velocity`` (its
``z`` is minus the forward ``z``): ``start_state(bwd, x, -velocity(fwd, st), s_b)``.

Everything here is deterministic: the same inputs give bit-identical outputs.

This module is longer than most (about 1000 lines): learning (the design matrices and
fits), phase arithmetic and execution share the :class:`DMP` record and its basis,
and splitting them would make the learning code import the execution code and back.

Why this module is long: one model, and every operation on it (the basis, the
weights' fits, the phase mirror, the step and its coefficients, rollouts), with the
reasons for each choice beside it; split, the choices would be read apart from the
code they explain.
"""

from __future__ import annotations

import array
import functools
import hashlib
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg
import scipy.sparse

__all__ = [
    "DEFAULT_ALPHA",
    "DEFAULT_A_S",
    "DEFAULT_N_BASIS",
    "DEFAULT_OVERLAP",
    "DEFAULT_REG",
    "DMP",
    "DMPState",
    "STEP",
    "TABLE_NODES_PER_BASIS",
    "advance",
    "advance_on",
    "backward",
    "basis",
    "forcing",
    "forcing_table",
    "imitate",
    "imitate_many",
    "imitate_pair",
    "mirror_of",
    "mirror_phase",
    "phase_of_time",
    "prepare",
    "rollout",
    "start_state",
    "step",
    "step_coeffs",
    "time_of_phase",
    "velocity",
]

#: Default number of basis functions per variable (see the module docstring for why).
DEFAULT_N_BASIS = 100
#: Default spring gain of the transformation system; beta defaults to alpha / 4.
DEFAULT_ALPHA = 25.0
#: Default canonical-system gain: the phase reaches 0.01 at the end of the segment.
DEFAULT_A_S = math.log(100.0)
#: Value at which neighbouring basis functions cross (sets the widths).
DEFAULT_OVERLAP = 0.5
#: Default ridge coefficient, relative to the mean diagonal of the normal equations.
DEFAULT_REG = 1e-9
#: Nodes of the step() forcing table per basis spacing.
TABLE_NODES_PER_BASIS = 32

_FIELDS = ("duration", "x0", "goal", "weights", "centers", "widths", "alpha", "beta", "a_s")


def _frozen_array(value, name: str, ndim: int) -> np.ndarray:
    # C order always: the BLAS products on these arrays (step table) must not depend on
    # whether the weights came from a solver (Fortran order) or a file.
    a = np.array(value, dtype=float, order="C")
    if a.ndim != ndim:
        raise ValueError(f"DMP.{name}: expected a {ndim}-D array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"DMP.{name}: expected finite numbers, got NaN or inf")
    a.setflags(write=False)
    return a


def _positive(value, name: str) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name}: expected a positive finite number, got {value!r}")
    return v


@dataclass(frozen=True, eq=False)
class DMP:
    """Parameters of the DMPs of one segment (one per variable, one shared phase).

    Arrays are copied and made read-only. Compare two DMPs with ``to_dict()``.

    Parameters
    ----------
    duration : float
        Segment duration T, seconds; also the time constant tau.
    x0 : array, shape (m,)
        Start state, in the variables' units (metres, newtons, surface coordinates).
    goal : array, shape (m,)
        Goal (attractor) state, same units.
    weights : array, shape (m, n_basis)
        Forcing-term weights, units of x (f, like ``tau^2 d2x/dt2``, has the units of x).
    centers : array, shape (n_basis,)
        Basis centres in phase, in (0, 1].
    widths : array, shape (n_basis,)
        Basis widths h_i (1 / phase^2), positive.
    alpha, beta : float
        Transformation-system gains (critically damped when beta = alpha / 4).
    a_s : float
        Canonical-system gain: the phase is ``exp(-a_s t / T)`` at rate 1.
    """

    duration: float
    x0: np.ndarray
    goal: np.ndarray
    weights: np.ndarray
    centers: np.ndarray
    widths: np.ndarray
    alpha: float = DEFAULT_ALPHA
    beta: float = DEFAULT_ALPHA / 4.0
    a_s: float = DEFAULT_A_S
    _cache: dict = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self):
        put = object.__setattr__
        put(self, "duration", _positive(self.duration, "DMP.duration"))
        for name in ("alpha", "beta", "a_s"):
            put(self, name, _positive(getattr(self, name), f"DMP.{name}"))
        for name, ndim in (("x0", 1), ("goal", 1), ("weights", 2), ("centers", 1), ("widths", 1)):
            put(self, name, _frozen_array(getattr(self, name), name, ndim))
        m, n = self.weights.shape
        if n < 2:
            raise ValueError(f"DMP.weights: expected at least 2 basis functions, got {n}")
        if self.x0.shape != (m,) or self.goal.shape != (m,):
            raise ValueError(
                f"DMP.x0, DMP.goal: expected shape ({m},) to match weights {self.weights.shape}, "
                f"got {self.x0.shape} and {self.goal.shape}"
            )
        if self.centers.shape != (n,) or self.widths.shape != (n,):
            raise ValueError(
                f"DMP.centers, DMP.widths: expected shape ({n},) to match weights "
                f"{self.weights.shape}, got {self.centers.shape} and {self.widths.shape}"
            )
        if np.any(self.widths <= 0.0):
            raise ValueError("DMP.widths: expected positive widths")

    @property
    def n_vars(self) -> int:
        """Number of state variables m."""
        return int(self.weights.shape[0])

    @property
    def n_basis(self) -> int:
        """Number of basis functions per variable."""
        return int(self.weights.shape[1])

    @property
    def s_end(self) -> float:
        """Phase at the end of the segment, ``exp(-a_s)``."""
        return math.exp(-self.a_s)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form: floats and (nested) lists of floats. Round-trips bit-exactly."""
        return {
            "duration": self.duration,
            "x0": self.x0.tolist(),
            "goal": self.goal.tolist(),
            "weights": self.weights.tolist(),
            "centers": self.centers.tolist(),
            "widths": self.widths.tolist(),
            "alpha": self.alpha,
            "beta": self.beta,
            "a_s": self.a_s,
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> DMP:
        """Inverse of :meth:`to_dict`; raises ValueError naming a missing or bad field."""
        missing = [k for k in _FIELDS if k not in d]
        if missing:
            raise ValueError(f"DMP: missing field(s) {', '.join(missing)}")
        extra = sorted(set(d) - set(_FIELDS))
        if extra:
            raise ValueError(f"DMP: unknown field(s) {', '.join(extra)}")
        return cls(**{k: d[k] for k in _FIELDS})


# --- basis and forcing term -----------------------------------------------------------


def basis(n_basis: int, a_s: float = DEFAULT_A_S, overlap: float = DEFAULT_OVERLAP):
    """Centres (evenly spaced in time) and widths of the Gaussian basis.

    Parameters
    ----------
    n_basis : int
        Number of basis functions, >= 2.
    a_s : float
        Canonical-system gain.
    overlap : float
        Value in (0, 1) of each Gaussian at its neighbour's centre.

    Returns
    -------
    centers : array, shape (n_basis,)
        ``exp(-a_s i / (n_basis - 1))``, from 1 down to ``exp(-a_s)``.
    widths : array, shape (n_basis,)
        ``ln(1 / overlap) / (c_{i+1} - c_i)^2``; the last repeats the previous one.
    """
    n_basis = int(n_basis)
    if n_basis < 2:
        raise ValueError(f"n_basis: expected an integer >= 2, got {n_basis}")
    if not 0.0 < overlap < 1.0:
        raise ValueError(f"overlap: expected a number in (0, 1), got {overlap!r}")
    centers = np.exp(-a_s * np.arange(n_basis) / (n_basis - 1))
    widths = np.empty(n_basis)
    widths[:-1] = math.log(1.0 / overlap) / np.diff(centers) ** 2
    widths[-1] = widths[-2]
    return centers, widths


def _normalised_basis(s: np.ndarray, centers: np.ndarray, widths: np.ndarray) -> np.ndarray:
    """psi_i(s) / sum_j psi_j(s), shape (n, n_basis), without underflow.

    Computed in one array, in place: a run builds the forcing table of every DMP of its
    model from it before its first tick. The operations, and so the roundings, are
    those of ``exp(-w (s - c)**2 - max) / sum``."""
    psi = np.subtract(s[:, None], centers, dtype=np.float64)
    np.multiply(psi, psi, out=psi)
    np.multiply(-widths, psi, out=psi)
    psi -= psi.max(axis=1, keepdims=True)
    np.exp(psi, out=psi)
    psi /= psi.sum(axis=1, keepdims=True)
    return psi


def forcing(dmp: DMP, s) -> np.ndarray:
    """Exact forcing term f(s) of every variable (zero past the end, s < s_end).

    Parameters
    ----------
    dmp : DMP
    s : float or array, shape (n,)
        Phase values in (0, 1].

    Returns
    -------
    array, shape (m,) for a scalar ``s``, else (n, m); units of x.
    """
    s_arr = np.atleast_1d(np.asarray(s, dtype=float))
    f = s_arr[:, None] * (_normalised_basis(s_arr, dmp.centers, dmp.widths) @ dmp.weights.T)
    f[s_arr < dmp.s_end] = 0.0
    return f[0] if np.ndim(s) == 0 else f


# --- phase ----------------------------------------------------------------------------


def phase_of_time(dmp: DMP, t):
    """Phase at path time ``t`` (seconds from the segment start, rate 1): exp(-a_s t / T)."""
    return np.exp(-dmp.a_s * np.asarray(t, dtype=float) / dmp.duration)


def time_of_phase(dmp: DMP, s):
    """Path time (seconds from the segment start) of phase ``s``: -T ln(s) / a_s."""
    return -dmp.duration * np.log(np.asarray(s, dtype=float)) / dmp.a_s


def mirror_phase(dmp: DMP, s):
    """Phase of the *other* direction's DMP at the same point of the path.

    The point at forward path time ``t_f`` is at backward path time ``T - t_f``, so
    ``s_b = exp(-a_s (T - t_f) / T) = s_end / s_f``. The map is its own inverse (use it
    from backward to forward as well); ``dmp`` is either DMP of the segment (they share
    duration and a_s). Phases past the end (``s < s_end``) are clamped to the end.

    Parameters
    ----------
    s : float or array
        Phase in (0, 1].

    Returns
    -------
    float or array, like ``s``, in [s_end, 1].
    """
    s_end = math.exp(-dmp.a_s)
    if type(s) is float:
        return mirror_of(s, s_end)
    out = np.clip(s_end / np.maximum(np.asarray(s, dtype=float), s_end), s_end, 1.0)
    return float(out) if out.ndim == 0 else out


def mirror_of(s: float, s_end: float) -> float:
    """:func:`mirror_phase` of one float phase, given the DMP's ``s_end``: plain Python
    that numba compiles as it is (the executor's tick calls it)."""
    out = s_end / (s_end if s < s_end else s)
    return s_end if out < s_end else (1.0 if out > 1.0 else out)


# --- learning -------------------------------------------------------------------------


def _check_demo(t, y, name: str = "demonstration") -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1 or t.shape[0] < 3:
        raise ValueError(f"{name}: times: expected shape (n,) with n >= 3, got {t.shape}")
    if y.ndim == 1:
        y = y[:, None]
    if y.ndim != 2 or y.shape[0] != t.shape[0]:
        raise ValueError(
            f"{name}: values: expected shape ({t.shape[0]}, m) to match the times, got {y.shape}"
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise ValueError(f"{name}: expected finite numbers, got NaN or inf")
    if np.any(np.diff(t) <= 0.0):
        raise ValueError(f"{name}: times: expected strictly increasing times")
    return t, y


def _gains(alpha, beta, a_s):
    alpha = _positive(alpha, "alpha")
    beta = alpha / 4.0 if beta is None else _positive(beta, "beta")
    return alpha, beta, _positive(a_s, "a_s")


def _targets(u, y, goal, tau, alpha, beta, yd=None, ydd=None):
    """Forcing-term targets f = tau^2 y'' - alpha (beta (g - y) - tau y'), shape (n, m).

    Differentiates ``y - goal`` so that a constant trajectory gives exactly zero targets
    (np.gradient's weights on a non-uniform grid do not sum to exactly zero), unless
    the derivatives are given (analytic references: min-jerk waypoints).
    """
    e = y - goal
    if yd is None:
        yd = np.gradient(e, u, axis=0, edge_order=2)
    if ydd is None:
        ydd = np.gradient(yd, u, axis=0, edge_order=2)
    return (tau * tau) * ydd + alpha * (beta * e + tau * yd)


def _fit(phis, targets, weights, reg):
    """Weighted ridge regression, returns weights (m, n_basis)."""
    n_basis = phis[0].shape[1]
    a = np.zeros((n_basis, n_basis))
    b = np.zeros((n_basis, targets[0].shape[1]))
    for phi, f, w in zip(phis, targets, weights, strict=True):
        a += w * (phi.T @ phi)
        b += w * (phi.T @ f)
    a[np.diag_indices(n_basis)] += reg * float(np.trace(a)) / n_basis
    if not np.any(b):  # e.g. a constant trajectory: exactly zero weights
        return np.zeros((b.shape[1], n_basis))
    return scipy.linalg.solve(a, b, assume_a="pos").T


def _check_fit_args(n_basis, reg, overlap):
    if int(n_basis) != n_basis or n_basis < 2:
        raise ValueError(f"n_basis: expected an integer >= 2, got {n_basis!r}")
    reg = float(reg)
    if not (math.isfinite(reg) and reg >= 0.0):
        raise ValueError(f"reg: expected a finite number >= 0, got {reg!r}")
    return int(n_basis), reg, float(overlap)


def imitate(
    t,
    y,
    n_basis: int = DEFAULT_N_BASIS,
    alpha: float = DEFAULT_ALPHA,
    beta: float | None = None,
    a_s: float = DEFAULT_A_S,
    reg: float = DEFAULT_REG,
    overlap: float = DEFAULT_OVERLAP,
    method: str = "lstsq",
) -> DMP:
    """Learn the DMP of one segment from a sampled trajectory.

    Velocities and accelerations are taken numerically (second-order differences,
    ``np.gradient`` with ``edge_order=2``), so sample densely (1 kHz for the tolerances
    in the module docstring). ``x0`` and ``goal`` are the first and last samples.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, seconds, strictly increasing, n >= 3 (need not be uniform).
    y : array_like, shape (n, m) or (n,)
        Samples, any unit per column (metres, newtons, surface coordinates).
    n_basis : int
        Basis functions per variable.
    alpha, beta : float
        Gains; ``beta=None`` gives ``alpha / 4`` (critically damped).
    a_s : float
        Canonical-system gain.
    reg : float
        Ridge coefficient relative to the mean diagonal of the normal equations.
    overlap : float
        Crossing value of neighbouring basis functions.

    Returns
    -------
    DMP
        duration ``t[-1] - t[0]``, weights shape (m, n_basis).
    """
    return _imitate_both(t, y, n_basis, alpha, beta, a_s, reg, overlap, both=False, method=method)[
        0
    ]


#: Basis functions evaluated around each sample (the nearest centre +- half of this).
#: Neighbours cross at ``overlap`` = 0.5, so the k-th neighbour weighs 0.5^(k^2):
#: beyond +-8 that is < 1e-19 of the largest term, below double precision.
BAND = 17


METHODS = ("lstsq", "lwr")


def _imitate_both(
    t,
    y,
    n_basis,
    alpha,
    beta,
    a_s,
    reg,
    overlap,
    both: bool = True,
    yd=None,
    ydd=None,
    method: str = "lstsq",
):
    """Forward DMP of (t, y) and, with ``both``, the backward one, from one design.

    The backward DMP learns the time-reversed path on the same time grid, so both share
    the basis matrix and its normal equations: one banded accumulation and one solve
    with twice the right-hand sides. Each sample's basis row is evaluated only on the
    :data:`BAND` functions around its nearest centre (exact to double precision, see
    there), and the normal equations are accumulated block by block.
    """
    t, y = _check_demo(t, y)
    n_basis, reg, overlap = _check_fit_args(n_basis, reg, overlap)
    alpha, beta, a_s = _gains(alpha, beta, a_s)
    centers, widths = basis(n_basis, a_s, overlap)
    u = t - t[0]
    tau = float(u[-1])
    s = np.exp(-a_s * u / tau)
    if yd is not None:
        yd = np.asarray(yd, dtype=float).reshape(y.shape)
        ydd = np.asarray(ydd, dtype=float).reshape(y.shape)
    m = y.shape[1]
    f = np.empty((y.shape[0], 2 * m if both else m))  # forward | backward targets
    rev = y[::-1]
    if yd is None:  # (finite differences need the whole path)
        f[:, :m] = _targets(u, y, y[-1], tau, alpha, beta)
        if both:
            f[:, m:] = _targets(u, rev, rev[-1], tau, alpha, beta)
    else:  # element by element: CHUNK samples at a time
        yd_rev, ydd_rev = yd[::-1], ydd[::-1]
        for lo in range(0, y.shape[0], CHUNK):
            c = slice(lo, lo + CHUNK)
            f[c, :m] = _targets(u[c], y[c], y[-1], tau, alpha, beta, yd[c], ydd[c])
            if both:  # reversed time: velocity flips, acceleration does not
                f[c, m:] = _targets(u[c], rev[c], rev[-1], tau, alpha, beta, -yd_rev[c],
                                    ydd_rev[c])  # fmt: skip
    if method == "lstsq":
        w = _fit_banded(s, u / tau, centers, widths, f, reg)
    elif method == "lwr":
        w = _fit_lwr(s, centers, widths, f)
    else:
        raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    out = [DMP(tau, y[0], y[-1], w[:m], centers, widths, alpha, beta, a_s)]
    if both:
        out.append(DMP(tau, y[-1], y[0], w[m:], centers, widths, alpha, beta, a_s))
    return out


def _fit_lwr(s, centers, widths, f):
    """Classic locally weighted regression (Schaal et al.): one weighted least-squares
    fit per basis function of ``f ~ s w_i``, weighted by psi_i(s):

        w_i = sum_k psi_i(s_k) s_k f_k / sum_k psi_i(s_k) s_k^2

    Returns weights (k, n_basis). Each fit ignores its neighbours, so the normalised
    mixture reproduces the targets less closely than the joint fit (:func:`_fit_banded`).
    The sums run over :data:`LWR_CHUNK` basis values at a time (psi is n x n_basis).
    """
    num = den = None
    rows = max(1, LWR_CHUNK // centers.shape[0])
    for lo in range(0, s.shape[0], rows):
        sc = s[lo : lo + rows]
        psi = np.exp(-widths * (sc[:, None] - centers) ** 2)  # (chunk, n_basis)
        n_c = (psi * sc[:, None]).T @ f[lo : lo + rows]  # (n_basis, k)
        d_c = (psi * (sc * sc)[:, None]).sum(axis=0)  # (n_basis,)
        num, den = (n_c, d_c) if num is None else (num + n_c, den + d_c)
    return (num / den[:, None]).T


#: Basis values (samples x basis functions) :func:`_fit_lwr` evaluates at a time.
LWR_CHUNK = 1 << 22

#: Samples of a reference processed at a time when the weights are fitted: the design
#: rows (BAND of them per sample) of one chunk exist at once, not of the whole segment
#: (an hour at 1 kHz is 3.6 million samples). A segment of at most CHUNK samples is
#: fitted in one piece (and its design cached, :data:`_DESIGNS`).
CHUNK = 1 << 18


def _fit_banded(s, frac, centers, widths, f, reg):
    """Ridge regression of targets f (n, k) on s * normalised basis, banded.

    The normal equations are accumulated :data:`CHUNK` samples at a time; the design
    and the Cholesky factor of a segment of one chunk are cached by grid (segments of
    a task with the same duration and sampling, ten roller passes say, share them).

    Returns weights (k, n_basis).
    """
    key = (
        hashlib.sha1(np.ascontiguousarray(s).data).hexdigest(),
        hashlib.sha1(centers.tobytes() + widths.tobytes()).hexdigest(),
        float(reg),
    )
    hit = _DESIGNS.get(key)
    if hit is not None:
        p, cho = hit
        b = np.asarray(p.T @ f)
    else:
        n, n_basis = s.shape[0], centers.shape[0]
        a = b = None
        for lo in range(0, n, CHUNK):
            hi = min(n, lo + CHUNK)
            p = _banded_rows(s[lo:hi], frac[lo:hi], centers, widths)
            a_c, b_c = (p.T @ p).toarray(), np.asarray(p.T @ f[lo:hi])
            a, b = (a_c, b_c) if a is None else (a + a_c, b + b_c)
        a[np.diag_indices(n_basis)] += reg * float(np.trace(a)) / n_basis
        cho = scipy.linalg.cho_factor(a)
        if n <= CHUNK:
            if len(_DESIGNS) >= _DESIGN_CACHE_SIZE:
                _DESIGNS.pop(next(iter(_DESIGNS)))
            _DESIGNS[key] = (p, cho)
    if not np.any(b):  # e.g. a constant trajectory: exactly zero weights
        return np.zeros((b.shape[1], centers.shape[0]))
    return scipy.linalg.cho_solve(cho, b).T


_DESIGNS: dict = {}
_DESIGN_CACHE_SIZE = 8


def _banded_rows(s, frac, centers, widths):
    """Sparse design rows (n, n_basis) of samples at phases ``s`` and time fractions
    ``frac``: s * the normalised basis, each row on the :data:`BAND` functions around
    its nearest centre."""
    n_basis = centers.shape[0]
    band = min(BAND, n_basis)
    n = s.shape[0]
    # centres are evenly spaced in time: the nearest one follows from the time fraction
    first = np.clip(np.rint(frac * (n_basis - 1)).astype(np.int64) - band // 2, 0,
                    n_basis - band)  # fmt: skip
    cols = first[:, None] + np.arange(band)
    expo = -widths[cols] * (s[:, None] - centers[cols]) ** 2
    expo -= expo.max(axis=1, keepdims=True)
    phi = np.exp(expo)
    phi *= (s / phi.sum(axis=1))[:, None]
    return scipy.sparse.csr_matrix(
        (phi.ravel(), cols.ravel(), np.arange(0, n * band + 1, band)), shape=(n, n_basis)
    )


def imitate_pair(
    t,
    y,
    n_basis: int = DEFAULT_N_BASIS,
    alpha: float = DEFAULT_ALPHA,
    beta: float | None = None,
    a_s: float = DEFAULT_A_S,
    reg: float = DEFAULT_REG,
    overlap: float = DEFAULT_OVERLAP,
    yd=None,
    ydd=None,
    method: str = "lstsq",
) -> tuple[DMP, DMP]:
    """The forward and the backward DMP of one segment (:func:`imitate` and
    :func:`backward` in one go, sharing the normal equations: half the cost).

    ``yd``, ``ydd`` (shape of ``y``): exact first and second time derivatives, when the
    reference is analytic (min-jerk waypoints); otherwise finite differences.
    ``method``: ``"lstsq"`` (default, all basis functions fitted jointly) or ``"lwr"``
    (classic per-basis locally weighted regression).
    """
    both = _imitate_both(
        t, y, n_basis, alpha, beta, a_s, reg, overlap, both=True, yd=yd, ydd=ydd, method=method
    )
    return both[0], both[1]


def backward(t, y, **kwargs) -> DMP:
    """The backward DMP of a segment: :func:`imitate` on the time-reversed path.

    Same duration; it starts at the forward path's end and ends at its start. Keyword
    arguments are those of :func:`imitate`. See :func:`mirror_phase` to switch.
    """
    t, y = _check_demo(t, y)
    return imitate(t[-1] - t[::-1], y[::-1], **kwargs)


def imitate_many(
    demos,
    n_basis: int = DEFAULT_N_BASIS,
    alpha: float = DEFAULT_ALPHA,
    beta: float | None = None,
    a_s: float = DEFAULT_A_S,
    reg: float = DEFAULT_REG,
    overlap: float = DEFAULT_OVERLAP,
    n_grid: int = 101,
) -> tuple[DMP, np.ndarray]:
    """Learn one segment's DMP from several demonstrations, and their spread.

    Each demonstration is time-normalised (linearly) onto the mean duration; the
    weights are fitted on all samples jointly, each demonstration weighted equally
    whatever its number of samples. ``x0`` and ``goal`` are the means of the first and
    last samples.

    Parameters
    ----------
    demos : sequence of (t, y)
        ``t`` shape (n_k,), seconds, strictly increasing; ``y`` shape (n_k, m) or
        (n_k,); the same m for all.
    n_basis, alpha, beta, a_s, reg, overlap
        As in :func:`imitate`.
    n_grid : int
        Number of points of the spread grid, >= 2.

    Returns
    -------
    dmp : DMP
        Duration: the mean duration.
    std : array, shape (n_grid, m)
        Standard deviation across demonstrations (ddof = 1; zeros for a single one) at
        time fractions ``linspace(0, 1, n_grid)`` of the segment, i.e. at phases
        ``exp(-a_s * linspace(0, 1, n_grid))``; units of the variables.
    """
    demos = list(demos)
    if not demos:
        raise ValueError("demonstrations: expected at least one (t, y) pair, got none")
    n_basis, reg, overlap = _check_fit_args(n_basis, reg, overlap)
    alpha, beta, a_s = _gains(alpha, beta, a_s)
    if int(n_grid) != n_grid or n_grid < 2:
        raise ValueError(f"n_grid: expected an integer >= 2, got {n_grid!r}")
    checked = []
    for k, demo in enumerate(demos):
        try:
            t, y = demo
        except (TypeError, ValueError):
            raise ValueError(f"demonstration {k}: expected a (t, y) pair") from None
        checked.append(_check_demo(t, y, f"demonstration {k}"))
    m = checked[0][1].shape[1]
    for k, (_, y) in enumerate(checked):
        if y.shape[1] != m:
            raise ValueError(f"demonstration {k}: expected {m} variables, got {y.shape[1]}")
    tau = float(np.mean([t[-1] - t[0] for t, _ in checked]))
    x0 = np.mean([y[0] for _, y in checked], axis=0)
    goal = np.mean([y[-1] for _, y in checked], axis=0)
    centers, widths = basis(n_basis, a_s, overlap)
    phis, targets, sample_w, grid_y = [], [], [], []
    frac = np.linspace(0.0, 1.0, int(n_grid))
    for t, y in checked:
        u = (t - t[0]) * (tau / (t[-1] - t[0]))
        s = np.exp(-a_s * u / tau)
        phis.append(s[:, None] * _normalised_basis(s, centers, widths))
        targets.append(_targets(u, y, goal, tau, alpha, beta))
        sample_w.append(1.0 / t.shape[0])
        uf = u / u[-1]
        grid_y.append(np.stack([np.interp(frac, uf, y[:, j]) for j in range(m)], axis=1))
    w = _fit(phis, targets, sample_w, reg)
    if len(checked) > 1:
        std = np.std(np.stack(grid_y), axis=0, ddof=1)
    else:
        std = np.zeros((int(n_grid), m))
    return DMP(tau, x0, goal, w, centers, widths, alpha, beta, a_s), std


# --- execution ------------------------------------------------------------------------


@dataclass(slots=True)
class DMPState:
    """Mutable execution state of one segment's DMPs; :func:`step` updates it in place.

    Attributes
    ----------
    s : float
        Phase in (0, 1].
    x : array, shape (m,)
        Nominal state, units of the variables.
    z : array, shape (m,)
        Scaled velocity ``tau dx/dt`` at rate 1 (units of x).
    """

    s: float
    x: np.ndarray
    z: np.ndarray


def start_state(dmp: DMP, x0=None, xd0=None, s: float = 1.0) -> DMPState:
    """Initial state of a DMP.

    Parameters
    ----------
    dmp : DMP
    x0 : array_like, shape (m,), optional
        Start state (default ``dmp.x0``).
    xd0 : array_like, shape (m,), optional
        Start velocity dx/dt at rate 1, units/s (default 0). When switching direction
        mid-path pass minus the other DMP's :func:`velocity`.
    s : float
        Start phase in (0, 1] (default 1; see :func:`mirror_phase` when switching).

    Returns
    -------
    DMPState
        ``z = duration * xd0``.
    """
    m = dmp.n_vars
    x = dmp.x0.copy() if x0 is None else np.array(x0, dtype=float).reshape(-1)
    z = np.zeros(m) if xd0 is None else dmp.duration * np.array(xd0, dtype=float).reshape(-1)
    if x.shape != (m,) or z.shape != (m,):
        raise ValueError(
            f"start state: expected x0 and xd0 of shape ({m},), got {x.shape} and {z.shape}"
        )
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(z))):
        raise ValueError("start state: expected finite numbers, got NaN or inf")
    s = float(s)
    if not 0.0 < s <= 1.0:
        raise ValueError(f"start phase: expected a number in (0, 1], got {s!r}")
    prepare(dmp)
    return DMPState(s, x, z)


def velocity(dmp: DMP, state: DMPState, rate: float = 1.0) -> np.ndarray:
    """Current nominal velocity ``dx/dt = rate * z / tau``, shape (m,), units/s."""
    return (rate / dmp.duration) * state.z


class _Kernel:
    """Per-DMP precomputed data for :func:`step` (built once, then read only)."""

    __slots__ = (
        "m",
        "goal",
        "g0",
        "dg",
        "s_end",
        "pos_scale",
        "zeros",
        "h",
        "coeffs",
        "alpha",
        "beta",
        "tau",
        "a_s",
    )

    def __init__(self, dmp: DMP):
        self.m = dmp.n_vars
        self.goal = dmp.goal.tolist()
        self.alpha, self.beta, self.tau, self.a_s = dmp.alpha, dmp.beta, dmp.duration, dmp.a_s
        n_nodes = (dmp.n_basis - 1) * TABLE_NODES_PER_BASIS
        du = 1.0 / n_nodes
        basis = _table_basis(n_nodes, dmp.a_s, dmp.centers.tobytes(), dmp.widths.tobytes())
        g = basis @ dmp.weights.T  # (n_nodes+1, m)
        dg = np.zeros_like(g)  # a zero last row: pos may round to n_nodes at s_end
        dg[:-1] = np.diff(g, axis=0)
        # flat rows of raw doubles (8 bytes a value; Python lists of floats take 4x that)
        self.g0 = array.array("d", g.ravel().tolist())
        self.dg = array.array("d", dg.ravel().tolist())
        self.s_end = math.exp(-dmp.a_s)
        # node position of phase s: -ln(s) / (a_s du)
        self.pos_scale = -1.0 / (dmp.a_s * du)
        self.zeros = (0.0,) * self.m
        self.h = None
        self.coeffs = None

    def set_h(self, h: float) -> None:
        """Exact discretisation of the spring-damper over virtual time step h."""
        self.coeffs = step_coeffs(h, self.tau, self.alpha, self.beta, self.a_s)
        self.h = h


@functools.lru_cache(maxsize=1)
def _table_basis(n_nodes: int, a_s: float, centers: bytes, widths: bytes) -> np.ndarray:
    """The normalised basis at the forcing table's ``n_nodes + 1`` nodes, read only:
    shared by the tables of DMPs built one after another with the same basis (a
    segment's forward and backward DMPs, and most models' segments), keyed on its exact
    centres and widths (float64 bytes); the last one is kept, for the process's life
    (8 bytes times ``(n_nodes + 1) n_basis``: 2.5 MB with 100 basis functions)."""
    frac = np.arange(n_nodes + 1) * (1.0 / n_nodes)
    s = np.exp(-a_s * frac)
    psi = _normalised_basis(s, np.frombuffer(centers), np.frombuffer(widths))
    psi.flags.writeable = False
    return psi


def step_coeffs(h: float, tau: float, alpha: float, beta: float, a_s: float) -> tuple:
    """The coefficients of :func:`advance` for virtual time step ``h``: the exact
    discretisation of the transformation system (duration ``tau``, gains ``alpha``,
    ``beta``) and the phase factors of the canonical system (``a_s``).

    Plain floats and ``math`` only: :mod:`csa_cli.accel` compiles this very function
    into the executor's tick.

    Returns
    -------
    tuple of 8 floats
        ``(m00, m01, m10, m11, n0, n1, eh, ef)``: the state map, the forcing input, the
        phase factor over half the step and over the whole step.
    """
    a = h / tau
    # B = a [[0, 1], [-alpha beta, -alpha]];  e^B = e^{tr/2} (C I + S (B - tr/2 I))
    half = -0.5 * alpha * a
    disc = 0.25 * alpha * alpha - alpha * beta
    mu = a * math.sqrt(abs(disc))
    if mu < 1e-4:
        c = 1.0 + (0.5 * mu * mu if disc > 0 else -0.5 * mu * mu)
        sq = mu * mu / 6.0
        sfac = 1.0 + (sq if disc > 0 else -sq)
    elif disc > 0:
        c, sfac = math.cosh(mu), math.sinh(mu) / mu
    else:
        c, sfac = math.cos(mu), math.sin(mu) / mu
    e = math.exp(half)
    m00 = e * (c - sfac * half)
    m01 = e * sfac * a
    m10 = -e * sfac * a * alpha * beta
    m11 = e * (c + sfac * (-alpha * a - half))
    n0 = (1.0 - m11 - alpha * m01) / (alpha * beta)
    n1 = m01
    eh = math.exp(-0.5 * a_s * a)
    return (m00, m01, m10, m11, n0, n1, eh, eh * eh)


def _kernel(dmp: DMP) -> _Kernel:
    k = dmp._cache.get("kernel")
    if k is None:
        k = _Kernel(dmp)
        dmp._cache["kernel"] = k
    return k


def prepare(dmp: DMP) -> DMP:
    """Build the step() forcing table of ``dmp`` now (milliseconds), and return ``dmp``.

    :func:`start_state` does this too; call it when loading a model so that the first
    tick of a segment, or a switch to a backward DMP, costs no more than any other tick.
    """
    _kernel(dmp)
    return dmp


def step(dmp: DMP, state: DMPState, dt: float, rate: float = 1.0) -> None:
    """Advance the DMP by one control tick, in place.

    The phase and the transformation system advance by the virtual time ``rate * dt``:
    rate 1 is nominal speed, 0.5 half speed, 0 frozen (the state is left untouched).
    Negative rates are not accepted: run the segment's backward DMP instead.

    Parameters
    ----------
    dmp : DMP
    state : DMPState
        Updated in place: ``s``, ``x`` and ``z``.
    dt : float
        Tick length, seconds (e.g. 1e-3).
    rate : float
        Execution rate, >= 0.

    Notes
    -----
    Bit-deterministic, and bit-identical to :func:`advance` on the same values. Cost
    is independent of ``n_basis``: the forcing comes from a table (see the module
    docstring), built on the first call for a DMP object.
    """
    h = dt * rate
    if h <= 0.0:
        if h == 0.0:
            return
        raise ValueError(f"step: expected rate * dt >= 0, got {h!r}; use the backward DMP")
    xs = state.x.tolist()
    zs = state.z.tolist()
    state.s = advance(dmp, state.s, xs, zs, h)
    state.x[:] = xs
    state.z[:] = zs


def advance(dmp: DMP, s: float, x, z, h: float) -> float:
    """:func:`step` on plain values (:func:`advance_on` with ``dmp``'s table).

    The caller guarantees ``h > 0`` (no checks here).

    Parameters
    ----------
    dmp : DMP
    s : float
        Phase in (0, 1].
    x, z : list or array of m floats
        State and scaled velocity (see :class:`DMPState`); updated in place.
    h : float
        Virtual time step ``rate * dt``, seconds, > 0.

    Returns
    -------
    float
        The new phase.
    """
    k = dmp._cache.get("kernel") or _kernel(dmp)
    if h != k.h:
        k.set_h(h)
    return advance_on(s, x, z, k.coeffs, k.goal, k.g0, k.dg, k.s_end, k.pos_scale)


def advance_on(s: float, x, z, coeffs, goal, g0, dg, s_end: float, pos_scale: float) -> float:
    """One step of the phase and the transformation system, in place: the step's
    arithmetic, on floats and sequences (lists, ``array.array`` or float64 arrays).

    Plain Python that numba compiles as it is (the executor's compiled tick calls it).

    Parameters
    ----------
    s : float
        Phase in (0, 1].
    x, z : sequences of m floats
        State and scaled velocity; updated in place.
    coeffs : tuple of 8 floats
        :func:`step_coeffs` of the step.
    goal : sequence of m floats
    g0, dg : sequences of floats, length (n_nodes + 1) m
        The forcing table (:func:`forcing_table`): the normalised weight sum at each
        node and its difference to the next node, node-major.
    s_end : float
        exp(-a_s): past it the forcing is off.
    pos_scale : float
        Node position per unit of ln(s).

    Returns
    -------
    float
        The new phase.
    """
    m00, m01, m10, m11, n0, n1, eh, ef = coeffs
    m = len(x)
    s_mid = s * eh
    forced = s_mid >= s_end
    i = 0
    fr = 0.0
    if forced:
        pos = math.log(s_mid) * pos_scale
        i = int(pos)
        fr = pos - i
        i *= m
    for j in range(m):
        gj = goal[j]
        e = x[j] - gj
        q = s_mid * (g0[i + j] + fr * dg[i + j]) if forced else 0.0
        zj = z[j]
        x[j] = gj + (m00 * e + m01 * zj + n0 * q)
        z[j] = m10 * e + m11 * zj + n1 * q
    return s * ef


#: The step constants of a 3-variable DMP as the executor's tick reads them (one
#: record; :func:`forcing_table` gives the table that goes with it).
STEP = np.dtype([
    ("goal", "f8", 3),
    ("s_end", "f8"),  # exp(-a_s)
    ("pos_scale", "f8"),  # forcing-table node position per unit of ln(s)
    ("alpha", "f8"),
    ("beta", "f8"),
    ("tau", "f8"),  # the duration, s
    ("a_s", "f8"),
])  # fmt: skip


def forcing_table(dmp: DMP):
    """The step forcing table of ``dmp`` and its constants, as float64 arrays.

    Returns
    -------
    table : array, shape (2, (n_nodes + 1) m)
        Rows ``g0`` and ``dg`` of :func:`advance_on`.
    goal : array, shape (m,)
    s_end, pos_scale : float
    """
    k = _kernel(dmp)
    table = np.array([np.frombuffer(k.g0, dtype=np.float64), np.frombuffer(k.dg, dtype=np.float64)])
    return table, np.array(k.goal, dtype=np.float64), k.s_end, k.pos_scale


def rollout(dmp: DMP, dt: float, x0=None, goal=None, n_steps: int | None = None, rate=1.0):
    """Integrate a DMP open loop at a fixed tick, with :func:`step`.

    Parameters
    ----------
    dmp : DMP
    dt : float
        Tick, seconds.
    x0 : array_like, shape (m,), optional
        Start state (default ``dmp.x0``), at rest.
    goal : array_like, shape (m,), optional
        Goal override: shifts the attractor (the forcing term is unchanged).
    n_steps : int, optional
        Number of samples including the start (default ``round(duration / (rate dt)) + 1``,
        covering the segment once).
    rate : float
        Constant execution rate, > 0.

    Returns
    -------
    t : array, shape (n_steps,)
        Wall time of each sample, seconds, ``k * dt``.
    x : array, shape (n_steps, m)
        States.
    xd : array, shape (n_steps, m)
        Velocities dx/dt (``rate * z / tau``), units/s.
    """
    dt = _positive(dt, "dt")
    rate = _positive(rate, "rate")
    if goal is not None:
        goal = np.array(goal, dtype=float).reshape(-1)
        if goal.shape != (dmp.n_vars,):
            raise ValueError(f"goal: expected shape ({dmp.n_vars},), got {goal.shape}")
        dmp = DMP(
            dmp.duration, dmp.x0, goal, dmp.weights, dmp.centers, dmp.widths,
            dmp.alpha, dmp.beta, dmp.a_s,
        )  # fmt: skip
    if n_steps is None:
        n_steps = int(round(dmp.duration / (rate * dt))) + 1
    n_steps = int(n_steps)
    if n_steps < 1:
        raise ValueError(f"n_steps: expected an integer >= 1, got {n_steps}")
    state = start_state(dmp, x0)
    x = np.empty((n_steps, dmp.n_vars))
    z = np.empty((n_steps, dmp.n_vars))
    x[0] = state.x
    z[0] = state.z
    for i in range(1, n_steps):
        step(dmp, state, dt, rate)
        x[i] = state.x
        z[i] = state.z
    return np.arange(n_steps) * dt, x, (rate / dmp.duration) * z
