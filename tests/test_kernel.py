"""The compiled controller, kinematics and read-out (csa_cli/sim/kernel.py, kinematics.py,
readout.py) against the interpreted run of the same source (``fn.py_func``), bit for bit,
and against pybullet's own kinematics to a tolerance."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from csa_cli.core.constants import PANDA_Q_MAX, PANDA_Q_MIN
from csa_cli.sim import Cell, UnreachableError, ik_solve
from csa_cli.sim import kernel as K
from csa_cli.sim import kinematics as KIN
from csa_cli.sim import panda as sim_panda
from csa_cli.sim import readout as R

compiled = pytest.mark.skipif(
    not hasattr(K.command, "py_func"), reason="numba JIT disabled: nothing compiled to compare"
)


def _random_args(rng, params, limits, chain):
    """Random states; a third of them close to their command (small, unlimited dq)."""
    q = rng.uniform(PANDA_Q_MIN, PANDA_Q_MAX)
    cp = rng.uniform(-0.4, 0.4, 3) + [0.4, 0.0, 0.4]
    cq = rng.normal(size=4)
    cq /= np.linalg.norm(cq)
    near = rng.random() < 0.33
    mp = cp + rng.normal(size=3) * (1e-5 if near else 0.3)
    mq = cq + rng.normal(size=4) * (1e-5 if near else 1.0)
    meas = np.full(R.N_VALUES, np.nan)  # (what the controller must not read stays NaN)
    meas[R.Q_AT : R.Q_AT + 7] = q
    meas[R.POS_AT : R.POS_AT + 3] = mp
    meas[R.QUAT_AT : R.QUAT_AT + 4] = mq / np.linalg.norm(mq)
    meas.flags.writeable = False
    return (
        bool(rng.integers(2)),
        cp,
        cq,
        rng.normal(size=3),
        float(rng.uniform(0, 0.01 if near else 30)),
        rng.normal(size=6) * (1e-5 if near else 0.1),
        int(rng.choice([0, 3, 6])),
        meas,
        tuple((rng.normal(size=3) * (1e-3 if near else 1.0)).tolist()),
        _state(rng, 0.0 if near else rng.choice([0.01, 1.0, 3.0])),
        params,
        limits,
        chain,
    )


def _state(rng, scale):
    """A random command state (kernel.limit_into): previous command and its change."""
    return np.stack([rng.normal(size=7) * scale, rng.normal(size=7) * scale * 1e-3])


@compiled
def test_compiled_kernel_is_bit_identical_to_its_source():
    rng = np.random.default_rng(7)
    with Cell.create("pad") as cell:
        tables = (cell._k_params, cell._k_limits, cell._k_chain)
    bits_seen = set()
    n_ok = 0
    for _ in range(2000):
        args = _random_args(rng, *tables)
        dq, dq_ref = np.empty(7), np.empty(7)
        args_ref = (*args[:9], args[9].copy(), *args[10:])
        out = K.command(*args, dq)
        ref = K.command.py_func(*args_ref, dq_ref)
        assert args[9].tobytes() == args_ref[9].tobytes()  # the state moved on alike
        assert out[:4] == ref[:4] and (
            out[4] == ref[4] or math.isnan(out[4]) and math.isnan(ref[4])
        )
        if out[0] == K.OK:
            assert dq.tobytes() == dq_ref.tobytes()
            n_ok += 1
            bits_seen.add(out[1])
        else:  # some random targets lie beyond the reach sphere
            assert out[0] == K.UNREACHABLE
    assert n_ok > 1500
    # every limit was exercised, and the untouched case
    assert 0 in bits_seen
    for bit in (K.VELOCITY_BIT, K.ACCELERATION_BIT, K.POSITION_BIT, K.JERK_BIT):
        assert any(b & bit for b in bits_seen), bit


def test_ik_solves_on_the_controllers_chain():
    """The IK iterates on the controller's own kinematics (no second copy of the chain):
    the pose it returns is the pose the cell's read-out measures there, to the IK's
    tolerance, and the chain it uses is the cell's table."""
    from csa_cli.sim import ik as IK

    with Cell.create("pad") as cell:
        target, down = np.array([0.5, 0.1, 0.3]), np.array([1.0, 0.0, 0.0, 0.0])
        seen = []
        real = IK.kinematics_into

        def spy(q, chain, jac, rot):
            seen.append(chain)
            return real(q, chain, jac, rot)

        IK.kinematics_into = spy
        try:
            q = ik_solve(cell, target, down)
        finally:
            IK.kinematics_into = real
        assert seen and all(c is cell._k_chain for c in seen)
        s = cell.reset(q)
        assert np.linalg.norm(s.tcp_pos - target) < 1e-4
        assert abs(float(s.tcp_quat @ down)) > math.cos(0.5e-3)
    assert not hasattr(sim_panda, "fk") and not hasattr(sim_panda, "jacobian")


