"""The robot the logs draw: a URDF's kinematic tree, its joints' transforms, its meshes.

The run hands the logger its robot's URDF (``Scene.robot_urdf``: the assembled arm
and tool, mesh paths absolute, see ``csa_cli.sim.panda.display_urdf``) and the names
of the joints whose angles the ``q`` tick field holds (``Scene.joint_names``).
:func:`robot_from_urdf` reads it once into a :class:`Robot`: the tree (each joint's
origin in its parent link, its axis), the visual geometry of each link (meshes read
from their files, boxes, spheres, cylinders) and the URDF text a ROS tool can load.
Every writer computes its frames from it: :meth:`Robot.joint_poses` gives each
joint's child link in its parent link for a column of joint angles, by the URDF's own
rules (origin, then the rotation about the axis; a translation along it for a
prismatic joint). Moving joints the run does not log (a tool's fingers or sprung
slides) are drawn fixed at zero: the display model is the URDF with those joints made
``fixed``.

Everything here is stdlib XML and numpy (the log-writer process imports it).
A URDF or mesh that cannot be read raises :class:`RobotError`; the logger then writes
its logs without the robot and says so once (:func:`load_robot`).
"""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from urllib.parse import unquote, urlparse

import numpy as np

#: Kinds of joint that take a value from ``q`` (when named in ``joint_names``).
MOVING = ("revolute", "continuous", "prismatic")
#: Colour (RGBA, 0..1) of a visual without a URDF material colour.
DEFAULT_COLOR = (0.85, 0.85, 0.88, 1.0)
#: The largest mesh file read for the logs, bytes.
MAX_MESH_BYTES = 200_000_000


class RobotError(ValueError):
    """The robot's URDF or one of its meshes cannot be read (the message says which)."""


@dataclass(frozen=True)
class Joint:
    """One URDF joint as the display model moves it.

    name, parent, child : str
    kind : str
        ``fixed``, or one of :data:`MOVING` for a joint whose value is ``q[index]``.
    origin : array, shape (7,)
        Joint frame in the parent link's frame, [x y z qx qy qz qw] (metres).
    axis : array, shape (3,)
        Unit axis in the joint frame.
    index : int
        Column of ``q`` this joint takes (-1: fixed).
    """

    name: str
    kind: str
    parent: str
    child: str
    origin: np.ndarray
    axis: np.ndarray
    index: int


@dataclass(frozen=True)
class Visual:
    """One ``<visual>`` of a link.

    link : str
    pose : array, shape (7,)
        The geometry's frame in the link's frame.
    kind : str
        ``mesh``, ``box`` (size: full extents (3,)), ``sphere`` (size: (radius,)) or
        ``cylinder`` (size: (radius, length), along its z axis).
    size : array
    vertices : array, shape (n, 3), metres, or None
        A mesh's vertices in the geometry frame (its URDF ``scale`` applied).
    faces : array, shape (m, 3), int, or None
    color : tuple of 4 floats, RGBA in 0..1
    """

    link: str
    pose: np.ndarray
    kind: str
    size: np.ndarray
    vertices: np.ndarray | None
    faces: np.ndarray | None
    color: tuple[float, float, float, float]


