"""The task file, ``csa.task/1`` and ``csa.task/2``: what a researcher writes by hand
(docs/formats.md).

:func:`load_task` validates every field and returns a frozen :class:`Task`; nothing in
the file names code. ``csa.task/2`` reads everything ``csa.task/1`` does, plus free-space
waypoints given relative to the surface (:mod:`csa_cli.files.task_surface`), which are
resolved here, at load, to world positions and quaternions: a :class:`Task` holds only
resolved values, and its ``doc`` the document with those forms replaced by them.

Positions are metres in the robot's world frame, quaternions scalar-last
``[x, y, z, w]``, surface coordinates (u, v) in [0, 1], forces newtons, times seconds
from the segment's start.

Why this module is long: it is the whole task-file contract, every field checked
at the edge with a message naming the file and the field; split over modules, the
rules of one format would have to be read in several places.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.constants import DEFAULT_EDGE_MARGIN, DEFAULT_FORCE_CAP
from ..errors import FormatError
from .fields import (
    WORKSPACE_M,
    check_array,
    check_float,
    check_format,
    check_int,
    check_keys,
    check_list,
    check_mapping,
    check_name,
    check_path,
    check_plain,
    check_str,
    join,
    load_yaml,
)
from .reading import check_file, check_inside, resolve
from .task_quality import check_quality, quality_of_scenario
from .task_surface import (
    AlongNormal,
    SurfaceRef,
    check_along_normal,
    check_on_surface,
    check_uv,
    resolve_orientation,
    resolve_position,
    resolved_doc,
)
from .task_world import Fixture, check_fixtures, check_variability, from_scenario

FORMAT = "csa.task/1"
FORMAT_V2 = "csa.task/2"
#: The versions this csa reads; /2 accepts everything /1 does.
FORMATS = (FORMAT, FORMAT_V2)
#: The longest segment a task may have, s (its reference is sampled at the control rate).
MAX_SEGMENT_S = 3600.0
MODES = ("free", "surface")
VARIABLES = {"free": ("x", "y", "z"), "surface": ("u", "v", "force")}
TOOLS = ("gripper", "pad", "roller")
ROBOTS = ("panda",)
EVENTS = ("gripper_open", "gripper_close", "tool_on", "tool_off")
ORIENTATION_MODES = ("fixed", "motion")
#: Tool pointing straight down (180 degrees about x): the default free-space orientation.
DOWN = (1.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Corrections:
    """Which variables the operator's three input axes drive, and how (one segment).

    Attributes
    ----------
    scale : dict
        Variable name -> correction at full input (m, N or surface units). Variables
        absent or with scale 0 cannot be corrected in this segment.
    stiffness : float or None
        k_c of Eq. 4 (1/s^2); None: the default, twice the DMP stiffness alpha.
    gamma : float
        Execution-rate gain of Eq. 7 (0: no rate control; > 1 allows reversing).
    learned : LearnedChoice or None
        Corrections learned from demonstrations (``csa learn --demo``), or None: the
        plain scales.
    """

    scale: dict
    stiffness: float | None
    gamma: float
    learned: LearnedChoice | None = None


#: Defaults of a segment's ``corrections.learned`` (docs/tasks.md).
LEARNED_DEFAULTS = {"k_std": 2.0, "floor": 0.1, "smooth": 0.05}


@dataclass(frozen=True)
class LearnedChoice:
    """A segment's choice of corrections learned from demonstrations
    (:mod:`csa_cli.core.learned`).

    Attributes
    ----------
    variables : tuple of str
        The learned variables (each with a scale > 0: its upper bound), segment order.
    k_std : float
        Scale along a direction = k_std x the demonstrations' standard deviation.
    floor : float
        Lowest scale along a direction, as a fraction of the variables' scales.
    smooth : float
        Phase smoothing width (standard deviation, phase units in [0, 1]).
    """

    variables: tuple
    k_std: float
    floor: float
    smooth: float


@dataclass(frozen=True)
class Segment:
    """One segment of a task: free-space motion or motion on the surface.

    Attributes
    ----------
    name, mode : str
    t : array, shape (k,)
        Waypoint times from the segment start (t[0] = 0), seconds.
    values : array, shape (k, 3)
        free: positions (m); surface: (u, v, force).
    orientations : array, shape (k, 4) or None
        free: unit quaternions [x, y, z, w] at the waypoints (filled forward from the
        previous waypoint where a waypoint gives none).
    orientation_mode : str or None
        surface: "fixed" (tool x along ``heading`` in the tangent plane) or "motion"
        (tool x along the direction of motion).
    heading : array, shape (3,) or None
    corrections : Corrections
    force_cap : float
        Cap on the commanded normal force, N.
    start_events, end_events : tuple of str
    """

    name: str
    mode: str
    t: np.ndarray
    values: np.ndarray
    orientations: np.ndarray | None
    orientation_mode: str | None
    heading: np.ndarray | None
    corrections: Corrections
    force_cap: float
    start_events: tuple
    end_events: tuple

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    @property
    def variables(self) -> tuple[str, str, str]:
        return VARIABLES[self.mode]


@dataclass(frozen=True)
class Task:
    """A validated task file.

    Attributes
    ----------
    name : str
    path : Path
        The task file.
    surface_path : Path or None
        Absolute path of the surface file (resolved relative to the task file).
    workpiece_position : array, shape (3,)
    workpiece_orientation : array, shape (4,)
        Pose of the part (its surface and mesh coordinates) in the robot's world.
    mesh_path : Path or None
    robot : str
    tool : str
    tcp : array, shape (3,) or None
        Tool-centre-point offset from the flange (m), None for the tool's default.
    input_rotation : array, shape (3, 3)
        Device axes -> world axes (spatially consistent with where the operator stands).
    control_rate : float
        Hz.
    n_basis, alpha : int, float
        DMP settings.
    dmp_weights : str
        How DMP weights are fitted: "least_squares" (default) or "lwr".
    edge_margin : float
        Margin kept from the (u, v) domain edge by corrections (parameter units).
    segments : tuple of Segment
    scenario : dict
        Free-form, validated by the simulation (injected errors of the study tasks).
    variability : tuple of Variability
        How the real cell differs from the model (:mod:`csa_cli.core.variability`);
        for a ``csa.task/1`` file, its scenario converted (:func:`from_scenario`).
    fixtures : tuple of Fixture
        The cell's fixtures (a part holder).
    quality : tuple of Measure
        The declared quality measures (``csa.task/2`` ``quality``; a ``csa.task/1``
        scenario's converted), in file order (:mod:`csa_cli.core.quality`).
    doc : dict
        The parsed document, for the model file; surface-relative waypoints
        (``csa.task/2``) replaced by the positions and quaternions they resolved to.
    format : str
        The file's ``format`` (one of :data:`FORMATS`).
    """

    name: str
    path: Path
    surface_path: Path | None
    workpiece_position: np.ndarray
    workpiece_orientation: np.ndarray
    mesh_path: Path | None
    robot: str
    tool: str
    tcp: np.ndarray | None
    input_rotation: np.ndarray
    control_rate: float
    n_basis: int
    alpha: float
    edge_margin: float
    dmp_weights: str
    segments: tuple
    scenario: dict = field(default_factory=dict)
    variability: tuple = ()
    fixtures: tuple = ()
    quality: tuple = ()
    doc: dict = field(default_factory=dict)
    format: str = FORMAT


_TOP_REQUIRED = ("format", "name", "segments")
_TOP_OPTIONAL_V1 = (
    "description",
    "surface",
    "workpiece",
    "robot",
    "tool",
    "input",
    "control_rate",
    "dmp",
    "edge_margin",
    "scenario",
)
#: Optional top-level blocks per version. A new ``csa.task/2`` block: its key here and
#: one ``_block(value, src, field)`` function called from :func:`task_from_doc`.
_TOP_OPTIONAL = {FORMAT: _TOP_OPTIONAL_V1,
                 FORMAT_V2: (*_TOP_OPTIONAL_V1, "variability", "fixtures", "quality")}  # fmt: skip
_SEG_REQUIRED = ("name", "mode", "waypoints")
_SEG_OPTIONAL = ("corrections", "orientation", "force_cap", "events", "description")


def load_task(path: str | Path, inside_only: bool = False) -> Task:
    """Read and validate a task file.

    With ``inside_only`` the files it names (``surface``, ``workpiece.mesh``) must lie
    in the task file's folder or below it (``csa learn`` without ``--allow-outside``);
    one outside is refused before it is read.

    Raises
    ------
    FormatError
        ``FILE: segments[2].waypoints[1].t: ...`` for the first problem found.
    """
    path = Path(path)
    doc = load_yaml(path)
    return task_from_doc(doc, path, inside_only=inside_only)


def task_from_doc(
    doc: Any, path: Path, check_files: bool = True, inside_only: bool = False
) -> Task:
    """Validate a parsed ``csa.task/1`` or ``csa.task/2`` document.

    ``path`` resolves relative paths; ``check_files=False`` skips checking that the
    surface and mesh files exist (for a task embedded in a model file, whose own
    references are checked instead; its waypoints are already resolved, and a
    surface-relative one left in it needs the surface file all the same);
    ``inside_only`` as in :func:`load_task`.
    """
    src = str(path)
    if doc is None:
        raise FormatError(src, "file is empty")
    check_mapping(doc, src, "")
    version = check_format(doc, src, FORMATS)
    check_keys(doc, src, "", _TOP_REQUIRED, _TOP_OPTIONAL[version])
    check_plain(doc, src, "")  # (the model file embeds the task as JSON)
    name = check_name(doc["name"], src, "name", "task's name")
    if "description" in doc:
        check_str(doc["description"], src, "description")
    base = path.parent

    files = _Files(src, base, check_files, inside_only)
    surface_path = None
    if "surface" in doc:
        surface_path = files.path(doc["surface"], "surface", "surface file")

    workpiece = doc.get("workpiece", _ABSENT)
    position, orientation, mesh_path = _workpiece(workpiece, src, files)
    robot = check_str(doc.get("robot", "panda"), src, "robot", ROBOTS)
    tool, tcp = _tool(doc.get("tool", _ABSENT), src, "tool")
    input_rotation = _input(doc.get("input", _ABSENT), src, "input")
    rate = check_float(doc.get("control_rate", 1000.0), src, "control_rate", 10.0, 10000.0)
    n_basis, alpha, dmp_weights = _dmp(doc.get("dmp", _ABSENT), src, "dmp")
    margin = check_float(doc.get("edge_margin", DEFAULT_EDGE_MARGIN), src, "edge_margin", 0.0, 0.25)

    scenario = {}
    if "scenario" in doc:
        scenario = dict(check_mapping(doc["scenario"], src, "scenario"))

    raw = check_list(doc["segments"], src, "segments", min_len=1)
    where = SurfaceRef(version, surface_path, position, orientation, src)
    segments, resolved = [], {}
    prev_q = np.array(DOWN)
    for i, sd in enumerate(raw):
        seg = _segment(sd, src, f"segments[{i}]", prev_q, where)
        if seg.orientations is not None:
            prev_q = seg.orientations[-1]
        segments.append(seg)
        resolved.update({(i, j): w for j, w in where.resolved.items()})
        where.resolved.clear()
    for i, seg in enumerate(segments):
        # at least three samples at the control rate to learn from; at most an hour
        duration = float(seg.t[-1])
        last = join(join(f"segments[{i}]", "waypoints"), len(seg.t) - 1)
        if duration * rate < 2.0:
            raise FormatError(
                src, f"the segment lasts {duration:g} s: expected at least 2 control "
                f"periods ({2.0 / rate:g} s at {rate:g} Hz)", join(last, "t"),
            )  # fmt: skip
        if duration > MAX_SEGMENT_S:
            raise FormatError(
                src, f"the segment lasts {duration:g} s: expected at most {MAX_SEGMENT_S:g} s",
                join(last, "t"),
            )  # fmt: skip
    names = [s.name for s in segments]
    for i, n in enumerate(names):
        if names.index(n) != i:
            raise FormatError(src, f"segment name '{n}' is used twice", f"segments[{i}].name")
    if any(s.mode == "surface" for s in segments) and surface_path is None:
        k = next(i for i, s in enumerate(segments) if s.mode == "surface")
        raise FormatError(
            src, "a surface segment needs the task's 'surface' file", f"segments[{k}].mode"
        )
    _check_continuity(segments, src)
    check_scenario(name, scenario, names, src)
    variability, fixtures = _variability(doc, version, scenario, src, segments,
                                         surface_path, mesh_path)  # fmt: skip
    quality = _quality(doc.get("quality", _ABSENT), src, "quality", version, scenario, names,
                       variability)  # fmt: skip
    return Task(
        name=name,
        path=resolve(path, src),
        surface_path=surface_path,
        workpiece_position=position,
        workpiece_orientation=orientation,
        mesh_path=mesh_path,
        robot=robot,
        tool=tool,
        tcp=tcp,
        input_rotation=input_rotation,
        control_rate=rate,
        n_basis=n_basis,
        alpha=alpha,
        edge_margin=margin,
        dmp_weights=dmp_weights,
        segments=tuple(segments),
        scenario=scenario,
        variability=variability,
        fixtures=fixtures,
        quality=quality,
        doc=resolved_doc(doc, resolved),
        format=version,
    )


# -- the top-level blocks: one function each, (value, src, field) -> values -----------

#: A block the document does not give (its defaults apply; an explicit null is refused).
_ABSENT = object()


def _variability(doc, version: str, scenario: dict, src: str, segments, surface_path,
                 mesh_path) -> tuple[tuple, tuple[Fixture, ...]]:  # fmt: skip
    """``variability`` and ``fixtures`` (:mod:`csa_cli.files.task_world`); a
    ``csa.task/1`` file's scenario converted into them."""
    if version == FORMAT:
        return from_scenario(scenario, segments)
    variability, fixtures = (), ()
    if "variability" in doc:
        variability = check_variability(
            doc["variability"], src, "variability", segments, surface_path is not None,
            surface_path is not None or mesh_path is not None,
        )  # fmt: skip
    if "fixtures" in doc:
        fixtures = check_fixtures(doc["fixtures"], src, "fixtures")
    return variability, fixtures


class _Files:
    """The files a task names (its surface, its mesh): each path resolved relative to
    the task's folder, refused outside it with ``inside_only``, and checked to be a
    file with ``check_files``."""

    def __init__(self, src: str, base: Path, check_files: bool, inside_only: bool):
        self.src, self.base, self.check_files, self.inside_only = (
            src, base, check_files, inside_only)  # fmt: skip

    def path(self, value, fld: str, what: str) -> Path:
        given = check_path(value, self.src, fld)
        p = resolve(self.base / given, self.src, fld)
        if self.inside_only:
            check_inside(p, resolve(self.base, self.src), self.src, fld, given)
        if self.check_files:
            check_file(p, self.src, fld, what)
        return p


def _workpiece(wp, src: str, files: _Files):
    """``workpiece``: position (3,), orientation (4,) and mesh path (or None)."""
    position, orientation, mesh_path = np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), None
    if wp is _ABSENT:
        return position, orientation, mesh_path
    check_mapping(wp, src, "workpiece")
    check_keys(wp, src, "workpiece", (), ("mesh", "position", "orientation"))
    if "position" in wp:
        position = _position(wp["position"], src, "workpiece.position")
    if "orientation" in wp:
        orientation = _quat(wp["orientation"], src, "workpiece.orientation")
    if "mesh" in wp:
        mesh_path = files.path(wp["mesh"], "workpiece.mesh", "mesh file")
    return position, orientation, mesh_path