@pytest.mark.parametrize("hybrid", [False, True])
def test_kernel_command_is_its_equations_on_pybullets_jacobian(hybrid):
    """Along a real contact trajectory: the tick's command is the kernel's twist, the
    damped least squares on pybullet's own Jacobian (calculateJacobian at the TCP) and
    the limits, to rounding (the Jacobian's sums are ordered differently)."""
    from test_sim import pybullet_jacobian

    rng = np.random.default_rng(5)
    with Cell.create("pad", (np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0.0]]),
                             np.array([[0, 1, 2], [0, 2, 3]]))) as cell:  # fmt: skip
        down = np.array([1.0, 0.0, 0.0, 0.0])
        start = np.array([0.45, 0.0, 0.003])
        cell.reset(ik_solve(cell, start, down))
        n = np.array([0.0, 0.0, 1.0])
        params, lim = cell._k_params, cell._k_limits
        worst = 0.0
        for k in range(600):
            target = start + [0.05 * math.sin(k * 1e-2), 0.02 * k * 1e-3, 0.0]
            ff = rng.normal(size=6) * 0.01
            s, prev, f_filt = cell.measure(), cell._k_prev.copy(), cell._f_filt
            force = float(np.dot(f_filt, n)) if hybrid else math.nan
            if hybrid:
                res = cell.command_hybrid(target, down, n, 10.0, ff)
            else:
                target = target + [0, 0, 0.05]
                res = cell.command_pose(target, down, ff[:3])
                lim = cell._k_limits_free  # (its jerk steps from the inertia: this tick's)
            twist = np.empty(6)
            K.twist_into(twist, hybrid, target, down, n, force, 10.0, ff, 6 if hybrid else 3,
                         s.tcp_pos, s.tcp_quat, params)  # fmt: skip
            z = lim[K.NULL_HOME] - params[K.K_NULL] * s.q
            dq = np.empty(7)
            jac = pybullet_jacobian(cell, s.q)
            assert K.dls_into(jac, twist, params[K.LAM2], z, params[K.MU2], True, dq)
            bits = K.limit_into(dq, s.q, prev, lim, cell.dt)
            worst = max(worst, float(np.abs(res.dq - dq).max()))
            assert res.limits == cell_flags(bits)
            if hybrid:
                assert res.force == pytest.approx(force, rel=1e-12, abs=1e-12)
                assert res.onloaded == (force >= 5.0)
            cell.step()
        assert worst < 1e-12


def cell_flags(bits: int):
    from csa_cli.sim.controller import LIMIT_FLAGS

    return LIMIT_FLAGS[bits]


def test_bad_targets_are_refused_with_the_field_named():
    with Cell.create("pad") as cell:
        s = cell.measure()
        pos, quat = s.tcp_pos, s.tcp_quat
        n = np.array([0.0, 0.0, 1.0])
        with pytest.raises(ValueError, match="pos: expected finite"):
            cell.command_pose([np.nan, 0.0, 0.5], quat)
        with pytest.raises(ValueError, match="quat: expected a non-zero finite"):
            cell.command_pose(pos, [0.0, 0.0, 0.0, 0.0])
        with pytest.raises(ValueError, match="normal: expected a non-zero finite"):
            cell.command_hybrid(pos, quat, [0.0, 0.0, 0.0], 5.0)
        with pytest.raises(ValueError, match=r"pos: expected shape \(3,\)"):
            cell.command_pose([0.1, 0.2], quat)
        with pytest.raises(ValueError, match=r"vel_ff: expected shape \(3,\) or \(6,\)"):
            cell.command_pose(pos, quat, [0.1, 0.2])
        with pytest.raises(ValueError, match="force_set"):
            cell.command_hybrid(pos, quat, n, -1.0)
        with pytest.raises(UnreachableError, match="farther than"):
            cell.command_pose([3.0, 0.0, 0.5], quat)
        # nothing was sent: the previous command is still the reset's zero
        assert cell._dq_cmd.tolist() == [0.0] * 7
        # a target given as a list, a tuple or a strided view works as an array does
        a = cell.command_pose(pos.tolist(), tuple(quat.tolist())).dq
        cell.reset(s.q)
        b = cell.command_pose(np.repeat(pos, 2)[::2], quat).dq
        np.testing.assert_array_equal(a, b)


def _joint_states(rng, q) -> tuple:
    """Random read-out inputs as the cell passes them: q, dq, reaction, torques (tuples)."""
    return (
        tuple(q.tolist()),
        tuple(rng.normal(size=7).tolist()),
        tuple((rng.normal(size=6) * 20).tolist()),
        tuple((rng.normal(size=7) * 40).tolist()),
    )


@compiled
def test_compiled_state_is_bit_identical_to_its_source():
    rng = np.random.default_rng(8)
    with Cell.create("roller") as cell:
        consts, chain = cell._k_sensor, cell._k_chain
    saturated = 0
    for k in range(1000):
        q, dq, react, taus = _joint_states(rng, rng.uniform(PANDA_Q_MIN, PANDA_Q_MAX))
        first = k % 50 == 0
        args = (q, dq, react, taus, tuple(rng.normal(size=3).tolist()), first, consts, chain)
        values, ref = np.full(R.N_VALUES, np.nan), np.full(R.N_VALUES, np.nan)
        filt, sat = R.state(*args, values)
        assert (filt, sat) == R.state.py_func(*args, ref)
        assert values.tobytes() == ref.tobytes()
        saturated += sat
        assert values[:21].tolist() == [*q, *dq, *taus]
        if first:
            assert values[34:].tolist() == [0.0] * 6 and filt == (0.0,) * 3
    assert 0 < saturated < 1000  # both branches of the torque check were taken