@dataclass(frozen=True)
class Robot:
    """A robot read from its URDF (see the module docstring).

    root : str
        The root link (the robot's base, placed at the world origin).
    joints : tuple of Joint
        In tree order: every joint after the joint of its parent link.
    visuals : tuple of Visual
    urdf : str
        The display URDF: joints not logged made ``fixed``, mesh paths as ``file://``
        URIs (what ``/robot_description`` carries).
    """

    root: str
    joints: tuple[Joint, ...]
    visuals: tuple[Visual, ...]
    urdf: str

    @property
    def links(self) -> tuple[str, ...]:
        """Every link, the root first, then in joint order."""
        return (self.root, *(j.child for j in self.joints))

    def parent_joint(self) -> dict[str, Joint]:
        """The joint above each link (the root has none)."""
        return {j.child: j for j in self.joints}

    def joint_poses(self, q: np.ndarray) -> np.ndarray:
        """Each joint's child link in its parent link's frame.

        Parameters
        ----------
        q : array, shape (m, k)
            Joint values per sample, rad (revolute) or m (prismatic), in the order of
            the run's ``joint_names``.

        Returns
        -------
        array, shape (m, n_joints, 7)
            [x y z qx qy qz qw] per sample and joint (in :attr:`joints` order).
        """
        q = np.asarray(q, dtype=float)
        m = len(q)
        out = np.empty((m, len(self.joints), 7))
        for i, j in enumerate(self.joints):
            out[:, i, :] = j.origin
            if j.index < 0:
                continue
            value = q[:, j.index]
            if j.kind == "prismatic":
                step = value[:, None] * quat_rotate(j.origin[3:], j.axis)[None, :]
                out[:, i, :3] = j.origin[:3] + step
            else:
                half = 0.5 * value
                turn = np.concatenate([np.sin(half)[:, None] * j.axis, np.cos(half)[:, None]], 1)
                out[:, i, 3:] = quat_mul(np.broadcast_to(j.origin[3:], turn.shape), turn)
        return out

    def link_poses(self, q: np.ndarray) -> np.ndarray:
        """Every link's pose in the world (the root at the origin), composed along the
        tree from :meth:`joint_poses`: array, shape (m, n_links, 7), links in
        :attr:`links` order."""
        rel = self.joint_poses(q)
        m = len(rel)
        index = {self.root: 0}
        out = np.empty((m, len(self.joints) + 1, 7))
        out[:, 0] = (0, 0, 0, 0, 0, 0, 1.0)
        for i, j in enumerate(self.joints):
            parent = out[:, index[j.parent]]
            out[:, i + 1, :3] = parent[:, :3] + quat_rotate(parent[:, 3:], rel[:, i, :3])
            out[:, i + 1, 3:] = quat_mul(parent[:, 3:], rel[:, i, 3:])
            index[j.child] = i + 1
        return out


def quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of quaternions [x y z w], shape (..., 4) each."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors v (..., 3) rotated by unit quaternions q (..., 4) [x y z w]."""
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_from_rpy(rpy) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z: R = Rz(yaw) Ry(pitch) Rx(roll)) as a
    quaternion [x y z w]."""
    r, p, y = (0.5 * float(a) for a in rpy)
    qx = np.array([math.sin(r), 0.0, 0.0, math.cos(r)])
    qy = np.array([0.0, math.sin(p), 0.0, math.cos(p)])
    qz = np.array([0.0, 0.0, math.sin(y), math.cos(y)])
    return quat_mul(quat_mul(qz, qy), qx)


def _floats(text: str | None, n: int, default: tuple, what: str) -> np.ndarray:
    if text is None:
        return np.array(default, dtype=float)
    try:
        vals = np.array([float(v) for v in text.split()])
    except ValueError:
        raise RobotError(f"{what}: expected {n} numbers, got {text!r}") from None
    if vals.shape != (n,) or not np.all(np.isfinite(vals)):
        raise RobotError(f"{what}: expected {n} finite numbers, got {text!r}")
    return vals


def _origin(el, what: str) -> np.ndarray:
    o = el.find("origin") if el is not None else None
    if o is None:
        return np.array([0, 0, 0, 0, 0, 0, 1.0])
    xyz = _floats(o.get("xyz"), 3, (0, 0, 0), f"{what}: origin xyz")
    rpy = _floats(o.get("rpy"), 3, (0, 0, 0), f"{what}: origin rpy")
    return np.concatenate([xyz, quat_from_rpy(rpy)])


def mesh_path(filename: str, base_dir: str | None) -> Path:
    """The file a URDF mesh ``filename`` names: an absolute path, a ``file://`` URI,
    or a path relative to the URDF's directory (``package://`` cannot be resolved
    without ROS: RobotError)."""
    if filename.startswith("file://"):
        return Path(unquote(urlparse(filename).path))
    if "://" in filename:
        raise RobotError(f"mesh {filename}: only absolute paths and file:// URIs are read")
    path = Path(filename)
    if not path.is_absolute():
        if base_dir is None:
            raise RobotError(f"mesh {filename}: a relative path, and no URDF directory")
        path = Path(base_dir) / path
    return path


@lru_cache(maxsize=64)
def _read_obj_cached(path: str, mtime_ns: int, size: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`read_obj`, kept in this process and on disk
    (:func:`csa_cli.files.mesh_cache.cached_mesh`, keyed on this reader's source): the
    Panda's meshes are 9 MB of text that take most of a second to read, and every run's
    log-writer process would read them again. (``mtime_ns`` and ``size`` key the
    in-process cache.)"""
    from ..files.mesh_cache import cached_mesh

    return cached_mesh(path, read_obj, __file__)