def _tool(td, src: str, fld: str):
    """``tool``: name and tool-centre-point offset (3,) or None."""
    if td is _ABSENT:
        return "pad", None
    check_mapping(td, src, fld)
    check_keys(td, src, fld, ("name",), ("tcp",))
    tool = check_str(td["name"], src, join(fld, "name"), TOOLS)
    tcp = _position(td["tcp"], src, join(fld, "tcp")) if "tcp" in td else None
    return tool, tcp


def _input(ind, src: str, fld: str) -> np.ndarray:
    """``input``: the device-to-world rotation, shape (3, 3)."""
    if ind is _ABSENT:
        return np.eye(3)
    check_mapping(ind, src, fld)
    check_keys(ind, src, fld, (), ("rotation",))
    if "rotation" not in ind:
        return np.eye(3)
    r = check_array(ind["rotation"], src, join(fld, "rotation"), (3, 3))
    if (
        np.abs(r).max() > 1.0 + 1e-6
        or not np.allclose(r.T @ r, np.eye(3), atol=1e-6)
        or np.linalg.det(r) < 0
    ):
        raise FormatError(
            src, "expected a proper rotation matrix (orthonormal, det +1)", join(fld, "rotation")
        )  # fmt: skip
    return r


def _dmp(dd, src: str, fld: str):
    """``dmp``: n_basis, alpha and the weights method."""
    n_basis, alpha, dmp_weights = 100, 25.0, "least_squares"
    if dd is _ABSENT:
        return n_basis, alpha, dmp_weights
    check_mapping(dd, src, fld)
    check_keys(dd, src, fld, (), ("n_basis", "alpha", "weights"))
    if "weights" in dd:
        dmp_weights = check_str(dd["weights"], src, join(fld, "weights"), ("least_squares", "lwr"))
    if "n_basis" in dd:
        n_basis = check_int(dd["n_basis"], src, join(fld, "n_basis"), 2, 1000)
    if "alpha" in dd:
        alpha = check_float(dd["alpha"], src, join(fld, "alpha"), 0.0, 1000.0, lo_open=True)
    return n_basis, alpha, dmp_weights


