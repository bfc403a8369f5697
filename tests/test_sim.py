"""The simulated robot cell: kinematics, control, force sensing, limits, determinism."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import tempfile

import numpy as np
import pytest

pytest.importorskip("pybullet")

from csa_cli.core.constants import PANDA_DDQ_MAX, PANDA_DQ_MAX, PANDA_Q_MAX, PANDA_Q_MIN  # noqa: E402
from csa_cli.core.frames import (  # noqa: E402
    frame_from_normal_heading,
    matrix_from_quat,
    quat_from_matrix,
)
from csa_cli.sim import (  # noqa: E402
    Cell,
    CellState,
    ControllerConfig,
    UnreachableError,
    get_tool,
    ik_solve,
)
from csa_cli.sim import kernel as K  # noqa: E402
from csa_cli.sim import kinematics as KIN  # noqa: E402
from csa_cli.sim import panda as sim_panda  # noqa: E402
from csa_cli.sim.controller import (  # noqa: E402
    LIMIT_FLAGS,
    JointLimiter,
    controller_tables,
    dls_velocity,
)

DOWN = np.array([1.0, 0.0, 0.0, 0.0])  # tool z down, tool x = world x
PLATE_TOP = 0.1
PLATE_POSE = ([0.5, 0.0, PLATE_TOP], [0.0, 0.0, 0.0, 1.0])


def tcp_kinematics(q, tcp_rot, tcp_pos):
    """The TCP's position (3,), orientation matrix (3, 3) and Jacobian (6, 7) at ``q`` by
    the arm's one kinematic chain (:func:`csa_cli.sim.kinematics.kinematics_into`)."""
    chain = KIN.chain_table(sim_panda._arm_chain(), tcp_rot, tcp_pos)
    jac, rot = np.empty((6, 7)), np.empty((3, 3))
    pos = KIN.kinematics_into(np.asarray(q, dtype=float), chain, jac, rot)
    return np.array(pos), rot, jac


# --- meshes made here -------------------------------------------------------------------


def plate_mesh(n: int = 20, size: float = 0.6):
    """Flat square plate in z = 0, n x n cells, two triangles each."""
    x = np.linspace(-size / 2, size / 2, n + 1)
    gx, gy = np.meshgrid(x, x)
    vertices = np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (i * (n + 1) + j).ravel()
    b, c = a + 1, a + n + 1
    d = c + 1
    faces = np.r_[np.c_[a, b, d], np.c_[a, d, c]]
    return vertices, faces


def arc_mesh(radius: float = 0.4, half_angle: float = 0.45, width: float = 0.3, n: int = 40):
    """Cylinder-arc patch, axis along y, apex at the origin, outward normal +z there."""
    th = np.linspace(-half_angle, half_angle, n + 1)
    y = np.linspace(-width / 2, width / 2, 7)
    gt, gy = np.meshgrid(th, y, indexing="ij")
    vertices = np.c_[radius * np.sin(gt.ravel()), gy.ravel(), radius * np.cos(gt.ravel()) - radius]
    m = len(y)
    i, j = np.meshgrid(np.arange(n), np.arange(m - 1), indexing="ij")
    a = (i * m + j).ravel()
    b, c = a + 1, a + m
    d = c + 1
    faces = np.r_[np.c_[a, c, d], np.c_[a, d, b]]
    return vertices, faces


# --- limit checking every tick ------------------------------------------------------------
class LimitLog:
    """Records measured states and checks the Panda limits on every tick."""

    # measured velocity may differ from the command by solver rounding
    DQ_TOL = 1e-6
    DDQ_TOL = 1e-6

    def __init__(self, cell: Cell):
        self.dt = cell.dt
        s = cell.measure()
        self.q = [s.q]
        self.dq = [s.dq]
        self.flags = []

    def add(self, s) -> None:
        self.q.append(s.q)
        self.dq.append(s.dq)
        self.flags.append(s.limits)

    def check(self) -> None:
        q, dq = np.array(self.q), np.array(self.dq)
        assert np.all(q >= PANDA_Q_MIN) and np.all(q <= PANDA_Q_MAX), "position limit"
        assert np.all(np.abs(dq) <= PANDA_DQ_MAX + self.DQ_TOL), "velocity limit"
        ddq = np.abs(np.diff(dq, axis=0))
        worst = np.max(ddq / (PANDA_DDQ_MAX * self.dt))
        assert np.all(ddq <= PANDA_DDQ_MAX * self.dt + self.DDQ_TOL), f"accel x{worst:.3f}"


def run(cell: Cell, n: int, command, log: LimitLog | None = None):
    """Step ``n`` ticks; ``command(k, state)`` issues one command; returns results."""
    log = log or LimitLog(cell)
    out = []
    for k in range(n):
        out.append(command(k, cell.measure()))
        log.add(cell.step())
    log.check()
    return out, log


def start_on_plate(cell: Cell, xy=(0.5, 0.0), gap=0.002):
    q = ik_solve(cell, [xy[0], xy[1], PLATE_TOP + gap], DOWN)
    cell.reset(q)
    return q


@pytest.fixture
def pad_cell():
    cell = Cell.create("pad", plate_mesh(), PLATE_POSE)
    yield cell
    cell.close()


# --- kinematics -----------------------------------------------------------------------------
@pytest.mark.parametrize("tool", ["gripper", "pad", "roller"])
def test_the_kinematic_chain_matches_pybullet(tool):
    rng = np.random.default_rng(3)
    with Cell.create(tool) as cell:
        rot, pos = sim_panda.tcp_transform(get_tool(tool))
        for _ in range(5):
            q = rng.uniform(PANDA_Q_MIN + 0.1, PANDA_Q_MAX - 0.1)
            s = cell.reset(q)
            x, r, jac = tcp_kinematics(q, rot, pos)
            np.testing.assert_allclose(s.tcp_pos, x, atol=1e-7)
            np.testing.assert_allclose(abs(s.tcp_quat @ quat_from_matrix(r)), 1.0, atol=1e-7)
            np.testing.assert_allclose(pybullet_jacobian(cell, s.q), jac, atol=1e-7)


