"""Rotations and quaternions (scalar-last [x, y, z, w])."""

from __future__ import annotations

import numpy as np
from conftest import assert_allclose
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from csa_cli.core import frames as F

quats = st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 0.1)


@settings(max_examples=100, deadline=None)
@given(quats)
def test_matrix_quaternion_round_trip_matches_scipy(q):
    q = F.check_quaternion(q)
    m = F.matrix_from_quat(q)
    assert_allclose(m, Rotation.from_quat(q).as_matrix(), 1e-12)  # scipy is scalar-last too
    back = F.quat_from_matrix(m)
    assert back[3] >= 0
    assert_allclose(F.matrix_from_quat(back), m, 1e-12)


def test_rotvec_matches_scipy():
    for w in ([0.0, 0.0, 0.0], [0.3, -0.2, 0.1], [0.0, 3.0, 0.0], [1e-13, 0, 0]):
        assert_allclose(F.matrix_from_rotvec(w), Rotation.from_rotvec(w).as_matrix(), 1e-12)


def test_nlerp_is_unit_and_hits_the_ends():
    q0 = F.check_quaternion([0, 0, 0, 1])
    q1 = F.check_quaternion([0, 0, np.sin(0.5), np.cos(0.5)])
    q = F.quat_nlerp(q0, -q1, np.linspace(0, 1, 11))  # the far hemisphere is flipped
    assert_allclose(np.linalg.norm(q, axis=1), 1.0, 1e-15)
    assert_allclose(q[0], q0, 1e-15)
    assert_allclose(q[-1], q1, 1e-15)


def test_check_quaternion_rejects_zero():
    import pytest

    with pytest.raises(ValueError):
        F.check_quaternion([0, 0, 0, 0])


def test_tool_frame_points_into_the_surface_with_heading():
    n = np.array([0.0, 0.0, 1.0])
    r = F.frame_from_normal_heading(n, np.array([1.0, 1.0, 0.5]))
    assert_allclose(r[:, 2], -n, 1e-15)
    assert_allclose(r[:, 0], np.array([1, 1, 0]) / np.sqrt(2), 1e-15)
    assert np.linalg.det(r) > 0.999999
    # heading along the normal falls back to a defined frame
    r2 = F.frame_from_normal_heading(n, n)
    assert_allclose(r2.T @ r2, np.eye(3), 1e-12)


@settings(max_examples=100, deadline=None)
@given(quats)
def test_quat_from_axes_matches_quat_from_matrix(q):
    m = F.matrix_from_quat(F.check_quaternion(q))
    got = F.quat_tuple_from_axes(tuple(m[:, 0].tolist()), tuple(m[:, 2].tolist()))
    assert type(got) is tuple and all(type(c) is float for c in got)
    assert got[3] >= 0.0
    # the same rotation (at w = 0, q and -q both have w >= 0: compare rotations)
    assert_allclose(F.matrix_from_quat(np.array(got)), m, 1e-12)
    assert abs(abs(np.dot(got, F.quat_from_matrix(m))) - 1.0) < 1e-12
    assert np.array_equal(F.quat_from_axes(m[:, 0], m[:, 2]), np.array(got))