@compiled
def test_compiled_link_poses_are_bit_identical_to_their_source():
    """kinematics.link_poses shares the chain step with the TCP kinematics; compiled and
    interpreted agree bit for bit, and its last row is the read-out's TCP pose."""
    rng = np.random.default_rng(9)
    with Cell.create("roller") as cell:
        consts, chain = cell._k_sensor, cell._k_chain
    for _ in range(200):
        q = rng.uniform(PANDA_Q_MIN, PANDA_Q_MAX)
        poses = KIN.link_poses(q, chain)
        np.testing.assert_array_equal(poses, KIN.link_poses.py_func(q, chain))
        values = np.empty(R.N_VALUES)
        R.state(*_joint_states(rng, q), (0.0,) * 3, True, consts, chain, values)
        assert poses[-1].tolist() == values[21:28].tolist()


def test_quaternion_of_a_rotation_is_the_core_ones():
    from csa_cli.core.frames import matrix_from_quat, quat_from_matrix

    rng = np.random.default_rng(9)
    for _ in range(500):
        quat = rng.normal(size=4)
        quat[rng.integers(4)] *= rng.choice([1.0, 1e-6])  # near each branch's edge too
        r = matrix_from_quat(quat / np.linalg.norm(quat))
        np.testing.assert_allclose(KIN.quat_from_rot(r), quat_from_matrix(r), rtol=0, atol=1e-15)


@pytest.mark.parametrize("tool", ["gripper", "pad", "roller"])
def test_measured_tcp_pose_and_twist_are_pybullets(tool):
    """The state's TCP pose and twist (kinematics of the measured joints) are what
    pybullet's getLinkState says of the simulated flange link carried to the TCP (the
    tool's fixed links are merged into the flange: it is the tool's rigid body), moving
    and in contact."""
    import pybullet as p

    rng = np.random.default_rng(11)
    with Cell.create(tool) as cell:
        s = cell.measure()
        for k in range(400):
            target = s.tcp_pos + 0.05 * np.array([math.sin(k / 60), math.cos(k / 80) - 1, 0.0])
            cell.command_pose(target, s.tcp_quat, rng.normal(size=3) * 0.01)
            state = cell.step()
            if k % 20:
                continue
            ls = p.getLinkState(cell.robot.body, cell.robot.flange_joint, computeLinkVelocity=1,
                                computeForwardKinematics=1, physicsClientId=cell._c)  # fmt: skip
            # the TCP frame on the flange link's frame (ls[4], ls[5]); the link's velocity
            # is its centre of mass's (ls[0]), carried to the TCP point by the rigid body
            tcp_quat = p.getQuaternionFromEuler(cell.tool.tcp_rpy.tolist())
            pos, quat = p.multiplyTransforms(ls[4], ls[5], cell._tcp_pos.tolist(), tcp_quat)
            np.testing.assert_allclose(state.tcp_pos, pos, atol=1e-7)
            assert abs(float(state.tcp_quat @ np.asarray(quat))) == pytest.approx(1.0, abs=1e-7)
            assert state.tcp_quat[3] >= 0.0
            w = np.asarray(ls[7])
            v = np.asarray(ls[6]) + np.cross(w, np.asarray(pos) - np.asarray(ls[0]))
            np.testing.assert_allclose(state.tcp_vel, np.r_[v, w], atol=1e-6)


def test_free_tool_at_rest_reads_no_wrench():
    """The sensor's weight compensation: a tool held still in free space reads ~0."""
    for tool in ("pad", "roller", "gripper"):
        with Cell.create(tool) as cell:
            s = cell.measure()
            for _ in range(300):
                cell.command_pose(s.tcp_pos, s.tcp_quat)
                state = cell.step()
            np.testing.assert_allclose(state.wrench_world[:3], 0.0, atol=0.05)
            np.testing.assert_allclose(cell._f_filt, state.wrench_world[:3], atol=0.05)


@compiled
def test_compiled_limiter_is_bit_identical_to_its_source():
    """kernel.limit (limit_into compiled) and limit_into interpreted give the same command,
    state and flags bit for bit over every branch: velocity, position, acceleration, jerk."""
    from csa_cli.sim.controller import ControllerConfig, torque_rate_rows_into

    with Cell.create("pad") as cell:
        plain = cell._k_limits.copy()
        inertia = sim_panda.inertia_matrix(cell._c, cell.robot, cell.measure().q)
    rated = plain.copy()  # (and the torque-rate scaling of step 3d, with the arm's inertia)
    torque_rate_rows_into(rated, ControllerConfig(), 1e-3, inertia)
    rng = np.random.default_rng(12)
    seen = set()
    for k in range(3000):
        table = rated if k % 2 else plain
        edge = rng.random() < 0.5  # near a position limit
        q = rng.uniform(PANDA_Q_MIN, PANDA_Q_MAX)
        if edge:
            side = rng.integers(2, size=7).astype(bool)
            q = np.where(side, PANDA_Q_MAX, PANDA_Q_MIN) + rng.uniform(-0.05, 0.05, 7)
        dq = rng.normal(size=7) * rng.choice([0.001, 0.5, 3.0])
        prev = np.stack([dq + rng.normal(size=7) * rng.choice([0.0, 1e-5, 1e-3, 0.1]),
                         rng.normal(size=7) * rng.choice([0.0, 1e-5, 1e-3])])  # fmt: skip
        want, got, state = dq.copy(), dq.copy(), prev.copy()
        bits = K.limit(got, q, state, table, 1e-3)
        assert bits == K.limit.py_func(want, q, prev, table, 1e-3)
        assert got.tobytes() == want.tobytes() and state.tobytes() == prev.tobytes()
        seen.add(bits)
    # none, and each limit (the others with it)
    assert 0 in seen
    for bit in (K.VELOCITY_BIT, K.ACCELERATION_BIT, K.POSITION_BIT, K.JERK_BIT):
        assert any(b & bit for b in seen), bit


