"""Rotations and quaternions.

Quaternion component order everywhere in csa (files, logs, code) is **scalar-last**
``[x, y, z, w]``: the order of pybullet, ROS, Foxglove and ``scipy.spatial.transform``.
So there is no conversion to make at the simulator boundary; this module is the one
place that defines the order.
"""

from __future__ import annotations

import math

import numpy as np

from .scalar import bisect_right


def check_quaternion(q) -> np.ndarray:
    """Return ``q`` as a unit float array, shape (..., 4), scalar-last.

    Raises ValueError on a zero-norm or non-finite quaternion.
    """
    q = np.asarray(q, dtype=float)
    if q.shape[-1] != 4:
        raise ValueError(f"expected quaternion(s) of shape (..., 4), got {q.shape}")
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(q)) or np.any(n < 1e-12):
        raise ValueError("quaternion of zero norm or non-finite")
    return q / n


def quat_canonical(q: np.ndarray) -> np.ndarray:
    """Flip quaternions so that w >= 0 (same rotation), shape (..., 4)."""
    q = np.asarray(q, dtype=float)
    sign = np.where(q[..., 3:4] < 0.0, -1.0, 1.0)
    return q * sign


def quat_continuous(qs: np.ndarray) -> np.ndarray:
    """Flip signs along a sequence so consecutive quaternions have positive dot product.

    Parameters
    ----------
    qs : array, shape (n, 4)
    """
    qs = np.array(qs, dtype=float)
    for i in range(1, len(qs)):
        if np.dot(qs[i - 1], qs[i]) < 0.0:
            qs[i] = -qs[i]
    return qs


