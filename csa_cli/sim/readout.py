"""The cell's read-out of one tick, compiled (numba): joints, TCP pose and twist, F/T wrench.

The force-torque sensor sits at the flange joint (``panda_joint8``), as the paper's ATI
Axia80 does: pybullet reports the flange joint's reaction in the flange link's
centre-of-mass frame, about that centre (the tool's fixed parts are merged into the
link, :func:`csa_cli.sim.panda.merge_fixed_links`). :func:`state` turns it into the
*external* wrench the environment exerts on the tool (force, N, and torque about the
TCP, N m, world axes), the static weight of everything beyond the sensor removed, and
low-passes its force for the admittance law; the TCP pose and twist are the forward
kinematics of the measured joints (:mod:`csa_cli.sim.kinematics`).

One source: :func:`state` is plain Python, compiled by ``numba.njit`` over the same
function object (``state.py_func`` is the interpreted run; tests compare the two bit
for bit). :class:`csa_cli.sim.cell.Cell` builds ``consts`` (:data:`SENSOR_CONSTS`) and
the chain once.
"""

from __future__ import annotations

import numpy as np

from csa_cli.accel import compiled
from csa_cli.sim.kinematics import kinematics_into, quat_from_rot

#: The fields of :func:`state`'s ``values`` (name, size), in order.
STATE_FIELDS = (
    ("q", 7), ("dq", 7), ("tau", 7), ("tcp_pos", 3), ("tcp_quat", 4), ("tcp_vel", 6),
    ("wrench_world", 6),
)  # fmt: skip
#: Where each field of :data:`STATE_FIELDS` starts in ``out``.
Q_AT, DQ_AT, TAU_AT, POS_AT, QUAT_AT, VEL_AT, WRENCH_AT = (
    sum(n for _, n in STATE_FIELDS[:i]) for i in range(len(STATE_FIELDS))
)
#: The length of :func:`state`'s ``out``.
N_VALUES = sum(n for _, n in STATE_FIELDS)


#: Names of ``consts`` entries of :func:`state`, in order: the rotation from the
#: sensor's frame to the TCP frame (row-major); the tool's centre of mass and the TCP in
#: the TCP frame, from the flange origin; the tool's weight along z (N); the force
#: filter's alpha; the torque-saturation levels (N m); the point the sensor's torque is
#: about, in the TCP frame from the flange origin.
SENSOR_CONSTS = (
    *(f"sensor_to_tcp{i}" for i in range(9)), "com_x", "com_y", "com_z", "ofs_x", "ofs_y",
    "ofs_z", "weight_z", "alpha", *(f"tau_sat{i}" for i in range(7)), "react_x",
    "react_y", "react_z",
)  # fmt: skip
_ALPHA = 16
_TAU_SAT = 17
_REACT = 24