@functools.lru_cache(maxsize=1)
def _limiter():
    """The cell's JointLimiter (its configuration's jerk steps), and dt."""
    from csa_cli.sim.controller import JointLimiter

    with Cell.create("pad") as cell:
        return JointLimiter(cell.config, cell.dt), cell.dt


def _check_bounds(lim, dq, before, dt):
    """The command's velocity, acceleration and jerk bounds (to rounding)."""
    t = lim.table
    step, jstep = dq - before[0], (dq - before[0]) - before[1]
    assert np.all(np.abs(dq) <= t[K.VMAX] * (1 + 1e-12))
    assert np.all(np.abs(step) <= t[K.STEP] * (1 + 1e-9))
    assert np.all(np.abs(jstep) <= t[K.JSTEP] * (1 + 1e-9) + 1e-15)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1e-3, 0.1, 1.0, 50.0]))
def test_jerk_bound_holds_for_random_command_sequences(seed, scale):
    """Random desired joint velocities, tick after tick from rest: every command keeps
    the velocity, acceleration and jerk bounds (jerk dt^2 against the table's jerk step,
    the torque-rate-aware one), and the joints, integrated exactly, their positions."""
    lim, dt = _limiter()
    lim.reset()
    rng = np.random.default_rng(seed)
    q = rng.uniform(PANDA_Q_MIN + 0.02, PANDA_Q_MAX - 0.02)
    want = rng.normal(size=7) * scale
    for k in range(300):
        if k % 50 == 0:
            want = rng.normal(size=7) * scale
        before = lim.state.copy()
        dq, _ = lim(want + rng.normal(size=7) * scale * 0.1, q)
        _check_bounds(lim, dq, before, dt)
        q = q + dq * dt
        assert np.all(q >= PANDA_Q_MIN) and np.all(q <= PANDA_Q_MAX)


@settings(max_examples=40, deadline=None)
@given(joint=st.integers(0, 6), upper=st.booleans(), speed=st.floats(0.05, 1.0),
       distance=st.floats(0.0, 0.4), accel=st.floats(-1.0, 1.0))  # fmt: skip
@example(joint=0, upper=False, speed=0.75, distance=0.375, accel=0.0)  # (the velocity
# limit was passed by 0.04 %: the continuous approach bound let the last change overshoot)
def test_braking_before_a_position_limit_is_feasible_with_the_jerk_bound(
    joint, upper, speed, distance, accel
):
    """A joint running at a fraction ``speed`` of its velocity limit toward a position
    limit ``distance`` rad before the margin's, already accelerating (``accel`` of a
    jerk step), commanded on into it: it stops at ``q_max - q_margin`` (``q_min +
    q_margin``), past it by at most 1e-4 rad (a hundredth of the margin: the discrete
    braking curve's rounding), without breaking the velocity, acceleration or jerk
    bound."""
    lim, dt = _limiter()
    t = lim.table
    sign = 1.0 if upper else -1.0
    edge = t[K.Q_HI, joint] if upper else t[K.Q_LO, joint]
    q = ControllerConfig_home().copy()
    q[joint] = edge - sign * (distance + 1e-9)
    v0 = np.zeros(7)
    # a state the limiter itself could have reached: within its own approach bounds
    v0[joint] = sign * speed * t[K.VMAX, joint] * min(1.0, distance / t[K.FAR, joint])
    lim.reset(v0, np.zeros(7))
    lim.state[1, joint] = sign * accel * min(t[K.STEP, joint], t[K.JSTEP, joint])
    push = np.zeros(7)
    push[joint] = sign * 10.0
    for _ in range(6000):
        before = lim.state.copy()
        dq, _ = lim(push, q)
        _check_bounds(lim, dq, before, dt)
        q = q + dq * dt
        assert sign * (q[joint] - edge) <= 1e-4
    assert abs(dq[joint]) < 1e-3  # it came to rest at the limit


@settings(max_examples=200, deadline=None)
@given(js=st.floats(1e-5, 0.1), gap=st.floats(0.0, 10.0))
def test_velocity_approach_is_the_largest_change_the_jerk_step_can_undo(js, gap):
    """``_approach``: the changes c, c - js, c - 2 js, ... while positive sum to at most
    the gap (the velocity bound is never passed), and a change a little larger would
    pass it (the bound is not needlessly slow)."""

    def passed(c):
        total = 0.0
        while c > 0.0:
            total, c = total + c, c - js
        return total

    c = K._approach(js, gap)
    assert 0.0 <= c and passed(c) <= gap * (1 + 1e-9) + 1e-15
    if gap > 1e-12:
        assert passed(c * (1 + 1e-6) + 1e-12) > gap


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), scale=st.sampled_from([1e-3, 0.05, 0.5, 0.9]))
def test_the_command_reaches_a_desired_velocity_without_passing_it(seed, scale):
    """From rest, a constant desired velocity (a fraction ``scale`` of each joint's
    limit, away from the position limits): every joint's command approaches it
    monotonically under the jerk and acceleration steps and never passes it (the
    desired velocity is a bound approached like the velocity limit), and it gets
    there."""
    lim, dt = _limiter()
    lim.reset()
    t = lim.table
    rng = np.random.default_rng(seed)
    want = rng.uniform(-1.0, 1.0, 7) * scale * t[K.VMAX]
    q = ControllerConfig_home().copy()
    sign = np.sign(want)
    last = np.zeros(7)
    for _ in range(1500):  # (0.9 of the limit is reached within about 400 ticks)
        before = lim.state.copy()
        dq, _ = lim(want, q)
        _check_bounds(lim, dq, before, dt)
        assert np.all(sign * (dq - want) <= 1e-12)  # never past it
        assert np.all(sign * (dq - last) >= -1e-12)  # nor back: monotone
        last = dq.copy()
    np.testing.assert_allclose(dq, want, rtol=0, atol=1e-9)


