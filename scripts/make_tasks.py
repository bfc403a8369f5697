"""Generate the bundled task files (tasks/*.yaml), designed like the paper's (Sec. V-C).

The files are ordinary hand-writable ``csa.task/2`` YAML (made as ``csa.task/1``
documents and converted by ``csa migrate``'s converter); this script only does the
arithmetic (surface points and tool orientations at the ends of approaches) so the
bundled tasks are exact and consistent with the bundled surfaces. Deterministic.

- rivets: pick three 6.35 mm rivets from a holder right of the cowling and place each
  into its hole on the cowling's top ridge. Free-space segments with gripper events;
  the holder is calibrated (corrections scaled to zero while picking); two of the
  three holes are 3 mm off where the model believes (target_offset variabilities).
- polishing: three overlapping circles over the cowling's exterior at a light 5 N;
  a marked region needs about 15 N to clear (a region variability).
- layup: ten roller passes along the span of the wing-like surface at 20 N, one of
  them (roll_6) misaligned so that a strip is missed without a correction.

Run: ``python scripts/make_tasks.py`` (``make tasks``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from csa_cli.core import surface as S  # noqa: E402
from csa_cli.core.frames import frame_from_normal_heading, quat_from_matrix  # noqa: E402
from csa_cli.files.atomic import write_text  # noqa: E402
from csa_cli.files.surface_file import load_surface  # noqa: E402
from csa_cli.files.yamlio import dump_yaml  # noqa: E402

DOWN = [1.0, 0.0, 0.0, 0.0]  # tool z pointing down (180 deg about x), [x, y, z, w]
COWLING_AT = [0.5, 0.0, 0.15]  # on a 15 cm fixture, so the arm is not folded
WING_AT = [0.5, 0.0, 0.15]
STANDOFF = 0.004  # approaches end this far above the surface (on-loading closes it)


def r6(x) -> list:
    return [round(float(v), 6) for v in x]


def world_surface(name: str, position) -> S.Surface:
    surf, _ = load_surface(ROOT / "surfaces" / f"{name}.surface.yaml")
    return S.Surface(
        surf.degree, surf.knots_u, surf.knots_v, surf.control_points + np.asarray(position),
        surf.frame,
    )  # fmt: skip


#: |w| below this: the rotation is a half-turn, whose sign :func:`stable_quat` fixes
HALF_TURN_W = 1e-9


def stable_quat(rot: np.ndarray) -> np.ndarray:
    """The quaternion [x, y, z, w] of a rotation matrix, its sign fixed whatever the
    round-off: w >= 0 (:func:`quat_from_matrix`), and for a half-turn (w = 0 to
    round-off; q and -q are both w = 0) the first non-zero component positive. Without
    the second rule the sign of a tool-down orientation followed the sign of a 1e-17
    residue of the surface normal, and the files' quaternions flipped with it."""
    q = quat_from_matrix(rot)
    if abs(q[3]) < HALF_TURN_W:
        q[3] = 0.0
        lead = next(c for c in q if abs(c) > HALF_TURN_W)
        q = q if lead > 0 else -q
    return q


def contact_pose(surf: S.Surface, u: float, v: float, heading, standoff: float = STANDOFF):
    """Point above (u, v) and the tool orientation there (z into the surface)."""
    r, _, _, n = S.point_frame(surf, u, v)
    rot = frame_from_normal_heading(n, np.asarray(heading, dtype=float))
    return r + standoff * n, stable_quat(rot)


def wp(t, position, orientation=None) -> dict:
    d = {"t": round(float(t), 6), "position": r6(position)}
    if orientation is not None:
        d["orientation"] = r6(orientation)
    return d


def free(name, waypoints, scale=None, gamma=0.0, events=None) -> dict:
    seg = {"name": name, "mode": "free", "waypoints": waypoints}
    if scale is not None:
        seg["corrections"] = {"scale": scale, "gamma": gamma}
    if events:
        seg["events"] = events
    return seg


