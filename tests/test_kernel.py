"""The compiled controller (csa_cli/sim/kernel.py) against its interpreted source and the
reference functions of csa_cli/sim/controller.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from csa_cli.constants import PANDA_Q_MAX, PANDA_Q_MIN
from csa_cli.sim import Cell, UnreachableError, get_tool, ik_solve
from csa_cli.sim import kernel as K
from csa_cli.sim import panda as sim_panda

compiled = pytest.mark.skipif(
    not hasattr(K.command, "py_func"), reason="numba JIT disabled: nothing compiled to compare"
)


def _same(a: tuple, b: tuple) -> bool:
    """Bit-equal results (NaN force equal to NaN)."""
    fa, fb = a[5], b[5]
    return a[:5] == b[:5] and (fa == fb or (math.isnan(fa) and math.isnan(fb)))


def _random_args(rng, params, limits, chain):
    """Random states; a third of them close to their command (small, unlimited dq)."""
    q = tuple(rng.uniform(PANDA_Q_MIN, PANDA_Q_MAX).tolist())
    cp = rng.uniform(-0.4, 0.4, 3) + [0.4, 0.0, 0.4]
    cq = rng.normal(size=4)
    cq /= np.linalg.norm(cq)
    near = rng.random() < 0.33
    mp = cp + rng.normal(size=3) * (1e-5 if near else 0.3)
    mq = cq + rng.normal(size=4) * (1e-5 if near else 1.0)
    return (
        bool(rng.integers(2)),
        cp,
        cq,
        rng.normal(size=3),
        float(rng.uniform(0, 0.01 if near else 30)),
        rng.normal(size=6) * (1e-5 if near else 0.1),
        int(rng.choice([0, 3, 6])),
        q,
        tuple(mp.tolist()),
        tuple((mq / np.linalg.norm(mq)).tolist()),
        tuple((rng.normal(size=3) * (1e-3 if near else 1.0)).tolist()),
        tuple((rng.normal(size=7) * (0.0 if near else rng.choice([0.01, 1.0, 3.0]))).tolist()),
        params,
        limits,
        chain,
    )


@compiled
def test_compiled_kernel_is_bit_identical_to_its_source():
    rng = np.random.default_rng(7)
    with Cell.create("pad") as cell:
        tables = (cell._k_params, cell._k_limits, cell._k_chain)
    bits_seen = set()
    n_ok = 0
    for _ in range(2000):
        args = _random_args(rng, *tables)
        out = K.command(*args)
        assert _same(out, K.command.py_func(*args))
        if out[0] == K.OK:
            n_ok += 1
            bits_seen.add(out[2])
        else:  # some random targets lie beyond the reach sphere
            assert out[0] == K.UNREACHABLE
    assert n_ok > 1500
    # every limit and their combinations were exercised, and the untouched case
    assert {0, K.ACCELERATION_BIT, K.VELOCITY_BIT | K.ACCELERATION_BIT} <= bits_seen
    assert any(b & K.POSITION_BIT for b in bits_seen)


def test_kernel_jacobian_matches_the_numpy_kinematics():
    rng = np.random.default_rng(2)
    for tool in ("gripper", "pad", "roller"):
        rot, pos = sim_panda.tcp_transform(get_tool(tool))
        chain = K.chain_table(sim_panda._arm_chain(), rot, pos)
        for _ in range(20):
            q = rng.uniform(PANDA_Q_MIN, PANDA_Q_MAX)
            jac = np.empty((6, 7))
            K.jacobian_into(tuple(q.tolist()), chain, jac)
            np.testing.assert_allclose(jac, sim_panda.jacobian(q, rot, pos), rtol=0, atol=1e-15)


@pytest.mark.parametrize("hybrid", [False, True])
def test_kernel_command_matches_the_reference_path(hybrid):
    """Along a real contact trajectory: the compiled tick and the interpreted one through
    controller.py and pybullet's Jacobian agree to rounding; both set the same state."""
    rng = np.random.default_rng(5)
    with Cell.create("pad", (np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0.0]]),
                             np.array([[0, 1, 2], [0, 2, 3]]))) as cell:  # fmt: skip
        down = np.array([1.0, 0.0, 0.0, 0.0])
        start = np.array([0.45, 0.0, 0.003])
        cell.reset(ik_solve(cell, start, down))
        n = np.array([0.0, 0.0, 1.0])
        worst = 0.0
        for k in range(600):
            target = start + [0.05 * math.sin(k * 1e-2), 0.02 * k * 1e-3, 0.0]
            ff = rng.normal(size=6) * 0.01
            prev = cell._dq_cmd
            if hybrid:
                res = cell.command_hybrid(target, down, n, 10.0, ff)
                cell._dq_cmd = prev
                ref = cell._command_reference(True, target, down, n, 10.0, ff)
            else:
                res = cell.command_pose(target + [0, 0, 0.05], down, ff[:3])
                cell._dq_cmd = prev
                ref = cell._command_reference(False, target + [0, 0, 0.05], down, None, 0.0,
                                              ff[:3])  # fmt: skip
            worst = max(worst, float(np.abs(res.dq - ref.dq).max()))
            assert res.limits == ref.limits
            assert res.pos_error == pytest.approx(ref.pos_error, rel=1e-9, abs=1e-15)
            assert res.rot_error == pytest.approx(ref.rot_error, rel=1e-6, abs=1e-7)
            if hybrid:
                assert res.force == pytest.approx(ref.force, rel=1e-12, abs=1e-12)
                assert res.onloaded == ref.onloaded
            cell.step()
        assert worst < 1e-12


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
        assert cell._dq_cmd == (0.0,) * 7
        # a target given as a list, a tuple or a strided view works as an array does
        a = cell.command_pose(pos.tolist(), tuple(quat.tolist())).dq
        cell.reset(s.q)
        b = cell.command_pose(np.repeat(pos, 2)[::2], quat).dq
        np.testing.assert_array_equal(a, b)