def ControllerConfig_home():
    from csa_cli.sim.controller import ControllerConfig

    return ControllerConfig().q_home


@compiled
def test_compiled_dls_is_bit_identical_to_its_source():
    rng = np.random.default_rng(13)
    for rank in (7, 5, 2):
        for _ in range(100):
            jac = rng.normal(size=(6, rank)) @ rng.normal(size=(rank, 7))
            twist, z = rng.normal(size=6), rng.normal(size=7)
            null = bool(rng.integers(2))
            got, want = np.empty(7), np.empty(7)
            assert K.dls(jac, twist, 0.0025, z, 1e-6, null, got)
            assert K.dls.py_func(jac, twist, 0.0025, z, 1e-6, null, want)
            assert got.tobytes() == want.tobytes()


@compiled
def test_the_cell_calls_each_compiled_function_with_one_type_signature(monkeypatch):
    """The cell passes the same numba types on every call (else numba compiles another
    version): hybrid and free ticks, every feed-forward form, read-only and strided
    targets, lists, a reset, the pad's and roller's spring."""
    import numba

    from csa_cli.sim import cell as cell_module

    for tool in ("roller", "pad", "gripper"):
        cell = Cell.create(tool=tool)
        seen: dict[str, set] = {"command": set(), "state": set()}

        def spy(fn, name, seen=seen):
            def record(*args):
                seen[name].add(tuple(numba.typeof(a) for a in args))
                return fn(*args)

            return record

        monkeypatch.setattr(K, "command", spy(K.command, "command"))
        monkeypatch.setattr(cell_module, "_read_state", spy(R.state, "state"))
        st = cell.measure()
        pos, quat = np.array(st.tcp_pos), np.array(st.tcp_quat)
        ro = pos.copy()
        ro.flags.writeable = False
        strided = np.repeat(quat, 2)[::2]
        for k in range(12):
            ff = (None, np.zeros(3), np.zeros(6), [0.0, 0.0, 0.01])[k % 4]
            target = (pos, ro, pos.tolist())[k % 3]
            if k % 2:
                cell.command_hybrid(target, strided, [0, 0, 1], 2.0, ff)
            else:
                cell.command_pose(target, quat if k % 4 else strided, ff)
            cell.step()
            if k == 6:
                cell.reset(cell.measure().q)
        monkeypatch.undo()
        assert all(len(v) == 1 for v in seen.values()), seen
        cell.close()


@pytest.mark.parametrize("tool", ["roller", "pad", "gripper"])
def test_link_poses_are_pybullets_link_frames(tool):
    """Cell.link_poses (kinematics.link_poses, the logs' 3-D views) gives the frames of the
    links Cell.link_names names, as pybullet's getLinkStates computes them from the
    joints (to its single precision), with w >= 0. (Without computeForwardKinematics,
    pybullet's link frames of a moving arm lag its joint state by about a step.)"""
    import pybullet as p

    cell = Cell.create(tool=tool)
    rng = np.random.default_rng(3)
    names = cell.link_names()
    assert names[-1] == "csa_tcp" and len(names) == 9
    for _ in range(10):
        cell.reset(rng.uniform(PANDA_Q_MIN + 0.1, PANDA_Q_MAX - 0.1))
        for _ in range(3):
            cell.command_pose(cell.measure().tcp_pos + [0.0, 0.0, 0.01], cell.measure().tcp_quat)
            cell.step()
        mine = cell.link_poses()
        ref = np.array([
            list(s[4]) + list(s[5])
            for s in p.getLinkStates(cell.robot.body, cell._pose_links(),
                                     computeForwardKinematics=1, physicsClientId=cell._c)
        ])  # fmt: skip
        # the TCP frame (no pybullet link of its own): on the flange link's frame
        tcp_quat = p.getQuaternionFromEuler(cell.tool.tcp_rpy.tolist())
        tcp = p.multiplyTransforms(
            ref[-1, :3].tolist(), ref[-1, 3:].tolist(), cell._tcp_pos.tolist(), tcp_quat
        )
        ref = np.vstack([ref, list(tcp[0]) + list(tcp[1])])
        assert mine.shape == ref.shape == (9, 7)
        assert np.all(mine[:, 6] >= 0.0)
        ref[:, 3:] *= np.sign(np.sum(ref[:, 3:] * mine[:, 3:], axis=1))[:, None]
        np.testing.assert_allclose(mine, ref, atol=5e-6)
    cell.close()


def _at_home():
    """The default configuration, dt, the torque-rate budget per tick (N m), the pad cell's
    limit table (no torque-rate rows), its home joints and the arm's inertia there."""
    from csa_cli.core.constants import PANDA_DTAU_MAX
    from csa_cli.sim.controller import ControllerConfig

    cfg, dt = ControllerConfig(), 1e-3
    with Cell.create("pad") as cell:
        table = cell._k_limits.copy()
        home = cell.measure().q.copy()
        inertia = sim_panda.inertia_matrix(cell._c, cell.robot, home)
    return cfg, dt, cfg.dtau_scale * PANDA_DTAU_MAX * dt, table, home, inertia


