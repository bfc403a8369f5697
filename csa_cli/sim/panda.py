"""The Franka Emika Panda: URDF assembly with a tool, its kinematic chain and reach.

The arm is ``franka_panda/panda.urdf`` from ``pybullet_data`` (links 0-7 and the
flange link ``panda_link8``), re-assembled at load time with

* the hand, fingers and grasp target removed and one tool of :mod:`csa_cli.sim.tools`
  mounted on the flange instead (the gripper tool puts a simplified hand back);
* the tool's fixed links merged into the flange link (:func:`merge_fixed_links`): one
  rigid body, its inertia combined, the same physics with fewer multibody links (each
  fixed link adds to Bullet's work every step). The TCP (``csa_tcp``) is a frame, not
  a link: the cell computes its pose, twist and Jacobian from the kinematic chain in
  :mod:`csa_cli.sim.kinematics`; tests check them against
  pybullet's flange link (``getLinkState``) carried to the TCP, and against
  ``calculateJacobian`` at the TCP point (``LoadedPanda.tcp_local``);
* the arm links' collision meshes dropped (only the tool collides, see
  :mod:`csa_cli.sim.world`); ``arm_collision=True`` keeps them;
* mesh paths made absolute, so the assembled file can live in a temporary directory.

Inertias are taken from the file (``URDF_USE_INERTIA_FROM_FILE``): without collision
shapes pybullet could not compute them. The chain's joint origins (:func:`_arm_chain`)
feed :mod:`csa_cli.sim.kinematics`, the one source of the arm's kinematics (the
controller, the read-out and :func:`csa_cli.sim.ik.ik_solve` all compute on it).

Joint order is always the seven arm joints ``panda_joint1..7``; other movable joints
(fingers, the tools' spring joints) are never commanded by the arm controller.
"""

from __future__ import annotations

import os
import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pybullet_data

from csa_cli.sim.tools import ToolSpec