def pybullet_jacobian(cell: Cell, q) -> np.ndarray:
    """pybullet's calculateJacobian (6, 7) of the arm joints at the TCP point at ``q``."""
    import pybullet as p

    r = cell.robot
    qa = [0.0] * r.n_dof
    for k, d in enumerate(r.dof_of_arm):
        qa[d] = float(q[k])
    zero = [0.0] * r.n_dof
    jt, jr = p.calculateJacobian(
        r.body, r.flange_joint, r.tcp_local, qa, zero, zero, physicsClientId=cell._c
    )
    return np.array([[row[d] for d in r.dof_of_arm] for row in (*jt, *jr)])


def _loaded(urdf: str):
    """A DIRECT client with ``urdf`` loaded as csa loads the Panda: (client, body)."""
    import os
    import tempfile

    import pybullet as p

    c = p.connect(p.DIRECT)
    fd, path = tempfile.mkstemp(suffix=".urdf")
    with os.fdopen(fd, "w") as fh:
        fh.write(urdf)
    try:
        body = p.loadURDF(
            path, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE, physicsClientId=c
        )
    finally:
        os.unlink(path)
    return c, body


@pytest.mark.parametrize("tool", ["gripper", "pad", "roller"])
def test_merged_tool_links_are_the_same_rigid_bodies(tool, monkeypatch):
    """Merging the tool's fixed links into the flange (panda.merge_fixed_links) changes
    no dynamics: pybullet's joint-space mass matrix and gravity torques of the merged
    robot are those of the robot as the URDF gives it, over random configurations; the
    merged file has a link fewer (the tool's holder or the hand), and no TCP link."""
    import pybullet as p

    spec = get_tool(tool)
    merged = sim_panda.assemble_urdf(spec, visual=False)
    monkeypatch.setattr(sim_panda, "merge_fixed_links", lambda *a, **k: None)
    plain = sim_panda.assemble_urdf(spec, visual=False)
    (cm, bm), (cp, bp) = _loaded(merged), _loaded(plain)
    try:
        assert p.getNumJoints(bp, physicsClientId=cp) - p.getNumJoints(bm, physicsClientId=cm) == 1
        names = {p.getJointInfo(bm, j, physicsClientId=cm)[12].decode()
                 for j in range(p.getNumJoints(bm, physicsClientId=cm))}  # fmt: skip
        assert "csa_tool" not in names and "panda_hand" not in names and "csa_tcp" not in names
        n_dof = sum(
            p.getJointInfo(bm, j, physicsClientId=cm)[2] != p.JOINT_FIXED
            for j in range(p.getNumJoints(bm, physicsClientId=cm))
        )
        rng = np.random.default_rng(5)
        for _ in range(5):
            q = [*rng.uniform(PANDA_Q_MIN, PANDA_Q_MAX).tolist(), *[0.01] * (n_dof - 7)]
            dq = rng.normal(size=n_dof).tolist()
            zero = [0.0] * n_dof
            mm = np.array(p.calculateMassMatrix(bm, q, physicsClientId=cm))
            mp = np.array(p.calculateMassMatrix(bp, q, physicsClientId=cp))
            np.testing.assert_allclose(mm, mp, rtol=1e-9, atol=1e-12)
            gm = p.calculateInverseDynamics(bm, q, dq, zero, physicsClientId=cm)
            gp = p.calculateInverseDynamics(bp, q, dq, zero, physicsClientId=cp)
            np.testing.assert_allclose(gm, gp, rtol=1e-9, atol=1e-9)
    finally:
        p.disconnect(cm)
        p.disconnect(cp)


