"""``csa learn``: a task file (or demonstrations) in, a model file out.

Per segment: a reference trajectory (minimum-jerk through the waypoints, or the
demonstrations), sampled at the control rate; one forward and one backward DMP per
state variable (:mod:`csa_cli.core.dmp`); in free space, the orientation waypoints
(nlerp with the min-jerk timing, the paper's scheme).

Surface-relative waypoints (``csa.task/2``) are resolved when the task is loaded
(:mod:`csa_cli.files.task_surface`), so the model holds world positions and
quaternions only. :func:`orientation_warnings` reports tool orientations that will
fight the surface: a free waypoint at or near the surface with its tool axis far from
the normal, and a contact whose start (or end) orientation differs from what the
executor commands there.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__
from .core import dmp as D
from .core.minjerk import minjerk, sample_times
from .errors import CsaError, FormatError, shown
from .files.demo_file import load_demo
from .files.fields import sha256_file
from .files.model_file import FORMAT as MODEL_FORMAT
from .files.model_file import save_model
from .files.task_file import Task, load_task
from .learned import check_learned_demos, learned_entry


@dataclass(frozen=True)
class Reference:
    """A segment's sampled reference: times (n,), values (n, 3), orientations (n, 4),
    and, for analytic (min-jerk) references, exact velocities and accelerations."""

    t: np.ndarray
    y: np.ndarray
    q: np.ndarray | None
    yd: np.ndarray | None = None
    ydd: np.ndarray | None = None


def reference(seg, rate: float) -> Reference:
    """Minimum-jerk reference of a task segment at the control rate."""
    t = sample_times(0.0, seg.duration, rate)
    return Reference(
        t,
        minjerk(seg.t, seg.values, t),
        None,
        minjerk(seg.t, seg.values, t, derivative=1),
        minjerk(seg.t, seg.values, t, derivative=2),
    )


#: bytes of memory per reference sample that learning a segment takes at its peak (the
#: sampled reference, its derivatives, the forcing targets both ways; the basis rows are
#: fitted in chunks of a bounded size, :data:`csa_cli.core.dmp.CHUNK`), with a margin.
BYTES_PER_SAMPLE = 240
#: bytes: what learning takes besides the samples (the interpreter, numpy, scipy).
BASE_BYTES = 120_000_000


def reference_samples(task: Task) -> list[int]:
    """Samples of each segment's reference at the control rate (as :func:`reference`
    draws them: ``round(duration * rate) + 1``)."""
    return [round(seg.duration * task.control_rate) + 1 for seg in task.segments]


def memory_estimate(task: Task) -> int:
    """Bytes ``csa learn`` needs for a task from its waypoints:
    :data:`BASE_BYTES` + :data:`BYTES_PER_SAMPLE` x the largest segment's samples
    (segments are learned one after the other) + 32 bytes x every other segment's
    samples (the references kept for the plot and summary)."""
    n = reference_samples(task)
    return BASE_BYTES + BYTES_PER_SAMPLE * max(n) + 32 * (sum(n) - max(n))


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (``MemAvailable`` of
    /proc/meminfo), or None where it cannot be read."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


#: bytes: the budget where the machine's available memory cannot be read.
FALLBACK_BUDGET = 2_000_000_000


def default_budget() -> int:
    """The default ``--max-memory``: half the machine's available memory."""
    avail = available_memory()
    return FALLBACK_BUDGET if avail is None else avail // 2


_UNITS = {"": 1, "B": 1, "K": 10**3, "KB": 10**3, "M": 10**6, "MB": 10**6,
          "G": 10**9, "GB": 10**9, "KIB": 2**10, "MIB": 2**20, "GIB": 2**30}  # fmt: skip


def parse_size(text: str, option: str = "--max-memory") -> int:
    """``"500M"``, ``"2G"``, ``"1.5GB"``, ``"800MiB"`` or a number of bytes, as bytes."""
    s = str(text).strip().upper()
    num = s.rstrip("KMGIB")
    unit = s[len(num) :]
    try:
        value = float(num) if num.isascii() and "_" not in num else math.nan
    except ValueError:
        value = math.nan
    if unit not in _UNITS or not math.isfinite(value) or value <= 0:
        raise CsaError(option, f"expected a size such as 800M or 2G, got '{shown(text)}'")
    return int(value * _UNITS[unit])