def _quality(value, src: str, fld: str, version: str, scenario: dict, segment_names,
             variabilities=None) -> tuple:  # fmt: skip
    """``quality`` (``csa.task/2``): the declared measures; a ``csa.task/1`` file's are
    its scenario's (:func:`~csa_cli.files.task_quality.quality_of_scenario`).
    ``variabilities``: the task's, which the measures' references must name (None:
    not checked)."""
    if version == FORMAT:
        return quality_of_scenario(scenario, src, EVENTS, segment_names, variabilities)
    if value is _ABSENT:
        return ()
    return check_quality(value, src, fld, EVENTS, segment_names, variabilities)


#: m, how far from the robot's base a position in a task may be (the Panda reaches 0.86).
MAX_POSITION_M = WORKSPACE_M


def _position(value, src, fld) -> np.ndarray:
    a = check_array(value, src, fld, (3,))
    if np.abs(a).max() > MAX_POSITION_M:
        raise FormatError(
            src, f"expected a position within {MAX_POSITION_M:g} m of the robot's base, "
            f"got {a.tolist()}", fld,
        )  # fmt: skip
    return a


def _quat(value, src, fld) -> np.ndarray:
    q = check_array(value, src, fld, (4,))
    if np.abs(q).max() > 2.0:  # (not near unit; and its norm could overflow)
        raise FormatError(src, f"expected a unit quaternion [x, y, z, w], got {q.tolist()}", fld)
    n = float(np.linalg.norm(q))
    if n < 1e-9:
        raise FormatError(src, "quaternion of zero norm (expected [x, y, z, w], unit)", fld)
    if abs(n - 1.0) > 1e-3:
        raise FormatError(
            src, f"expected a unit quaternion [x, y, z, w], got norm {n:.6g}", fld
        )  # fmt: skip
    return q / n


