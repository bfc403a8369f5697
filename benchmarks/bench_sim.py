"""Time one control tick of the simulated cell, split into its parts.

Run ``python benchmarks/bench_sim.py``. For each scenario, after a settling phase, it
times ticks of

* physics: :meth:`Cell.physics_step` (the tool's spring force and ``stepSimulation``),
* state read: :meth:`Cell.read` (``getJointStates``, then one call of the compiled
  read-out, csa_cli/sim/readout.py: TCP pose and twist by forward kinematics, F/T
  wrench, force filter),
* controller: ``command_pose`` / ``command_hybrid`` (one call of the compiled controller,
  csa_cli/sim/kernel.py: pose error, Jacobian, damped-least-squares IK, joint limits;
  then ``setJointMotorControlArray``),

and reports microseconds per tick (median of several blocks) and the real-time factor
at the cell's 1 kHz rate: ``1 ms / (physics + read + controller)``.

Scenarios: the pad in free space tracking a circle; the pad sliding at 10 N on a flat
plate mesh (20 x 20 cells, 800 triangles); the roller at 8 N on a curved patch
(cylinder arc, 560 triangles); the pad sliding again with the arm links' collision
meshes kept (``arm_collision=True``), to show what the collision filtering saves; and
one layup pass of the roller at 20 N on the bundled wing mesh (1 cm triangles), for the
roller's collision shape and for the capsule it replaced (see ``csa_cli/sim/tools.py``),
with the normal force's spread while rolling.

Times are CPU time of the benchmark's thread (``time.thread_time``, about 0.6 us per
reading included in each part), so that other processes on the machine disturb them
less than wall-clock time would.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from csa_cli.core.frames import frame_from_normal_heading, quat_from_matrix  # noqa: E402
from csa_cli.sim import Cell, ik_solve  # noqa: E402

DOWN = np.array([1.0, 0.0, 0.0, 0.0])
BLOCKS, BLOCK = 5, 1000  # timed ticks: BLOCKS x BLOCK
SETTLE = 1000


def plate_mesh(n: int = 20, size: float = 0.6):
    x = np.linspace(-size / 2, size / 2, n + 1)
    gx, gy = np.meshgrid(x, x)
    vertices = np.c_[gx.ravel(), gy.ravel(), np.zeros(gx.size)]
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (i * (n + 1) + j).ravel()
    b, c = a + 1, a + n + 1
    faces = np.r_[np.c_[a, b, c + 1], np.c_[a, c + 1, c]]
    return vertices, faces


def arc_mesh(radius: float = 0.4, half_angle: float = 0.45, width: float = 0.3, n: int = 40):
    th = np.linspace(-half_angle, half_angle, n + 1)
    y = np.linspace(-width / 2, width / 2, 7)
    gt, gy = np.meshgrid(th, y, indexing="ij")
    vertices = np.c_[radius * np.sin(gt.ravel()), gy.ravel(), radius * np.cos(gt.ravel()) - radius]
    m = len(y)
    i, j = np.meshgrid(np.arange(n), np.arange(m - 1), indexing="ij")
    a = (i * m + j).ravel()
    b, c = a + 1, a + m
    faces = np.r_[np.c_[a, c, c + 1], np.c_[a, c + 1, b]]
    return vertices, faces


def _time(cell: Cell, command, targets: list) -> dict:
    """Run one tick per entry of ``targets`` (precomputed command arguments), timing
    ``command(*args)``, the physics and the read; per-block medians of each part, us."""
    parts = {"physics": [], "read": [], "controller": []}
    clock = time.thread_time
    it = iter(targets)
    for _ in range(BLOCKS):
        tc = tp = tr = 0.0
        for _ in range(BLOCK):
            args = next(it)
            t0 = clock()
            command(*args)
            t1 = clock()
            cell.physics_step()
            t2 = clock()
            cell.read()
            t3 = clock()
            tc += t1 - t0
            tp += t2 - t1
            tr += t3 - t2
        parts["controller"].append(tc / BLOCK * 1e6)
        parts["physics"].append(tp / BLOCK * 1e6)
        parts["read"].append(tr / BLOCK * 1e6)
    out = {k: float(np.median(v)) for k, v in parts.items()}
    out["total"] = out["physics"] + out["read"] + out["controller"]
    out["realtime_factor"] = cell.dt * 1e6 / out["total"]
    return out


def _drive(cell: Cell, command, targets: list) -> dict:
    for args in targets[:SETTLE]:
        command(*args)
        cell.step()
    return _time(cell, command, targets[SETTLE:])


def _times(cell: Cell) -> np.ndarray:
    return cell.dt * np.arange(1, SETTLE + BLOCKS * BLOCK + 1)


def free_space() -> dict:
    with Cell.create("pad") as cell:
        c = cell.measure().tcp_pos + np.array([0.05, 0.0, -0.05])
        targets = [
            (
                c + 0.08 * np.array([np.cos(2 * t), np.sin(2 * t), 0.0]),
                DOWN,
                0.16 * np.array([-np.sin(2 * t), np.cos(2 * t), 0.0]),
            )
            for t in _times(cell)
        ]
        cell.reset(ik_solve(cell, c + [0.08, 0.0, 0.0], DOWN))
        return _drive(cell, lambda p, q, v: cell.command_pose(p, q, vel_ff=v), targets)


def pad_on_plate(arm_collision: bool = False) -> dict:
    top = 0.1
    with Cell.create(
        "pad", plate_mesh(), ([0.5, 0.0, top], [0, 0, 0, 1]), arm_collision=arm_collision
    ) as cell:
        cell.reset(ik_solve(cell, [0.4, 0.0, top + 0.002], DOWN))
        normal = np.array([0.0, 0.0, 1.0])
        targets = [  # back and forth over 20 cm, weaving +-5 cm
            (
                np.array([0.4 + 0.1 * (1 - np.cos(0.5 * t)), 0.05 * np.sin(0.7 * t), top]),
                np.array([0.05 * np.sin(0.5 * t), 0.035 * np.cos(0.7 * t), 0.0]),
            )
            for t in _times(cell)
        ]
        forces = []

        def cmd(pos, vel):
            forces.append(cell.command_hybrid(pos, DOWN, normal, 10.0, vel_ff=vel).force)

        out = _drive(cell, cmd, targets)
        f = np.array(forces[SETTLE:])
        out["force_mean_N"], out["force_max_dev_N"] = float(f.mean()), float(np.abs(f - 10).max())
        return out


def roller_on_patch() -> dict:
    radius, apex = 0.4, np.array([0.5, 0.0, 0.15])
    centre = apex - [0.0, 0.0, radius]
    with Cell.create("roller", arc_mesh(radius), (apex, [0, 0, 0, 1])) as cell:

        def on_arc(th):
            n = np.array([np.sin(th), 0.0, np.cos(th)])
            quat = quat_from_matrix(frame_from_normal_heading(n, np.array([1.0, 0.0, 0.0])))
            return centre + radius * n, n, quat

        targets = []
        for t in _times(cell):  # slow passes over +-0.25 rad of arc
            th, dth = 0.25 * np.sin(0.2 * t), 0.05 * np.cos(0.2 * t)
            pos, n, quat = on_arc(th)
            targets.append((pos, quat, n, radius * dth * np.array([np.cos(th), 0.0, -np.sin(th)])))
        forces = []

        def cmd(pos, quat, n, vel):
            forces.append(cell.command_hybrid(pos, quat, n, 8.0, vel_ff=vel).force)

        p0, n0, q0 = on_arc(0.0)
        cell.reset(ik_solve(cell, p0 + 0.002 * n0, q0))
        out = _drive(cell, cmd, targets)
        f = np.array(forces[SETTLE:])
        out["force_mean_N"], out["force_max_dev_N"] = float(f.mean()), float(np.abs(f - 8).max())
        return out


#: The roller's collision before it became a sphere (tools.py documents the trade-off).
CAPSULE_ROLLER = (
    '<collision><origin rpy="1.57079632679 0 0" xyz="0 0 0"/>'
    '<geometry><capsule radius="0.025" length="0.08"/></geometry></collision>'
)


def roller_on_wing(collision: str | None = None) -> dict:
    """One layup pass (u = 0.3, v 0.1 -> 0.9 in 6 s) at 20 N on the wing mesh;
    ``collision``: a URDF ``<collision>`` element replacing the roller's."""
    import dataclasses
    import re

    from csa_cli.core.surface import point_frame
    from csa_cli.files.task_file import load_task
    from csa_cli.learn import world_surface
    from csa_cli.sim import get_tool

    task = load_task(ROOT / "tasks" / "layup.yaml")
    surf = world_surface(task)
    tool = get_tool("roller")
    if collision is not None:
        urdf = re.sub(r"<collision>.*?</collision>", collision, tool.urdf, count=1, flags=re.S)
        tool = dataclasses.replace(tool, urdf=urdf)
    pose = (task.workpiece_position, task.workpiece_orientation)
    u, v0, v1, duration, f_set, onload = 0.3, 0.1, 0.9, 6.0, 20.0, 0.8

    def frame(v):
        r, _, r_v, n = point_frame(surf, u, v)
        heading = r_v / np.linalg.norm(r_v)
        return r, r_v, n, quat_from_matrix(frame_from_normal_heading(n, heading))

    with Cell.create(tool, str(task.mesh_path), pose) as cell:
        r, _, n, quat = frame(v0)
        cell.reset(ik_solve(cell, r + 0.002 * n, quat))
        targets = []
        rate = (v1 - v0) / duration
        for t in _times(cell):
            moving = t > onload
            v = min(v0 + rate * max(t - onload, 0.0), v1)
            r, r_v, n, quat = frame(v)
            targets.append((r, quat, n, r_v * rate if moving and v < v1 else None))
        forces = []

        def cmd(pos, quat, n, vel):
            forces.append(cell.command_hybrid(pos, quat, n, f_set, vel_ff=vel).force)

        out = _drive(cell, cmd, targets)
        f = np.array(forces[SETTLE:]) - f_set
        out["force_std_N"] = float(f.std())
        out["force_max_dev_N"] = float(np.abs(f).max())
        out["force_step_N"] = float(np.abs(np.diff(f)).mean())
        return out


