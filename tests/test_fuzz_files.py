"""A seeded corpus of bad files, run through the command line (issue 26).

Mutations of the bundled task, surface, model, demonstration and mesh files: keys
dropped, values of the wrong type, huge, NaN and infinite numbers, deep nesting, long
strings, control characters, truncation and bit flips. Every case must end as the
README promises: exit 0 (the mutation was harmless) or 2 with exactly one line
``error: ...`` of bounded length on stderr, never a traceback, and on refusal no
output file (nor a temporary one) left behind.
"""

from __future__ import annotations

import json
import math
import shutil
import unicodedata

import numpy as np
import pytest
import yaml
from conftest import ROOT

import csa_cli.run as run_module
from csa_cli.cli import main
from csa_cli.files.model_file import content_sha256
from csa_cli.files.task_file import load_task
from csa_cli.learn import learn_task, reference

SEED = 26
#: Bidirectional controls, which would reorder what a terminal shows of an error line.
BIDI = "\u061c\u200e\u200f\u202a\u202b\u202c\u202d\u202e\u2066\u2067\u2068\u2069"
#: Longest error line accepted: the file, the field and a message of bounded values.
MAX_LINE = 2000

pytestmark = pytest.mark.slow  # (a few hundred CLI calls, ~30 s)


# -- mutations ---------------------------------------------------------------------------


def _paths(doc, where=()):
    """Every (container, key) of a nested document."""
    out = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc)
    for k, v in items:
        out.append((doc, k))
        if isinstance(v, (dict, list)) and v:
            out.extend(_paths(v, (*where, k)))
    return out


def _nested(depth: int):
    v = [0.5]
    for _ in range(depth):
        v = [v]
    return v


BAD_VALUES = [
    None, "", "x", "x" * 50_000, "lay\0up\n\u202e", True, -1, 0, 10**400, 2**63, -(2**63) - 1,
    1e308, -1e308, 5e-324, math.nan, math.inf, -math.inf, [], {}, [1, "a"], {"a": 1},
    [[1.0, 2.0], [3.0]], _nested(300), "1e3", "../../../../etc/passwd",
]  # fmt: skip


def mutate_doc(doc, rng):
    """A copy of ``doc`` with one or a few of its values changed, dropped or nested."""
    doc = json.loads(json.dumps(doc))
    for _ in range(int(rng.integers(1, 4))):
        paths = _paths(doc)
        if not paths:
            break
        box, key = paths[int(rng.integers(len(paths)))]
        op = rng.integers(4)
        if op == 0 and isinstance(box, dict):
            del box[key]
        elif op == 1 and isinstance(box[key], (int, float)) and not isinstance(box[key], bool):
            box[key] = box[key] * float(rng.choice([-1.0, 1e6, 1e300, 0.0, 1.0000001]))
        elif op == 2 and isinstance(box, list):
            box.append(box[key])  # one entry more
        else:
            box[key] = BAD_VALUES[int(rng.integers(len(BAD_VALUES)))]
    return doc


def mutate_bytes(data: bytes, rng) -> bytes:
    """``data`` truncated, with bits flipped, or with a run of random bytes."""
    op = rng.integers(3)
    if op == 0:
        return data[: int(rng.integers(len(data)))]
    b = bytearray(data)
    if op == 1:
        for _ in range(int(rng.integers(1, 9))):
            i = int(rng.integers(len(b)))
            b[i] ^= 1 << int(rng.integers(8))
    else:
        i = int(rng.integers(len(b)))
        b[i : i + 16] = rng.integers(0, 256, 16, dtype=np.uint8).tobytes()
    return bytes(b)


def _yaml(doc) -> str:
    try:
        return yaml.safe_dump(doc, sort_keys=False, allow_unicode=False)
    except (yaml.YAMLError, RecursionError):  # (nesting the emitter refuses)
        return json.dumps(doc, allow_nan=True)  # (JSON is YAML, NaN as .nan is not)


# -- the contract ------------------------------------------------------------------------


def check(capsys, argv, out, what):
    """Run the CLI; exit 0 or 2, and on 2 one bounded ``error:`` line and no output."""
    try:
        code = main([str(a) for a in argv])
    except _Accepted:
        code = 0
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err, (what, cap.err)
    assert code in (0, 2), (what, code, cap.err)
    if code == 2:
        lines = cap.err.splitlines()
        errors = [ln for ln in lines if not ln.startswith("warning: ")]
        assert len(errors) == 1 and errors[0].startswith("error: "), (what, cap.err)
        assert len(errors[0]) <= MAX_LINE, (what, len(errors[0]))
        assert not any(unicodedata.category(ch) == "Cc" or ch in BIDI for ch in errors[0]), (
            what, errors[0])  # fmt: skip
        assert not out.exists(), (what, "output left")
        assert not list(out.parent.glob(f".{out.name}.*")), (what, "temporary file left")
    elif out.exists():
        out.unlink() if out.is_file() else shutil.rmtree(out)
    return code


class _Accepted(Exception):
    """A model ``csa run`` accepted: its run is not simulated (seconds each)."""


@pytest.fixture(scope="module")
def project(tmp_path_factory):
    d = tmp_path_factory.mktemp("fuzz")
    (d / "tasks").mkdir()
    shutil.copytree(ROOT / "surfaces", d / "surfaces")
    for name in ("datums", "rivets"):
        shutil.copy(ROOT / "tasks" / f"{name}.yaml", d / "tasks" / f"{name}.yaml")
    return d


