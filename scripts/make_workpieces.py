"""Generate the bundled work-piece meshes (surfaces/*.stl) and fit their surface files.

The three work pieces of the paper's study (Sec. V-C), in part coordinates (metres,
z up, origin at the centre of the part's footprint); the task files place them in the
robot's world:

- cowling: the top skin of an engine-inlet cowling section, a cylinder arc of radius
  0.25 m over +-50 degrees, 0.30 m long (axis along y). Its crest line (x = 0) is the
  top ridge that carries the fastener holes used by tasks/rivets.yaml.
- wing: a wing-like layup surface: the upper surface of a NACA 0015-like section from
  10 % to 90 % chord (0.5 m chord), 0.5 m span, bowed 20 mm along the span so it is
  doubly curved.
- plate: a flat 0.30 m x 0.30 m plate, 10 mm above the table.

Run: ``python scripts/make_workpieces.py`` (``make surfaces``). The output is
deterministic: running it twice gives identical files.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from csa_cli.files.mesh import save_mesh  # noqa: E402
from csa_cli.fit import fit_mesh_file  # noqa: E402

COWLING_RADIUS = 0.25
COWLING_HALF_ANGLE = np.radians(50.0)
COWLING_LENGTH = 0.30
COWLING_EDGE_HEIGHT = 0.02


def grid_faces(nu: int, nv: int) -> np.ndarray:
    """Two counter-clockwise triangles per grid cell (normal = d/du x d/dv side)."""
    idx = np.arange(nu * nv).reshape(nu, nv)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])


def cowling(nu: int = 41, nv: int = 31) -> np.ndarray:
    """Vertices (nu, nv, 3): u across the arc (+x), v along the axis (+y)."""
    th = np.linspace(-COWLING_HALF_ANGLE, COWLING_HALF_ANGLE, nu)
    y = np.linspace(-COWLING_LENGTH / 2, COWLING_LENGTH / 2, nv)
    t, yy = np.meshgrid(th, y, indexing="ij")
    zc = COWLING_EDGE_HEIGHT - COWLING_RADIUS * np.cos(COWLING_HALF_ANGLE)
    return np.stack([COWLING_RADIUS * np.sin(t), yy, zc + COWLING_RADIUS * np.cos(t)], axis=-1)


def wing(nu: int = 41, nv: int = 51) -> np.ndarray:
    chord, thickness = 0.5, 0.15
    xc = np.linspace(0.1, 0.9, nu)
    y = np.linspace(-0.25, 0.25, nv)
    x, yy = np.meshgrid(xc, y, indexing="ij")
    half = (
        5
        * thickness
        * (0.2969 * np.sqrt(x) - 0.1260 * x - 0.3516 * x**2 + 0.2843 * x**3 - 0.1015 * x**4)
    )
    z = 0.02 + chord * half + 0.02 * (yy / 0.25) ** 2
    return np.stack([chord * (x - 0.5), yy, z], axis=-1)


def plate(nu: int = 16, nv: int = 16) -> np.ndarray:
    g = np.linspace(-0.15, 0.15, nu)
    h = np.linspace(-0.15, 0.15, nv)
    x, y = np.meshgrid(g, h, indexing="ij")
    return np.stack([x, y, np.full_like(x, 0.01)], axis=-1)


PIECES = {"cowling": cowling, "wing": wing, "plate": plate}


def main(out_dir: Path = ROOT / "surfaces") -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, make in PIECES.items():
        grid = make()
        nu, nv = grid.shape[:2]
        mesh_path = out_dir / f"{name}.stl"
        save_mesh(mesh_path, grid.reshape(-1, 3), grid_faces(nu, nv))
        summary = fit_mesh_file(
            str(mesh_path.relative_to(ROOT)) if mesh_path.is_relative_to(ROOT) else mesh_path,
            out_dir / f"{name}.surface.yaml",
            (3, 3),
            (16, 16),
            1e-6,
            2,
            "m",
        )
        print(
            f"{name}: {summary['n_vertices']} vertices, fit RMS {summary['rms_mm']:.4f} mm, "
            f"max {summary['max_mm']:.4f} mm"
        )


if __name__ == "__main__":
    main()
