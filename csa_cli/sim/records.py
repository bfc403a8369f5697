"""What the cell returns each tick (:class:`CellState`, :class:`CommandResult`), and the
one check of its vector inputs (:func:`check_vector`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from csa_cli.sim.controller import LimitFlags

_F64 = np.dtype(np.float64)


def check_vector(x, n, name: str, values: str | None = "finite") -> np.ndarray:
    """``x`` as a C-contiguous, writeable float64 array of one of the sizes ``n``.

    Parameters
    ----------
    x : array_like
    n : int or tuple of int
        The allowed length(s).
    name : str
        The input's name, for the error message.
    values : {"finite", "unit", None}
        ``"finite"``: every entry finite; ``"unit"``: a non-zero finite vector, returned
        normalised; None: the values are not looked at (the compiled controller checks
        them itself).

    Returns
    -------
    array, shape (k,)
        ``x`` itself when it is such an array already (and ``values`` is not "unit").

    Raises
    ------
    ValueError
        Naming ``name``, what was expected and what came.
    """
    sizes = (n,) if isinstance(n, int) else tuple(n)
    if type(x) is np.ndarray and x.dtype is _F64 and x.flags.carray:
        a = x  # (the usual case: the executor's arrays)
    else:
        a = np.array(x, dtype=np.float64, order="C")
    if a.ndim != 1 or a.shape[0] not in sizes:
        want = " or ".join(f"({k},)" for k in sizes)
        raise ValueError(f"{name}: expected shape {want}, got {a.shape}")
    if values is None:
        return a
    norm = math.hypot(*a.tolist())
    if values == "unit":
        if not 1e-9 < norm < math.inf:
            raise ValueError(f"{name}: expected a non-zero finite vector, got {a.tolist()}")
        return a / norm
    if not norm < math.inf:
        raise ValueError(f"{name}: expected finite values, got {a.tolist()}")
    return a


@dataclass(frozen=True, slots=True, eq=False)
class CellState:
    """The cell's state at one tick (immutable; the arrays are read-only).

    Attributes
    ----------
    t : float
        s since the last reset.
    q, dq, tau : array, shape (7,)
        Arm joint positions (rad), velocities (rad/s), motor torques (N m).
    tcp_pos : array, shape (3,)
        TCP position, metres, world frame.
    tcp_quat : array, shape (4,)
        TCP orientation [x, y, z, w], w >= 0.
    tcp_vel : array, shape (6,)
        TCP twist [v (m/s); w (rad/s)], world frame.
    wrench_world : array, shape (6,)
        External wrench on the tool [F (N); torque about the TCP (N m)], world axes,
        tool weight compensated.
    limits : LimitFlags
        Limits that shaped the command that led to this state, and torque saturation
        during the step.
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    tcp_pos: np.ndarray
    tcp_quat: np.ndarray
    tcp_vel: np.ndarray
    wrench_world: np.ndarray
    limits: LimitFlags

    @property
    def sequences(self) -> tuple:
        """``(q, dq, tau, tcp_pos, tcp_quat, tcp_vel, wrench_world)`` as lists of floats,
        for loggers that pack values (``struct`` packs floats faster than array items)."""
        return (
            self.q.tolist(), self.dq.tolist(), self.tau.tolist(), self.tcp_pos.tolist(),
            self.tcp_quat.tolist(), self.tcp_vel.tolist(), self.wrench_world.tolist(),
        )  # fmt: skip

    def normal_force(self, normal) -> float:
        """Contact force (N) along the unit outward normal (3,); positive when pressing."""
        fx, fy, fz = self.wrench_world[:3].tolist()
        nx, ny, nz = normal.tolist() if isinstance(normal, np.ndarray) else map(float, normal)
        return fx * nx + fy * ny + fz * nz


@dataclass(frozen=True, slots=True, eq=False)
class CommandResult:
    """What one ``command_*`` call sent and why (immutable; ``dq`` is read-only).

    Attributes
    ----------
    dq : array, shape (7,)
        Joint velocity command, rad/s (after limits).
    limits : LimitFlags
        Limits active on this command.
    pos_error : float
        m, |commanded - measured| TCP position (hybrid: tangent-plane part only).
    rot_error : float
        rad, orientation error angle.
    force : float
        N, measured (filtered) normal force (NaN in free space).
    onloaded : bool
        Hybrid: the measured normal force has reached half the set-point (the paper's
        force on-loading gate); False in free space.
    """

    dq: np.ndarray
    limits: LimitFlags
    pos_error: float
    rot_error: float
    force: float = math.nan
    onloaded: bool = False
