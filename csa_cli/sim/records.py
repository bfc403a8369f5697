"""What the cell returns each tick (:class:`CellState`, :class:`CommandResult`), and the
one check of its vector inputs (:func:`check_vector`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from csa_cli.sim.controller import LimitFlags
from csa_cli.sim.readout import (
    DQ_AT,
    N_VALUES,
    POS_AT,
    Q_AT,
    QUAT_AT,
    STATE_FIELDS,
    TAU_AT,
    VEL_AT,
    WRENCH_AT,
)

_F64 = np.dtype(np.float64)
#: (start, length) of each field of a CellState's values
_SPANS = tuple((sum(n for _, n in STATE_FIELDS[:i]), n) for i, (_, n) in enumerate(STATE_FIELDS))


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
    """The cell's state at one tick (immutable; its arrays are read-only).

    Attributes
    ----------
    t : float
        s since the last reset.
    values : array, shape (readout.N_VALUES,)
        The read-out (:func:`csa_cli.sim.readout.state`): the fields below one after the
        other, in the order of :data:`csa_cli.sim.readout.STATE_FIELDS`.
    limits : LimitFlags
        Limits that shaped the command that led to this state, and torque saturation
        during the step.

    The fields, each a read-only view of ``values``:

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
    """

    t: float
    values: np.ndarray
    limits: LimitFlags

    @classmethod
    def from_fields(
        cls, t, q, dq, tau, tcp_pos, tcp_quat, tcp_vel, wrench_world, limits
    ) -> CellState:
        """A state from its fields (arrays or float sequences of the sizes above), e.g.
        for another robot backend or a test; the values are copied."""
        parts = (q, dq, tau, tcp_pos, tcp_quat, tcp_vel, wrench_world)
        values = np.empty(N_VALUES)
        for (name, n), (at, _), x in zip(STATE_FIELDS, _SPANS, parts, strict=True):
            values[at : at + n] = check_vector(x, n, name, None)
        values.setflags(write=False)
        return cls(float(t), values, limits)

    @property
    def q(self) -> np.ndarray:
        """Arm joint positions (7,), rad."""
        return self.values[Q_AT : Q_AT + 7]

    @property
    def dq(self) -> np.ndarray:
        """Arm joint velocities (7,), rad/s."""
        return self.values[DQ_AT : DQ_AT + 7]

    @property
    def tau(self) -> np.ndarray:
        """Arm motor torques (7,), N m."""
        return self.values[TAU_AT : TAU_AT + 7]

    @property
    def tcp_pos(self) -> np.ndarray:
        """TCP position (3,), metres, world frame."""
        return self.values[POS_AT : POS_AT + 3]

    @property
    def tcp_quat(self) -> np.ndarray:
        """TCP orientation (4,) [x, y, z, w], w >= 0."""
        return self.values[QUAT_AT : QUAT_AT + 4]

    @property
    def tcp_vel(self) -> np.ndarray:
        """TCP twist (6,) [v (m/s); w (rad/s)], world frame."""
        return self.values[VEL_AT : VEL_AT + 6]

    @property
    def wrench_world(self) -> np.ndarray:
        """External wrench on the tool (6,) [F (N); torque about the TCP (N m)], world axes."""
        return self.values[WRENCH_AT : WRENCH_AT + 6]

    @property
    def sequences(self) -> tuple:
        """``(q, dq, tau, tcp_pos, tcp_quat, tcp_vel, wrench_world)`` as lists of floats,
        for loggers that pack values (``struct`` packs floats faster than array items)."""
        v = self.values.tolist()
        return tuple(v[a : a + n] for a, n in _SPANS)

    def normal_force(self, normal) -> float:
        """Contact force (N) along the unit outward normal (3,); positive when pressing."""
        fx, fy, fz = self.values[WRENCH_AT : WRENCH_AT + 3].tolist()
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