def check_memory(task: Task, max_memory: int | None) -> None:
    """Refuse, before anything is allocated, a task whose :func:`memory_estimate`
    exceeds ``max_memory`` bytes (None: :func:`default_budget`)."""
    budget = default_budget() if max_memory is None else max_memory
    need = memory_estimate(task)
    if need > budget:
        n = reference_samples(task)
        k = n.index(max(n))
        last = len(task.segments[k].t) - 1
        raise CsaError(
            str(task.path), f"learning needs about {need / 1e6:,.0f} MB ({max(n):,} "
            f"reference samples in this segment at {task.control_rate:g} Hz, "
            f"{BYTES_PER_SAMPLE} bytes each), more than the {budget / 1e6:,.0f} MB allowed "
            "(--max-memory; default half the available memory): shorten the segment or "
            "lower control_rate", f"segments[{k}].waypoints[{last}].t",
        )  # fmt: skip


def learn_task(
    task_path: str | Path,
    out_path: str | Path,
    demos: tuple[str, ...] = (),
    plot: str | Path | None = None,
    allow_outside: bool = True,
    max_memory: int | None = None,
) -> dict:
    """Learn a task's model and write it atomically.

    Parameters
    ----------
    task_path : path
        The ``csa.task/1`` file.
    out_path : path
        The model file to write (``csa.model/2``).
    demos : paths
        ``csa.demo/1`` demonstration files; when given, each segment is learned from
        them (time-normalised, jointly) instead of from its waypoints.
    plot : path, optional
        PNG of each variable's waypoints, reference and forward/backward rollouts.
    allow_outside : bool
        Whether the task may name files (surface, mesh) outside its own folder. The
        command line gives False unless ``--allow-outside``; a program calling this
        names its own files (the study, the tests), hence the default.
    max_memory : int, optional
        Bytes learning may take (:func:`memory_estimate`); a task needing more is
        refused before anything is allocated. None: half the available memory.

    Returns
    -------
    dict
        Summary (segments, samples, learn time, and ``warnings``: the lines of
        :func:`orientation_warnings`, ``FILE: FIELD: ...``).
    """
    if not str(out_path).strip():  # (Path("") would be the current directory)
        raise CsaError("-o", "expected a file path, got an empty path")
    task = load_task(task_path, inside_only=not allow_outside)
    check_memory(task, max_memory)
    check_transitions(task)
    warnings = orientation_warnings(task, world_surface(task))
    out_path = Path(out_path)
    demo_data = [load_demo(p, task) for p in demos]
    check_learned_demos(task, len(demo_data))
    t0 = time.perf_counter()
    segments, refs = learn_segments(task, demo_data, warnings)
    learn_s = time.perf_counter() - t0
    model = model_doc(task, segments, out_path, demos)
    if plot is not None:
        from .plots import plot_model  # matplotlib only when asked for

        plot_model(task, segments, refs, plot)
    save_model(out_path, model)
    return {
        "task": task.name,
        "output": str(out_path),
        "segments": len(segments),
        "samples": int(sum(len(r.t) for r in refs)),
        "source": "demonstrations" if demos else "waypoints",
        "learn_ms": learn_s * 1e3,
        "warnings": warnings,
    }


#: Largest distance (m) between a free segment's end next to a surface segment and the
#: surface point it meets (approaches may stop short: force on-loading closes the gap).
SURFACE_GAP_TOL = 0.02


def world_surface(task: Task, surface_path=None):
    """The task's surface placed in the world by the work-piece pose (or None).

    ``surface_path`` overrides the task's own (a model's checked reference).
    """
    path = task.surface_path if surface_path is None else surface_path
    if path is None:
        return None
    from .files.surface_file import load_surface
    from .files.task_surface import world_surface as placed

    surf, _ = load_surface(path)
    return placed(surf, task.workpiece_position, task.workpiece_orientation)


def model_surface(model):
    """A loaded model's surface, in the world (or None)."""
    return world_surface(model.task, model.surface_path) if model.surface_path else None


def check_transitions(task: Task) -> None:
    """Free segments that meet a surface segment must end (or start) at its surface
    point, within :data:`SURFACE_GAP_TOL`."""
    surf = world_surface(task)
    if surf is None:
        return
    from .core.surface import point_frame

    segs = task.segments
    for i in range(1, len(segs)):
        a, b = segs[i - 1], segs[i]
        if a.mode == b.mode:
            continue
        if a.mode == "free":  # approach: its end meets b's first (u, v)
            p, uv, fld = a.values[-1], b.values[0][:2], f"segments[{i - 1}].waypoints[-1]"
        else:  # leaving: b's start meets a's last (u, v)
            p, uv, fld = b.values[0], a.values[-1][:2], f"segments[{i}].waypoints[0]"
        r = point_frame(surf, *uv)[0]
        gap = float(np.linalg.norm(p - r))
        if gap > SURFACE_GAP_TOL:
            raise FormatError(
                str(task.path),
                f"is {gap * 1e3:.1f} mm from the surface point at uv {uv.tolist()} it "
                f"meets (at most {SURFACE_GAP_TOL * 1e3:.0f} mm)",
                fld + ".position",
            )