def read_obj(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) float and triangles (m, 3) int of a Wavefront OBJ file: ``v``
    and ``f`` records (polygons as fans; ``i/t/n`` and negative indices read), all
    else ignored. Raises RobotError for a file that is not a usable mesh."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_MESH_BYTES:
            raise RobotError(f"mesh {path}: larger than {MAX_MESH_BYTES} bytes")
        text = path.read_bytes().decode("utf-8", "replace")
    except OSError as exc:
        raise RobotError(f"mesh {path}: {exc.strerror or exc}") from None
    verts: list[list[str]] = []
    tris: list[tuple[int, int, int]] = []
    try:
        for line in text.splitlines():
            if line.startswith("v "):
                verts.append(line.split()[1:4])
            elif line.startswith("f "):
                n = len(verts)
                idx = []
                for tok in line.split()[1:]:
                    i = int(tok.split("/", 1)[0])
                    idx.append(i - 1 if i > 0 else n + i)
                for k in range(1, len(idx) - 1):
                    tris.append((idx[0], idx[k], idx[k + 1]))
        vertices = np.array(verts, dtype=float)
    except ValueError:
        raise RobotError(f"mesh {path}: not a Wavefront OBJ mesh") from None
    faces = np.array(tris, dtype=np.int64).reshape(-1, 3)
    if vertices.ndim != 2 or vertices.shape[1:] != (3,) or not len(faces):
        raise RobotError(f"mesh {path}: no vertices or no faces")
    if not np.all(np.isfinite(vertices)):
        raise RobotError(f"mesh {path}: vertices that are not finite")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise RobotError(f"mesh {path}: a face names a vertex it does not have")
    return vertices, faces


def read_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A mesh file's vertices and faces (OBJ; the last few read are cached)."""
    if path.suffix.lower() != ".obj":
        raise RobotError(f"mesh {path}: only OBJ meshes are drawn in the logs")
    try:
        st = path.stat()
    except OSError as exc:
        raise RobotError(f"mesh {path}: {exc.strerror or exc}") from None
    return _read_obj_cached(str(path), st.st_mtime_ns, st.st_size)


def _visual(link: str, el, materials: dict, base_dir: str | None) -> tuple[Visual, str | None]:
    """A Visual of a ``<visual>`` element, and the file of its mesh (or None)."""
    what = f"link {link}: visual"
    geom = el.find("geometry")
    shape = None if geom is None else next(iter(geom), None)
    if shape is None:
        raise RobotError(f"{what}: no geometry")
    color = DEFAULT_COLOR
    mat = el.find("material")
    if mat is not None:
        c = mat.find("color")
        rgba = c.get("rgba") if c is not None else materials.get(mat.get("name"))
        if rgba is not None:
            color = tuple(float(v) for v in _floats(rgba, 4, DEFAULT_COLOR, f"{what}: rgba"))
    pose = _origin(el, what)
    verts = faces = None
    file = None
    if shape.tag == "mesh":
        fn = shape.get("filename")
        if not fn:
            raise RobotError(f"{what}: a mesh without a filename")
        path = mesh_path(fn, base_dir)
        verts, faces = read_mesh(path)
        scale = _floats(shape.get("scale"), 3, (1, 1, 1), f"{what}: mesh scale")
        verts = verts * scale
        size = scale
        file = str(path)
    elif shape.tag == "box":
        size = _floats(shape.get("size"), 3, (0, 0, 0), f"{what}: box size")
    elif shape.tag == "sphere":
        size = _floats(shape.get("radius"), 1, (0,), f"{what}: sphere radius")
    elif shape.tag == "cylinder":
        r = _floats(shape.get("radius"), 1, (0,), f"{what}: cylinder radius")
        length = _floats(shape.get("length"), 1, (0,), f"{what}: cylinder length")
        size = np.concatenate([r, length])
    else:
        raise RobotError(f"{what}: unknown geometry <{shape.tag}>")
    return Visual(link, pose, shape.tag, size, verts, faces, color), file