def test_merge_fixed_links_combines_inertia_and_moves_parts():
    """A child fixed 1 m up the parent's z and turned 90 deg about it: the merged link
    keeps the total mass, the joint centre of mass, the inertia about any point (here
    the parent's origin, summed part by part), the child's collision and its joints."""
    import xml.etree.ElementTree as ET

    root = ET.fromstring(
        '<robot><link name="a"><inertial><origin xyz="0 0 0"/><mass value="1"/>'
        '<inertia ixx="1" ixy="0" ixz="0" iyy="2" iyz="0" izz="3"/></inertial></link>'
        '<joint name="ab" type="fixed"><parent link="a"/><child link="b"/>'
        '<origin xyz="0 0 1" rpy="0 0 1.5707963267948966"/></joint>'
        '<link name="b"><inertial><origin xyz="1 0 0"/><mass value="2"/>'
        '<inertia ixx="0.1" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.3"/></inertial>'
        '<collision><origin xyz="1 0 0"/><geometry><sphere radius="0.1"/></geometry>'
        "</collision></link>"
        '<joint name="bc" type="revolute"><parent link="b"/><child link="c"/>'
        '<origin xyz="0 1 0"/><axis xyz="0 0 1"/></joint>'
        '<link name="c"><inertial><mass value="1"/>'
        '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link>'
        "</robot>"
    )
    sim_panda.merge_fixed_links(root, "a")
    assert [el.get("name") for el in root.findall("link")] == ["a", "c"]
    mass, com, inertia = sim_panda._inertial_of(root.find("link"))
    assert mass == 3.0
    np.testing.assert_allclose(com, [0.0, 2.0 / 3.0, 2.0 / 3.0], atol=1e-15)
    # about a's origin, part by part: a's own tensor; b's tensor turned 90 deg about z
    # (its x and y swap) plus its mass at (0, 1, 1)
    b_at = np.array([0.0, 1.0, 1.0])
    want = np.diag([1.0, 2.0, 3.0]) + np.diag([0.2, 0.1, 0.3])
    want += 2.0 * (b_at @ b_at * np.eye(3) - np.outer(b_at, b_at))
    got = inertia + mass * (com @ com * np.eye(3) - np.outer(com, com))
    np.testing.assert_allclose(got, want, atol=1e-12)
    col = root.find("link").find("collision")
    rot, pos = sim_panda._origin(col)
    np.testing.assert_allclose(pos, [0.0, 1.0, 1.0], atol=1e-15)
    np.testing.assert_allclose(rot @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    bc = root.find("joint")
    assert bc.get("name") == "bc" and bc.find("parent").get("link") == "a"
    np.testing.assert_allclose(sim_panda._origin(bc)[1], [-1.0, 0.0, 1.0], atol=1e-15)


def _random_tree(rng, bare_child: bool):
    """A URDF tree of a revolute joint, then a link with two fixed links below it
    (``b``, then ``b2``; ``b`` without ``<inertial>`` when ``bare_child``), then a
    revolute grandchild: every origin (joints, inertias, collisions) turned at random."""
    import xml.etree.ElementTree as ET

    def s(v):
        return " ".join(repr(float(x)) for x in v)

    def origin():
        return f'<origin xyz="{s(rng.normal(size=3) * 0.1)}" rpy="{s(rng.uniform(-3, 3, 3))}"/>'

    def inertial(mass):
        a = rng.normal(size=(3, 3))
        sym = a @ a.T * 0.01 + np.eye(3) * 0.002
        i = np.trace(sym) * np.eye(3) - sym  # principal moments obey the triangle rule
        return (
            f'<inertial>{origin()}<mass value="{mass}"/><inertia ixx="{i[0, 0]}" '
            f'ixy="{i[0, 1]}" ixz="{i[0, 2]}" iyy="{i[1, 1]}" iyz="{i[1, 2]}" '
            f'izz="{i[2, 2]}"/></inertial>'
        )

    def box():
        return f'<collision>{origin()}<geometry><box size="0.05 0.02 0.01"/></geometry></collision>'

    lim = '<limit lower="-3" upper="3" effort="1" velocity="1"/>'
    return ET.fromstring(
        f'<robot name="r"><link name="root">{inertial(1.0)}</link>'
        f'<joint name="j0" type="revolute"><parent link="root"/><child link="a"/>{origin()}'
        f'<axis xyz="0 0 1"/>{lim}</joint><link name="a">{inertial(0.5)}{box()}</link>'
        f'<joint name="ab" type="fixed"><parent link="a"/><child link="b"/>{origin()}</joint>'
        f'<link name="b">{"" if bare_child else inertial(0.7)}{box()}{box()}</link>'
        f'<joint name="bb2" type="fixed"><parent link="b"/><child link="b2"/>{origin()}</joint>'
        f'<link name="b2">{inertial(0.2)}{box()}</link>'
        f'<joint name="bc" type="revolute"><parent link="b2"/><child link="c"/>{origin()}'
        f'<axis xyz="0 1 0"/>{lim}</joint><link name="c">{inertial(0.3)}{box()}</link></robot>'
    )


def test_merge_fixed_links_keeps_turned_parts_in_place():
    """Random trees with every origin turned (joints, inertial frames, collisions), a
    chain of two fixed links, one without <inertial>, and a moving grandchild: merged,
    pybullet gives the same mass matrix and inverse dynamics, the same collision boxes
    at the same world poses, and the grandchild at the same pose as the tree as written.
    (A rotation composed in the wrong order, or an inertial frame's turn left out,
    moves the boxes by centimetres and the inertias by far more than the tolerances.)"""
    import copy
    import xml.etree.ElementTree as ET

    import pybullet as p

    def load(c, root):
        fd, path = tempfile.mkstemp(suffix=".urdf")
        os.write(fd, ET.tostring(root))
        os.close(fd)
        try:
            return p.loadURDF(path, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE,
                              physicsClientId=c)  # fmt: skip
        finally:
            os.unlink(path)

    def boxes(c, b):  # world pose (position, rotation matrix) of every collision shape
        out = []
        for j in range(-1, p.getNumJoints(b, physicsClientId=c)):
            if j == -1:
                lp, lq = p.getBasePositionAndOrientation(b, physicsClientId=c)
            else:
                lp, lq = p.getLinkState(b, j, computeForwardKinematics=1, physicsClientId=c)[:2]
            for d in p.getCollisionShapeData(b, j, physicsClientId=c):
                wp, wq = p.multiplyTransforms(lp, lq, d[5], d[6])
                out.append(np.r_[wp, p.getMatrixFromQuaternion(wq)])
        return np.array(sorted(out, key=lambda v: tuple(np.round(v, 4))))

    rng = np.random.default_rng(11)
    for trial in range(4):
        written = _random_tree(rng, bare_child=trial % 2 == 1)
        merged = copy.deepcopy(written)
        sim_panda.merge_fixed_links(merged, "a")
        assert [el.get("name") for el in merged.findall("link")] == ["root", "a", "c"]
        c0, c1 = p.connect(p.DIRECT), p.connect(p.DIRECT)
        try:
            b0, b1 = load(c0, written), load(c1, merged)
            for _ in range(3):
                q, dq = rng.uniform(-2, 2, 2).tolist(), rng.normal(size=2).tolist()
                for c, b, moving in ((c0, b0, (0, 3)), (c1, b1, (0, 1))):
                    for j, v in zip(moving, q, strict=True):
                        p.resetJointState(b, j, v, physicsClientId=c)
                m0 = np.array(p.calculateMassMatrix(b0, q, physicsClientId=c0))
                m1 = np.array(p.calculateMassMatrix(b1, q, physicsClientId=c1))
                np.testing.assert_allclose(m1, m0, rtol=1e-8, atol=1e-10)
                t0 = p.calculateInverseDynamics(b0, q, dq, [0.0, 0.0], physicsClientId=c0)
                t1 = p.calculateInverseDynamics(b1, q, dq, [0.0, 0.0], physicsClientId=c1)
                np.testing.assert_allclose(t1, t0, rtol=1e-8, atol=1e-10)
                # (pybullet's shape data and link states are single precision)
                np.testing.assert_allclose(boxes(c1, b1), boxes(c0, b0), atol=2e-6)
                g0 = p.getLinkState(b0, 3, computeForwardKinematics=1, physicsClientId=c0)
                g1 = p.getLinkState(b1, 1, computeForwardKinematics=1, physicsClientId=c1)
                np.testing.assert_allclose(g1[4], g0[4], atol=1e-9)
                np.testing.assert_allclose(
                    p.getMatrixFromQuaternion(g1[5]), p.getMatrixFromQuaternion(g0[5]), atol=1e-9
                )
        finally:
            p.disconnect(c0)
            p.disconnect(c1)


def test_urdf_rpy_round_trip_up_to_gimbal_lock():
    """_matrix_rpy inverts _rpy_matrix to rounding, pitches near +-90 deg included."""
    rng = np.random.default_rng(3)
    worst = 0.0
    for k in range(3000):
        a = rng.uniform(-np.pi, np.pi, 3)
        if k % 3 == 0:  # within 1e-13 to 1e-5 rad of gimbal lock, or on it
            a[1] = np.copysign(np.pi / 2, a[1]) - np.copysign(10 ** rng.uniform(-13, -5), a[1])
        if k % 100 == 0:
            a[1] = np.pi / 2
        r = sim_panda._rpy_matrix(a)
        worst = max(worst, float(np.abs(sim_panda._rpy_matrix(sim_panda._matrix_rpy(r)) - r).max()))
    assert worst < 1e-12


def test_tcp_offsets_follow_the_tool_table():
    for tool in ("gripper", "pad", "roller"):
        with Cell.create(tool) as cell:
            s = cell.measure()
            flange, _, _ = tcp_kinematics(s.q, np.eye(3), np.zeros(3))
            assert np.linalg.norm(s.tcp_pos - flange) == pytest.approx(
                np.linalg.norm(get_tool(tool).tcp_pos), abs=1e-7
            )
    with Cell.create("pad", tcp_pos=[0.0, 0.0, 0.2]) as cell:
        s = cell.measure()
        flange, _, _ = tcp_kinematics(s.q, np.eye(3), np.zeros(3))
        assert np.linalg.norm(s.tcp_pos - flange) == pytest.approx(0.2, abs=1e-7)


def test_home_is_inside_the_limits():
    q = ControllerConfig().q_home
    assert np.all(q > PANDA_Q_MIN + 0.05) and np.all(q < PANDA_Q_MAX - 0.05)


# --- free space -----------------------------------------------------------------------------
@pytest.mark.slow
def test_reaches_a_free_space_pose():
    with Cell.create("pad") as cell:
        s0 = cell.measure()
        target = s0.tcp_pos + np.array([0.12, -0.15, -0.1])
        rot = frame_from_normal_heading(
            np.array([0.3, 0.0, 1.0]) / np.hypot(0.3, 1.0), np.array([1.0, 0.3, 0.0])
        )
        quat = quat_from_matrix(rot)
        res, _ = run(cell, 2000, lambda k, s: cell.command_pose(target, quat))
        s = cell.measure()
        assert np.linalg.norm(s.tcp_pos - target) < 1e-3
        assert res[-1].rot_error < np.radians(1.0)
        assert not res[-1].limits.any
        assert np.linalg.norm(s.tcp_vel[:3]) < 1e-3 and np.linalg.norm(s.tcp_vel[3:]) < 1e-2


@pytest.mark.slow
def test_tracks_a_moving_target():
    with Cell.create("roller") as cell:
        c = cell.measure().tcp_pos + np.array([0.05, 0.0, -0.05])
        r, w = 0.08, 2.0  # m, rad/s: 0.16 m/s along a circle

        def target(t):
            return (
                c + r * np.array([np.cos(w * t), np.sin(w * t), 0.0]),
                r * w * np.array([-np.sin(w * t), np.cos(w * t), 0.0]),
            )

        cell.reset(ik_solve(cell, target(0.0)[0], DOWN))
        errs = []

        def cmd(k, s):
            pos, vel = target(s.t)
            errs.append(np.linalg.norm(pos - s.tcp_pos))
            return cell.command_pose(pos, DOWN, vel_ff=vel)

        run(cell, 3000, cmd)
        assert max(errs[500:]) < 1e-3  # feed-forward: sub-mm while moving


def test_unreachable_pose_raises():
    with Cell.create("pad") as cell:
        with pytest.raises(UnreachableError, match="shoulder"):
            cell.command_pose([1.5, 0.0, 0.3], DOWN)
        with pytest.raises(UnreachableError, match="shoulder"):
            ik_solve(cell, [0.0, 1.2, 0.3], DOWN)
        # inside the reach sphere, but pointing the tool up at the base is impossible
        with pytest.raises(UnreachableError, match="did not converge"):
            ik_solve(cell, [0.0, 0.0, -0.3], [0.0, 0.0, 0.0, 1.0])


def test_ik_solve_lands_the_tcp_and_respects_limits():
    with Cell.create("gripper") as cell:
        q = ik_solve(cell, [0.45, 0.2, 0.25], DOWN)
        assert np.all(q > PANDA_Q_MIN) and np.all(q < PANDA_Q_MAX)
        s = cell.reset(q)
        np.testing.assert_allclose(s.tcp_pos, [0.45, 0.2, 0.25], atol=2e-4)
        assert abs(s.tcp_quat @ DOWN) > np.cos(np.radians(0.1) / 2)


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="unknown tool"):
        Cell.create("hammer")
    with Cell.create("pad") as cell:
        with pytest.raises(ValueError, match="quat"):
            cell.command_pose([0.4, 0.0, 0.4], [0.0, 0.0, 0.0, 0.0])
        with pytest.raises(ValueError, match="pos"):
            cell.command_pose([0.4, 0.0], DOWN)
        with pytest.raises(ValueError, match="force_set"):
            cell.command_hybrid([0.4, 0.0, 0.4], DOWN, [0, 0, 1], -1.0)
        with pytest.raises(ValueError, match="outside"):
            cell.reset(PANDA_Q_MAX + 0.1)
        with pytest.raises(ValueError, match="faces"):
            cell.add_workpiece((np.zeros((3, 3)), np.array([[0, 1, 5]])))
        with pytest.raises(RuntimeError, match="no fingers"):
            cell.gripper(True)