#: m: a free waypoint this close to the surface has its tool axis checked against the normal.
NEAR_SURFACE_M = 0.02
#: degrees: largest angle between a tool axis near the surface and the inward normal.
TOOL_AXIS_WARN_DEG = 15.0
#: degrees: largest turn of the tool where a free segment meets a surface segment.
CONTACT_TURN_WARN_DEG = 5.0


def orientation_warnings(task: Task, surf) -> list[str]:
    """Tool orientations that will fight the surface, as ``FILE: FIELD: ...`` lines.

    - A free waypoint within :data:`NEAR_SURFACE_M` of the surface whose tool z axis is
      more than :data:`TOOL_AXIS_WARN_DEG` from the inward normal at its closest point
      (the suggested quaternion keeps the tool x axis as near as it can).
    - A free segment that ends (starts) next to a surface segment with an orientation
      more than :data:`CONTACT_TURN_WARN_DEG` from the one the executor commands at that
      segment's first (last) (u, v): tool z into the surface, x along the segment's
      heading (``orientation.mode: fixed``) or its direction of motion (``motion``).

    Parameters
    ----------
    task : Task
    surf : Surface or None
        The task's surface in the world (:func:`world_surface`); None: no warnings.
    """
    if surf is None:
        return []
    from .core.frames import matrix_from_quat
    from .core.surface import closest_point

    src, out = str(task.path), []
    segs = task.segments
    for i, seg in enumerate(segs):
        if seg.mode != "free":
            continue
        for j, (p, q) in enumerate(zip(seg.values, seg.orientations, strict=True)):
            u, v, dist = closest_point(surf, p)
            if dist > NEAR_SURFACE_M:
                continue
            rot = matrix_from_quat(q)
            sp = _tool_pose(surf, u, v, rot[:, 0])
            angle = math.degrees(math.acos(min(1.0, max(-1.0, float(-sp.normal @ rot[:, 2])))))
            if angle > TOOL_AXIS_WARN_DEG:
                out.append(
                    f"{src}: segments[{i}].waypoints[{j}]: the tool axis is {angle:.1f} degrees "
                    f"from the surface normal at uv {_fmt(sp.uv, 3)}, {dist * 1e3:.1f} mm from "
                    f"the surface (more than {TOOL_AXIS_WARN_DEG:g}); suggested orientation "
                    f"{_fmt(sp.orientation, 6)} (or {{along_normal: true, heading: "
                    f"{_fmt(sp.heading, 6)}}})"
                )
    for i, seg in enumerate(segs):
        if seg.mode != "surface":
            continue
        for k, at_start in ((i - 1, True), (i + 1, False)):
            if not 0 <= k < len(segs) or segs[k].mode != "free":
                continue
            q_free = segs[k].orientations[-1 if at_start else 0]
            sp = contact_pose(surf, seg, at_start)
            uv = sp.uv
            turn = _angle_deg(q_free, sp.orientation)
            if turn > CONTACT_TURN_WARN_DEG:
                end = "starts" if at_start else "ends"
                wp = f"segments[{k}].waypoints[{-1 if at_start else 0}]"
                out.append(
                    f"{src}: segments[{i}]: the contact {end} {turn:.1f} degrees from the "
                    f"orientation of {wp} (more than {CONTACT_TURN_WARN_DEG:g}): the executor "
                    f"turns the tool at uv {_fmt(uv, 3)} to z into the surface, x along "
                    f"{_fmt(sp.heading, 3)}; suggested orientation for {wp}: "
                    f"{_fmt(sp.orientation, 6)} (or {{along_normal: true, heading: "
                    f"{_fmt(sp.heading, 6)}}})"
                )
    return out


def _tool_pose(surf, u, v, heading):
    """:func:`~csa_cli.files.task_surface.surface_point` with ``heading``, or with the
    u direction where the heading is along the normal."""
    from .files.task_surface import surface_point

    try:
        return surface_point(surf, u, v, heading)
    except ValueError:
        return surface_point(surf, u, v)