@compiled
def test_compiled_state_is_bit_identical_to_its_source():
    rng = np.random.default_rng(8)
    with Cell.create("roller") as cell:
        consts, chain = cell._k_sensor, cell._k_chain
    saturated = 0
    for k in range(1000):
        args = (
            tuple(rng.uniform(PANDA_Q_MIN, PANDA_Q_MAX).tolist()),
            tuple(rng.normal(size=7).tolist()),
            tuple((rng.normal(size=6) * 20).tolist()),
            tuple((rng.normal(size=7) * 40).tolist()),
            tuple(rng.normal(size=3).tolist()),
            k % 50 == 0,
            consts,
            chain,
        )
        out = K.state(*args)
        assert out == K.state.py_func(*args)
        saturated += out[5]
        if args[5]:
            assert out[3:5] == ((0.0,) * 6, (0.0,) * 3)
    assert 0 < saturated < 1000  # both branches of the torque check were taken


@compiled
def test_compiled_link_poses_are_bit_identical_to_their_source():
    """kernel.link_poses shares the chain step with the TCP kinematics; compiled and
    interpreted agree bit for bit, and its last row is kernel.state's TCP pose."""
    rng = np.random.default_rng(9)
    with Cell.create("roller") as cell:
        consts, chain = cell._k_sensor, cell._k_chain
    zeros = (0.0,) * 7
    for _ in range(200):
        q = tuple(rng.uniform(PANDA_Q_MIN, PANDA_Q_MAX).tolist())
        poses = K.link_poses(q, chain)
        np.testing.assert_array_equal(poses, K.link_poses.py_func(q, chain))
        pos, quat = K.state(q, zeros, (0.0,) * 6, zeros, (0.0,) * 3, True, consts, chain)[:2]
        assert tuple(poses[-1]) == pos + quat


def test_quaternion_of_a_rotation_is_the_core_ones():
    from csa_cli.core.frames import matrix_from_quat, quat_from_matrix

    rng = np.random.default_rng(9)
    for _ in range(500):
        quat = rng.normal(size=4)
        quat[rng.integers(4)] *= rng.choice([1.0, 1e-6])  # near each branch's edge too
        r = matrix_from_quat(quat / np.linalg.norm(quat))
        np.testing.assert_allclose(K.quat_from_rot(r), quat_from_matrix(r), rtol=0, atol=1e-15)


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


