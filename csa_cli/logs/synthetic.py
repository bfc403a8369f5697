"""Synthetic runs with known input patterns, for tests and benchmarks.

A synthetic run is a few seconds of ticks at a fixed rate whose operator input is a set
of windows: in each window the device is held at a constant displacement (corrective
condition) and/or the hand moves at a constant velocity (manual, divisible). Outside the
windows the device is at neutral and the hand still (but it may stay displaced after a
move). The expected input time of Eq. 8-9 is then known in closed form.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import schema as S

LINK_NAMES = tuple(f"panda_link{i}" for i in range(8)) + ("panda_hand",)


@dataclass(frozen=True)
class Window:
    """[t0, t1): device held at ``displacement`` (normalised axes) and hand moving at
    ``velocity`` (m/s)."""

    t0: float
    t1: float
    displacement: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass
class SyntheticRun:
    config: dict
    scene: S.Scene
    ticks: dict[str, object]
    events: list[S.Event]
    summary: dict
    windows: list[Window] = field(default_factory=list)


def grid_mesh(nu: int = 12, nv: int = 8, z: float = 0.0) -> S.Mesh:
    """A flat 0.3 m x 0.2 m patch (a stand-in work piece / surface)."""
    u, v = np.meshgrid(np.linspace(-0.15, 0.15, nu), np.linspace(-0.1, 0.1, nv), indexing="ij")
    verts = np.stack([u.ravel() + 0.5, v.ravel(), np.full(u.size, z)], 1)
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])
    return S.Mesh(verts, faces)


def synthetic_run(
    duration_s: float = 3.0,
    rate_hz: float = 1000.0,
    windows: list[Window] | None = None,
    condition: str = "corrective",
    task: str = "polishing",
    participant: str | None = "P01",
    trial: int | None = 1,
    quality: dict | None = None,
    passed: bool = True,
    seed: int = 0,
) -> SyntheticRun:
    """Build a run's columns (every numeric tick field, links, strings)."""
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * rate_hz))
    t = np.arange(n) / rate_hz
    windows = list(windows) if windows is not None else []
    inp = np.zeros((n, 3))
    vel = np.zeros((n, 3))
    for w in windows:
        m = (t >= w.t0) & (t < w.t1)
        inp[m] = w.displacement
        vel[m] = w.velocity
    hand = np.array([0.4, 0.0, 0.3]) + np.cumsum(vel, axis=0) / rate_hz
    phase = np.clip(1.0 - t / max(duration_s, 1e-9), 0.0, 1.0)
    half = n // 2
    segment = np.where(np.arange(n) < half, 0, 1)
    mode = np.where(segment == 0, "free", "surface")
    names = np.where(segment == 0, "approach", "polish")
    path = np.stack([0.4 + 0.1 * t / duration_s, 0.05 * np.sin(t), 0.3 - 0.05 * t / duration_s], 1)
    correction = 0.02 * inp
    nominal = path.copy()
    commanded = nominal + correction
    tool = commanded + rng.normal(0, 1e-4, (n, 3))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    q = np.tile(np.linspace(-0.5, 0.5, 7), (n, 1)) + 0.01 * np.sin(t)[:, None]
    dq = np.gradient(q, axis=0) * rate_hz
    tau = np.tile(np.linspace(-8.0, 8.0, 7), (n, 1)) + np.cos(t)[:, None]
    force = np.where(segment == 1, 10.0 + 0.5 * np.sin(2 * np.pi * t), 0.0)
    wrench = np.zeros((n, 6))
    wrench[:, 2] = force
    flags = np.zeros(n, dtype=np.int64)
    flags[(t > 0.5 * duration_s) & (t < 0.55 * duration_s)] |= S.FLAG_BITS["edge_clamped"]
    flags[force > 10.4] |= S.FLAG_BITS["force_capped"]
    links = np.zeros((n, len(LINK_NAMES), 7))
    links[:, :, 6] = 1.0
    heights = np.linspace(0.0, 1.0, len(LINK_NAMES))
    links[:, :, 0] = (heights[None, :] * tool[:, 0:1]).astype(float)
    links[:, :, 1] = heights[None, :] * tool[:, 1:2]
    links[:, :, 2] = 0.333 + heights[None, :] * (tool[:, 2:3] - 0.333)
    ticks = {
        "t": t,
        "segment": segment,
        "segment_name": list(names),
        "mode": list(mode),
        "phase": phase,
        "direction": np.ones(n, dtype=np.int64),
        "rate": np.ones(n) - 0.1 * np.abs(inp[:, 0]),
        "input": inp,
        "buttons": np.zeros(n, dtype=np.int64),
        "input_stale": np.zeros(n, dtype=bool),
        "correction": correction,
        "correction_variables": [
            ("x", "y", "z") if s == 0 else ("u", "v", "force") for s in segment
        ],
        "nominal": nominal,
        "commanded": commanded,
        "tool_position": tool,
        "tool_orientation": quat,
        "commanded_position": commanded,
        "nominal_position": nominal,
        "q": q,
        "dq": dq,
        "tau": tau,
        "wrench": wrench,
        "force_measured": force,
        "force_setpoint": np.where(segment == 1, 10.0, 0.0),
        "flags": flags,
        "hand_position": hand,
        "lateness": np.full(n, np.nan),
        "links": links,
    }
    config = {
        "task": {"name": task, "file": f"tasks/{task}.task.yaml"},
        "model": {"sha256": "0" * 64},
        "scenario": {"seed": seed},
        "operator": {"kind": "synthetic"},
        "condition": condition,
        "versions": {"csa": "0.1.0"},
    }
    if participant is not None:
        config["participant"] = participant
    if trial is not None:
        config["trial"] = trial
    events = [S.Event(float(t[half]), "segment", {"from": 0, "to": 1})]
    summary = {
        "passed": passed,
        "quality": quality if quality is not None else {"fraction_polished": 0.9},
        "total_time_s": float(n / rate_hz),
    }
    return SyntheticRun(
        config,
        S.Scene(LINK_NAMES, grid_mesh(), grid_mesh(z=0.001)),
        ticks,
        events,
        summary,
        windows,
    )


def tick_records(run: SyntheticRun):
    """The run's ticks as (t, record) pairs, as ``csa run`` passes them to ``tick``."""
    ticks = run.ticks
    n = len(ticks["t"])
    keys = [k for k in ticks if k != "t"]
    for i in range(n):
        yield float(ticks["t"][i]), {k: ticks[k][i] for k in keys}
