"""The Panda's kinematic chain as plain float code, compiled (numba): TCP pose, Jacobian,
link frames.

One source for the arm's forward kinematics in the per-tick path: the controller
(:func:`csa_cli.sim.kernel.command`) and the read-out (:func:`csa_cli.sim.readout.state`)
call :func:`kinematics_into` / :func:`jacobian_into`, the logs' 3-D views
:func:`link_poses`. The chain is a table (:func:`chain_table`) of the joint origins read
from the URDF (:func:`csa_cli.sim.panda._arm_chain`) and the TCP in the flange frame.

The functions are plain Python over floats and small float64 arrays. The helpers are
marked ``register_jitable`` (compiled where a compiled function calls them, plain
Python where the interpreted source does) and :func:`link_poses` is compiled by
``numba.njit`` over the same function object, so ``link_poses.py_func`` is its
interpreted run; tests compare the two bit for bit, and the results with pybullet's
``getLinkState`` and ``calculateJacobian`` to a tolerance.
"""

from __future__ import annotations

import math

import numpy as np

from csa_cli.accel import compiled, register_jitable


def chain_table(chain, tcp_rot, tcp_pos) -> np.ndarray:
    """The kinematic chain as one array.

    Parameters
    ----------
    chain : sequence of 8 (rotation (3, 3), position (3,)) pairs
        Joint origins of ``panda_joint1..8`` in their parent frames
        (:func:`csa_cli.sim.panda._arm_chain`), metres.
    tcp_rot, tcp_pos : array, shapes (3, 3) and (3,)
        The TCP in the flange frame (:func:`csa_cli.sim.panda.tcp_transform`), metres.

    Returns
    -------
    array, shape (9, 12)
        Rows 0-7 the joint origins, row 8 the TCP; each row the rotation (row-major),
        then the position.
    """
    rows = [np.r_[r.reshape(-1), p] for r, p in chain]
    rows.append(np.r_[np.asarray(tcp_rot, dtype=float).reshape(-1), tcp_pos])
    return np.ascontiguousarray(rows, dtype=np.float64)


@register_jitable
def _joint_origin(r, t, pos, c):
    """One step down the chain: ``pos += R jp`` and ``t = R jr`` for the frame ``R``
    (``r``, 3 x 3) reached so far and a row ``c`` of :func:`chain_table` (the joint's
    origin: rotation row-major, then position)."""
    for a in range(3):
        pos[a] = pos[a] + (r[a, 0] * c[9] + r[a, 1] * c[10] + r[a, 2] * c[11])
    for a in range(3):
        for b in range(3):
            t[a, b] = r[a, 0] * c[b] + r[a, 1] * c[3 + b] + r[a, 2] * c[6 + b]


@register_jitable
def _turn(r, t, qi):
    """``R = t Rz(qi)``: a revolute joint's rotation about its z axis."""
    cq = math.cos(qi)
    sq = math.sin(qi)
    for a in range(3):
        r[a, 0] = t[a, 0] * cq + t[a, 1] * sq
        r[a, 1] = t[a, 1] * cq - t[a, 0] * sq
        r[a, 2] = t[a, 2]


