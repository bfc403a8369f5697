"""The three task tools: one place for each tool's mass, TCP offset and collision shape.

Every tool is mounted on the Panda's flange (URDF link ``panda_link8``, 0.107 m beyond
joint 7; its z axis points out of the flange); its fixed links are merged into the
flange link on load. Each tool defines the ``csa_tcp`` frame, the tool-centre point
(TCP; a frame of the kinematic chain, not a link): for the surface tools its z axis
points out of the tool, i.e. *into* the surface when the tool is in contact (the
convention of :func:`csa_cli.core.frames.frame_from_normal_heading`).

Collision shapes are primitives on purpose: a sphere or cylinder against a concave
triangle mesh costs a fraction of the hand's convex-mesh pair (see
:mod:`csa_cli.sim.world` for the collision filtering). The arm's own links carry no
collision shape at all.

==========  ======  ==========================  ==============================================
tool        mass    TCP (flange frame)          collision
==========  ======  ==========================  ==============================================
gripper     1.01    z = 0.1034 m, rz = -45 deg  box hand + two box fingers (prismatic, driven
                                                 in position control); rivets are held by a
                                                 fixed constraint, see :mod:`csa_cli.sim.parts`
pad         0.40    z = 0.120 m                 sphere r = 0.030 m (0.1 kg) on sprung slides
                                                 along tool z and across it (x, y),
                                                 centre 0.090 m at rest
roller      0.50    z = 0.120 m                 sphere r = 0.025 m at the middle of a roller
                                                 of r = 0.025 m, length 0.080 m (axis = tool
                                                 y; inertia and visual are the cylinder's),
                                                 friction 0.05, on sprung slides along tool
                                                 z and across it (x, y), axis 0.095 m at rest
==========  ======  ==========================  ==============================================

Compliance. The pad and the roller are compliant (2e4 N/m, 60 N s/m: 0.5 mm at 10 N)
so that the admittance law meets a finite contact stiffness (loop gain k_f k = 40 /s).
The compliance is a prismatic "spring joint" between holder and contact element whose
force ``-k x - f_c`` (``f_c`` the damper's) the cell applies every tick; the contact
itself is Bullet's rigid one. The damper acts through a spring in series as stiff as
the main one (a standard linear solid): its force relaxes toward ``c v`` with the time
constant :data:`SPRING_RELAXATION` (3 ms). A plain damper passes every jump of the
contact element's velocity into the arm at once, as a step ``c dv`` of the force on
the holder; Bullet's rigid contact makes such jumps as its contact points switch while
the tool slides, and they put the arm's joint torques over the Panda's torque-rate
limit. Relaxed, a jump's force spreads over a few ticks. Below 10 Hz it damps as the
plain damper does (within 4 %). At the contact element's own mode on the spring (45 Hz
for the roller, 71 Hz for the pad) it damps at 58 % and 36 % of the plain damper's
rate (``1 / (1 + (w tau)^2)``), and its series spring stiffens the mode a little.
Putting the stiffness into the contact instead (``contactStiffness``) does not
work on meshes: Bullet applies it per contact point, and a sphere on a triangulated
plate has one to four points depending on how close it is to a triangle edge, so the
force jumped by +-20 % at every edge while sliding (measured on a 3 cm grid); with the
spring joint the force is set by the spring's deflection, whatever the point count.

The pad and the roller are sprung across the tool axis too (two lateral slides, x and
y, each a spring of the same stiffness and relaxing damper as the main one, standing
in for a foam pad's or a rubber-covered roller's shear compliance): Bullet's friction
steps the tangential force in one step, by a few newtons where it switches between
the pad's contact points, and by up to the whole of the roller's (0.05 of the normal
force, about 1 N) where an operator's input steps the roller's motion; a contact
element rigid sideways passed each step into the arm's joint torques at once, over
the Panda's torque-rate limit (decisions 0030, 0031). On the spring the step reaches
the holder over a few milliseconds. Under polishing's friction (about 0.3 of 17 N) the
pad lags the holder by about 0.25 mm.

The roller does not spin: it slides with friction 0.05, standing in for a free
roller's small rolling resistance. A free-spinning cylinder (an unmotorised revolute
joint) was tried and rolled correctly, but Bullet keeps contact points in the bodies'
frames between steps, and on a turning cylinder they go stale, so the normal force
saw-toothed at about 10 Hz by +-1.2 N around an 8 N set-point; locked, it stays within
about +-0.5 N on the same curved patch.

The roller's collision shape is a sphere of the roller's radius at the middle of its
axis, not the cylinder, because a straight roller on the bundled wing touches at one
point anyway and the sphere's narrow phase is several times cheaper. The wing is
convex along the roller's axis (chordwise radius of curvature 0.48-3.1 m over the ten
passes), so an 80 mm roller tangent at its middle clears the surface by 0.26-1.7 mm at
its ends, while the 1 cm facets deviate from the smooth surface by at most 0.03 mm:
the capsule it replaces touched near its middle too (its force-weighted contact
centre within 5 mm of the middle 90 % of the time, 14 mm at most). The sphere has the
roller's curvature along the rolling direction; what it lacks is the line contact on a surface
that is straight along the axis (a plate, a cylinder along its generators), i.e. the
contact's moment about the rolling direction, which nothing in csa reads (the hybrid
law and the scores use the normal force; the arm holds the orientation). On the layup
task's recorded expert run the sphere steps in about half the capsule's time, with the
same scores and a smaller spread of the normal force while rolling
(``benchmarks/bench_sim.py`` runs the roller with either shape).

A capsule (or cylinder) is costly because Bullet runs GJK against every triangle under
its bounding box (~130 of the 1 cm wing mesh for the capsule; ~40 for the sphere),
while sphere-triangle has a closed-form test. The sphere also gives the smoother force
(fewer contact-point switches along a line of facet ridges). A smaller sphere saves a
little more but changes the rolling-direction curvature; not worth it.

Contact processing. Bullet keeps up to four points per tool-work-piece manifold,
many of them a fraction of a millimetre apart from the surface (the previous steps'
points on neighbouring triangles). The solver makes three rows (normal, two friction)
for every point closer than the body's contact processing threshold (default: all);
a point at distance d only acts if the tool approaches faster than d / dt. The tool
links' threshold is :data:`CONTACT_PROCESSING_THRESHOLD` = 0.1 mm, i.e. speculative
contact up to 0.1 m/s of approach, twice the admittance law's clamp
(``ControllerConfig.v_normal_max``); faster impacts (a free-space crash) meet the
contact one step later, at most v dt deep (0.85 mm at the cell's Cartesian speed
limit), and the spring takes it. Against the default threshold the layup run is
bit-identical and the polishing run's forces agree to three decimals (the same score),
with less work for the solver; a threshold of 0 (only penetrating points) is not the
same: the roller's normal force while rolling grew noisier, with a dip of several
newtons.

The TCP lies on the holder at the rest position of the contact element's tip; it
does not move with the spring, so under 10 N it sits 0.5 mm "inside" the surface.

Masses are what the F/T sensor's gravity compensation removes (the sensor sits at the
flange, so everything beyond it, fingers and sprung parts included, is "tool").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Names accepted by :func:`get_tool`.
TOOL_NAMES = ("gripper", "pad", "roller")
#: m, contact processing threshold of the tool links (see the module docstring).
CONTACT_PROCESSING_THRESHOLD = 1e-4
#: s, relaxation time of the pad's and the roller's damper (see the module docstring).
SPRING_RELAXATION = 3e-3
#: kg, each of the pad's or the roller's two lateral slides (the holder is lighter by
#: their mass).
SLIDE_MASS = 1e-3


@dataclass(frozen=True)
class ToolSpec:
    """Geometry, mass and contact parameters of one tool.

    Attributes
    ----------
    name : str
    mass : float
        kg, everything distal to the F/T sensor (the flange joint).
    com : array, shape (3,)
        Centre of mass of that distal mass in the flange frame, metres.
    tcp_pos : array, shape (3,)
        TCP position in the flange frame, metres.
    tcp_rpy : array, shape (3,)
        TCP orientation relative to the flange as URDF roll-pitch-yaw, radians.
    lateral_friction : float
        Coulomb friction coefficient of the tool's contact.
    urdf : str
        URDF ``<link>``/``<joint>`` elements of the tool, parent ``panda_link8``; must
        contain no ``csa_tcp`` link (the TCP is the frame ``tcp_pos``/``tcp_rpy``).
    finger_joints : tuple of str
        Names of prismatic finger joints (gripper only).
    spring_joint : str or None
        Prismatic joint along the tool z axis carrying the contact element: the tool's
        compliance (see the module docstring).
    spring_stiffness, spring_damping : float
        N/m and N s/m of that joint (force ``-k x - f_c``, x < 0 when compressed, f_c
        the damper's force).
    spring_relaxation : float
        s, the damper's relaxation time ``tau``: the damper acts through a spring of
        stiffness ``c / tau`` in series (a standard linear solid), so that its force
        follows ``c v`` as ``df_c/dt = (c v - f_c) / tau`` rather than at once; 0 is a
        plain damper, ``f_c = c v``.
    lateral_joints : tuple of str
        Prismatic joints across the tool z axis that also carry the contact element (the
        pad and the roller: x and y), each a spring of its own like the spring joint.
    lateral_stiffness, lateral_damping : float
        N/m and N s/m of each lateral joint (its damper relaxes with
        ``spring_relaxation`` too).
    """

    name: str
    mass: float
    com: np.ndarray
    tcp_pos: np.ndarray
    tcp_rpy: np.ndarray
    lateral_friction: float
    urdf: str
    finger_joints: tuple[str, ...] = ()
    spring_joint: str | None = None
    spring_stiffness: float = 0.0
    spring_damping: float = 0.0
    spring_relaxation: float = 0.0
    lateral_joints: tuple[str, ...] = ()
    lateral_stiffness: float = 0.0
    lateral_damping: float = 0.0
    #: Largest finger opening per finger (m): the finger joint's upper limit.
    finger_max: float = 0.04

    def __post_init__(self):
        if not 0.0 <= self.spring_relaxation < math.inf:  # (NaN too)
            raise ValueError(
                f"spring_relaxation: expected a time >= 0 s, got {self.spring_relaxation!r}"
            )
        if self.lateral_joints and self.spring_joint is None:
            raise ValueError("lateral_joints: a tool with lateral springs needs a spring_joint")

    @property
    def springs(self) -> tuple[tuple[str, float, float], ...]:
        """The sprung joints as (name, stiffness N/m, damping N s/m): the spring joint,
        then the lateral ones; empty for a rigid tool."""
        if self.spring_joint is None:
            return ()
        lateral = tuple((j, self.lateral_stiffness, self.lateral_damping)
                        for j in self.lateral_joints)  # fmt: skip
        return ((self.spring_joint, self.spring_stiffness, self.spring_damping), *lateral)


def _inertial(mass: float, xyz: str, ixx: float, iyy: float, izz: float) -> str:
    return (
        f'<inertial><origin rpy="0 0 0" xyz="{xyz}"/><mass value="{mass}"/>'
        f'<inertia ixx="{ixx}" ixy="0" ixz="0" iyy="{iyy}" iyz="0" izz="{izz}"/></inertial>'
    )


def _slide(element: str, axis: str, parent: str, xyz: str, direction: str) -> str:
    """A light link ``csa_ELEMENT_AXIS`` on a prismatic joint ``csa_lateral_AXIS`` (+-1
    cm) along ``direction`` from ``parent``: one of the lateral slides of the contact
    element (pad or roller)."""
    link = f"csa_{element}_{axis}"
    return (
        f'  <link name="{link}">{_inertial(SLIDE_MASS, "0 0 0", 1e-7, 1e-7, 1e-7)}</link>\n'
        f'  <joint name="csa_lateral_{axis}" type="prismatic">\n'
        f'    <parent link="{parent}"/><child link="{link}"/>\n'
        f'    <origin rpy="0 0 0" xyz="{xyz}"/><axis xyz="{direction}"/>\n'
        '    <limit effort="1000" lower="-0.01" upper="0.01" velocity="10"/>\n'
        "  </joint>"
    )


_MESH = "@MESHES@"  # replaced by the absolute pybullet_data mesh directory on load

# --- gripper: the Panda hand with box collision shapes --------------------------------
_GRIPPER_URDF = f"""
<robot>
  <link name="panda_hand">
    {_inertial(0.81, "0 0 0.04", 1e-3, 2.5e-3, 3e-3)}
    <visual><geometry><mesh filename="{_MESH}/visual/hand.obj"/></geometry></visual>
    <collision><origin rpy="0 0 0" xyz="0 0 0.03"/>
      <geometry><box size="0.05 0.2 0.055"/></geometry></collision>
  </link>
  <joint name="panda_hand_joint" type="fixed">
    <parent link="panda_link8"/><child link="panda_hand"/>
    <origin rpy="0 0 -0.785398163397" xyz="0 0 0"/>
  </joint>
  <link name="panda_leftfinger">
    {_inertial(0.1, "0 0.01 0.02", 2e-5, 2e-5, 1e-5)}
    <visual><geometry><mesh filename="{_MESH}/visual/finger.obj"/></geometry></visual>
    <collision><origin rpy="0 0 0" xyz="0 0.006 0.027"/>
      <geometry><box size="0.02 0.012 0.045"/></geometry></collision>
  </link>
  <link name="panda_rightfinger">
    {_inertial(0.1, "0 -0.01 0.02", 2e-5, 2e-5, 1e-5)}
    <visual><origin rpy="0 0 3.14159265359" xyz="0 0 0"/>
      <geometry><mesh filename="{_MESH}/visual/finger.obj"/></geometry></visual>
    <collision><origin rpy="0 0 0" xyz="0 -0.006 0.027"/>
      <geometry><box size="0.02 0.012 0.045"/></geometry></collision>
  </link>
  <joint name="panda_finger_joint1" type="prismatic">
    <parent link="panda_hand"/><child link="panda_leftfinger"/>
    <origin rpy="0 0 0" xyz="0 0 0.0584"/><axis xyz="0 1 0"/>
    <limit effort="20" lower="0.0" upper="0.04" velocity="0.2"/>
  </joint>
  <joint name="panda_finger_joint2" type="prismatic">
    <parent link="panda_hand"/><child link="panda_rightfinger"/>
    <origin rpy="0 0 0" xyz="0 0 0.0584"/><axis xyz="0 -1 0"/>
    <limit effort="20" lower="0.0" upper="0.04" velocity="0.2"/>
  </joint>
</robot>
"""

# --- pad: a holder and a spherical pad on a sprung slide along the tool z axis -------
_PAD_URDF = f"""
<robot>
  <link name="csa_tool">
    {_inertial(0.30 - 2 * SLIDE_MASS, "0 0 0.04", 3e-4, 3e-4, 1e-4)}
    <visual><origin rpy="0 0 0" xyz="0 0 0.03"/>
      <geometry><cylinder radius="0.02" length="0.06"/></geometry></visual>
  </link>
  <joint name="csa_tool_joint" type="fixed">
    <parent link="panda_link8"/><child link="csa_tool"/>
    <origin rpy="0 0 0" xyz="0 0 0"/>
  </joint>
{_slide("pad", "x", "csa_tool", "0 0 0.09", "1 0 0")}
{_slide("pad", "y", "csa_pad_x", "0 0 0", "0 1 0")}
  <link name="csa_pad">
    {_inertial(0.10, "0 0 0", 4e-5, 4e-5, 4e-5)}
    <visual><geometry><sphere radius="0.03"/></geometry></visual>
    <collision><geometry><sphere radius="0.03"/></geometry></collision>
  </link>
  <joint name="csa_spring_joint" type="prismatic">
    <parent link="csa_pad_y"/><child link="csa_pad"/>
    <origin rpy="0 0 0" xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit effort="1000" lower="-0.02" upper="0.005" velocity="10"/>
  </joint>
</robot>
"""

# --- roller: a fork and a sprung, low-friction cylinder whose axis is the tool y axis --
# (collision: a sphere of its radius at its middle, see the module docstring)
_ROLLER_URDF = f"""
<robot>
  <link name="csa_tool">
    {_inertial(0.25 - 2 * SLIDE_MASS, "0 0 0.04", 3e-4, 3e-4, 1e-4)}
    <visual><origin rpy="0 0 0" xyz="0 0 0.035"/>
      <geometry><box size="0.03 0.10 0.07"/></geometry></visual>
  </link>
  <joint name="csa_tool_joint" type="fixed">
    <parent link="panda_link8"/><child link="csa_tool"/>
    <origin rpy="0 0 0" xyz="0 0 0"/>
  </joint>
{_slide("roller", "x", "csa_tool", "0 0 0.095", "1 0 0")}
{_slide("roller", "y", "csa_roller_x", "0 0 0", "0 1 0")}
  <link name="csa_roller">
    {_inertial(0.25, "0 0 0", 1.6e-4, 8e-5, 1.6e-4)}
    <visual><origin rpy="1.57079632679 0 0" xyz="0 0 0"/>
      <geometry><cylinder radius="0.025" length="0.08"/></geometry></visual>
    <collision><geometry><sphere radius="0.025"/></geometry></collision>
  </link>
  <joint name="csa_spring_joint" type="prismatic">
    <parent link="csa_roller_y"/><child link="csa_roller"/>
    <origin rpy="0 0 0" xyz="0 0 0"/><axis xyz="0 0 1"/>
    <limit effort="1000" lower="-0.02" upper="0.005" velocity="10"/>
  </joint>
</robot>
"""

_TOOLS = {
    "gripper": ToolSpec(
        name="gripper",
        mass=1.01,
        com=np.array([0.0, 0.0, (0.81 * 0.04 + 0.2 * 0.0784) / 1.01]),
        tcp_pos=np.array([0.0, 0.0, 0.1034]),
        tcp_rpy=np.array([0.0, 0.0, -np.pi / 4]),
        lateral_friction=1.0,
        urdf=_GRIPPER_URDF,
        finger_joints=("panda_finger_joint1", "panda_finger_joint2"),
    ),
    "pad": ToolSpec(
        name="pad",
        mass=0.40,
        com=np.array(
            [0.0, 0.0, ((0.30 - 2 * SLIDE_MASS) * 0.04 + (0.10 + 2 * SLIDE_MASS) * 0.09) / 0.40]
        ),
        tcp_pos=np.array([0.0, 0.0, 0.12]),
        tcp_rpy=np.zeros(3),
        lateral_friction=0.3,
        urdf=_PAD_URDF,
        spring_joint="csa_spring_joint",
        spring_stiffness=2.0e4,
        spring_damping=60.0,
        spring_relaxation=SPRING_RELAXATION,
        lateral_joints=("csa_lateral_x", "csa_lateral_y"),
        lateral_stiffness=2.0e4,
        lateral_damping=60.0,
    ),
    "roller": ToolSpec(
        name="roller",
        mass=0.50,
        com=np.array(
            [0.0, 0.0, ((0.25 - 2 * SLIDE_MASS) * 0.04 + (0.25 + 2 * SLIDE_MASS) * 0.095) / 0.50]
        ),
        tcp_pos=np.array([0.0, 0.0, 0.12]),
        tcp_rpy=np.zeros(3),
        lateral_friction=0.05,
        urdf=_ROLLER_URDF,
        spring_joint="csa_spring_joint",
        spring_stiffness=2.0e4,
        spring_damping=60.0,
        spring_relaxation=SPRING_RELAXATION,
        lateral_joints=("csa_lateral_x", "csa_lateral_y"),
        lateral_stiffness=2.0e4,
        lateral_damping=60.0,
    ),
}


def get_tool(name: str) -> ToolSpec:
    """The :class:`ToolSpec` called ``name`` (one of :data:`TOOL_NAMES`).

    Raises ValueError naming the accepted tools otherwise.
    """
    try:
        return _TOOLS[name]
    except KeyError:
        raise ValueError(
            f"unknown tool {name!r}: expected one of {', '.join(TOOL_NAMES)}"
        ) from None
