"""Shared fixtures: analytic patches posed at arbitrary rotations and offsets."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

from csa_cli import accel

ROOT = Path(__file__).resolve().parents[1]

# The tests' processes run the tick compiled, whatever run a test makes first (a short
# run's --jit auto would choose interpreted for the whole process: csa_cli.accel.choose).
accel.choose(True)
#: A test of compiled code against its source: skipped where numba is missing or
#: disabled (NUMBA_DISABLE_JIT=1), where there is nothing compiled to compare.
compiled = pytest.mark.skipif(not accel.JIT, reason="numba is not installed or disabled")

#: ``--hypothesis-profile=ci`` (.ci/run): the property tests draw the same examples on
#: every CI run, so that a landing never fails on an example no change brought; a run
#: anywhere else draws new ones (and a failure found so is pinned with ``@example``).
settings.register_profile("ci", derandomize=True, print_blob=True)


class FullDisk:
    """Wraps an open file so that its writes fail as on a full disk (ENOSPC)."""

    def __init__(self, f):
        self._f = f

    def write(self, data):
        raise OSError(28, "No space left on device")

    def flush(self):
        pass

    def close(self):
        self._f.close()


def grid_faces(nu: int, nv: int) -> np.ndarray:
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])


def rotation(rotvec) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(rotvec).as_matrix()


class Analytic:
    """An analytic patch: grid vertices in a local frame, posed by (R, t).

    ``distance(points)`` is the exact distance of world points to the analytic surface
    (for points near it).
    """

    def __init__(self, kind: str, rot: np.ndarray, off: np.ndarray, n: int = 60):
        self.kind, self.rot, self.off = kind, rot, off
        a = np.linspace(-0.15, 0.15, n)
        b = np.linspace(-0.1, 0.1, n)
        if kind == "plane":
            x, y = np.meshgrid(a, b, indexing="ij")
            local = np.stack([x, y, np.zeros_like(x)], -1)
        elif kind == "cylinder":
            self.radius = 0.3
            th, y = np.meshgrid(np.linspace(-0.6, 0.6, n), b, indexing="ij")
            local = np.stack([self.radius * np.sin(th), y, self.radius * np.cos(th)], -1)
        elif kind == "saddle":
            self.k = 2.0
            x, y = np.meshgrid(a, b, indexing="ij")
            local = np.stack([x, y, self.k * (x**2 - y**2)], -1)
        else:
            raise ValueError(kind)
        self.shape = local.shape[:2]
        self.vertices = local.reshape(-1, 3) @ rot.T + off
        self.faces = grid_faces(*self.shape)

    def local(self, points: np.ndarray) -> np.ndarray:
        return (np.asarray(points) - self.off) @ self.rot

    def distance(self, points: np.ndarray) -> np.ndarray:
        p = self.local(points)
        if self.kind == "plane":
            return np.abs(p[:, 2])
        if self.kind == "cylinder":
            return np.abs(np.hypot(p[:, 0], p[:, 2]) - self.radius)
        # saddle: distance to z = k (x^2 - y^2), by Newton on the foot point
        from scipy.optimize import minimize

        out = np.empty(len(p))
        for i, q in enumerate(p):

            def f(xy, q=q):
                height = self.k * (xy[0] ** 2 - xy[1] ** 2) - q[2]
                return (xy[0] - q[0]) ** 2 + (xy[1] - q[1]) ** 2 + height**2

            out[i] = np.sqrt(minimize(f, q[:2], method="BFGS", options={"gtol": 1e-14}).fun)
        return out


POSES = [
    (np.zeros(3), np.zeros(3)),
    (np.array([0.3, -0.5, 0.7]), np.array([0.4, -0.2, 0.3])),
    (np.array([2.0, 0.4, -1.1]), np.array([-1.0, 2.0, 0.5])),
]


@pytest.fixture(params=["plane", "cylinder", "saddle"])
def analytic(request) -> Analytic:
    rv, off = POSES[1]
    return Analytic(request.param, rotation(rv), off)


def assert_allclose(a, b, atol, msg=""):
    np.testing.assert_allclose(a, b, rtol=0, atol=atol, err_msg=msg)


@pytest.fixture
def started_writers(monkeypatch) -> list:
    """The log-writer processes (``worker.LoggerProcess``) started during the test, in
    order: csa_cli.logs.worker's class replaced by a subclass that records each."""
    from csa_cli.logs import worker

    started: list = []

    class Recorded(worker.LoggerProcess):
        def __init__(self, formats):
            super().__init__(formats)
            started.append(self)

    monkeypatch.setattr(worker, "LoggerProcess", Recorded)
    return started


@pytest.fixture
def saved(monkeypatch):
    """The figures saved during the test: [(format, Figure)]."""
    from matplotlib.figure import Figure

    out = []
    save = Figure.savefig

    def record(self, fname, *args, **kwargs):
        out.append((kwargs.get("format"), self))
        return save(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", record)
    return out