def contact_pose(surf, seg, at_start: bool = True):
    """The tool pose the executor commands where a surface segment starts (or ends).

    Tool z into the surface at the segment's first (last) (u, v); x along the segment's
    ``heading`` (``orientation.mode: fixed``) or, for ``motion``, along the world
    direction of its first (last) move in the correction frame's (e_u, e_v) plane.

    Parameters
    ----------
    surf : Surface
        The task's surface in the world.
    seg : Segment
        A surface segment of the task.

    Returns
    -------
    SurfacePoint
        :class:`~csa_cli.files.task_surface.SurfacePoint`; its ``orientation`` is the
        quaternion [x, y, z, w].
    """
    from .core.surface import point_frame

    uv = seg.values[0 if at_start else -1][:2]
    heading = seg.heading
    if seg.orientation_mode == "motion":
        steps = np.diff(seg.values[:, :2], axis=0)
        moving = [d for d in (steps if at_start else steps[::-1]) if np.linalg.norm(d) > 0.0]
        heading = None
        if moving:
            _, ru, rv, _ = point_frame(surf, *uv)
            w = ru * moving[0][0] + rv * moving[0][1]
            eu, ev = surf.frame[:, 0], surf.frame[:, 1]
            heading = eu * float(w @ eu) + ev * float(w @ ev)
    return _tool_pose(surf, uv[0], uv[1], heading)


def _angle_deg(q0, q1) -> float:
    """Angle of the rotation between two unit quaternions, degrees."""
    c = min(1.0, abs(float(np.dot(q0, q1))))
    return math.degrees(2.0 * math.acos(c))


def _fmt(a, digits: int) -> str:
    return "[" + ", ".join(f"{round(float(x), digits) + 0.0:.{digits}g}" for x in a) + "]"


def learn_segments(task: Task, demos=(), warnings: list | None = None):
    """Forward and backward DMPs (and orientation, and learned corrections) of every
    segment; lines of warnings are appended to ``warnings``.

    Returns
    -------
    segments : list of dict
        The model file's ``segments`` entries.
    refs : list of Reference
    """
    out, refs = [], []
    for i, seg in enumerate(task.segments):
        std = None
        if demos:
            runs = [d[seg.name] for d in demos]
            fwd, std = D.imitate_many(
                [(r.t, r.y) for r in runs], n_basis=task.n_basis, alpha=task.alpha
            )
            bwd, _ = D.imitate_many(
                [(r.t, r.y[::-1]) for r in runs], n_basis=task.n_basis, alpha=task.alpha
            )
            ref = Reference(runs[0].t, runs[0].y, runs[0].q)
        else:
            ref = reference(seg, task.control_rate)
            fwd, bwd = D.imitate_pair(
                ref.t, ref.y, n_basis=task.n_basis, alpha=task.alpha, yd=ref.yd, ydd=ref.ydd,
                method="lwr" if task.dmp_weights == "lwr" else "lstsq",
            )  # fmt: skip
        entry = {
            "index": i,
            "name": seg.name,
            "mode": seg.mode,
            "variables": list(seg.variables),
            "duration": float(fwd.duration),
            "forward": fwd.to_dict(),
            "backward": bwd.to_dict(),
        }
        if seg.mode == "free":
            if demos and ref.q is not None:
                k = np.linspace(0, len(ref.t) - 1, 21).round().astype(int)
                entry["orientation"] = {
                    "t": (ref.t[k] * fwd.duration / ref.t[-1]).tolist(),
                    "q": ref.q[k].tolist(),
                }
            else:
                entry["orientation"] = {"t": seg.t.tolist(), "q": seg.orientations.tolist()}
        if std is not None:
            entry["demo_std"] = std.tolist()
        if demos and seg.corrections.learned is not None:
            entry["learned"] = learned_entry(task, i, runs, warnings)
        out.append(entry)
        refs.append(Reference(ref.t, ref.y, ref.q))  # (not its derivatives: memory)
    return out, refs


def model_doc(task: Task, segments: list[dict], out_path: Path, demos=()) -> dict:
    """The ``csa.model/2`` document; paths are stored relative to the model file."""
    base = out_path.resolve().parent

    def ref(p: Path | None):
        if p is None:
            return None
        return {"path": _relative(p, base), "sha256": sha256_file(p)}

    return {
        "format": MODEL_FORMAT,
        "csa_version": __version__,
        "task_name": task.name,
        "task_file": _relative(task.path, base),
        "task_sha256": sha256_file(task.path),
        "task": task.doc,
        "surface": ref(task.surface_path),
        "mesh": ref(task.mesh_path),
        "control_rate": task.control_rate,
        "source": "demonstrations" if demos else "waypoints",
        "demos": [ref(Path(d).resolve()) for d in demos],
        "segments": segments,
    }


def _relative(p: Path, base: Path) -> str:
    import os

    try:
        return os.path.relpath(Path(p).resolve(), base)
    except ValueError:  # another drive (Windows)
        return str(Path(p).resolve())


__all__ = [
    "FormatError",
    "learn_segments",
    "learn_task",
    "contact_pose",
    "model_doc",
    "orientation_warnings",
    "reference",
]
