"""Surface benchmarks: fit of a 100k-vertex mesh, evaluation, closest point; geomdl beside.

Run: ``python benchmarks/bench_surface.py`` (or ``make bench``).
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import median_time, row  # noqa: E402

from csa_cli.core import surface as S  # noqa: E402
from csa_cli.core.surface_fit import fit_surface  # noqa: E402


def cylinder_grid(n_u: int, n_v: int, radius: float = 0.3):
    th, y = np.meshgrid(np.linspace(-0.6, 0.6, n_u), np.linspace(0, 0.4, n_v), indexing="ij")
    pts = np.stack([radius * np.sin(th), y, radius * np.cos(th)], -1)
    idx = np.arange(n_u * n_v).reshape(n_u, n_v)
    a, b = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c, d = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    faces = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return pts, faces


def cylinder_error(surf, radius: float = 0.3) -> float:
    g = np.linspace(0, 1, 201)
    uu, vv = np.meshgrid(g, g, indexing="ij")
    p = S.evaluate(surf, uu.ravel(), vv.ravel())
    return float(np.sqrt(np.mean((np.hypot(p[:, 0], p[:, 2]) - radius) ** 2)))


def main() -> dict:
    out: dict = {}
    print("surface (csa_cli.core.surface)")
    grid, faces = cylinder_grid(317, 317)  # 100,489 vertices
    pts = grid.reshape(-1, 3)
    fit_surface(pts, faces)  # warm-up (imports, caches)
    t_fit = median_time(lambda: fit_surface(pts, faces), repeat=3)
    res = fit_surface(pts, faces)
    out["fit_100k_s"] = t_fit
    out["fit_100k_rms_mm"] = res.rms * 1e3
    print(
        row(
            f"fit {len(pts):,} vertices, 16x16 net",
            f"{t_fit:.3f} s",
            "target <= 0.5 s",
            t_fit <= 0.5,
        )
    )
    print(row("  fit RMS vs vertices", f"{res.rms * 1e3:.5f} mm"))

    surf = res.surface
    rng = np.random.default_rng(0)
    n = 2_000_000
    u, v = rng.random(n), rng.random(n)
    t_eval = median_time(lambda: S.evaluate(surf, u, v), repeat=3)
    out["eval_Mpts_s"] = n / t_eval / 1e6
    print(
        row(
            "vectorised evaluation",
            f"{n / t_eval / 1e6:.2f} M pts/s",
            "target >= 2 M/s",
            n / t_eval >= 2e6,
        )
    )
    t_der = median_time(lambda: S.derivatives(surf, u[:500_000], v[:500_000]), repeat=3)
    print(row("  point + all 2nd derivatives", f"{5e5 / t_der / 1e6:.2f} M pts/s"))

    m = 5000
    uv = rng.uniform(0.02, 0.98, (m, 2))
    q = S.evaluate(surf, uv[:, 0], uv[:, 1]) + 0.005 * S.normals(surf, uv[:, 0], uv[:, 1])
    S.closest_point(surf, q[0])  # builds the seed tree
    # warm start as in a 1 kHz control loop: the previous tick's answer, ~0.1 mm away
    prev = uv + rng.normal(0, 3e-4, uv.shape)
    # the core's function interpreted (the reference), and its arithmetic compiled
    # (csa_cli.accel.spatial.closest_point, the same results: what per-tick callers use)
    from csa_cli.accel import spatial as SP

    SP.closest_point(surf, q[0], prev[0])  # (compiles, or loads the cache)
    for label, fn, target in (("interpreted", S.closest_point, None),
                              ("compiled", SP.closest_point, 20e-6)):  # fmt: skip
        t0 = time.perf_counter()
        for p in q:
            fn(surf, p)
        t_cold = (time.perf_counter() - t0) / m
        t0 = time.perf_counter()
        for p, w in zip(q, prev, strict=True):
            fn(surf, p, w)
        t_warm = (time.perf_counter() - t0) / m
        out[f"closest_cold_{label}_us"] = t_cold * 1e6
        out[f"closest_warm_{label}_us"] = t_warm * 1e6
        for case, t in (("cold", t_cold), ("warm start", t_warm)):
            print(
                row(
                    f"closest point, single, {case}, {label}",
                    f"{t * 1e6:.1f} us",
                    "" if target is None else f"target <= {target * 1e6:g} us",
                    None if target is None else t <= target,
                )
            )
    big = np.repeat(q, 40, axis=0)
    t_batch = median_time(lambda: S.closest_points(surf, big), repeat=3)
    out["closest_batched_k_s"] = len(big) / t_batch / 1e3
    print(
        row(
            "closest point, batched (KD-tree seeds)",
            f"{len(big) / t_batch / 1e3:.0f} k/s",
            "target >= 200 k/s",
            len(big) / t_batch >= 2e5,
        )
    )

    # peer: geomdl's approximate_surface on the same kind of points (grid required)
    try:
        from geomdl import fitting
    except ImportError:
        print("  geomdl not installed: peer comparison skipped")
        return out
    n_peer = 60
    g, f = cylinder_grid(n_peer, n_peer)
    gp = g.reshape(-1, 3)
    t0 = time.perf_counter()
    peer = fitting.approximate_surface(
        gp.tolist(), n_peer, n_peer, 3, 3, ctrlpts_size_u=16, ctrlpts_size_v=16
    )
    t_peer = time.perf_counter() - t0
    ours_t = median_time(lambda: fit_surface(gp, f), repeat=5)
    ours = fit_surface(gp, f)
    peer_pts = np.array(peer.evalpts)
    peer_err = float(np.sqrt(np.mean((np.hypot(peer_pts[:, 0], peer_pts[:, 2]) - 0.3) ** 2)))
    ours_err = cylinder_error(ours.surface)
    out.update(
        peer_fit_s=t_peer,
        ours_fit_small_s=ours_t,
        peer_rms_mm=peer_err * 1e3,
        ours_rms_small_mm=ours_err * 1e3,
    )
    print(f"  vs geomdl fitting.approximate_surface, {n_peer}x{n_peer} grid, 16x16 net:")
    print(
        row(
            "    fit time  csa / geomdl",
            f"{ours_t * 1e3:.1f} / {t_peer * 1e3:.0f} ms",
            f"csa {t_peer / ours_t:.0f}x faster",
        )
    )
    print(
        row(
            "    RMS error vs the true cylinder",
            f"{ours_err * 1e3:.5f} / {peer_err * 1e3:.5f} mm",
            f"ratio {peer_err / max(ours_err, 1e-15):.1f}",
        )
    )
    t_pe = median_time(lambda: peer.evaluate(), repeat=1)
    n_pe = len(peer.evalpts)
    print(
        row(
            "    evaluation  csa / geomdl",
            f"{out['eval_Mpts_s']:.2f} / {n_pe / t_pe / 1e6:.3f} M/s",
            f"csa {out['eval_Mpts_s'] / (n_pe / t_pe / 1e6):.0f}x faster",
        )
    )
    return out


if __name__ == "__main__":
    main()
