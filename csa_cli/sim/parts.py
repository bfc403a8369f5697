"""The cell's scene beyond the robot: work pieces, fixtures, rivets, and the gripper's grasp.

Rivets (gripper tool): the fingers are driven in position control but never push a
part (a part's collision group excludes the tool). :meth:`Parts.grasp` attaches the
nearest registered rivet whose centre lies within ``grasp_tol`` of the TCP with a
fixed constraint at its current relative pose (no jump) and closes the fingers onto
its diameter; :meth:`Parts.release` removes the constraint. This is robust at 1 ms
where friction grasps of a 6 mm cylinder are not, and the part still collides with
work pieces and other parts, so an insertion meets the surface.
"""

from __future__ import annotations

import numpy as np
import pybullet as p

from csa_cli.sim.panda import LoadedPanda
from csa_cli.sim.records import check_vector
from csa_cli.sim.tools import ToolSpec
from csa_cli.sim.world import GROUP_WORKPIECE, World

#: Default rivet (paper: 6.35 mm rivets): diameter, length (m), mass (kg).
RIVET_DIAMETER = 0.00635
RIVET_LENGTH = 0.02
RIVET_MASS = 0.005


class Parts:
    """Work pieces, fixtures and rivets of one cell, and the rivet the gripper holds.

    Parameters
    ----------
    world : World
    robot : LoadedPanda
    tool : ToolSpec
    """

    def __init__(self, world: World, robot: LoadedPanda, tool: ToolSpec):
        self.world = world
        self.robot = robot
        self.tool = tool
        self._c = world.client
        #: body ids of the static work-piece meshes
        self.workpieces: list[int] = []
        #: rivet body -> (start position (3,), start quaternion (4,), diameter m)
        self.rivets: dict[int, tuple[np.ndarray, np.ndarray, float]] = {}
        self._grasp: tuple[int, int] | None = None  # (constraint id, body)

    def add_workpiece(self, mesh, pos=None, quat=None) -> int:
        """Add a static concave mesh (path or (vertices, faces)) at a pose; returns body id."""
        pos = np.zeros(3) if pos is None else check_vector(pos, 3, "workpiece position")
        quat = (
            np.array([0.0, 0.0, 0.0, 1.0])
            if quat is None
            else check_vector(quat, 4, "workpiece quat", "unit")
        )
        body = self.world.add_mesh(mesh, pos, quat)
        self.workpieces.append(body)
        return body

    def add_box(self, center, half_extents, quat=(0.0, 0.0, 0.0, 1.0)) -> int:
        """Add a static box (a fixture such as the rivet holder); returns its body id.

        It collides like a work piece (with the tool and with parts).
        """
        c = self._c
        ext = check_vector(half_extents, 3, "box half extents").tolist()
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=ext, physicsClientId=c)
        vis = -1
        if self.world.gui:
            vis = p.createVisualShape(
                p.GEOM_BOX, halfExtents=ext, rgbaColor=[0.3, 0.3, 0.35, 1.0], physicsClientId=c
            )
        body = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=col,
            baseVisualShapeIndex=vis,
            basePosition=check_vector(center, 3, "box centre").tolist(),
            baseOrientation=check_vector(quat, 4, "box quat", "unit").tolist(),
            physicsClientId=c,
        )
        self.world.set_group(body, -1, GROUP_WORKPIECE)
        return body

    def add_rivet(self, pos, quat, diameter: float, length: float, mass: float) -> int:
        """Add a graspable rivet (cylinder, axis = its z) at a pose; returns its body id.

        :meth:`reset` puts it back at this pose.
        """
        pos = check_vector(pos, 3, "rivet position")
        quat = check_vector(quat, 4, "rivet quat", "unit")
        if not (diameter > 0 and length > 0 and mass > 0):
            raise ValueError("rivet: diameter, length and mass must be > 0")
        body = self.world.add_cylinder(diameter / 2, length, mass, pos, quat)
        self.rivets[body] = (pos, quat, diameter)
        return body

    @property
    def grasped(self) -> int | None:
        """Body id of the rivet held by the gripper, or None."""
        return None if self._grasp is None else self._grasp[1]

    def set_fingers(self, target: float) -> None:
        """Drive the fingers (if any) toward an opening ``target``, m."""
        for j in self.robot.fingers:
            p.setJointMotorControl2(
                self.robot.body,
                j,
                p.POSITION_CONTROL,
                targetPosition=target,
                force=20.0,
                maxVelocity=0.2,
                physicsClientId=self._c,
            )

    def release(self) -> None:
        """Let go of the held rivet, if any (the fingers are not moved)."""
        if self._grasp is not None:
            p.removeConstraint(self._grasp[0], physicsClientId=self._c)
            self._grasp = None

    def grasp(self, tcp_pos: np.ndarray, grasp_tol: float) -> int | None:
        """Hold the nearest rivet within ``grasp_tol`` m of ``tcp_pos`` (3,) and close
        the fingers onto it (or fully, if there is none); returns its body id or None.
        The held rivet again if one is held."""
        if self._grasp is not None:
            return self._grasp[1]
        c, r = self._c, self.robot
        best, best_d = None, float(grasp_tol)
        for body, (_, _, diam) in self.rivets.items():
            bpos, _ = self.world.body_pose(body)
            d = float(np.linalg.norm(bpos - tcp_pos))
            if d <= best_d:
                best, best_d = (body, diam), d
        if best is None:
            self.set_fingers(0.0)
            return None
        body, diam = best
        hand = r.flange_joint  # the flange link, the hand merged into it (panda.py)
        hs = p.getLinkState(r.body, hand, computeForwardKinematics=1, physicsClientId=c)
        bpos, bquat = p.getBasePositionAndOrientation(body, physicsClientId=c)
        inv_pos, inv_quat = p.invertTransform(hs[0], hs[1])
        rel_pos, rel_quat = p.multiplyTransforms(inv_pos, inv_quat, bpos, bquat)
        cid = p.createConstraint(
            r.body,
            hand,
            body,
            -1,
            p.JOINT_FIXED,
            [0, 0, 0],
            parentFramePosition=rel_pos,
            childFramePosition=[0, 0, 0],
            parentFrameOrientation=rel_quat,
            physicsClientId=c,
        )
        p.changeConstraint(cid, maxForce=100.0, physicsClientId=c)
        self._grasp = (cid, body)
        self.set_fingers(diam / 2)
        return body

    def reset_fingers(self) -> None:
        """The fingers open and at rest (joint states; the motors are set apart)."""
        for j in self.robot.fingers:
            p.resetJointState(
                self.robot.body, j, self.tool.finger_max, 0.0, physicsClientId=self._c
            )

    def reset_rivets(self) -> None:
        """Every rivet back at its start pose, at rest."""
        c = self._c
        for body, (pos, quat, _) in self.rivets.items():
            p.resetBasePositionAndOrientation(body, pos.tolist(), quat.tolist(), physicsClientId=c)
            p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0], physicsClientId=c)