def robot_from_urdf(text: str, joint_names, base_dir: str | None = None) -> Robot:
    """Read a URDF for the logs.

    Parameters
    ----------
    text : str
        The URDF (XML).
    joint_names : sequence of str
        The joints whose values the run's ``q`` holds, in its order; other moving
        joints are drawn fixed at zero.
    base_dir : str, optional
        Directory relative mesh paths are read from.

    Returns
    -------
    Robot

    Raises
    ------
    RobotError
        Not XML, not a URDF tree (no root, a link with two parents, a joint naming a
        link that is not there), a number that is not one, a mesh that cannot be read.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise RobotError(f"not XML: {exc}") from None
    if root.tag != "robot":
        raise RobotError(f"expected a <robot> element, got <{root.tag}>")
    links = {el.get("name"): el for el in root.findall("link")}
    materials = {}
    for m in root.findall("material"):
        c = m.find("color")
        if c is not None and c.get("rgba"):
            materials[m.get("name")] = c.get("rgba")
    column = {name: i for i, name in enumerate(joint_names)}
    by_parent: dict[str, list] = {}
    children = set()
    for el in root.findall("joint"):
        name = el.get("name")
        parent, child = el.find("parent"), el.find("child")
        if parent is None or child is None:
            raise RobotError(f"joint {name}: no parent or child link")
        p, c = parent.get("link"), child.get("link")
        if p not in links or c not in links:
            raise RobotError(f"joint {name}: link {p if p not in links else c!r} is not defined")
        if c in children:
            raise RobotError(f"link {c}: more than one parent joint")
        children.add(c)
        kind = el.get("type", "")
        if kind not in (*MOVING, "fixed"):
            kind = "fixed"  # (floating, planar: never logged)
        index = column.get(name, -1) if kind in MOVING else -1
        if index < 0:
            kind = "fixed"
            el.set("type", "fixed")
        ax = _floats(el.find("axis").get("xyz") if el.find("axis") is not None else None,
                     3, (1, 0, 0), f"joint {name}: axis")  # fmt: skip
        norm = float(np.linalg.norm(ax))
        if kind != "fixed" and norm == 0.0:
            raise RobotError(f"joint {name}: a zero axis")
        joint = Joint(name, kind, p, c, _origin(el, f"joint {name}"), ax / (norm or 1.0), index)
        by_parent.setdefault(p, []).append(joint)
    roots = [name for name in links if name not in children]
    if len(roots) != 1:
        raise RobotError(f"expected one root link, found {len(roots)}: {', '.join(roots)}")
    ordered = _tree_order(roots[0], by_parent)
    if len(ordered) != len(children):  # (a joint below no root: a cycle)
        raise RobotError("the joints do not form one tree (a cycle)")
    visuals = []
    for name, el in links.items():
        for vis in el.findall("visual"):
            visual, _file = _visual(name, vis, materials, base_dir)
            visuals.append(visual)
    for mesh in root.iter("mesh"):
        fn = mesh.get("filename") or ""
        if "://" not in fn:
            mesh.set("filename", mesh_path(fn, base_dir).resolve().as_uri())
    return Robot(roots[0], tuple(ordered), tuple(visuals), ET.tostring(root, encoding="unicode"))


def _tree_order(root: str, by_parent: dict[str, list]) -> list[Joint]:
    """Joints depth first from ``root``, each parent's in the file's order."""
    out: list[Joint] = []

    def walk(link: str) -> None:
        for j in by_parent.get(link, []):
            out.append(j)
            walk(j.child)

    walk(root)
    return out


def load_robot(urdf: str | None, joint_names) -> Robot | None:
    """The scene's robot, or None: without a URDF, or when it or a mesh cannot be read,
    which is said once on stderr (the logs are then written without the robot)."""
    if not urdf:
        return None
    try:
        return robot_from_urdf(urdf, joint_names)
    except RobotError as exc:
        sys.stderr.write(f"warning: robot model: {exc}; the logs show no robot\n")
        sys.stderr.flush()
        return None