def main() -> dict:
    """Run every scenario; print a table and return {scenario: {figure: value}}."""
    results = {
        "free_space": free_space(),
        "pad_on_plate": pad_on_plate(),
        "roller_on_patch": roller_on_patch(),
        "pad_on_plate_arm_meshes": pad_on_plate(arm_collision=True),
        "roller_on_wing": roller_on_wing(),
        "roller_on_wing_capsule": roller_on_wing(CAPSULE_ROLLER),
    }
    print(
        f"{'scenario':26s} {'physics':>8s} {'read':>8s} {'control':>8s} {'total':>8s}"
        f" {'x real time':>12s}   (us per 1 ms tick)"
    )
    for name, r in results.items():
        extra = ""
        if "force_mean_N" in r:
            extra = f"   force {r['force_mean_N']:.2f} N, max dev {r['force_max_dev_N']:.2f} N"
        elif "force_std_N" in r:
            extra = (
                f"   force dev: std {r['force_std_N']:.2f} N, max {r['force_max_dev_N']:.2f} N,"
                f" mean tick step {r['force_step_N']:.3f} N"
            )
        print(
            f"{name:26s} {r['physics']:8.1f} {r['read']:8.1f} {r['controller']:8.1f}"
            f" {r['total']:8.1f} {r['realtime_factor']:12.1f}{extra}"
        )
    return results


if __name__ == "__main__":
    main()