def test_the_limiters_torque_rate_scaling_holds_the_budget_through_the_inertia():
    """Step 3d with the torque-rate rows of an inertia M (controller.torque_rate_rows_into):
    from states where no hard per-joint bound binds (far from the position limits, the
    desired velocities at least 0.2 rad/s from the command), every change ``e`` of the
    command's change keeps ``|M e / dt|`` within ``dtau_scale PANDA_DTAU_MAX dt`` on every
    joint; with zero rows the same commands exceed it. The arm's own inertia, and random
    ones."""
    from csa_cli.sim.controller import torque_rate_rows_into

    cfg, dt, budget, plain, home, arm = _at_home()
    rng = np.random.default_rng(27)
    worst = {"rated": 0.0, "plain": 0.0}
    for trial in range(60):
        if trial == 0:
            m = arm
        else:
            a = rng.normal(size=(7, 7)) * rng.uniform(0.05, 1.0)
            m = a @ a.T + 0.01 * np.eye(7)
        rated = plain.copy()
        torque_rate_rows_into(rated, cfg, dt, m)
        for name, table in (("rated", rated), ("plain", plain)):
            prev = np.zeros((2, 7))
            for _ in range(20):
                before = prev.copy()
                dq = before[0] + rng.choice([-1.0, 1.0], 7) * rng.uniform(0.2, 1.0, 7)
                dq = np.clip(dq, -0.9 * table[K.VMAX], 0.9 * table[K.VMAX])
                dq = np.where(np.abs(dq - before[0]) < 0.2, before[0] - 0.2 * np.sign(dq), dq)
                K.limit_into(dq, home, prev, table, dt)
                e = prev[1] - before[1]
                ratio = float(np.abs(m @ e / dt).max() / budget)
                worst[name] = max(worst[name], ratio)
                if name == "rated":
                    assert ratio <= 1.0 + 1e-9, (trial, ratio)
    assert worst["plain"] > 2.0  # (the scaling acts: without it the budget is exceeded)


def test_a_desired_velocity_is_reached_within_the_torque_rate_budget():
    """With the torque-rate rows of the arm's inertia, a joint's command brought from rest
    to a desired velocity also comes down to it at a step whose torque, through the
    inertia's column of that joint, stays within the budget: the approach brakes no
    faster than the torque rate allows, not at the jerk step (which, on the joints
    tested, would exceed it). Also where the desired velocity jumps back to one tick
    ahead of the command while it still accelerates: the change is cut by at most the
    tracker's step a tick, and the command passes it and comes back.
    Each joint on its own (joints together: the next test)."""
    from csa_cli.sim.controller import torque_rate_rows_into

    cfg, dt, budget, table, home, m = _at_home()
    torque_rate_rows_into(table, cfg, dt, m)
    # the joints whose jerk step alone exceeds the budget through their column
    steep = [j for j in range(7) if np.abs(m[:, j]).max() * table[K.JSTEP, j] / dt > budget]
    assert len(steep) >= 2
    for unit in (np.eye(7)[j] for j in steep):
        for jump_at in (None, 40):
            _ramp(0.3 * unit * table[K.VMAX], jump_at, 800, table, home, m, budget, dt)


def _ramp(want, jump_at, ticks, table, home, m, budget, dt, atol=1e-12) -> float:
    """The command from rest toward ``want`` for ``ticks`` ticks, the desired velocity
    jumping to one tick ahead of the command at tick ``jump_at`` (None: never): the torque
    its changes take through ``m`` is within ``budget`` on every tick, no velocity passes
    its limit, and it ends at the desired velocity (scaled to the velocity limits as step
    3a scales it, where it is past them), to ``atol``. Returns how far it passed the
    desired velocity (as a fraction of it; without a jump)."""
    prev = np.zeros((2, 7))
    passed = 0.0
    for k in range(ticks):
        if k == jump_at:  # mid-ramp: the desired velocity jumps to one tick ahead
            want = prev[0] + prev[1]
        before = prev.copy()
        dq = want.copy()
        K.limit_into(dq, home, prev, table, dt)
        e = prev[1] - before[1]
        assert np.abs(m @ e / dt).max() <= budget * (1 + 1e-9), (want, jump_at, k)
        assert np.all(np.abs(prev[0]) <= table[K.VMAX] * (1 + 1e-12)), (want, jump_at, k)
        if jump_at is None:
            with np.errstate(divide="ignore", invalid="ignore"):
                over = np.where(want != 0.0, (prev[0] - want) / want, 0.0)
            passed = max(passed, float(over.max()))
    scale = max(1.0, float(np.abs(want * table[K.INV_VMAX]).max()))  # step 3a's
    np.testing.assert_allclose(prev[0], want / scale, rtol=0, atol=atol)
    return passed


def test_joints_braking_together_hold_the_torque_rate_budget():
    """Step 3f: several joints brought from rest to desired velocities at once, in random
    directions, come down to them together; the torque their changes take through the
    arm's inertia adds up, and the limiter scales the change the per-joint bounds left,
    so that every tick stays within the budget on every joint. Without step 3f these
    ramps exceed it (the tracker's step is a single joint's). Also where the desired
    velocities jump to one tick ahead mid-ramp."""
    from csa_cli.sim.controller import torque_rate_rows_into

    cfg, dt, budget, table, home, m = _at_home()
    torque_rate_rows_into(table, cfg, dt, m)
    rng = np.random.default_rng(29)
    worst_pass = 0.0
    for trial in range(12):
        want = rng.choice([-1.0, 1.0], 7) * rng.uniform(0.1, 0.4, 7) * table[K.VMAX]
        for jump_at in (None, 30 + trial):
            passed = _ramp(want, jump_at, 1500, table, home, m, budget, dt)
            worst_pass = max(worst_pass, passed)
    # the price (the tracker's bound gives way to the torque rate): a little past it
    assert worst_pass <= 0.15, worst_pass