def _segment(sd, src: str, fld: str, prev_q: np.ndarray, where: SurfaceRef) -> Segment:
    check_mapping(sd, src, fld)
    check_keys(sd, src, fld, _SEG_REQUIRED, _SEG_OPTIONAL)
    name = check_name(sd["name"], src, join(fld, "name"), "segment's name")
    mode = check_str(sd["mode"], src, join(fld, "mode"), MODES)
    if "description" in sd:
        check_str(sd["description"], src, join(fld, "description"))
    wps = check_list(sd["waypoints"], src, join(fld, "waypoints"), min_len=2)
    ts, vals, quats = [], [], []
    for j, wd in enumerate(wps):
        wf = join(join(fld, "waypoints"), j)
        check_mapping(wd, src, wf)
        if mode == "free":
            p, q = _free_waypoint(wd, src, wf, where, j)
            vals.append(p)
            if q is not None:
                prev_q = q
            quats.append(prev_q)
        else:
            check_keys(wd, src, wf, ("t", "uv", "force"), ())
            uv = check_uv(wd["uv"], src, join(wf, "uv"))
            force = check_float(wd["force"], src, join(wf, "force"), lo=0.0)
            vals.append(np.array([uv[0], uv[1], force]))
        t = check_float(wd["t"], src, join(wf, "t"), lo=0.0)
        if j == 0 and t != 0.0:
            raise FormatError(src, f"the first waypoint must be at t: 0, got {t:g}", join(wf, "t"))
        if j > 0 and t <= ts[-1]:
            raise FormatError(
                src, f"times must increase: {t:g} s follows {ts[-1]:g} s", join(wf, "t")
            )
        ts.append(t)

    corr = Corrections({}, None, 0.0)
    if "corrections" in sd:
        cf = join(fld, "corrections")
        cd = check_mapping(sd["corrections"], src, cf)
        check_keys(cd, src, cf, (), ("scale", "stiffness", "gamma", "learned"))
        scale = {}
        if "scale" in cd:
            sm = check_mapping(cd["scale"], src, join(cf, "scale"))
            allowed = VARIABLES[mode]
            for var, val in sm.items():
                if var not in allowed:
                    raise FormatError(
                        src,
                        f"'{var}' is not a correction variable of a {mode} segment "
                        f"(expected {', '.join(allowed)})",
                        join(join(cf, "scale"), str(var)),
                    )
                scale[var] = check_float(val, src, join(join(cf, "scale"), var), lo=0.0)
        stiffness = None
        if "stiffness" in cd:
            stiffness = check_float(
                cd["stiffness"], src, join(cf, "stiffness"), 0.0, 1e6, lo_open=True
            )
        gamma = check_float(cd.get("gamma", 0.0), src, join(cf, "gamma"), 0.0, 10.0)
        learned = None
        if "learned" in cd:
            learned = _learned_choice(cd["learned"], src, join(cf, "learned"), mode, scale)
        corr = Corrections(scale, stiffness, gamma, learned)

    omode, heading = None, None
    if mode == "surface":
        omode, heading = "fixed", np.array([1.0, 0.0, 0.0])
        if "orientation" in sd:
            of = join(fld, "orientation")
            od = check_mapping(sd["orientation"], src, of)
            check_keys(od, src, of, ("mode",), ("heading",))
            omode = check_str(od["mode"], src, join(of, "mode"), ORIENTATION_MODES)
            if "heading" in od:
                heading = check_array(od["heading"], src, join(of, "heading"), (3,))
                if np.linalg.norm(heading) < 1e-9:
                    raise FormatError(src, "heading of zero length", join(of, "heading"))
    elif "orientation" in sd:
        raise FormatError(
            src, "free segments take orientations per waypoint, not a segment orientation",
            join(fld, "orientation"),
        )  # fmt: skip

    cap = check_float(
        sd.get("force_cap", DEFAULT_FORCE_CAP), src, join(fld, "force_cap"), 0.0, 500.0,
        lo_open=True,
    )  # fmt: skip
    if mode == "surface":
        peak = max(v[2] for v in vals)
        if peak > cap:
            raise FormatError(
                src, f"a waypoint force ({peak:g} N) exceeds the segment's force_cap ({cap:g} N)",
                join(fld, "waypoints"),
            )  # fmt: skip

    start_ev, end_ev = (), ()
    if "events" in sd:
        ef = join(fld, "events")
        ed = check_mapping(sd["events"], src, ef)
        check_keys(ed, src, ef, (), ("start", "end"))
        lists = []
        for key in ("start", "end"):
            items = check_list(ed.get(key, []), src, join(ef, key))
            for k, ev in enumerate(items):
                check_str(ev, src, join(join(ef, key), k), EVENTS)
            lists.append(tuple(items))
        start_ev, end_ev = lists

    return Segment(
        name=name,
        mode=mode,
        t=np.array(ts),
        values=np.array(vals),
        orientations=np.array(quats) if mode == "free" else None,
        orientation_mode=omode,
        heading=heading,
        corrections=corr,
        force_cap=cap,
        start_events=start_ev,
        end_events=end_ev,
    )


