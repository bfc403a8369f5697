"""Inverse kinematics: the joint configuration that puts the TCP at a pose.

:func:`ik_solve` searches configurations on the arm's one kinematic chain, the
controller's (:func:`csa_cli.sim.kinematics.kinematics_into`, its TCP pose and Jacobian
in one call, and :func:`csa_cli.sim.kinematics.quat_from_rot`), without touching the
simulated robot; each iteration is a damped-least-squares step of the controller's own
:func:`csa_cli.sim.kernel.dls_into`, with a pull toward home and the joint limits kept.
"""

from __future__ import annotations

import math

import numpy as np

from csa_cli.core.constants import PANDA_Q_MAX, PANDA_Q_MIN
from csa_cli.sim import kernel as _kernel
from csa_cli.sim import panda as _panda
from csa_cli.sim.controller import ControllerConfig, UnreachableError, dls_velocity, rotvec_error
from csa_cli.sim.kinematics import kinematics_into, quat_from_rot
from csa_cli.sim.records import check_vector


def ik_iterate(
    chain,
    pos_cmd,
    quat_cmd,
    q0,
    cfg: ControllerConfig,
    tol_pos=1e-4,
    tol_rot=1e-3,
    max_iter=500,
):
    """Kinematic IK by damped least squares, joint limits respected; no dynamics.

    Parameters
    ----------
    chain : array, shape (9, 12)
        The arm's chain with its TCP (:func:`csa_cli.sim.kinematics.chain_table`).
    pos_cmd : array, shape (3,)
        TCP position, metres, world frame.
    quat_cmd : array, shape (4,)
        TCP orientation [x, y, z, w].
    q0 : array, shape (7,)
        Start configuration, rad.

    Returns
    -------
    q : array, shape (7,)
    converged : bool
    err : tuple (position error m, angle error rad)
    """
    lo = PANDA_Q_MIN + 2.0 * cfg.q_margin
    hi = PANDA_Q_MAX - 2.0 * cfg.q_margin
    q = np.clip(np.asarray(q0, dtype=float), lo, hi)
    jac, rot = np.empty((6, 7)), np.empty((3, 3))
    ep = er = np.inf
    for _ in range(max_iter):
        pos = np.array(kinematics_into(q, chain, jac, rot))
        e = np.concatenate((pos_cmd - pos, rotvec_error(quat_cmd, quat_from_rot(rot))))
        ep, er = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
        if ep < tol_pos and er < tol_rot:
            return q, True, (ep, er)
        # step-size limit keeps the linearisation valid far from the target
        e = np.array((*_kernel.clip3(*e[:3].tolist(), 0.05), *_kernel.clip3(*e[3:].tolist(), 0.2)))
        dq = dls_velocity(jac, e, 0.02, 0.05 * (cfg.q_home - q))
        q = np.clip(q + dq, lo, hi)
    return q, False, (ep, er)


def ik_solve(
    cell,
    pos,
    quat,
    q0=None,
    tol_pos: float = 1e-4,
    tol_rot: float = 1e-3,
    max_iter: int = 500,
) -> np.ndarray:
    """Joint configuration (7,) that puts a cell's TCP at a pose; the robot is not moved.

    Parameters
    ----------
    cell : csa_cli.sim.cell.Cell
    pos : array, shape (3,)
        TCP position, metres, world frame.
    quat : array, shape (4,)
        TCP orientation [x, y, z, w] (normalised here).
    q0 : array, shape (7,), optional
        Start of the iteration, rad.

    Damped-least-squares iteration on the controller's kinematics from ``q0`` (default home)
    with a pull toward home, so the answer is the solution near home; every joint stays
    ``2 q_margin`` inside its limits.

    Raises
    ------
    UnreachableError
        If the pose is out of reach or the iteration does not converge to the
        tolerances (m, rad).
    """
    pos = check_vector(pos, 3, "pos")
    quat = check_vector(quat, 4, "quat", "unit")
    dx, dy, dz = (pos - _panda.SHOULDER).tolist()
    if math.sqrt(dx * dx + dy * dy + dz * dz) > cell._reach:
        raise UnreachableError(pos, f"farther than {cell._reach:.3f} m from the shoulder")
    start = cell.config.q_home if q0 is None else check_vector(q0, 7, "q0")
    q, ok, (ep, er) = ik_iterate(cell._k_chain, pos, quat, start, cell.config, tol_pos, tol_rot,
                                 max_iter)  # fmt: skip
    if not ok:
        raise UnreachableError(
            pos, f"IK did not converge (residual {ep * 1e3:.2f} mm, {np.degrees(er):.2f} deg)"
        )
    return q
