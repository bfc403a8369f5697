"""The pybullet world: connection, deterministic settings, static meshes, small parts.

A :class:`World` owns one pybullet physics client, DIRECT (headless) unless ``gui=True``.
It sets a fixed time step (1 ms default, the Panda's control period), gravity, a fixed
number of solver iterations and ``deterministicOverlappingPairs=1`` (broadphase pairs
sorted, so contact order does not depend on memory layout), and never sub-steps.

Determinism
-----------
pybullet 3.2.7 (this build, this machine) is bit-deterministic for a given sequence of
API calls, and csa's cell keeps it so. Measured by comparing float64 joint positions
and velocities with ``==`` over 0.8-1.5 s runs of the pad cell pressing and sliding
with 10 N on a concave plate mesh, and in free space: two fresh cells in two processes;
two cells side by side in one process (two DIRECT clients, run one after the other or
stepped interleaved); and one cell reset (``resetJointState``) and run again, also when
the previous run ended in contact at the very spot the next one starts: all
bit-identical, from the first tick to the last. Nothing in the pipeline is threaded or
randomised (fixed step, no sub-steps, ``deterministicOverlappingPairs=1``, LAPACK on
6x6 systems), and each client has its own solver and caches. The one trap found is on
the wrapper's side: pybullet keeps the joint reaction forces (the F/T reading) of the
last step across ``resetJointState``, so a reading taken right after a reset is the
previous run's; fed into the force filter it made every run after the first diverge
from tick 0 (by up to 4e-3 rad within 1.5 s). The cell therefore reports a zero wrench
until the first step after a reset. Not covered by these measurements, and not to be
relied on: other CPUs or pybullet builds (SIMD paths and compilers change the last
bits), or a different sequence of calls (bodies added in another order, say), which
is a different simulation.

Collision filtering
-------------------
Collision groups (bit masks, pybullet ``setCollisionFilterGroupMask``):

=========  =====  ===================================================
group      bit    collides with
=========  =====  ===================================================
TOOL       0x2    WORKPIECE
WORKPIECE  0x4    TOOL, PART
PART       0x8    WORKPIECE, PART (a rivet: never the tool that holds it)
=========  =====  ===================================================

The arm's links have no collision shapes (see :mod:`csa_cli.sim.panda`), so the only
narrow-phase pairs are tool-vs-work-piece and part-vs-work-piece, all primitive vs
triangle mesh (sphere, cylinder, boxes). The work piece is a static body (mass 0) with
a ``GEOM_FORCE_CONCAVE_TRIMESH | GEOM_CONCAVE_INTERNAL_EDGE`` shape (internal-edge
information, so a tool sliding across triangle edges does not catch on them), and
friction 1.0 so that the tool's own coefficient is the effective one.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import pybullet as p

#: Collision group bits (see module docstring).
GROUP_TOOL = 0x2
GROUP_WORKPIECE = 0x4
GROUP_PART = 0x8
MASK = {
    GROUP_TOOL: GROUP_WORKPIECE,
    GROUP_WORKPIECE: GROUP_TOOL | GROUP_PART,
    GROUP_PART: GROUP_WORKPIECE | GROUP_PART,
}

#: Default solver iterations per step.
SOLVER_ITERATIONS = 20
#: Residual below which Bullet's solver stops before its iterations are done: none, so
#: that it runs all of them every step. pybullet's own default (1e-7) stops early on
#: some steps and not on others, and the joint motors' tracking error then jumps by
#: about 1e-4 rad/s from one step to the next: a torque step of a few tenths of a N m
#: that put layup's landings over the Panda's torque-rate limit (decision 0031).
SOLVER_RESIDUAL_THRESHOLD = 0.0
#: Friction coefficient of work pieces; Bullet multiplies the two bodies' coefficients,
#: so with 1.0 the tool's own coefficient is the effective one.
WORKPIECE_FRICTION = 1.0
#: Gravity, m/s^2, world frame.
GRAVITY = np.array([0.0, 0.0, -9.81])


def check_mesh(mesh) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) float and faces (k, 3) int from ``(vertices, faces)`` or a path.

    A path (str or Path) is read with trimesh (STL, OBJ, PLY, ...), once: its arrays are
    kept on disk (:func:`csa_cli.files.mesh_cache.cached_mesh`, keyed on the file and on
    the trimesh release), so a run whose part was read before does not import trimesh.
    Raises ValueError describing what was expected.
    """
    if isinstance(mesh, (str, Path)):
        from ..files.mesh_cache import cached_mesh

        vertices, faces = cached_mesh(mesh, _read_with_trimesh, __file__, _trimesh_release())
    else:
        try:
            vertices, faces = mesh
        except (TypeError, ValueError):
            raise ValueError(
                f"expected a mesh path or a (vertices, faces) pair, got {type(mesh).__name__}"
            ) from None
    vertices = np.asarray(vertices, dtype=float)
    faces = np.asarray(faces)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) < 3:
        raise ValueError(f"mesh vertices: expected shape (n >= 3, 3), got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) < 1:
        raise ValueError(f"mesh faces: expected shape (k >= 1, 3), got {faces.shape}")
    if not np.issubdtype(faces.dtype, np.integer):
        raise ValueError(f"mesh faces: expected integer indices, got {faces.dtype}")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise ValueError(f"mesh faces: indices must lie in [0, {len(vertices) - 1}]")
    if not np.all(np.isfinite(vertices)):
        raise ValueError("mesh vertices: non-finite values")
    return vertices, faces.astype(np.int64)


def _read_with_trimesh(path: str) -> tuple[np.ndarray, np.ndarray]:
    import trimesh

    tm = trimesh.load(path, force="mesh")
    return np.asarray(tm.vertices, dtype=np.float64), np.asarray(tm.faces, dtype=np.int64)


@lru_cache(maxsize=1)
def _trimesh_release() -> str:
    """The trimesh release that reads work-piece meshes, read once per process without
    importing trimesh (part of their cache key, with this module's source)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"trimesh {version('trimesh')}"
    except PackageNotFoundError:
        return "trimesh ?"


class World:
    """One pybullet client with csa's fixed settings.

    Parameters
    ----------
    dt : float
        Fixed time step, s (default 1 ms).
    gui : bool
        Open the pybullet GUI instead of DIRECT.
    solver_iterations : int
        Constraint-solver iterations per step.
    """

    def __init__(
        self, dt: float = 1e-3, gui: bool = False, solver_iterations: int = SOLVER_ITERATIONS
    ):
        if not (0.0 < dt <= 0.01):
            raise ValueError(f"dt: expected a time step in (0, 0.01] s, got {dt}")
        self.dt = float(dt)
        self.gui = bool(gui)
        self.client = p.connect(p.GUI if gui else p.DIRECT)
        if self.client < 0:
            raise RuntimeError("pybullet: could not connect a physics client")
        c = self.client
        if gui:
            p.configureDebugVisualizer(p.COV_ENABLE_GUI, 0, physicsClientId=c)
        p.setGravity(*GRAVITY, physicsClientId=c)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self.dt,
            numSubSteps=0,
            numSolverIterations=int(solver_iterations),
            solverResidualThreshold=SOLVER_RESIDUAL_THRESHOLD,
            deterministicOverlappingPairs=1,
            enableFileCaching=0,
            physicsClientId=c,
        )
        self._open = True

    # -- bodies ------------------------------------------------------------------------
    def add_mesh(self, mesh, pos=(0.0, 0.0, 0.0), quat=(0.0, 0.0, 0.0, 1.0)) -> int:
        """Add a static concave triangle mesh (a work piece or fixture); returns its body id.

        Parameters
        ----------
        mesh : path or (vertices (n, 3), faces (k, 3))
            Metres, in the body frame.
        pos : array, shape (3,)
            Body position in the world, metres.
        quat : array, shape (4,)
            Body orientation, [x, y, z, w].
        """
        vertices, faces = check_mesh(mesh)
        c = self.client
        col = p.createCollisionShape(
            p.GEOM_MESH,
            vertices=vertices.tolist(),
            indices=faces.reshape(-1).tolist(),
            flags=p.GEOM_FORCE_CONCAVE_TRIMESH | p.GEOM_CONCAVE_INTERNAL_EDGE,
            physicsClientId=c,
        )
        vis = -1
        if self.gui:
            vis = p.createVisualShape(
                p.GEOM_MESH,
                vertices=vertices.tolist(),
                indices=faces.reshape(-1).tolist(),
                rgbaColor=[0.7, 0.7, 0.75, 1.0],
                physicsClientId=c,
            )
        body = p.createMultiBody(
            baseMass=0.0,
            baseCollisionShapeIndex=col,
            baseVisualShapeIndex=vis,
            basePosition=list(map(float, pos)),
            baseOrientation=list(map(float, quat)),
            physicsClientId=c,
        )
        p.changeDynamics(body, -1, lateralFriction=WORKPIECE_FRICTION, physicsClientId=c)
        self.set_group(body, -1, GROUP_WORKPIECE)
        return body

    def add_cylinder(
        self, radius: float, length: float, mass: float, pos, quat=(0.0, 0.0, 0.0, 1.0)
    ) -> int:
        """Add a dynamic cylinder (a rivet: axis = body z); group PART. Returns its body id."""
        c = self.client
        col = p.createCollisionShape(
            p.GEOM_CYLINDER, radius=radius, height=length, physicsClientId=c
        )
        vis = -1
        if self.gui:
            vis = p.createVisualShape(
                p.GEOM_CYLINDER,
                radius=radius,
                length=length,
                rgbaColor=[0.8, 0.6, 0.2, 1.0],
                physicsClientId=c,
            )
        body = p.createMultiBody(
            baseMass=float(mass),
            baseCollisionShapeIndex=col,
            baseVisualShapeIndex=vis,
            basePosition=list(map(float, pos)),
            baseOrientation=list(map(float, quat)),
            physicsClientId=c,
        )
        p.changeDynamics(
            body,
            -1,
            lateralFriction=0.8,
            spinningFriction=1e-3,
            rollingFriction=1e-4,
            physicsClientId=c,
        )
        self.set_group(body, -1, GROUP_PART)
        return body

    def set_group(self, body: int, link: int, group: int) -> None:
        """Put one link in a collision group (mask from :data:`MASK`)."""
        p.setCollisionFilterGroupMask(body, link, group, MASK[group], physicsClientId=self.client)

    def body_pose(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """Base position (3,) and quaternion [x, y, z, w] (4,) of ``body``."""
        pos, quat = p.getBasePositionAndOrientation(body, physicsClientId=self.client)
        return np.array(pos), np.array(quat)

    # -- time --------------------------------------------------------------------------
    def step(self) -> None:
        """Advance physics one time step."""
        p.stepSimulation(self.client)  # (positionally: no keyword look-up, every tick)

    def close(self) -> None:
        """Disconnect the client (idempotent)."""
        if self._open:
            p.disconnect(physicsClientId=self.client)
            self._open = False