def _learned_choice(doc, src: str, fld: str, mode: str, scale: dict) -> LearnedChoice:
    """A segment's ``corrections.learned`` (its variables need scales > 0)."""
    ld = check_mapping(doc, src, fld)
    check_keys(ld, src, fld, ("variables",), tuple(LEARNED_DEFAULTS))
    names = check_list(ld["variables"], src, join(fld, "variables"), min_len=1)
    allowed = VARIABLES[mode]
    for k, var in enumerate(names):
        vf = join(join(fld, "variables"), k)
        check_str(var, src, vf, allowed)
        if names.count(var) > 1:
            raise FormatError(src, f"'{var}' is given twice", vf)
        if not scale.get(var, 0.0) > 0.0:
            raise FormatError(
                src, f"'{var}' needs a scale > 0 in corrections.scale (its upper bound)", vf
            )
    vals = {k: ld.get(k, v) for k, v in LEARNED_DEFAULTS.items()}
    k_std = check_float(vals["k_std"], src, join(fld, "k_std"), 0.0, 100.0, lo_open=True)
    floor = check_float(vals["floor"], src, join(fld, "floor"), 0.0, 1.0)
    smooth = check_float(vals["smooth"], src, join(fld, "smooth"), 0.0, 0.5)
    ordered = tuple(v for v in allowed if v in names)
    return LearnedChoice(ordered, k_std, floor, smooth)


