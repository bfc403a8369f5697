"""The correction layer (METHOD.md Eq. 4) and the execution-rate heuristic (Eq. 7).

Correction dynamics, per correction variable::

    dy'' + 2 w dy' + w^2 dy = w^2 s u,      w = sqrt(k_c),   u in [-1, 1]

a critically damped second-order system whose steady state is ``s u``: the paper's
``d'' + b_c d' + k_c d = u`` with its output linearly scaled so that full input gives
the variable's scale ``s`` (metres, newtons or surface units). It is discretised
exactly (zero-order hold on the input), so

- zero input from rest gives exactly zero (bit for bit);
- the discrete impulse response is the difference of a monotone step response, so it
  is non-negative and sums to one: from rest, ``|dy| <= s`` for *any* input sequence
  in [-1, 1] (the result is clipped to ``s`` only to absorb rounding);
- the state is kept in physical units, so it stays continuous when a segment boundary
  changes the scale (see :mod:`csa_cli.core.executor` for what happens then).

Execution rate (Eq. 7), read as a rate multiplier on the phase and the DMP dynamics::

    rate = 1 + gamma (v_n . f_d)    if v_n . f_d <= 0     (pushing against the motion)
    rate = 1                         otherwise

``v_n``: unit direction of the *forward* nominal motion at the current point of the
path, in the frame the input acts in; ``f_d``: the correction direction, the
normalised correction state ``dy / s`` of the correctable variables (norm at most 1).
Using the forward direction even while running backward is the trigger that keeps a
push against the motion reversing after the DMPs switch (the paper's "additional
triggers"). Using the filtered correction rather than the raw input keeps the rate
continuous. The rate never exceeds 1; ``gamma <= 1`` only slows, ``gamma > 1`` lets
the rate go negative (backtracking).
"""

from __future__ import annotations

import math

#: Input magnitudes below this count as no input (for the executor's IGNORED flag).
INPUT_EPS = 1e-9


def correction_target(scale: float, c: float):
    """Target ``s u`` of one variable's correction for the input component ``c``.

    Parameters
    ----------
    scale : float
        The variable's correction at full input (0: not correctable).
    c : float
        Input along the variable, clipped to [-1, 1].

    Returns
    -------
    target : float
        ``scale * clip(c)``, or 0 where the variable is not correctable.
    ignored : bool
        Input (above ``INPUT_EPS``) on a variable that is not correctable.
    """
    if scale > 0.0:
        return scale * (-1.0 if c < -1.0 else (1.0 if c > 1.0 else c)), False
    return 0.0, abs(c) > INPUT_EPS


def discretise(stiffness: float, dt: float) -> tuple[float, ...]:
    """Exact zero-order-hold discretisation of the critically damped correction system.

    Parameters
    ----------
    stiffness : float
        k_c, 1/s^2 (> 0); the natural frequency is sqrt(k_c) rad/s.
    dt : float
        Tick, seconds.

    Returns
    -------
    tuple
        (p00, p01, p10, p11, g0, g1): ``dy+ = p00 dy + p01 dy' + g0 (s u)``,
        ``dy'+ = p10 dy + p11 dy' + g1 (s u)``.
    """
    if not stiffness > 0.0 or not dt > 0.0:
        raise ValueError(f"expected stiffness > 0 and dt > 0, got {stiffness}, {dt}")
    w = math.sqrt(stiffness)
    e = math.exp(-w * dt)
    wt = w * dt
    return (
        e * (1.0 + wt),
        e * dt,
        -e * w * w * dt,
        e * (1.0 - wt),
        1.0 - e * (1.0 + wt),
        w * w * dt * e,
    )


def correction_step(coeffs, dy, dyd, target) -> None:
    """Advance the correction states one tick, in place (Eq. 4, discretised).

    Plain Python that numba compiles as it is (the executor's tick calls it).

    Parameters
    ----------
    coeffs : sequence of 6 floats
        From :func:`discretise`.
    dy, dyd : list or float64 array, shape (m,)
        Correction and its rate per variable (physical units); updated in place.
    target : sequence of m floats
        ``s u`` per variable: the scale times the input (0 where not correctable).
    """
    p00, p01, p10, p11, g0, g1 = coeffs
    for k in range(len(dy)):
        y, yd, r = dy[k], dyd[k], target[k]
        dy[k] = p00 * y + p01 * yd + g0 * r
        dyd[k] = p10 * y + p11 * yd + g1 * r


def rate_from_correction(direction, f_d, gamma: float) -> float:
    """Execution rate of Eq. 7.

    Parameters
    ----------
    direction : sequence of 3 floats or None
        Unit direction of the forward nominal motion (None: not moving, rate 1).
        Plain Python that numba compiles as it is (the executor's tick calls it).
    f_d : sequence of 3 floats
        Correction direction, norm <= 1.
    gamma : float
        >= 0.

    Returns
    -------
    float
        In [1 - gamma, 1].
    """
    if direction is None or gamma == 0.0:
        return 1.0
    dot = direction[0] * f_d[0] + direction[1] * f_d[1] + direction[2] * f_d[2]
    if dot >= 0.0:
        return 1.0
    return 1.0 + gamma * dot
