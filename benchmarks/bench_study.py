"""csa study: throughput on one and two local workers and on a local Ray cluster.

One small study (the polishing task under the three conditions, SIZE participants, one
trial each: every run full length) is run three times into fresh directories, in one
bench run: ``--workers 1``, ``--workers 2``, and ``--engine ray`` on a local Ray
cluster of 2 CPUs started with ``ray start --head`` on 127.0.0.1 (joined by its
address; its start is not counted). Figures:

- runs per minute and simulated seconds per wall second of each;
- the speed-up from one worker to two (goal >= 1.8x), and Ray's throughput against the
  local pool's at two workers (goal: within 10 %);
- the overhead of a run outside its control loop (start, model load, compile cache,
  logs closed: a run's wall time in its worker less the loop's ``wall_time_s``), median
  over the runs of the one-worker study (goal <= 0.5 s).
"""

from __future__ import annotations

import json
import os
import secrets
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _util import row  # noqa: E402

SIZE = 4  # participants


def _study(path: Path) -> Path:
    doc = {
        "format": "csa.study/1", "name": "bench", "seed": 3,
        "tasks": [str(ROOT / "tasks" / "polishing.yaml")],
        "conditions": ["manual", "divisible", "corrective"],
        "participants": SIZE, "trials": 1,
    }  # fmt: skip
    path.write_text(yaml.safe_dump(doc))
    return path


def _run(study: Path, out: Path, *args) -> dict:
    cmd = [sys.executable, "-m", "csa_cli.cli", "study", "run", str(study), "-o", str(out),
           "--json", "--no-report", *args]  # fmt: skip
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if res.returncode != 0:
        raise RuntimeError(res.stderr)
    outcome = json.loads(res.stdout)
    sim, overhead = 0.0, []
    for d in sorted((out / "runs").iterdir()):
        s = json.loads((d / "summary.json").read_text())
        r = json.loads((d / "study-row.json").read_text())
        sim += s["total_time_s"]
        overhead.append(r["wall_time_s"] - s["wall_time_s"])
    n = outcome["ran"]
    return {"runs": n, "wall_s": wall, "study_wall_s": outcome["wall_s"], "sim_s": sim,
            "runs_per_min": 60 * n / outcome["wall_s"], "sim_per_wall": sim / outcome["wall_s"],
            "overhead_median_s": float(np.median(overhead))}  # fmt: skip


def _ray_cluster(cpus: int):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ray = str(Path(sys.executable).parent / "ray")
    os.environ.setdefault("RAY_AUTH_TOKEN", secrets.token_hex(16))  # (Ray's token auth)
    env = {**os.environ, "RAY_USAGE_STATS_ENABLED": "0"}
    subprocess.run([ray, "start", "--head", "--node-ip-address", "127.0.0.1", "--port",
                    str(port), "--num-cpus", str(cpus), "--include-dashboard", "false",
                    "--disable-usage-stats"], check=True, env=env, capture_output=True)  # fmt: skip
    return f"127.0.0.1:{port}", lambda: subprocess.run([ray, "stop", "--force"], env=env,
                                                       capture_output=True)  # fmt: skip


def main() -> dict:
    print("csa study: throughput (polishing x 3 conditions x "
          f"{SIZE} participants, full runs)")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        study = _study(tmp / "s.yaml")
        # warm the compile cache and the model, so that no engine pays for it alone
        _run(study, tmp / "warm", "--workers", "2")
        w1 = _run(study, tmp / "w1", "--workers", "1")
        w2 = _run(study, tmp / "w2", "--workers", "2")
        address, stop = _ray_cluster(2)
        try:
            ray = _run(study, tmp / "ray", "--engine", "ray", "--address", address)
        finally:
            stop()
    for name, f in (("--workers 1", w1), ("--workers 2", w2), ("ray, 2 CPUs", ray)):
        print(row(f"{name}: runs per minute", f"{f['runs_per_min']:.1f}"))
        print(row(f"{name}: simulated s per wall s", f"{f['sim_per_wall']:.2f}"))
    speedup = w2["runs_per_min"] / w1["runs_per_min"]
    ray_ratio = ray["runs_per_min"] / w2["runs_per_min"]
    print(row("speed-up, 1 -> 2 workers", f"{speedup:.2f}x", ">= 1.8x", speedup >= 1.8))
    print(row("ray / local pool, 2 workers", f"{ray_ratio:.2f}", "within 10 %",
              abs(ray_ratio - 1) <= 0.10))  # fmt: skip
    print(row("overhead per run outside the loop", f"{w1['overhead_median_s']:.2f} s",
              "<= 0.5 s", w1["overhead_median_s"] <= 0.5))  # fmt: skip
    return {"workers_1": w1, "workers_2": w2, "ray_2": ray, "speedup_1_to_2": speedup,
            "ray_over_local": ray_ratio}  # fmt: skip


if __name__ == "__main__":
    main()