def header(name: str, description: str, surface: str, position, tool: str) -> dict:
    return {
        "format": "csa.task/1",
        "name": name,
        "description": description,
        "surface": f"../surfaces/{surface}.surface.yaml",
        "workpiece": {
            "mesh": f"../surfaces/{surface}.stl",
            "position": r6(position),
            "orientation": [0.0, 0.0, 0.0, 1.0],
        },
        "robot": "panda",
        "tool": {"name": tool},
        # the operator stands across the table, facing the robot: device +x (away
        # from the operator) is world -x, device +y (operator's left) is world -y
        "input": {"rotation": [[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]},
        "control_rate": 1000,
    }


# ------------------------------------------------------------------------------------


def rivets() -> dict:
    crest = COWLING_AT[2] + 0.25 * (1 - np.cos(np.radians(50))) + 0.02  # top of the arc
    holes = [[COWLING_AT[0], y, crest] for y in (-0.09, 0.0, 0.09)]
    holder = [[0.45, y, 0.17] for y in (-0.30, -0.34, -0.38)]  # on a fixture, clear of the part
    rivet_grip = 0.012  # grip the rivet this far below its head
    clear = 0.10  # travel height above holder and holes
    home = [0.35, -0.15, 0.35]
    doc = header(
        "rivets",
        "Pick three 6.35 mm rivets from a holder and insert each into its hole on the "
        "cowling's top ridge. Two of the three holes are 3 mm off where the model "
        "believes (registration error).",
        "cowling",
        COWLING_AT,
        "gripper",
    )
    segs = []
    pos = home
    zero = {"x": 0.0, "y": 0.0, "z": 0.0}  # calibrated holder: bumps ignored
    place = {"x": 0.01, "y": 0.01, "z": 0.01}
    for k, (h, src) in enumerate(zip(holes, holder, strict=True), start=1):
        above_src = [src[0], src[1], src[2] + clear]
        grip = [src[0], src[1], src[2] - rivet_grip]
        above_hole = [h[0], h[1], h[2] + clear]
        insert = [h[0], h[1], h[2] + 0.018]  # rivet seated: head 18 mm above the ridge
        segs += [
            free(f"to_holder_{k}", [wp(0, pos, DOWN), wp(2.0, above_src, DOWN)], zero,
                 events={"start": ["gripper_open"]}),
            free(f"pick_{k}", [wp(0, above_src), wp(1.5, grip)], zero,
                 events={"end": ["gripper_close"]}),
            free(f"lift_{k}", [wp(0, grip), wp(1.0, above_src)], zero),
            free(f"transfer_{k}", [wp(0, above_src), wp(2.5, above_hole)], place, gamma=0.9),
            free(f"insert_{k}", [wp(0, above_hole), wp(3.0, insert)], place, gamma=0.9,
                 events={"end": ["gripper_open"]}),
            free(f"retreat_{k}", [wp(0, insert), wp(1.0, above_hole)], zero),
        ]  # fmt: skip
        pos = above_hole
    doc["segments"] = segs
    doc["scenario"] = {
        "holes": [r6(h) for h in holes],
        "hole_errors": [[0.003, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, -0.003, 0.0]],
        "holder": [r6(s) for s in holder],
        "rivet_diameter": 0.00635,
        "insert_tolerance": 0.001,
    }
    return doc


def polishing() -> dict:
    surf = world_surface("cowling", COWLING_AT)
    heading = [1.0, 0.0, 0.0]
    centres = [(0.36, 0.5), (0.5, 0.5), (0.64, 0.5)]
    radius, per_circle, t_circle, force = 0.12, 12, 6.0, 5.0
    doc = header(
        "polishing",
        "Polish the exterior of the cowling with three overlapping circles at a light, "
        "constant 5 N. A marked region needs about three times that force to clear.",
        "cowling",
        COWLING_AT,
        "pad",
    )
    start_uv = (centres[0][0] + radius, centres[0][1])
    above, q = contact_pose(surf, *start_uv, heading)
    home = [0.40, 0.0, 0.35]
    segs = [free("approach", [wp(0, home, DOWN), wp(1.2, above + [0, 0, 0.05], q),
                              wp(2.2, above, q)], {"x": 0.02, "y": 0.02, "z": 0.02})]  # fmt: skip
    for k, (cu, cv) in enumerate(centres, start=1):
        pts = []
        for j in range(per_circle + 1):
            ang = 2 * np.pi * j / per_circle
            pts.append(
                {"t": round(t_circle * j / per_circle, 6),
                 "uv": r6([cu + radius * np.cos(ang), cv + radius * np.sin(ang)]),
                 "force": force}
            )  # fmt: skip
        if k < len(centres):  # slide to the next circle's start along u
            nxt = centres[k][0] + radius
            pts.append({"t": round(t_circle + 0.8, 6), "uv": r6([nxt, cv]), "force": force})
        segs.append(
            {"name": f"circle_{k}", "mode": "surface",
             "orientation": {"mode": "fixed", "heading": heading},
             "waypoints": pts,
             "corrections": {"scale": {"u": 0.05, "v": 0.05, "force": 12.0},
                             "gamma": 1.9},
             "force_cap": 30.0,
             "events": {"start": ["tool_on"]} if k == 1 else {}}
        )  # fmt: skip
        if not segs[-1]["events"]:
            del segs[-1]["events"]
    end_uv = (centres[-1][0] + radius, centres[-1][1])
    end, q_end = contact_pose(surf, *end_uv, heading, standoff=0.0)
    segs.append(free("retreat", [wp(0, end, q_end), wp(1.5, end + [0, 0, 0.10], q_end)],
                     {"x": 0.02, "y": 0.02, "z": 0.02},
                     events={"start": ["tool_off"]}))  # fmt: skip
    doc["dmp"] = {"n_basis": 100}
    doc["segments"] = segs
    doc["scenario"] = {
        "marked_region": {"center_uv": [0.5, 0.62], "radius_uv": 0.03},
        # work (force x sliding distance, N m) a surface cell needs under the pad: one
        # nominal pass at 5 N over a cell gives ~0.15 N m, the marked region needs 3x
        "work_to_clear_normal": 0.08,
        "work_to_clear_marked": 0.3,
        "pad_radius": 0.015,
    }
    return doc


def layup() -> dict:
    surf = world_surface("wing", WING_AT)
    n_pass, v0, v1, t_roll, force = 10, 0.06, 0.94, 6.0, 20.0
    us = np.linspace(0.1, 0.9, n_pass)
    misaligned, offset = 6, 0.075
    doc = header(
        "layup",
        "Ten unidirectional roller passes along the span of a wing-like surface at 20 N. "
        "Pass 6 is misaligned in the nominal model, so a strip is missed without a "
        "correction.",
        "wing",
        WING_AT,
        "roller",
    )
    segs = []
    pos = [0.45, 0.0, 0.35]
    for k, u in enumerate(us, start=1):
        if k == misaligned:
            u = u + offset
        r0, _, rv0, _ = S.point_frame(surf, u, v0)
        heading = rv0 / np.linalg.norm(rv0)  # roll along +v
        above, q = contact_pose(surf, u, v0, heading)
        lifted = above + np.array([0.0, 0.0, 0.04])
        first = wp(0, pos, DOWN if k == 1 else None)
        segs.append(free(f"approach_{k}", [first, wp(1.5, lifted, q), wp(2.3, above, q)],
                         {"x": 0.02, "y": 0.02, "z": 0.01}))  # fmt: skip
        segs.append(
            {"name": f"roll_{k}", "mode": "surface",
             "orientation": {"mode": "motion"},
             "waypoints": [{"t": 0.0, "uv": r6([u, v0]), "force": force},
                           {"t": t_roll, "uv": r6([u, v1]), "force": force}],
             "corrections": {"scale": {"u": 0.1, "v": 0.1, "force": 10.0}, "gamma": 1.9},
             "force_cap": 40.0}
        )  # fmt: skip
        end, q_end = contact_pose(surf, u, v1, heading, standoff=0.0)
        pos = end + np.array([0.0, 0.0, 0.05])
        segs.append(free(f"lift_{k}", [wp(0, end, q_end), wp(1.0, pos, q_end)],
                         {"x": 0.02, "y": 0.02, "z": 0.01}))  # fmt: skip
    doc["dmp"] = {"n_basis": 60}
    doc["segments"] = segs
    doc["scenario"] = {
        "layup_area_uv": [[0.06, 0.06], [0.94, 0.94]],
        "roller_width": 0.05,  # effective pressing width of the 80 mm roller
        "min_pressure": 10.0,
        "misaligned_segment": f"roll_{misaligned}",
        "misalignment_uv": [offset, 0.0],
    }
    return doc


def main() -> None:
    """Write the three study tasks: made as csa.task/1 documents (their scenarios), then
    written as csa.task/2 by ``csa migrate``'s converter (variability, fixtures and
    quality blocks), so the bundled files declare their variability and measures as
    data."""
    from csa_cli.migrate import migrate_task

    out = ROOT / "tasks"
    out.mkdir(exist_ok=True)
    for name, make in (("rivets", rivets), ("polishing", polishing), ("layup", layup)):
        v1 = out / f".{name}.v1.yaml"  # (beside it: its relative paths hold)
        try:
            write_text(v1, dump_yaml(make()))
            migrate_task(v1, out / f"{name}.yaml", force=True)
        finally:
            v1.unlink(missing_ok=True)
        print(f"tasks/{name}.yaml")


if __name__ == "__main__":
    main()