def test_a_command_coming_to_the_velocity_limit_holds_the_torque_rate_budget():
    """Step 3e's approach to the velocity limit is planned at the tracker's step, as the
    approach to the desired velocity is, and step 3f counts a joint that such a hard
    bound holds and scales the other joints' change back further: with the torque-rate
    rows set, joints asked for more than one joint's velocity limit (step 3a scales the
    command to it) come up to the limit and stay there, with the torque their changes
    take through the arm's inertia within the budget on every tick and no velocity past
    its limit. Planned at the jerk step, the approach let the change grow as the budget
    allowed and then brought it down at the jerk step (up to 6.8 times the budget in
    these ramps); at the tracker's step without the count, the joints' sum passed it."""
    from csa_cli.sim.controller import torque_rate_rows_into

    cfg, dt, budget, table, home, m = _at_home()
    torque_rate_rows_into(table, cfg, dt, m)
    rng = np.random.default_rng(31)
    for _trial in range(40):
        want = rng.choice([-1.0, 1.0], 7) * rng.uniform(0.1, 0.6, 7) * table[K.VMAX]
        j = rng.integers(7)  # one joint asked for more than its limit
        want[j] = np.sign(want[j]) * rng.uniform(1.2, 3.0) * table[K.VMAX, j]
        _ramp(want, None, 1500, table, home, m, budget, dt, atol=1e-9)


@pytest.mark.parametrize("n_joints", [2, 3, 7])
def test_joints_coming_to_their_velocity_limits_together_hold_the_torque_rate_budget(
    n_joints,
):
    """Step 3e: where two or more joints are headed for their velocity limits (asked
    alike for 1.2 to 3 times them, so that step 3a scales them to their limits
    together), their approaches are planned at one share of their tracker's steps, and
    the torque of their changes through the arm's inertia stays within the budget on
    every tick, with no velocity past its limit. Each planned at its own step, these
    ramps passed the budget (up to 1.9 times with two joints, 2.7 with seven)."""
    from csa_cli.sim.controller import torque_rate_rows_into

    cfg, dt, budget, table, home, m = _at_home()
    torque_rate_rows_into(table, cfg, dt, m)
    rng = np.random.default_rng(33 + n_joints)
    for _trial in range(12):
        want = rng.choice([-1.0, 1.0], 7) * rng.uniform(0.1, 0.6, 7) * table[K.VMAX]
        js = rng.choice(7, n_joints, replace=False)
        want[js] = np.sign(want[js]) * rng.uniform(1.2, 3.0) * table[K.VMAX, js]
        _ramp(want, None, 1500, table, home, m, budget, dt, atol=1e-9)


def test_joints_headed_for_their_velocity_limits_in_turn_stay_near_the_budget():
    """Step 3e where the joints headed for their velocity limits change mid-approach
    (desired velocities from 0.8 to 1.3 times the limits, redrawn every 20 to 200 ticks,
    directions flipped now and then): the share of the tracker's step falls as a joint
    joins, and a change is then cut by no more than the joint's own tracker step a
    tick; it rises as one leaves. No velocity passes its limit; the torque rate stays
    within the budget on all but a few of the transitions' ticks, and within 1.35 times
    it on those (the largest over ten seeds of these walks: 1.31; here 3 ticks, up to
    1.07; each joint planned at its own step: 10 ticks, up to 1.56). The compiled
    limiter gives the interpreted one's command bit for bit on every tick."""
    from csa_cli.sim.controller import torque_rate_rows_into

    cfg, dt, budget, table, home, m = _at_home()
    torque_rate_rows_into(table, cfg, dt, m)
    rng = np.random.default_rng(5)
    over, worst, headed = 0, 0.0, 0
    for _trial in range(20):
        prev = np.zeros((2, 7))
        js = rng.choice(7, int(rng.integers(2, 5)), replace=False)
        sign = rng.choice([-1.0, 1.0], 7)
        want = sign * rng.uniform(0.1, 0.6, 7) * table[K.VMAX]
        redraw = 0
        for t in range(3000):
            if t == redraw:
                redraw = t + int(rng.integers(20, 200))
                want = sign * rng.uniform(0.1, 0.6, 7) * table[K.VMAX]
                want[js] = sign[js] * rng.uniform(0.8, 1.3, len(js)) * table[K.VMAX, js]
                if rng.random() < 0.2:
                    sign[js] *= -1
            before = prev.copy()
            dq, got, state = want.copy(), want.copy(), prev.copy()
            bits = K.limit_into(dq, home, prev, table, dt)
            assert K.limit(got, home, state, table, dt) == bits
            assert got.tobytes() == dq.tobytes() and state.tobytes() == prev.tobytes()
            scaled = want / max(1.0, float(np.abs(want * table[K.INV_VMAX]).max()))
            headed += int((np.abs(scaled) * table[K.INV_VMAX] >= K.VLIM_HEADED).sum() >= 2)
            ratio = float(np.abs(m @ (prev[1] - before[1]) / dt).max() / budget)
            over += ratio > 1.0 + 1e-9
            worst = max(worst, ratio)
            assert np.all(np.abs(prev[0]) <= table[K.VMAX] * (1 + 1e-12)), t
    assert headed > 10_000  # (ticks with two or more joints headed)
    assert over <= 20, over  # of 60,000 ticks
    assert worst <= 1.35, worst