def quat_nlerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Normalised linear interpolation (the paper's orientation scheme).

    Parameters
    ----------
    q0, q1 : array, shape (4,)
        End quaternions, scalar-last; q1 is flipped to the hemisphere of q0.
    t : array, shape (n,)
        Interpolation fractions in [0, 1].

    Returns
    -------
    array, shape (n, 4)
        Unit quaternions.
    """
    q0 = np.asarray(q0, dtype=float)
    q1 = np.asarray(q1, dtype=float)
    if np.dot(q0, q1) < 0.0:
        q1 = -q1
    t = np.asarray(t, dtype=float)[..., None]
    q = (1.0 - t) * q0 + t * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def matrix_from_quat(q: np.ndarray) -> np.ndarray:
    """Rotation matrix from a unit quaternion [x, y, z, w]; shape (..., 3, 3)."""
    q = np.asarray(q, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    m = np.empty(q.shape[:-1] + (3, 3))
    m[..., 0, 0] = 1 - 2 * (yy + zz)
    m[..., 0, 1] = 2 * (xy - wz)
    m[..., 0, 2] = 2 * (xz + wy)
    m[..., 1, 0] = 2 * (xy + wz)
    m[..., 1, 1] = 1 - 2 * (xx + zz)
    m[..., 1, 2] = 2 * (yz - wx)
    m[..., 2, 0] = 2 * (xz - wy)
    m[..., 2, 1] = 2 * (yz + wx)
    m[..., 2, 2] = 1 - 2 * (xx + yy)
    return m


def quat_from_matrix(m: np.ndarray) -> np.ndarray:
    """Unit quaternion [x, y, z, w] with w >= 0 from rotation matrices, shape (..., 3, 3)."""
    m = np.asarray(m, dtype=float)
    flat = m.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    for k, r in enumerate(flat):
        tr = r[0, 0] + r[1, 1] + r[2, 2]
        if tr > 0.0:
            s = 2.0 * np.sqrt(tr + 1.0)
            q = [(r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s, s / 4]
        elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
            s = 2.0 * np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
            q = [s / 4, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s, (r[2, 1] - r[1, 2]) / s]
        elif r[1, 1] > r[2, 2]:
            s = 2.0 * np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
            q = [(r[0, 1] + r[1, 0]) / s, s / 4, (r[1, 2] + r[2, 1]) / s, (r[0, 2] - r[2, 0]) / s]
        else:
            s = 2.0 * np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
            q = [(r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, s / 4, (r[1, 0] - r[0, 1]) / s]
        out[k] = q
    out /= np.linalg.norm(out, axis=-1, keepdims=True)
    return quat_canonical(out).reshape(m.shape[:-2] + (4,))


def matrix_from_rotvec(w: np.ndarray) -> np.ndarray:
    """Rodrigues: rotation matrix e^{[w]x} from exponential coordinates, shape (3,)."""
    w = np.asarray(w, dtype=float)
    theta = float(np.linalg.norm(w))
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-12:
        return np.eye(3) + k
    k /= theta
    return np.eye(3) + np.sin(theta) * k + (1.0 - np.cos(theta)) * (k @ k)


def frame_from_normal_heading(normal: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Tool rotation whose z axis points *into* the surface (along -normal).

    The x axis is ``heading`` projected into the tangent plane; where the heading is
    (nearly) parallel to the normal, a fallback axis is used so the result is defined.

    Parameters
    ----------
    normal : array, shape (..., 3)
        Unit outward surface normals.
    heading : array, shape (..., 3)
        Desired tool x direction (need not be tangent or unit).

    Returns
    -------
    array, shape (..., 3, 3)
        Columns are the tool x, y, z axes in the world frame.
    """
    n = np.asarray(normal, dtype=float)
    h = np.broadcast_to(np.asarray(heading, dtype=float), n.shape)
    z = -n
    x = h - np.sum(h * n, axis=-1, keepdims=True) * n
    xn = np.linalg.norm(x, axis=-1, keepdims=True)
    fallback = np.where(np.abs(n[..., :1]) < 0.9, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    fb = fallback - np.sum(fallback * n, axis=-1, keepdims=True) * n
    x = np.where(xn > 1e-9, x, fb)
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=-1)


def quat_from_axes(x, z) -> np.ndarray:
    """Unit quaternion [x, y, z, w] (w >= 0) of the frame with unit x and z axes.

    ``x`` and ``z`` are orthonormal sequences of 3 floats; y = z cross x. Same result
    as ``quat_from_matrix`` on the column stack. Returns an array, shape (4,); see
    :func:`quat_tuple_from_axes` for the plain-float version.
    """
    x0, x1, x2 = float(x[0]), float(x[1]), float(x[2])
    z0, z1, z2 = float(z[0]), float(z[1]), float(z[2])
    return np.array(quat_tuple_from_axes((x0, x1, x2), (z0, z1, z2)))


def quat_tuple_from_axes(x, z) -> tuple[float, float, float, float]:
    """:func:`quat_from_axes` on Python floats: ``x``, ``z`` are tuples of 3 floats (not
    checked; the executor's scalar path), and so is the result, [x, y, z, w]."""
    x0, x1, x2 = x
    z0, z1, z2 = z
    y0, y1, y2 = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0
    # rotation matrix r[i][j]: columns x, y, z
    tr = x0 + y1 + z2
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q0, q1, q2, q3 = (y2 - z1) / s, (z0 - x2) / s, (x1 - y0) / s, 0.25 * s
    elif x0 > y1 and x0 > z2:
        s = 2.0 * math.sqrt(1.0 + x0 - y1 - z2)
        q0, q1, q2, q3 = 0.25 * s, (y0 + x1) / s, (z0 + x2) / s, (y2 - z1) / s
    elif y1 > z2:
        s = 2.0 * math.sqrt(1.0 + y1 - x0 - z2)
        q0, q1, q2, q3 = (y0 + x1) / s, 0.25 * s, (z1 + y2) / s, (z0 - x2) / s
    else:
        s = 2.0 * math.sqrt(1.0 + z2 - x0 - y1)
        q0, q1, q2, q3 = (z0 + x2) / s, (z1 + y2) / s, 0.25 * s, (x1 - y0) / s
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    if q3 < 0.0:
        n = -n
    return q0 / n, q1 / n, q2 / n, q3 / n


# -- the tool's pose along a task, one tick at a time (plain floats; compiled by accel) --


def quat_blend(times, pairs, t: float):
    """Tool orientation at time ``t`` between orientation waypoints: each pair blended
    by a minimum-jerk (quintic) progress, normalised linear interpolation.

    Parameters
    ----------
    times : sequence or array, shape (n,)
        Waypoint times, s, increasing (n >= 2).
    pairs : array, shape (n - 1, 2, 4)
        Per stretch, the start and end quaternions [x, y, z, w] (the end's sign chosen
        for the shorter way round).
    t : float
        s; before the first or after the last waypoint the orientation is held.

    Returns
    -------
    tuple of 4 floats
        Unit quaternion [x, y, z, w].
    """
    j = bisect_right(times, t) - 1
    last = len(times) - 2
    j = 0 if j < 0 else (last if j > last else j)
    s = (t - times[j]) / (times[j + 1] - times[j])
    s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
    p = s * s * s * (10.0 + s * (-15.0 + 6.0 * s))
    a = pairs[j][0]
    b = pairs[j][1]
    r = 1.0 - p
    q0 = r * a[0] + p * b[0]
    q1 = r * a[1] + p * b[1]
    q2 = r * a[2] + p * b[2]
    q3 = r * a[3] + p * b[3]
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    return q0 / n, q1 / n, q2 / n, q3 / n


def quat_tool_on_surface(h0: float, h1: float, h2: float, n0: float, n1: float, n2: float):
    """Tool orientation on a surface: z into the surface (-n), x along the heading
    (h0, h1, h2) projected into the tangent plane (any tangent when the heading is
    along the unit normal (n0, n1, n2)). Returns [x, y, z, w] (tuple of 4 floats)."""
    hn = h0 * n0 + h1 * n1 + h2 * n2
    x0, x1, x2 = h0 - hn * n0, h1 - hn * n1, h2 - hn * n2
    norm = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if norm < 1e-9:  # heading along the normal: any tangent will do
        a0, a1, a2 = (0.0, 1.0, 0.0) if abs(n1) < 0.9 else (1.0, 0.0, 0.0)
        an = a0 * n0 + a1 * n1 + a2 * n2
        x0, x1, x2 = a0 - an * n0, a1 - an * n1, a2 - an * n2
        norm = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    return quat_tuple_from_axes((x0 / norm, x1 / norm, x2 / norm), (-n0, -n1, -n2))


def pose_rate(p0, q0, p1, q1, dt: float):
    """Twist taking pose (p0, q0) to (p1, q1) over ``dt``: [v (m/s); w (rad/s)], world
    frame, the angular part to first order (small angle: q1 conj(q0), the shorter way).

    Parameters
    ----------
    p0, p1 : sequences of 3 floats, metres
    q0, q1 : sequences of 4 floats, [x, y, z, w]
    dt : float, s

    Returns
    -------
    tuple of 6 floats
    """
    x0, y0, z0, w0 = q0[0], q0[1], q0[2], q0[3]
    x1, y1, z1, w1 = q1[0], q1[1], q1[2], q1[3]
    if x0 * x1 + y0 * y1 + z0 * z1 + w0 * w1 < 0.0:
        x1, y1, z1, w1 = -x1, -y1, -z1, -w1
    return (
        (p1[0] - p0[0]) / dt,
        (p1[1] - p0[1]) / dt,
        (p1[2] - p0[2]) / dt,
        2.0 * (w0 * x1 - x0 * w1 - (y1 * z0 - z1 * y0)) / dt,
        2.0 * (w0 * y1 - y0 * w1 - (z1 * x0 - x1 * z0)) / dt,
        2.0 * (w0 * z1 - z0 * w1 - (x1 * y0 - y1 * x0)) / dt,
    )