def test_kernel_limiter_is_the_reference_limiter():
    """kernel._limit (its table form) gives the reference JointLimiter's command and
    flags bit for bit, over every branch: velocity, position and acceleration bounds."""
    from csa_cli.sim.controller import ControllerConfig, JointLimiter

    cfg = ControllerConfig()
    ref = JointLimiter(cfg, 1e-3)
    with Cell.create("pad") as cell:
        table = cell._k_limits
    rng = np.random.default_rng(12)
    seen = set()
    for _ in range(3000):
        edge = rng.random() < 0.5  # near a position limit
        q = rng.uniform(PANDA_Q_MIN, PANDA_Q_MAX)
        if edge:
            side = rng.integers(2, size=7).astype(bool)
            q = np.where(side, PANDA_Q_MAX, PANDA_Q_MIN) + rng.uniform(-0.05, 0.05, 7)
        dq = rng.normal(size=7) * rng.choice([0.001, 0.5, 3.0])
        prev = dq + rng.normal(size=7) * rng.choice([0.0, 0.001, 0.1])
        want, flags = ref.limit(dq.tolist(), q.tolist(), prev.tolist())
        got = dq.copy()
        bits = K._limit(got, tuple(q.tolist()), tuple(prev.tolist()), table, 1e-3)
        assert got.tolist() == list(want)
        assert bits == (flags.velocity * K.VELOCITY_BIT + flags.acceleration * K.ACCELERATION_BIT
                        + flags.position * K.POSITION_BIT)  # fmt: skip
        seen.add(bits)
    # none, acceleration, position, both, and all three (velocity with them)
    assert {0, 2, 4, 6, 7} <= seen


@compiled
@pytest.mark.parametrize("c_api", ["1", "0"])
def test_the_cell_calls_the_kernel_with_one_type_signature(monkeypatch, c_api):
    """kernel.entry skips numba's type dispatch, so the cell must call each kernel with
    the types of its first call, always: hybrid and free ticks, every feed-forward form,
    read-only and strided targets, lists, a reset and the pad's spring; the kernels and,
    where the cell uses pybullet's C API, its compiled calls (csa_cli/sim/capi.py)."""
    from csa_cli.sim import capi

    monkeypatch.setenv("CSA_PYBULLET_CAPI", c_api)
    for tool in ("roller", "pad"):
        cell = Cell.create(tool=tool)
        hooks = [(cell, "command", K.command)]
        if cell._io is None:
            hooks.append((cell, "state", K.state))
        else:
            hooks += [(cell._io, n, getattr(capi, f"_{n}")) for n in ("drive", "step", "read")]
        seen: dict[str, set] = {name: set() for _obj, name, _fn in hooks}
        for obj, name, fn in hooks:

            def record(*args, _fn=fn, _name=name, _seen=seen):
                _seen[_name].add(tuple(_fn.typeof_pyval(a) for a in args))
                return _fn(*args)

            setattr(obj, f"_k_{name}", record)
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
        assert all(len(v) == 1 for v in seen.values()), seen
        # and the looked-up versions compute what the dispatchers do
        cell2 = Cell.create(tool=tool)
        for c in (cell, cell2):
            c.reset(st.q)
        cell2._k_command = K.command
        cell2._k_state = K.state
        if cell2._io is not None:
            cell2._io._k_drive, cell2._io._k_step = capi._drive, capi._step
            cell2._io._k_read = capi._read
        for _ in range(5):
            a = cell.command_hybrid(pos, quat, np.array([0.0, 0.0, 1.0]), 2.0)
            b = cell2.command_hybrid(pos, quat, np.array([0.0, 0.0, 1.0]), 2.0)
            assert a.dq.tolist() == b.dq.tolist()
            assert cell.step().tcp_pos.tolist() == cell2.step().tcp_pos.tolist()
        cell.close()
        cell2.close()


@pytest.mark.parametrize("tool", ["roller", "pad", "gripper"])
def test_link_poses_are_pybullets_link_frames(tool):
    """Cell.link_poses (kernel.link_poses, the logs' 3-D views) gives the frames of the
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