def _free_waypoint(wd, src: str, wf: str, where: SurfaceRef, j: int):
    """A free waypoint's position (3,) and orientation (4,) or None (not given).

    ``csa.task/1``: ``position`` and an optional quaternion. ``csa.task/2`` also takes
    ``on_surface`` instead of ``position`` and ``{along_normal: ...}`` instead of a
    quaternion, resolved on the surface (``where``), which records them.
    """
    v2 = where.version == FORMAT_V2
    if not v2 and "on_surface" in wd:
        raise FormatError(
            src, f"unknown field in {FORMAT} (surface-relative waypoints need "
            f"format: {FORMAT_V2})", join(wf, "on_surface"),
        )  # fmt: skip
    optional = ("position", "orientation", "on_surface") if v2 else ("orientation",)
    check_keys(wd, src, wf, ("t",) if v2 else ("t", "position"), optional)
    uv = None
    if "on_surface" in wd:
        if "position" in wd:
            raise FormatError(
                src, "give either 'position' or 'on_surface', not both", join(wf, "on_surface")
            )  # fmt: skip
        spec = check_on_surface(wd["on_surface"], src, join(wf, "on_surface"))
        surf = where.get(join(wf, "on_surface"))
        p, uv = resolve_position(surf, spec), spec.uv
        p = _position(p.tolist(), src, join(wf, "on_surface"))
        where.resolved.setdefault(j, {})["position"] = p.tolist()
    elif "position" in wd:
        p = _position(wd["position"], src, join(wf, "position"))
    else:
        raise FormatError(src, "missing required field (or on_surface)", join(wf, "position"))
    if "orientation" not in wd:
        return p, None
    of = join(wf, "orientation")
    if not isinstance(wd["orientation"], dict):
        return p, _quat(wd["orientation"], src, of)
    if not v2:
        raise FormatError(
            src, f"expected a quaternion [x, y, z, w] (along_normal needs format: "
            f"{FORMAT_V2})", of,
        )  # fmt: skip
    spec_q: AlongNormal = check_along_normal(wd["orientation"], src, of)
    q = resolve_orientation(where.get(of), spec_q, p, uv, src, of)
    where.resolved.setdefault(j, {})["orientation"] = q.tolist()
    return p, q