def test_the_torque_rate_check_keeps_the_stop_before_a_position_limit():
    """Step 3f scales a braking joint's change back toward its last change; near a
    position limit that can leave less room to stop, so the stop is checked again:
    from states near the upper limits, every joint moving toward its limit and braking,
    each joint that could still stop before the limit less its margin (braking at the
    jerk step from here) still can after the command, with the torque-rate rows set."""
    from csa_cli.sim.controller import torque_rate_rows_into

    cfg, dt, _budget, t, _home, m = _at_home()
    torque_rate_rows_into(t, cfg, dt, m)
    rng = np.random.default_rng(1)
    jerk_max, brake = t[K.JSTEP] / (dt * dt), 0.5 * t[K.A2]
    checked = 0
    for _ in range(4000):
        room = rng.uniform(0.0, 0.3, 7)
        q = t[K.Q_HI] - room
        p = rng.uniform(0.0, 1.0, 7) * np.sqrt(t[K.A2] * np.maximum(room - t[K.D_JERK], 0))
        pd = -rng.uniform(0.0, 1.0, 7) * t[K.STEP]
        prev = np.vstack([p, pd])
        dq = p * rng.uniform(0.0, 1.0, 7)  # slower than now: every joint brakes
        K.limit_into(dq, q, prev, t, dt)
        for i in range(7):
            hardest = max(pd[i] - t[K.JSTEP, i], -t[K.STEP, i])
            if K._stops(p[i] + hardest, hardest / dt, room[i], dt, jerk_max[i], brake[i]):
                d = prev[1, i]
                assert K._stops(p[i] + d, d / dt, room[i], dt, jerk_max[i], brake[i]), (i, d)
                checked += 1
    assert checked > 20000


def test_the_cell_sets_the_torque_rate_rows_on_a_surface():
    """On a surface command the cell's table holds the inertia rows of the measured joints
    (read every INERTIA_PERIOD ticks) and the jerk limit's steps; with
    ``tau_rate_surface=False`` the rows are zero."""
    from csa_cli.sim.controller import ControllerConfig, torque_rate_rows_into

    for on in (True, False):
        cfg = ControllerConfig(tau_rate_surface=on)
        with Cell.create("pad", config=cfg) as cell:
            default_js = cell._k_limits[K.JSTEP].copy()
            s = cell.measure()
            cell.command_hybrid(s.tcp_pos, s.tcp_quat, np.array([0.0, 0.0, 1.0]), 5.0)
            want = np.zeros((7, 7))
            if on:
                rows = cell._k_limits.copy()
                torque_rate_rows_into(rows, cfg, cell.dt, sim_panda.inertia_matrix(
                    cell._c, cell.robot, s.q))  # fmt: skip
                want = rows[K.TAU_RATE :]
                assert np.abs(want).max() > 0.0
            np.testing.assert_array_equal(cell._k_limits[K.TAU_RATE :], want)
            np.testing.assert_array_equal(cell._k_limits[K.JSTEP], default_js)


def test_the_torque_rate_aware_jerk_steps_bound_the_inertial_torque_rate():
    """controller.jerk_steps with an inertia M and dtau_scale: any change of acceleration
    within the per-joint jerk steps changes M e by at most dtau_scale PANDA_DTAU_MAX dt
    on every joint; without dtau_scale the steps are the jerk limit's. The cell with
    dtau_scale set (the default) takes them from pybullet's inertia at the measured
    joints."""
    from csa_cli.core.constants import PANDA_DDDQ_MAX, PANDA_DTAU_MAX
    from csa_cli.sim.controller import ControllerConfig, jerk_steps

    dt = 1e-3
    cfg = ControllerConfig(dtau_scale=0.5)
    rng = np.random.default_rng(21)
    for _ in range(200):
        a = rng.normal(size=(7, 7))
        m = a @ a.T + 0.05 * np.eye(7)
        js = jerk_steps(cfg, dt, m)
        assert np.all(js <= cfg.dddq_scale * PANDA_DDDQ_MAX * dt * dt)
        e = js / dt * rng.choice([-1.0, 1.0], (50, 7))  # the worst corners, rad/s^2 per tick
        assert np.abs(e @ m.T).max() <= 0.5 * PANDA_DTAU_MAX * dt * (1 + 1e-12)
    off = ControllerConfig(dtau_scale=None)
    np.testing.assert_array_equal(jerk_steps(off, dt, m), off.dddq_scale * PANDA_DDDQ_MAX * dt * dt)
    with Cell.create("pad", config=cfg) as cell:
        default = cell._k_limits[K.JSTEP].copy()
        cell.command_pose(cell.measure().tcp_pos, cell.measure().tcp_quat)
        m = sim_panda.inertia_matrix(cell._c, cell.robot, cell.measure().q)
        np.testing.assert_array_equal(cell._k_limits_free[K.JSTEP], jerk_steps(cfg, dt, m))
        assert np.all(cell._k_limits_free[K.JSTEP] < default)
        # on a surface, the jerk limit's steps (and the torque-rate rows, tested above)
        np.testing.assert_array_equal(cell._k_limits[K.JSTEP], default)