def state(q, dq, react, taus, f_filt, first, consts, chain, out):
    """The measured state of one tick from pybullet's joint states.

    The TCP pose and twist (forward kinematics of the measured joints, as the Panda's
    own ``O_T_EE``), the F/T read-out (external wrench on the tool, filtered force) and
    the torque check.

    Parameters
    ----------
    q, dq, taus : tuple of 7 floats
        Arm joint angles (rad), velocities (rad/s), motor torques (N m), as pybullet's
        ``getJointStates`` gives them.
    react : tuple of 6 floats
        Reaction wrench of link 7 on the flange subtree (pybullet's joint sensor of the
        flange joint) in the flange link's centre-of-mass frame, about its centre of
        mass (``react_*``; pybullet's frame of a link).
    f_filt : tuple of 3 floats
        N, the force filter's previous output.
    first : bool
        No step since the reset: the reaction pybullet holds is the old run's (the
        wrench reads zero, the filter restarts).
    consts : array
        See :data:`SENSOR_CONSTS`.
    chain : array
        See :func:`csa_cli.sim.kinematics.chain_table`.
    out : array, shape (40,)
        Filled with the fields of :data:`STATE_FIELDS` one after the other: q (rad), dq
        (rad/s), tau (N m), TCP position (m), orientation [x, y, z, w] (w >= 0), twist
        [v; w] (J dq), and the external wrench on the tool [F (N); torque about the TCP
        (N m)], world axes, weight compensated (statics: reaction + weight + external =
        0).

    Returns
    -------
    f_filt : tuple of 3 floats
        The low-passed force (the wrench's force when ``alpha`` is 1 or on ``first``).
    saturated : bool
        A motor torque reached its saturation level.
    """
    for i in range(7):
        out[Q_AT + i], out[DQ_AT + i], out[TAU_AT + i] = q[i], dq[i], taus[i]
    jac = np.empty((6, 7))
    m3 = np.empty((3, 3))
    out[POS_AT], out[POS_AT + 1], out[POS_AT + 2] = kinematics_into(q, chain, jac, m3)
    x, y, z, w = quat_from_rot(m3)
    out[QUAT_AT], out[QUAT_AT + 1], out[QUAT_AT + 2], out[QUAT_AT + 3] = x, y, z, w
    for i in range(6):
        s = jac[i, 0] * dq[0]
        for k in range(1, 7):
            s = s + jac[i, k] * dq[k]
        out[VEL_AT + i] = s
    saturated = False
    for i in range(7):
        if abs(taus[i]) >= consts[_TAU_SAT + i]:
            saturated = True
    if first:
        for i in range(6):
            out[WRENCH_AT + i] = 0.0
        return (0.0, 0.0, 0.0), saturated
    m = m3.ravel()
    t = consts
    fx, fy, fz, mx, my, mz = react
    # the reaction's frame (the flange link's centre-of-mass frame, where pybullet
    # reports it) -> TCP frame: sensor_to_tcp = R_tcp^T R_com
    ax = t[0] * fx + t[1] * fy + t[2] * fz
    ay = t[3] * fx + t[4] * fy + t[5] * fz
    az = t[6] * fx + t[7] * fy + t[8] * fz
    rx, ry, rz = t[_REACT], t[_REACT + 1], t[_REACT + 2]
    # the torque about the flange origin: about the sensor's point, plus r x F
    bx = t[0] * mx + t[1] * my + t[2] * mz + (ry * az - rz * ay)
    by = t[3] * mx + t[4] * my + t[5] * mz + (rz * ax - rx * az)
    bz = t[6] * mx + t[7] * my + t[8] * mz + (rx * ay - ry * ax)
    wz = t[15]  # weight = (0, 0, wz)
    f0 = -(m[0] * ax + m[1] * ay + m[2] * az)
    f1 = -(m[3] * ax + m[4] * ay + m[5] * az)
    f2 = -(m[6] * ax + m[7] * ay + m[8] * az) - wz
    cx, cy, cz = t[9], t[10], t[11]  # flange->COM, TCP frame
    ox, oy, oz = t[12], t[13], t[14]  # flange->TCP, TCP frame
    c0 = m[0] * cx + m[1] * cy + m[2] * cz
    c1 = m[3] * cx + m[4] * cy + m[5] * cz
    o0 = m[0] * ox + m[1] * oy + m[2] * oz
    o1 = m[3] * ox + m[4] * oy + m[5] * oz
    o2 = m[6] * ox + m[7] * oy + m[8] * oz
    # torque about the flange origin minus COM x weight, then moved to the TCP
    k = WRENCH_AT
    out[k], out[k + 1], out[k + 2] = f0, f1, f2
    out[k + 3] = -(m[0] * bx + m[1] * by + m[2] * bz) - c1 * wz - (o1 * f2 - o2 * f1)
    out[k + 4] = -(m[3] * bx + m[4] * by + m[5] * bz) + c0 * wz - (o2 * f0 - o0 * f2)
    out[k + 5] = -(m[6] * bx + m[7] * by + m[8] * bz) - (o0 * f1 - o1 * f0)
    a = consts[_ALPHA]
    if a < 1.0:
        gx, gy, gz = f_filt[0], f_filt[1], f_filt[2]
        return (gx + a * (f0 - gx), gy + a * (f1 - gy), gz + a * (f2 - gz)), saturated
    return (f0, f1, f2), saturated


state = compiled(state, error_model="numpy")


__all__ = [
    "DQ_AT", "N_VALUES", "POS_AT", "QUAT_AT", "Q_AT", "SENSOR_CONSTS", "STATE_FIELDS",
    "TAU_AT", "VEL_AT", "WRENCH_AT", "state",
]  # fmt: skip