def test_workpiece_from_an_stl_file(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    v, f = plate_mesh(4, 0.4)
    path = tmp_path / "plate.stl"
    trimesh.Trimesh(v, f).export(path)
    with Cell.create("pad", path, PLATE_POSE) as cell:
        assert len(cell.workpieces) == 1


def test_cell_state_is_immutable_and_reads_like_arrays():
    import dataclasses
    import pickle

    import pybullet as p

    with Cell.create("pad") as cell:
        s = cell.step()
        fields = (("q", 7), ("dq", 7), ("tau", 7), ("tcp_pos", 3), ("tcp_quat", 4),
                  ("tcp_vel", 6), ("wrench_world", 6))  # fmt: skip
        for (name, n), seq in zip(fields, s.sequences, strict=True):
            a = getattr(s, name)
            assert isinstance(a, np.ndarray) and a.shape == (n,) and a.dtype == float
            assert not a.flags.writeable
            with pytest.raises(ValueError, match="read-only"):
                a[0] = 1.0
            assert seq == a.tolist()
        assert s.q.tolist() == [
            x[0] for x in p.getJointStates(cell.robot.body, cell.robot.arm, physicsClientId=cell._c)
        ]
        assert s.normal_force([0.0, 0.0, 1.0]) == pytest.approx(s.wrench_world[2])
        with pytest.raises(dataclasses.FrozenInstanceError):
            s.values = np.zeros(7)
        with pytest.raises((AttributeError, TypeError)):  # (TypeError: CPython 3.11's slots)
            s.q = np.zeros(7)
        same = CellState.from_fields(s.t, *(x for x in s.sequences), s.limits)
        assert same.values.tobytes() == s.values.tobytes() and not same.values.flags.writeable
        with pytest.raises(ValueError, match=r"tcp_quat: expected shape \(4,\)"):
            CellState.from_fields(0.0, *s.sequences[:4], [1.0, 0.0, 0.0], *s.sequences[5:], None)
        again = pickle.loads(pickle.dumps(s))
        np.testing.assert_array_equal(again.q, s.q)
        assert again.limits == s.limits and again.t == s.t


# --- the controller's float kernels ---------------------------------------------------------
def _dls_reference(jac, twist, damping, null, mu=1e-3):
    """dls_velocity by its formula, with LAPACK solves."""
    a = jac @ jac.T
    x = np.linalg.solve(a + damping**2 * np.eye(6), twist)
    if null is None:
        return jac.T @ x
    xn = np.linalg.solve(a + mu**2 * np.eye(6), jac @ null)
    return jac.T @ (x - xn) + null


@pytest.mark.parametrize("rank", [6, 5, 3])
def test_dls_matches_lapack(rank):
    """The kernel's Cholesky solves against np.linalg.solve, also at singularities
    (rank-deficient Jacobians, where only the damping keeps the systems definite)."""
    rng = np.random.default_rng(rank)
    for _ in range(50):
        jac = rng.normal(size=(6, rank)) @ rng.normal(size=(rank, 7)) * rng.uniform(0.1, 2.0)
        twist, null = rng.normal(size=6), rng.normal(size=7)
        for damping in (0.05, 0.02):
            for z in (None, null):
                ref = _dls_reference(jac, twist, damping, z)
                got = dls_velocity(jac, twist, damping, z)
                np.testing.assert_allclose(got, ref, rtol=1e-7, atol=1e-9 * np.abs(ref).max())


def test_dls_refuses_a_system_that_is_not_definite():
    jac = np.zeros((6, 7))
    jac[0, 0] = 1.0  # rank 1: without damping J J^T is singular
    twist = np.array([0.3, 1.0, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="not positive definite"):
        dls_velocity(jac, twist, 0.0)
    np.testing.assert_allclose(dls_velocity(jac, twist, 1e-6)[0], 0.3, rtol=1e-9)


def test_twists_follow_the_control_law():
    """kernel.twist_into against the law of its docstring: free space, v = kp e + v_ff;
    on a surface the normal component is the admittance velocity plus the feed-forward's,
    the tangential one the position term's; w as in free space; and the clips."""
    cfg = ControllerConfig()
    params = controller_tables(cfg, 1e-3, 1.0, np.zeros(3))[0]
    pos, cmd = np.array([0.4, 0.1, 0.3]), np.array([0.41, 0.09, 0.28])
    quat = quat_from_matrix(frame_from_normal_heading(np.array([0.0, 0.6, 0.8]), np.ones(3)))
    ff = np.array([0.01, -0.02, 0.03, 0.1, 0.0, -0.1])
    n = np.array([0.0, 0.6, 0.8])
    free, hyb = np.empty(6), np.empty(6)
    K.twist_into(free, False, cmd, quat, n, np.nan, 0.0, ff, 6, pos, DOWN, params)
    K.twist_into(hyb, True, cmd, quat, n, 7.0, 10.0, ff, 6, pos, DOWN, params)
    np.testing.assert_allclose(free[:3], cfg.kp_pos * (cmd - pos) + ff[:3], rtol=1e-12)
    rot = cfg.kp_rot * np.asarray(K.rotvec_error(*quat, *DOWN)) + ff[3:]
    assert np.linalg.norm(rot) > cfg.cart_w_max  # the angular clip binds here
    np.testing.assert_allclose(free[3:], rot * cfg.cart_w_max / np.linalg.norm(rot), rtol=1e-12)
    np.testing.assert_array_equal(hyb[3:], free[3:])
    assert hyb[:3] @ n == pytest.approx(-cfg.k_f * 3.0 + ff[:3] @ n, rel=1e-12)
    tangent = free[:3] - ff[:3] - (free[:3] - ff[:3]) @ n * n
    np.testing.assert_allclose(hyb[:3] - hyb[:3] @ n * n, tangent + ff[:3] - ff[:3] @ n * n,
                               atol=1e-15)  # fmt: skip
    # a far target: the linear clip
    K.twist_into(free, False, cmd + 10.0, DOWN, n, np.nan, 0.0, ff, 0, pos, DOWN, params)
    assert np.linalg.norm(free[:3]) == pytest.approx(cfg.cart_v_max, rel=1e-12)
    np.testing.assert_array_equal(free[3:], 0.0)


# --- limits -----------------------------------------------------------------------------------
def test_limiter_never_lets_a_joint_cross_its_limits():
    """Kinematic property test: random desired velocities, integrated exactly."""
    rng = np.random.default_rng(0)
    cfg = ControllerConfig()
    dt = 1e-3
    lim = JointLimiter(cfg, dt)
    for _trial in range(20):
        q = rng.uniform(PANDA_Q_MIN + 0.02, PANDA_Q_MAX - 0.02)
        dq = np.zeros(7)
        push = rng.choice([-1.0, 1.0], 7) * 50.0  # far beyond the velocity limits
        for k in range(800):
            if k % 200 == 0:
                push = -push if rng.random() < 0.5 else push
            new, flags = lim(push + rng.normal(0.0, 5.0, 7), q, dq)
            assert np.all(np.abs(new) <= PANDA_DQ_MAX + 1e-12)
            assert np.all(np.abs(new - dq) <= PANDA_DDQ_MAX * dt + 1e-12)
            assert flags.velocity or flags.position or flags.acceleration
            dq = new
            q = q + dq * dt
            assert np.all(q >= PANDA_Q_MIN) and np.all(q <= PANDA_Q_MAX)


def test_limiter_leaves_small_commands_alone():
    lim = JointLimiter(ControllerConfig(), 1e-3)
    q = ControllerConfig().q_home
    dq, flags = lim(np.full(7, 0.001), q, np.zeros(7))
    np.testing.assert_array_equal(dq, np.full(7, 0.001))
    assert not flags.any


@pytest.mark.slow
def test_joint_limits_hold_when_the_target_needs_more():
    """Joint 7 starts 0.05 rad below its limit; the target needs it 1 rad beyond."""
    with Cell.create("pad") as cell:
        cfg = cell.config
        q0 = cfg.q_home.copy()
        q0[6] = PANDA_Q_MAX[6] - 0.05
        beyond = q0.copy()
        beyond[6] += 1.0
        rot, pos = sim_panda.tcp_transform(get_tool("pad"))
        target, r, _ = tcp_kinematics(beyond, rot, pos)
        cell.reset(q0)
        _, log = run(cell, 1500, lambda k, s: cell.command_pose(target, quat_from_matrix(r)))
        assert any(f.position for f in log.flags)
        q = np.array(log.q)
        assert q[:, 6].max() <= PANDA_Q_MAX[6] - cfg.q_margin + 1e-4


def test_velocity_and_acceleration_limits_bind_with_aggressive_gains():
    cfg = ControllerConfig(kp_pos=200.0, kp_rot=200.0, cart_v_max=1.7, cart_w_max=2.5)
    with Cell.create("pad", config=cfg) as cell:
        s0 = cell.measure()
        target = s0.tcp_pos + np.array([0.0, 0.4, -0.2])
        _, log = run(cell, 400, lambda k, s: cell.command_pose(target, s0.tcp_quat))
        assert any(f.acceleration for f in log.flags)
        assert any(f.velocity for f in log.flags)


# --- force sensing ----------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("tool", ["gripper", "pad", "roller"])
def test_ft_reads_zero_for_a_free_tool(tool):
    with Cell.create(tool) as cell:
        tilted = quat_from_matrix(
            frame_from_normal_heading(
                np.array([0.5, -0.3, 0.8]) / np.linalg.norm([0.5, -0.3, 0.8]),
                np.array([1.0, 0.0, 0.0]),
            )
        )
        for quat in (cell.measure().tcp_quat, tilted):
            pos = cell.measure().tcp_pos
            run(cell, 1500, lambda k, s, pos=pos, quat=quat: cell.command_pose(pos, quat))
            w = cell.measure().wrench_world
            assert np.linalg.norm(w[:3]) < 0.05, w  # N; the gripper's fingers settle a bit
            assert np.linalg.norm(w[3:]) < 0.03, w  # N m


def test_ft_measures_an_applied_force_in_the_world_frame():
    import pybullet as p

    with Cell.create("pad") as cell:
        s = cell.measure()
        pos, quat = s.tcp_pos.copy(), s.tcp_quat.copy()
        force = np.array([3.0, -2.0, 5.0])
        lever = np.array([0.0, 0.02, 0.0])
        holder = cell.robot.flange_joint  # the flange link: the pad's holder is merged in
        for _ in range(300):
            cell.command_pose(pos, quat)
            p.applyExternalForce(
                cell.robot.body,
                holder,
                force.tolist(),
                (cell.measure().tcp_pos + lever).tolist(),
                p.WORLD_FRAME,
                physicsClientId=cell.world.client,
            )
            s = cell.step()
        np.testing.assert_allclose(s.wrench_world[:3], force, atol=0.05)
        np.testing.assert_allclose(s.wrench_world[3:], np.cross(lever, force), atol=0.01)
        assert s.normal_force([0.0, 0.0, -1.0]) == pytest.approx(-5.0, abs=0.05)


# --- hybrid control on surfaces --------------------------------------------------------------
@pytest.mark.slow
def test_pad_holds_10N_on_a_plate_while_sliding(pad_cell):
    cell = pad_cell
    start_on_plate(cell)
    f_set, v = 10.0, 0.05

    def cmd(k, s):
        t = s.t
        x = 0.5 + (v * (t - 1.0) if t > 1.0 else 0.0)
        ff = np.array([v, 0.0, 0.0]) if t > 1.0 else None
        return cell.command_hybrid(
            [x, 0.02 * (t > 1.0), 0.3], DOWN, [0.0, 0.0, 1.0], f_set, vel_ff=ff
        )

    res, log = run(cell, 4000, cmd)
    force = np.array([r.force for r in res])
    onloaded = np.array([r.onloaded for r in res])
    k_on = int(np.argmax(onloaded))
    assert 0 < k_on < 400  # the on-loading gate opens: force passed 5 N
    assert np.all(np.abs(force[700:] - f_set) < 1.0), (force[700:].min(), force[700:].max())
    s = cell.measure()
    assert s.tcp_pos[0] == pytest.approx(0.5 + v * (s.t - 1.0), abs=2e-3)
    assert s.tcp_pos[1] == pytest.approx(0.02, abs=1e-3)
    # on the surface: the TCP is the pad tip at rest, 0.5 mm spring travel at 10 N
    assert abs(s.tcp_pos[2] - PLATE_TOP) < 2e-3
    assert s.normal_force([0.0, 0.0, 1.0]) == pytest.approx(f_set, abs=1.0)
    # across the tool axis the pad is sprung too: sliding, the friction (0.3 of 10 N)
    # holds it back against the motion by about mu N / k on its lateral springs
    tool = cell.tool
    assert len(cell.robot.springs) == 3 and tool.lateral_stiffness > 0.0
    (x_lat, _), (y_lat, _) = cell._spring_state[1], cell._spring_state[2]
    lag = matrix_from_quat(s.tcp_quat)[:, :2] @ np.array([x_lat, y_lat])
    want = tool.lateral_friction * f_set / tool.lateral_stiffness
    assert np.linalg.norm(lag) == pytest.approx(want, rel=0.3)
    assert lag[0] < -0.8 * want


def test_the_tools_damper_relaxes_toward_c_v():
    """The pad's and the roller's damper acts through a spring in series: after a jump of
    the contact element's velocity to v, its force approaches c v by the exact first-order
    step, (1 - e^(-dt / tau)) of the gap a tick, rather than jumping to it; with
    ``spring_relaxation=0`` it is c v at once."""
    import dataclasses

    from csa_cli.sim.tools import get_tool

    for name in ("pad", "roller"):
        tool = get_tool(name)
        c, tau, v = tool.spring_damping, tool.spring_relaxation, 0.05
        assert c > 0.0 and tau > 0.0
        for spec, gain in ((tool, -math.expm1(-1e-3 / tau)),
                           (dataclasses.replace(tool, spring_relaxation=0.0), 1.0)):  # fmt: skip
            with Cell.create(spec) as cell:
                forces = []
                for _ in range(6):
                    # (the spring joint's state as the cell read it)
                    cell._spring_state[0] = (0.0, v)
                    cell.physics_step()
                    forces.append(cell._damper[0])
            k = np.arange(1, 7)
            np.testing.assert_allclose(forces, c * v * (1.0 - (1.0 - gain) ** k), rtol=1e-12)
            if gain < 1.0:
                assert forces[0] < 0.35 * c * v  # a fraction of the plain damper's step
        for bad in (-1e-3, math.nan, math.inf):
            with pytest.raises(ValueError, match="spring_relaxation"):
                dataclasses.replace(tool, spring_relaxation=bad)


@pytest.mark.slow
def test_roller_follows_a_curved_patch_at_constant_force():
    radius, apex = 0.4, np.array([0.5, 0.0, 0.15])
    with Cell.create("roller", arc_mesh(radius), (apex, [0, 0, 0, 1])) as cell:
        centre = apex - [0.0, 0.0, radius]

        def on_arc(theta):
            n = np.array([np.sin(theta), 0.0, np.cos(theta)])
            quat = quat_from_matrix(frame_from_normal_heading(n, np.array([1.0, 0.0, 0.0])))
            return centre + radius * n, n, quat

        p0, n0, q0 = on_arc(-0.2)
        cell.reset(ik_solve(cell, p0 + 0.002 * n0, q0))
        omega = 0.12  # rad/s: 4.8 cm/s along the arc
        force, gap = [], []

        def cmd(k, s):
            th = -0.2 + omega * max(s.t - 0.8, 0.0)
            pos, n, quat = on_arc(th)
            tangent = np.array([np.cos(th), 0.0, -np.sin(th)])
            ff = radius * omega * tangent if s.t > 0.8 else None
            r = cell.command_hybrid(pos, quat, n, 8.0, vel_ff=ff)
            force.append(r.force)
            gap.append(np.linalg.norm(s.tcp_pos - centre) - radius)
            return r

        res, _ = run(cell, 4000, cmd)
        force = np.array(force)
        # faceted arc (2.25 deg facets) and a turning normal: +-1.5 N around 8 N
        assert np.all(np.abs(force[800:] - 8.0) < 1.5), (force[800:].min(), force[800:].max())
        assert np.all(np.abs(gap[800:]) < 2e-3)  # on the surface (0.4 mm spring travel)
        assert max(r.pos_error for r in res[1000:]) < 2e-3  # tangential tracking
        assert max(r.rot_error for r in res[1000:]) < np.radians(1.0)


# --- gripper and rivets ----------------------------------------------------------------------
@pytest.mark.slow
def test_gripper_picks_a_rivet_and_lets_it_go():
    with Cell.create("gripper", plate_mesh(4, 0.4), PLATE_POSE) as cell:
        rivet_pos = np.array([0.5, 0.0, PLATE_TOP + 0.01])
        rivet = cell.add_rivet(rivet_pos)
        cell.reset(ik_solve(cell, rivet_pos + [0.0, 0.0, 0.05], DOWN))
        assert cell.gripper(True) is None  # nothing within reach: fingers close on air
        cell.gripper(False)
        run(
            cell,
            1300,
            lambda k, s: cell.command_pose(rivet_pos + [0, 0, max(0.05 - 5e-5 * k, 0.0)], DOWN),
        )
        assert cell.gripper(True) == rivet
        assert cell.grasped == rivet
        lift = rivet_pos + [0.05, 0.0, 0.1]
        run(cell, 1500, lambda k, s: cell.command_pose(lift, DOWN))
        pos, _ = cell.body_pose(rivet)
        np.testing.assert_allclose(pos, lift, atol=3e-3)
        cell.gripper(False)
        run(cell, 600, lambda k, s: cell.command_pose(lift, DOWN))
        pos, _ = cell.body_pose(rivet)
        assert cell.grasped is None
        assert pos[2] == pytest.approx(PLATE_TOP + 0.01, abs=2e-3)  # fell back on the plate
        cell.reset()
        np.testing.assert_allclose(cell.body_pose(rivet)[0], rivet_pos)


# --- determinism ------------------------------------------------------------------------------
def _sliding_run(cell: Cell, n: int = 700) -> np.ndarray:
    start_on_plate(cell, gap=0.0005)
    out = []
    for k in range(n):
        x = 0.5 + 0.04 * np.sin(3e-3 * k)
        cell.command_hybrid([x, 0.01, 0.1], DOWN, [0.0, 0.0, 1.0], 10.0)
        s = cell.step()
        out.append(np.concatenate((s.q, s.dq, s.wrench_world)))
    return np.array(out)


@pytest.mark.slow
def test_identical_commands_give_bit_identical_runs(pad_cell):
    first = _sliding_run(pad_cell)
    again = _sliding_run(pad_cell)  # same cell, after a reset from a run in contact
    with Cell.create("pad", plate_mesh(), PLATE_POSE) as other:
        fresh = _sliding_run(other)
    assert first[-1, 14:17] @ [0, 0, 1] > 5.0  # really in contact
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, fresh)


@pytest.mark.slow
def test_runs_in_separate_processes_are_bit_identical(pad_cell):
    code = (
        "import sys, numpy as np; sys.path.insert(0, 'tests');"
        "import test_sim as t; from csa_cli.sim import Cell;"
        "c = Cell.create('pad', t.plate_mesh(), t.PLATE_POSE);"
        "sys.stdout.write(t._sliding_run(c).tobytes().hex())"
    )
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=str(__import__("pathlib").Path(__file__).parents[1]),
    )
    other = np.frombuffer(bytes.fromhex(out.stdout), dtype=float).reshape(-1, 20)
    np.testing.assert_array_equal(_sliding_run(pad_cell), other)