def _cases(n, salt):
    return [np.random.default_rng([SEED, salt, i]) for i in range(n)]


def test_fuzzed_task_files(project, capsys):
    base = yaml.safe_load((project / "tasks" / "datums.yaml").read_text())
    text = (project / "tasks" / "datums.yaml").read_bytes()
    codes = []
    for i, rng in enumerate(_cases(150, 1)):
        p = project / "tasks" / f"fuzz{i}.yaml"
        if i % 3 == 2:
            p.write_bytes(mutate_bytes(text, rng))
        else:
            p.write_text(_yaml(mutate_doc(base, rng)))
        out = project / "out" / f"t{i}.model"
        codes.append(check(capsys, ["learn", p, "-o", out, "--allow-outside"], out, p.name))
    assert codes.count(2) > 100  # (the corpus is bad: most cases are refused)


def test_fuzzed_surface_files(project, capsys):
    src = project / "surfaces" / "plate.surface.yaml"
    base, text = yaml.safe_load(src.read_text()), src.read_bytes()
    codes = []
    for i, rng in enumerate(_cases(120, 2)):
        p = project / "surfaces" / f"fuzz{i}.surface.yaml"
        if i % 3 == 2:
            p.write_bytes(mutate_bytes(text, rng))
        else:
            p.write_text(_yaml(mutate_doc(base, rng)))
        out = project / "none"  # (surface info writes nothing)
        cmd = ["surface", "info", p] if i % 2 else ["surface", "eval", p, "0.3", "0.7"]
        codes.append(check(capsys, cmd, out, p.name))
    assert codes.count(2) > 80


@pytest.fixture(scope="module")
def model(project):
    out = project / "datums.model"
    learn_task(project / "tasks" / "datums.yaml", out)
    return out


def test_fuzzed_model_files(project, model, capsys, monkeypatch):
    def accepted(*args, **kwargs):
        raise _Accepted

    monkeypatch.setattr(run_module, "execute", accepted)
    base, text = json.loads(model.read_text()), model.read_bytes()
    codes = []
    for i, rng in enumerate(_cases(100, 3)):
        p = project / f"fuzz{i}.model"
        if i % 4 == 3:
            p.write_bytes(mutate_bytes(text, rng))
        else:
            doc = mutate_doc(base, rng)
            if i % 4 != 0 and isinstance(doc, dict):  # sealed again: the fields are checked
                try:
                    doc["content_sha256"] = content_sha256(doc)
                except ValueError:  # (NaN: not JSON, the hash cannot be computed)
                    pass
            p.write_text(json.dumps(doc, allow_nan=True))
        out = project / "runs" / f"r{i}"
        codes.append(check(capsys, ["run", p, "-o", out, "--operator", "expert", "--no-logs"],
                           out, p.name))  # fmt: skip
    assert codes.count(2) > 60


def _demo_text(task) -> str:
    rows = ["# format: csa.demo/1", "t,segment,x,y,z,qx,qy,qz,qw,u,v,force"]
    t0 = 0.0
    for seg in task.segments:
        ref = reference(seg, 20.0)
        for t, y in zip(ref.t.tolist(), ref.y.tolist(), strict=True):
            if seg.mode == "free":
                q = seg.orientations[0]
                rows.append(f"{t0 + t!r},{seg.name},{y[0]!r},{y[1]!r},{y[2]!r},"
                            f"{q[0]},{q[1]},{q[2]},{q[3]},,,")  # fmt: skip
            else:
                u, v, f = min(max(y[0], 0), 1), min(max(y[1], 0), 1), max(y[2], 0)
                rows.append(f"{t0 + t!r},{seg.name},,,,,,,,{u!r},{v!r},{f!r}")
        t0 += float(ref.t[-1]) + 1e-3
    return "\n".join(rows) + "\n"


def test_fuzzed_demonstration_files(project, capsys):
    task = project / "tasks" / "datums.yaml"
    text = _demo_text(load_task(task)).encode()
    lines = text.decode().splitlines()
    codes = []
    for i, rng in enumerate(_cases(60, 4)):
        p = project / f"fuzz{i}.demo.csv"
        if i % 2:
            p.write_bytes(mutate_bytes(text, rng))
        else:  # a cell of a row replaced
            rows = list(lines)
            k = int(rng.integers(1, len(rows)))
            cells = rows[k].split(",")
            j = int(rng.integers(len(cells)))
            cells[j] = str(BAD_VALUES[int(rng.integers(len(BAD_VALUES)))])[:100_000]
            rows[k] = ",".join(cells)
            p.write_text("\n".join(rows) + "\n")
        out = project / "out" / f"d{i}.model"
        argv = ["learn", task, "--demo", p, "-o", out, "--allow-outside"]
        codes.append(check(capsys, argv, out, p.name))
    assert codes.count(2) > 30


def test_fuzzed_mesh_files(project, capsys):
    stl = (project / "surfaces" / "plate.stl").read_bytes()
    import trimesh

    obj = trimesh.load(project / "surfaces" / "plate.stl").export(file_type="obj").encode()
    codes = []
    for i, rng in enumerate(_cases(60, 5)):
        ext, data = ("stl", stl) if i % 2 else ("obj", obj)
        p = project / f"fuzz{i}.{ext}"
        p.write_bytes(mutate_bytes(data, rng))
        out = project / "out" / f"m{i}.surface.yaml"
        argv = ["fit-surface", p, "-o", out, "--control-points", "5"]
        codes.append(check(capsys, argv, out, p.name))
    assert codes.count(2) > 10