@register_jitable
def kinematics_into(q, chain, jac, rot):
    """Forward kinematics and Jacobian of the TCP.

    Parameters
    ----------
    q : array or tuple, shape (7,)
        Arm joint angles, rad.
    chain : array, shape (9, 12)
        See :func:`chain_table`.
    jac : array, shape (6, 7)
        Filled with the geometric Jacobian: rows [v (m/s); w (rad/s)] per rad/s, world
        frame; column i = [z_i x (p_tcp - o_i); z_i] for joint i's axis z_i and origin
        o_i.
    rot : array, shape (3, 3)
        Filled with the TCP orientation: columns the TCP axes, world frame.

    Returns
    -------
    tuple of 3 floats
        The TCP position, metres, world frame.
    """
    r = np.eye(3)
    t = np.empty((3, 3))
    pos = np.zeros(3)
    axes = np.empty((7, 3))
    origins = np.empty((7, 3))
    for i in range(7):
        _joint_origin(r, t, pos, chain[i])
        for a in range(3):
            axes[i, a] = t[a, 2]
            origins[i, a] = pos[a]
        _turn(r, t, q[i])
    _joint_origin(r, t, pos, chain[7])  # the fixed flange joint: no axis, no rotation
    r[:, :] = t
    _joint_origin(r, rot, pos, chain[8])  # the TCP: R_flange R_tcp, and its position
    for i in range(7):
        zx, zy, zz = axes[i, 0], axes[i, 1], axes[i, 2]
        dx, dy, dz = pos[0] - origins[i, 0], pos[1] - origins[i, 1], pos[2] - origins[i, 2]
        jac[0, i] = zy * dz - zz * dy
        jac[1, i] = zz * dx - zx * dz
        jac[2, i] = zx * dy - zy * dx
        jac[3, i] = zx
        jac[4, i] = zy
        jac[5, i] = zz
    return pos[0], pos[1], pos[2]


@register_jitable
def jacobian_into(q, chain, jac):
    """The TCP Jacobian (6, 7) at ``q`` into ``jac`` (see :func:`kinematics_into`)."""
    kinematics_into(q, chain, jac, np.empty((3, 3)))


@register_jitable
def quat_from_rot(r):
    """Unit quaternion of a rotation matrix.

    Parameters
    ----------
    r : array, shape (3, 3)

    Returns
    -------
    tuple of 4 floats
        [x, y, z, w], w >= 0, as :func:`csa_cli.core.frames.quat_from_matrix` computes
        it (Shepperd's method).
    """
    tr = r[0, 0] + r[1, 1] + r[2, 2]
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        x, y, z, w = (
            (r[2, 1] - r[1, 2]) / s,
            (r[0, 2] - r[2, 0]) / s,
            (r[1, 0] - r[0, 1]) / s,
            s / 4,
        )
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        x, y, z, w = (
            s / 4,
            (r[0, 1] + r[1, 0]) / s,
            (r[0, 2] + r[2, 0]) / s,
            (r[2, 1] - r[1, 2]) / s,
        )
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        x, y, z, w = (
            (r[0, 1] + r[1, 0]) / s,
            s / 4,
            (r[1, 2] + r[2, 1]) / s,
            (r[0, 2] - r[2, 0]) / s,
        )
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        x, y, z, w = (
            (r[0, 2] + r[2, 0]) / s,
            (r[1, 2] + r[2, 1]) / s,
            s / 4,
            (r[1, 0] - r[0, 1]) / s,
        )
    n = math.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    return x, y, z, w


def link_poses(q, chain):
    """World poses of ``panda_link1..8`` and the TCP.

    Parameters
    ----------
    q : array or tuple, shape (7,)
        Arm joint angles, rad.
    chain : array, shape (9, 12)
        See :func:`chain_table`.

    Returns
    -------
    array, shape (9, 7)
        [x y z qx qy qz qw] per frame (metres, w >= 0): the link frames of the URDF, by
        the chain of :func:`kinematics_into` (double precision, where pybullet's
        ``getLinkStates`` rounds to single).
    """
    out = np.empty((9, 7))
    r = np.eye(3)
    t = np.empty((3, 3))
    pos = np.zeros(3)
    for i in range(9):
        _joint_origin(r, t, pos, chain[i])
        if i < 7:  # a revolute joint
            _turn(r, t, q[i])
        else:  # the fixed flange joint, then the TCP in the flange frame
            r[:, :] = t
        x, y, z, w = quat_from_rot(r)
        out[i, 0], out[i, 1], out[i, 2] = pos[0], pos[1], pos[2]
        out[i, 3], out[i, 4], out[i, 5], out[i, 6] = x, y, z, w
    return out


link_poses = compiled(link_poses, error_model="numpy")


__all__ = ["chain_table", "jacobian_into", "kinematics_into", "link_poses", "quat_from_rot"]