#: Largest jump (m) allowed between consecutive free segments' end and start positions.
CONTINUITY_TOL = 1e-3


def _check_continuity(segments, src: str) -> None:
    for i in range(1, len(segments)):
        a, b = segments[i - 1], segments[i]
        if a.mode == "free" and b.mode == "free":
            gap = float(np.linalg.norm(a.values[-1] - b.values[0]))
            if gap > CONTINUITY_TOL:
                raise FormatError(
                    src,
                    f"does not continue from the end of segments[{i - 1}] "
                    f"(off by {gap * 1e3:.1f} mm)",
                    f"segments[{i}].waypoints[0].position",
                )
        if a.mode == "surface" and b.mode == "surface":
            gap = float(np.linalg.norm(a.values[-1][:2] - b.values[0][:2]))
            if gap > 1e-6:
                raise FormatError(
                    src,
                    f"does not continue from the end of segments[{i - 1}] (uv off by {gap:.3g})",
                    f"segments[{i}].waypoints[0].uv",
                )


def _uv(value, src: str, field: str, shape: tuple) -> np.ndarray:
    a = check_array(value, src, field, shape)
    if np.any(a < 0.0) or np.any(a > 1.0):
        raise FormatError(src, "expected surface coordinates in [0, 1]", field)
    return a