# --- packaging --------------------------------------------------------------------------------
def test_importing_csa_core_does_not_import_pybullet():
    code = (
        "import sys, csa_cli, csa_cli.core.constants, csa_cli.core.frames;"
        "print('pybullet' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_send_is_command_pose_and_hybrid_without_their_result(pad_cell):
    """Cell.send (the run loop's path) gives what command_pose / command_hybrid give:
    the same limit flags, errors and force, and the same next states (so the same joint
    commands), on the same cell from the same reset; its inputs may be lists (checked,
    converted), and a wrong shape or a negative force set-point is refused."""
    cell = pad_cell
    q0 = start_on_plate(cell)  # (once: the IK starts from the arm's pose)

    def drive(send: bool):
        cell.reset(q0)
        out = []
        for k in range(300):
            x = [0.5 + 1e-4 * k, 0.0, 0.3]
            hybrid = k >= 100
            ff = np.array([0.1, 0.0, 0.0]) if k % 2 else None
            if send:
                bits, pe, re, f = cell.send(hybrid, x, DOWN, [0.0, 0.0, 1.0], 10.0, ff)
                res = (LIMIT_FLAGS[bits], pe, re, f)
            elif hybrid:
                r = cell.command_hybrid(x, DOWN, [0.0, 0.0, 1.0], 10.0, vel_ff=ff)
                res = (r.limits, r.pos_error, r.rot_error, r.force)
            else:
                r = cell.command_pose(x, DOWN, vel_ff=ff)
                res = (r.limits, r.pos_error, r.rot_error, math.nan)
            s = cell.step()  # (the reset's state holds the last run's torques: not compared)
            out.append((*res[:3], repr(res[3]), s.values.tobytes(), s.limits))
        return out

    assert drive(True) == drive(False)
    with pytest.raises(ValueError, match="pos: expected shape"):
        cell.send(False, [0.5, 0.0], DOWN, None, 0.0, None)
    with pytest.raises(ValueError, match="force_set"):
        cell.send(True, [0.5, 0.0, 0.3], DOWN, [0.0, 0.0, 1.0], -1.0, None)