#: Home configuration (rad): elbow up, flange pointing down; inside every FCI limit.
PANDA_Q_HOME = np.array([0.0, -np.pi / 4, 0.0, -3.0 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
#: Arm joint names in control order.
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
#: Name of the fixed joint between joint 7 and the flange: the F/T sensor's place.
FLANGE_JOINT = "panda_joint8"
#: Name of the flange link (the sensor frame and the tools' mounting frame).
FLANGE_LINK = "panda_link8"
#: Name of the TCP frame (the last of Cell.link_names; a frame, not a pybullet link).
TCP_LINK = "csa_tcp"

_PANDA_DIR = os.path.join(pybullet_data.getDataPath(), "franka_panda")
_PANDA_URDF = os.path.join(_PANDA_DIR, "panda.urdf")
_HAND_PARTS = {"panda_hand", "panda_leftfinger", "panda_rightfinger", "panda_grasptarget"}


def _rpy_matrix(rpy) -> np.ndarray:
    """URDF fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


@lru_cache(maxsize=1)
def _arm_chain() -> tuple[tuple[np.ndarray, np.ndarray], ...]:
    """Joint origins (R, p) of panda_joint1..8 read from the stock URDF (joint 8 fixed)."""
    root = ET.parse(_PANDA_URDF).getroot()
    joints = {j.get("name"): j for j in root.findall("joint")}
    chain = []
    for name in (*ARM_JOINTS, FLANGE_JOINT):
        origin = joints[name].find("origin")
        xyz = np.array([float(v) for v in origin.get("xyz").split()])
        rpy = np.array([float(v) for v in origin.get("rpy").split()])
        chain.append((_rpy_matrix(rpy), xyz))
    return tuple(chain)


def tcp_transform(tool: ToolSpec, tcp_pos=None) -> tuple[np.ndarray, np.ndarray]:
    """Rotation (3, 3) and position (3,) of the TCP in the flange frame."""
    pos = tool.tcp_pos if tcp_pos is None else np.asarray(tcp_pos, dtype=float)
    return _rpy_matrix(tool.tcp_rpy), pos


def reach_radius(tcp_pos: np.ndarray) -> float:
    """Upper bound (m) on the distance from the shoulder (:data:`SHOULDER`) to the TCP.

    Triangle inequality over shoulder -> joint 4 -> joint 6 -> TCP (the joint origins
    between them lie on the previous axes); the last leg is maximised over joint 7's
    rotation. Targets farther away cannot be reached.
    """
    chain = _arm_chain()
    upper = np.linalg.norm(chain[2][1] + chain[2][0] @ chain[3][1])
    fore = np.linalg.norm(chain[4][1])
    a = chain[6][0].T @ chain[6][1]  # joint 6 -> 7 offset in joint 7's frame
    b = chain[7][1] + np.asarray(tcp_pos, dtype=float)  # flange + TCP, rotates with q7
    last = np.hypot(np.hypot(*a[:2]) + np.hypot(*b[:2]), a[2] + b[2])
    return float(upper + fore + last)


#: Shoulder point (joint 1 and 2 axes cross here), world frame.
SHOULDER = np.array([0.0, 0.0, 0.333])


@dataclass(frozen=True)
class LoadedPanda:
    """Body and joint indices of a loaded Panda with its tool (pybullet ids)."""

    body: int
    arm: tuple[int, ...]
    flange_joint: int
    #: the TCP point in the flange link's frame: pybullet's
    #: ``calculateJacobian(body, flange_joint, tcp_local, ...)`` is the TCP's Jacobian
    tcp_local: tuple[float, float, float]
    tool_links: tuple[int, ...]
    arm_links: tuple[int, ...]
    fingers: tuple[int, ...]
    #: the tool's sprung joints (ToolSpec.springs): the spring joint first
    springs: tuple[int, ...]
    n_dof: int
    #: position of each arm joint within the all-DOF vector calculateJacobian expects
    dof_of_arm: tuple[int, ...]


def _matrix_rpy(r: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw of a rotation matrix (the inverse of :func:`_rpy_matrix`)."""
    # the yaw first, then pitch and roll from Rz(yaw)^T r = Ry(pitch) Rx(roll): exact to
    # rounding right up to +-90 deg of pitch (at it, yaw 0 and the roll takes the turn)
    yaw = float(np.arctan2(r[1, 0], r[0, 0]))
    cy, sy = np.cos(yaw), np.sin(yaw)
    pitch = np.arctan2(-r[2, 0], cy * r[0, 0] + sy * r[1, 0])
    roll = np.arctan2(sy * r[0, 2] - cy * r[1, 2], cy * r[1, 1] - sy * r[0, 1])
    return np.array([roll, pitch, yaw]) + 0.0  # (-0.0 written as 0.0)


def _origin(el) -> tuple[np.ndarray, np.ndarray]:
    """(R, p) of an element's ``<origin>`` (identity where it has none)."""
    o = el.find("origin") if el is not None else None
    if o is None:
        return np.eye(3), np.zeros(3)
    xyz = np.array([float(v) for v in o.get("xyz", "0 0 0").split()])
    rpy = np.array([float(v) for v in o.get("rpy", "0 0 0").split()])
    return _rpy_matrix(rpy), xyz


def _set_origin(el, rot: np.ndarray, pos: np.ndarray) -> None:
    o = el.find("origin")
    if o is None:
        o = ET.Element("origin")
        el.insert(0, o)
    o.set("xyz", " ".join(repr(float(v)) for v in pos))
    o.set("rpy", " ".join(repr(float(v)) for v in _matrix_rpy(rot)))


def _inertial_of(link) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass, centre of mass, inertia tensor about it) of a link, in the link frame."""
    el = link.find("inertial")
    if el is None:  # what pybullet gives a link without one (it warns so): 1 kg, I = 1
        return 1.0, np.zeros(3), np.eye(3)
    rot, com = _origin(el)
    mass = float(el.find("mass").get("value"))
    i = el.find("inertia")
    v = {k: float(i.get(k, "0")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    tensor = np.array(
        [
            [v["ixx"], v["ixy"], v["ixz"]],
            [v["ixy"], v["iyy"], v["iyz"]],
            [v["ixz"], v["iyz"], v["izz"]],
        ]
    )
    return mass, com, rot @ tensor @ rot.T


def _combined_inertial(parts) -> ET.Element:
    """The ``<inertial>`` of rigidly joined (mass, com, tensor) parts, one frame."""
    total = sum(m for m, _c, _i in parts)
    if total > 0.0:
        com = sum(m * c for m, c, _i in parts) / total
    else:
        com = parts[0][1]
    tensor = np.zeros((3, 3))
    for m, c, inertia in parts:
        d = c - com
        tensor += inertia + m * (float(d @ d) * np.eye(3) - np.outer(d, d))
    el = ET.Element("inertial")
    ET.SubElement(el, "origin", xyz=" ".join(repr(float(v)) for v in com), rpy="0 0 0")
    ET.SubElement(el, "mass", value=repr(float(total)))
    ET.SubElement(
        el,
        "inertia",
        {
            k: repr(float(tensor[a, b]))
            for k, (a, b) in {
                "ixx": (0, 0), "ixy": (0, 1), "ixz": (0, 2),
                "iyy": (1, 1), "iyz": (1, 2), "izz": (2, 2),
            }.items()
        },
    )  # fmt: skip
    return el


def merge_fixed_links(root, base: str, keep: frozenset = frozenset()) -> None:
    """Merge, in place, every link below the link ``base`` (at any depth, also below
    moving joints) that hangs from its parent by a ``fixed`` joint into that parent:
    its inertia combined with the parent's (parallel axis theorem, one tensor about the
    joint centre of mass; a link without ``<inertial>`` counts as pybullet loads it,
    1 kg with a unit inertia), its visuals and collisions and the joints it parents
    moved into the parent's frame. Joints named in ``keep`` stay. What Bullet simulates
    is the same rigid bodies with fewer links.
    """
    links = {el.get("name"): el for el in root.findall("link")}
    while True:
        below = {base}  # base and the links hanging from it
        grew = True
        while grew:
            grew = False
            for j in root.findall("joint"):
                if (
                    j.find("parent").get("link") in below
                    and j.find("child").get("link") not in below
                ):
                    below.add(j.find("child").get("link"))
                    grew = True
        joint = next(
            (
                j
                for j in root.findall("joint")
                if j.get("type") == "fixed"
                and j.get("name") not in keep
                and j.find("parent").get("link") in below
            ),
            None,
        )
        if joint is None:
            return
        parent = links[joint.find("parent").get("link")]
        child = links.pop(joint.find("child").get("link"))
        rot, pos = _origin(joint)
        m, c, inertia = _inertial_of(child)
        mp, cp, ip = _inertial_of(parent)
        parent.remove(parent.find("inertial"))
        parent.insert(
            0, _combined_inertial([(mp, cp, ip), (m, rot @ c + pos, rot @ inertia @ rot.T)])
        )
        for el in list(child):
            if el.tag in ("visual", "collision"):
                r, p = _origin(el)
                _set_origin(el, rot @ r, rot @ p + pos)
                parent.append(el)
        for j in root.findall("joint"):
            if j.find("parent").get("link") == child.get("name"):
                j.find("parent").set("link", parent.get("name"))
                r, p = _origin(j)
                _set_origin(j, rot @ r, rot @ p + pos)
        root.remove(joint)
        root.remove(child)


def assemble_urdf(tool: ToolSpec, arm_collision: bool = False, visual: bool = True) -> str:
    """URDF text of the Panda arm with ``tool`` on the flange, its fixed links merged.

    ``visual=False`` drops every visual element (loading the visual meshes costs
    50-150 ms and nothing in a headless run looks at them).
    """
    root = ET.parse(_PANDA_URDF).getroot()
    for el in list(root):
        if el.tag == "link" and el.get("name") in _HAND_PARTS:
            root.remove(el)
        elif el.tag == "joint" and el.find("child").get("link") in _HAND_PARTS:
            root.remove(el)
    if not arm_collision:
        for link in root.findall("link"):
            for col in link.findall("collision"):
                link.remove(col)
    tool_root = ET.fromstring(tool.urdf.replace("@MESHES@", "package://meshes"))
    for el in tool_root:
        root.append(el)
    merge_fixed_links(root, FLANGE_LINK)
    if not visual:
        for link in root.findall("link"):
            for vis in link.findall("visual"):
                link.remove(vis)
    for mesh in root.iter("mesh"):
        fn = mesh.get("filename")
        if fn.startswith("package://"):
            mesh.set("filename", os.path.join(_PANDA_DIR, fn[len("package://") :]))
    return ET.tostring(root, encoding="unicode")


def display_urdf(tool: ToolSpec, tcp_rot: np.ndarray, tcp_pos: np.ndarray) -> str:
    """URDF text of the arm and ``tool`` as the logs draw it: :func:`assemble_urdf`
    with its visuals (mesh paths absolute), plus the TCP frame as a fixed link
    :data:`TCP_LINK` on the flange (``tcp_rot`` (3, 3), ``tcp_pos`` (3,) m, flange
    frame), so that the viewers' tree ends at the pose the run logs as the tool's."""
    root = ET.fromstring(assemble_urdf(tool, visual=True))
    ET.SubElement(root, "link", name=TCP_LINK)
    joint = ET.SubElement(root, "joint", name=f"{TCP_LINK}_joint", type="fixed")
    ET.SubElement(joint, "parent", link=FLANGE_LINK)
    ET.SubElement(joint, "child", link=TCP_LINK)
    _set_origin(joint, np.asarray(tcp_rot, dtype=float), np.asarray(tcp_pos, dtype=float))
    return ET.tostring(root, encoding="unicode")


def load(
    client: int, tool: ToolSpec, tcp_pos=None, arm_collision: bool = False, visual: bool = False
) -> LoadedPanda:
    """Load the assembled Panda into pybullet ``client`` (fixed base at the origin);
    ``tcp_pos`` (flange frame, default the tool's) places ``LoadedPanda.tcp_local``."""
    import pybullet as p

    text = assemble_urdf(tool, arm_collision, visual)
    fd, path = tempfile.mkstemp(suffix=".urdf", prefix="csa_panda_")
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        body = p.loadURDF(
            path,
            useFixedBase=True,
            flags=p.URDF_USE_INERTIA_FROM_FILE,
            physicsClientId=client,
        )
    finally:
        os.unlink(path)
    names = {}
    n_dof = 0
    dof_index = {}
    for j in range(p.getNumJoints(body, physicsClientId=client)):
        info = p.getJointInfo(body, j, physicsClientId=client)
        names[info[1].decode()] = j
        names["link:" + info[12].decode()] = j
        if info[2] != p.JOINT_FIXED:
            dof_index[j] = n_dof
            n_dof += 1
    arm = tuple(names[n] for n in ARM_JOINTS)
    flange_link = names["link:" + FLANGE_LINK]
    arm_links = tuple(range(-1, flange_link + 1))
    # the links that touch things: the flange (which carries the tool's fixed parts,
    # merge_fixed_links) when it has a collision shape, and the tool's moving links
    tool_links = tuple(
        j
        for j in range(flange_link, p.getNumJoints(body, physicsClientId=client))
        if j > flange_link or p.getCollisionShapeData(body, j, physicsClientId=client)
    )
    pos = tool.tcp_pos if tcp_pos is None else np.asarray(tcp_pos, dtype=float)
    tcp_local = tuple(float(v) for v in pos)
    return LoadedPanda(
        body=body,
        arm=arm,
        flange_joint=names[FLANGE_JOINT],
        tcp_local=tcp_local,
        tool_links=tool_links,
        arm_links=arm_links,
        fingers=tuple(names[n] for n in tool.finger_joints),
        springs=tuple(names[name] for name, _k, _c in tool.springs),
        n_dof=n_dof,
        dof_of_arm=tuple(dof_index[j] for j in arm),
    )


def inertia_matrix(client: int, robot: LoadedPanda, q) -> np.ndarray:
    """The arm joints' joint-space inertia matrix (7, 7), kg m^2, at ``q`` (7,) rad
    (pybullet's ``calculateMassMatrix``; the tool's own joints at 0)."""
    import pybullet as p

    full = [0.0] * robot.n_dof
    for k, j in enumerate(robot.dof_of_arm):
        full[j] = float(q[k])
    m = np.array(p.calculateMassMatrix(robot.body, full, physicsClientId=client))
    arm = list(robot.dof_of_arm)
    return m[np.ix_(arm, arm)]
