"""Record the executor's commands on the bundled tasks: tests/golden/executor.json.

Each bundled task (tasks/*.yaml) is learned into a model in a temporary directory and
its executor ticked to the end with a seeded random input pattern (a new input every
40 ms, 30 % of them zero, some beyond [-1, 1], every other 3 s one axis held at full
input), a held phase now and then, and a measured force from a stand-in for the cell
(none on the first surface segment, so on-loading times out; elsewhere 0.3 or 0.7 of
the set-point in turns), so that every validation flag is raised. The golden holds, per
task, the number of ticks and a sha256 per :class:`~csa_cli.core.executor.Command`
field over every tick (values encoded exactly: floats as hex, arrays as dtype, shape
and bytes). ``tests/test_accel.py`` replays the same pattern and compares.

Usage::

    .venv/bin/python scripts/make_executor_goldens.py [--check]
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "golden" / "executor.json"
TASKS = ("layup", "polishing", "rivets")
#: tick limit of a drive (the bundled tasks end well before)
MAX_TICKS = 400_000


def encode(value) -> bytes:
    """An exact, type-tagged byte encoding of one Command field's value."""
    if value is None:
        return b"N"
    if isinstance(value, bool):
        return b"B1" if value else b"B0"
    if isinstance(value, int):
        return b"I" + str(value).encode()
    if isinstance(value, float):
        return b"F" + value.hex().encode()
    if isinstance(value, str):
        return b"S" + value.encode() + b"\0"
    if isinstance(value, tuple):
        return b"T(" + b",".join(encode(v) for v in value) + b")"
    if isinstance(value, np.ndarray):
        head = f"A{value.dtype.str}{value.shape}".encode()
        return head + np.ascontiguousarray(value).tobytes()
    raise TypeError(f"cannot encode a {type(value).__name__}")


def inputs(seed: int) -> np.ndarray:
    """The input pattern of a drive: array (480_000, 3), device axes."""
    rng = np.random.default_rng(seed)
    u = np.repeat(rng.uniform(-1.2, 1.2, (12_000, 3)), 40, axis=0)
    u[np.repeat(rng.random(12_000) < 0.3, 40)] = 0.0
    for k0 in range(0, len(u), 6000):
        u[k0 : k0 + 3000] = 0.0
        u[k0 : k0 + 3000, rng.integers(3)] = rng.choice([-1.0, 1.0])
    return u


def drive(executor, seed: int, max_ticks: int = MAX_TICKS):
    """Tick ``executor`` with the seeded pattern; yields each Command."""
    u = inputs(seed)
    first_surface = next(
        (i for i, p in enumerate(executor.plans) if p.mode == "surface"), len(executor.plans)
    )
    f = None
    k = 0
    while not executor.done and k < min(len(u), max_ticks):
        uk = u[k].tolist() if k % 2 else tuple(u[k])  # (lists and tuples alike)
        cmd = executor.tick(uk, f, k % 997 < 15)
        yield cmd
        if cmd.mode != "surface":  # (None, no force feedback, now and then)
            f = None if k % 7 == 0 else 0.0
        elif cmd.segment == first_surface:
            f = 0.0
        else:
            f = (0.3 if (k // 300) % 2 else 0.7) * cmd.force_setpoint
        k += 1


def seed_of(task: str) -> int:
    return len(task)


def digests(commands) -> dict:
    """{"ticks": n, "fields": {name: sha256 hex}} over a sequence of Commands."""
    from csa_cli.core.executor import Command

    names = Command._fields
    hashes = {name: hashlib.sha256() for name in names}
    n = 0
    for cmd in commands:
        for name in names:
            hashes[name].update(encode(getattr(cmd, name)))
        n += 1
    return {"ticks": n, "fields": {name: h.hexdigest() for name, h in hashes.items()}}


def learn_models(tmp: Path) -> dict:
    from csa_cli.files.model_file import load_model
    from csa_cli.learn import learn_task

    out = {}
    for name in TASKS:
        path = tmp / f"{name}.model"
        learn_task(ROOT / "tasks" / f"{name}.yaml", path)
        out[name] = load_model(path)
    return out


def executor_of(model, cls=None):
    """The executor of a loaded model, as the run builds it (default dt)."""
    from csa_cli.core import executor as E
    from csa_cli.learn import model_surface

    cfg = E.ExecutorConfig(
        input_rotation=model.task.input_rotation, edge_margin=model.task.edge_margin
    )
    return (cls or E.Executor)(E.plans_from_model(model), model_surface(model), cfg)


def record(models: dict) -> dict:
    out = {}
    for name in TASKS:
        ex = executor_of(models[name])
        out[name] = digests(drive(ex, seed_of(name)))
        assert ex.done, f"{name}: the drive did not reach the task's end"
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the golden, write nothing")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    with tempfile.TemporaryDirectory() as tmp:
        got = record(learn_models(Path(tmp)))
    if args.check:
        want = json.loads(GOLDEN.read_text())
        bad = [
            f"{task}: {field}"
            for task in TASKS
            for field in set(want[task]["fields"]) | set(got[task]["fields"])
            if want[task]["fields"].get(field) != got[task]["fields"].get(field)
        ] + [f"{t}: ticks" for t in TASKS if want[t]["ticks"] != got[t]["ticks"]]
        print("\n".join(bad) if bad else "identical")
        return 1 if bad else 0
    GOLDEN.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n")
    print(f"wrote {GOLDEN}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