def _points(value, src: str, field: str, n: int | None = None) -> np.ndarray:
    """Points (k, 3) in metres, k >= 1 (k = n when given), within 10 m of the robot."""
    a = check_array(value, src, field, (n, 3))
    if len(a) == 0:
        raise FormatError(src, "expected at least one point", field)
    if np.abs(a).max() > MAX_POSITION_M:
        raise FormatError(
            src, f"expected points within {MAX_POSITION_M:g} m of the robot's base", field
        )  # fmt: skip
    return a


def check_scenario(task: str, scn: dict, segment_names: list[str], src: str) -> None:
    """A ``csa.task/1`` scenario: the blocks the bundled study tasks' scenarios are made
    of, recognised by their own keys (``holes``: targets off their nominal positions;
    ``marked_region``: a region that needs more force; ``layup_area_uv``: an area to
    cover, with a misaligned segment), each of the right kind; a scenario with none of
    them may carry any JSON data (nothing reads it). ``task`` is not read: a block means
    the same in a task of any name."""
    if not scn:
        return
    f = "scenario"
    blocks = {
        "holes": ("hole_errors", "holder", "rivet_diameter", "insert_tolerance"),
        "marked_region": ("work_to_clear_normal", "work_to_clear_marked", "pad_radius"),
        "layup_area_uv": ("roller_width", "min_pressure", "misaligned_segment", "misalignment_uv"),
    }
    present = [k for k in blocks if k in scn]
    if not present:
        return
    check_keys(scn, src, f, (), tuple(k for b in present for k in (b, *blocks[b])))
    if "holes" in scn:
        holes = _points(scn["holes"], src, join(f, "holes"))
        n = len(holes)
        if "hole_errors" in scn:
            err = check_array(scn["hole_errors"], src, join(f, "hole_errors"), (n, 3))
            if np.abs(err).max() > 0.1:
                raise FormatError(src, "expected errors of 0.1 m at most", join(f, "hole_errors"))
        if "holder" in scn:
            _points(scn["holder"], src, join(f, "holder"), n)
        for key in ("rivet_diameter", "insert_tolerance"):
            if key in scn:
                check_float(scn[key], src, join(f, key), 0.0, 0.1, lo_open=True)
    if "marked_region" in scn:
        mf = join(f, "marked_region")
        mark = check_mapping(scn["marked_region"], src, mf)
        check_keys(mark, src, mf, ("center_uv", "radius_uv"), ())
        _uv(mark["center_uv"], src, join(mf, "center_uv"), (2,))
        check_float(mark["radius_uv"], src, join(mf, "radius_uv"), 0.0, 1.0, lo_open=True)
        for key in ("work_to_clear_normal", "work_to_clear_marked"):
            if key in scn:
                check_float(scn[key], src, join(f, key), 0.0, lo_open=True)
        if "pad_radius" in scn:
            check_float(scn["pad_radius"], src, join(f, "pad_radius"), 0.0, 0.5, lo_open=True)
    if "layup_area_uv" in scn:
        area = _uv(scn["layup_area_uv"], src, join(f, "layup_area_uv"), (2, 2))
        if not (area[0, 0] < area[1, 0] and area[0, 1] < area[1, 1]):
            raise FormatError(
                src, "expected [[u0, v0], [u1, v1]] with u0 < u1 and v0 < v1",
                join(f, "layup_area_uv"),
            )  # fmt: skip
        if "roller_width" in scn:
            check_float(scn["roller_width"], src, join(f, "roller_width"), 0.0, 1.0, lo_open=True)
        if "min_pressure" in scn:
            check_float(scn["min_pressure"], src, join(f, "min_pressure"), 0.0)
        if "misaligned_segment" in scn:
            check_str(scn["misaligned_segment"], src, join(f, "misaligned_segment"),
                      segment_names)  # fmt: skip
        if "misalignment_uv" in scn:
            d = check_array(scn["misalignment_uv"], src, join(f, "misalignment_uv"), (2,))
            if np.abs(d).max() > 1.0:
                raise FormatError(
                    src, "expected offsets of 1 at most", join(f, "misalignment_uv")
                )  # fmt: skip
