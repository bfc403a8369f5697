"""The simulated expert operator (csa_cli.operators.expert) and the progress line of
recorded runs (csa_cli.run._progress, shown by ``csa run`` on a terminal).

The expert is tested at the operator level, without pybullet: it is fed Observations
the way csa_cli/run.py feeds them (``observe`` then ``read``, once per tick). The
rivets task's scenario is the truth: hole 1 and hole 3 are 3 mm off the model.
"""

from __future__ import annotations

import ast
import dataclasses
import math
import re
import sys

import numpy as np
import pytest
from conftest import ROOT

from csa_cli.cli import cli, main
from csa_cli.files.task_file import load_task
from csa_cli.learn import learn_task
from csa_cli.operators.expert import ExpertConfig, ExpertOperator, Observation
from csa_cli.run import _progress

DT = 1e-3
#: Tick from which the rivet is at its true hole (before it, it is far from it).
SEEN = 200


@pytest.fixture(scope="module")
def rivets():
    return load_task(ROOT / "tasks" / "rivets.yaml")


def true_hole(task, k: int) -> np.ndarray:
    from csa_cli.core.variability import world_of

    return np.asarray(world_of(task.variability).targets[f"hole_{k + 1}"].true, dtype=float)


def transfer(task, n: int, hole: int = 0, seen: int = SEEN):
    """Observations of the transfer of rivet ``hole + 1``: far from its hole (20 cm
    off, outside ``notice_radius``) before tick ``seen``, at its true hole from then."""
    at = true_hole(task, hole)
    far = at + np.array([0.0, 0.2, 0.0])
    seg = f"transfer_{hole + 1}"
    return [Observation(k * DT, seg, "free", (far if k < seen else at).copy(), 0.0)
            for k in range(n)]  # fmt: skip


def drive(op: ExpertOperator, observations) -> np.ndarray:
    """The expert's device axes, array shape (n, 3), one row per observation."""
    out = []
    for obs in observations:
        op.observe(obs)
        out.append(op.read(obs.t).axes)
    return np.array(out)


def expert(task, **kw) -> ExpertOperator:
    return ExpertOperator(task, None, ExpertConfig(**kw), DT)


def onset(axes: np.ndarray) -> int:
    """First tick with a non-zero input."""
    moving = np.flatnonzero(np.any(axes != 0.0, axis=1))
    assert moving.size, "the expert never acted"
    return int(moving[0])


def correction(task, segment: str, axes) -> np.ndarray:
    """The correction target the executor makes of device axes (Eq. 4 after the input
    mapping): scale * (R_in @ axes), metres."""
    seg = next(s for s in task.segments if s.name == segment)
    scale = np.array([seg.corrections.scale.get(v, 0.0) for v in "xyz"])
    return scale * (np.asarray(task.input_rotation) @ np.asarray(axes))


# -- (a) reaction delay --------------------------------------------------------------------


@pytest.mark.parametrize("d1, d2", [(0.0, 0.25), (0.1, 0.35), (0.2504, 0.5)])
def test_reaction_delay_shifts_the_onset_by_the_delay_difference(rivets, d1, d2):
    obs = transfer(rivets, SEEN + 700)
    on1 = onset(drive(expert(rivets, reaction_delay=d1, noise=0.0), obs))
    on2 = onset(drive(expert(rivets, reaction_delay=d2, noise=0.0), obs))
    # each starts its delay after the error is seen, so the two differ by d2 - d1
    assert abs((on1 - SEEN) * DT - d1) <= DT and abs((on2 - SEEN) * DT - d2) <= DT
    assert abs((on2 - on1) * DT - (d2 - d1)) <= DT


def test_reaction_delay_also_delays_the_release(rivets):
    """After the insert the expert lets go, a reaction delay later."""
    obs = transfer(rivets, SEEN + 500)
    end = len(obs)
    at = obs[-1].tool_position
    obs += [Observation((end + k) * DT, "retreat_1", "free", at.copy(), 0.0) for k in range(600)]
    axes = drive(expert(rivets, reaction_delay=0.3, noise=0.0), obs)
    moving = np.flatnonzero(np.any(axes != 0.0, axis=1))
    assert moving[0] == SEEN + 300 and moving[-1] == end + 300 - 1
    assert np.all(np.any(axes[moving[0] : moving[-1] + 1] != 0.0, axis=1))


# -- (b) gain ------------------------------------------------------------------------------


@pytest.mark.parametrize("hole", [0, 2])
def test_gain_one_holds_the_registration_error_as_the_correction(rivets, hole):
    axes = drive(expert(rivets, reaction_delay=0.0, noise=0.0), transfer(rivets, 400, hole))
    target = correction(rivets, f"transfer_{hole + 1}", axes[-1])
    t = next(v for v in rivets.variability if v.name == f"hole_{hole + 1}")
    np.testing.assert_allclose(target, t.fields["offset"], rtol=0, atol=1e-15)
    assert np.all(axes[:SEEN] == 0.0) and np.all(axes[SEEN:] == axes[-1])


@pytest.mark.parametrize("gain", [0.0, 0.5, 0.97, 2.0, 3.2])
def test_gain_scales_the_input_amplitude(rivets, gain):
    obs = transfer(rivets, 400)
    exact = drive(expert(rivets, reaction_delay=0.0, noise=0.0), obs)
    scaled = drive(expert(rivets, reaction_delay=0.0, noise=0.0, gain=gain), obs)
    assert np.max(np.abs(gain * exact)) < 1.0  # below the clip: exactly gain times
    np.testing.assert_allclose(scaled, gain * exact, rtol=1e-15, atol=0)


def test_gain_is_applied_before_the_clip_to_the_device_range(rivets):
    obs = transfer(rivets, 400)
    exact = drive(expert(rivets, reaction_delay=0.0, noise=0.0), obs)[-1]
    big = drive(expert(rivets, reaction_delay=0.0, noise=0.0, gain=10.0), obs)[-1]
    assert np.max(np.abs(10.0 * exact)) > 1.0  # the clip is reached
    np.testing.assert_array_equal(big, np.clip(10.0 * exact, -1.0, 1.0))


# -- (c) noise -----------------------------------------------------------------------------


def test_zero_noise_gives_a_noise_free_input(rivets):
    axes = drive(expert(rivets, reaction_delay=0.0, noise=0.0, seed=3), transfer(rivets, 3000))
    assert np.all(axes[:SEEN] == 0.0)
    assert np.all(axes[SEEN:] == axes[SEEN]) and np.any(axes[SEEN] != 0.0)


@pytest.mark.parametrize("noise_hz, n", [(2.0, 40000), (20.0, 8000)])
def test_noise_has_the_configured_standard_deviation_and_cutoff(rivets, noise_hz, n):
    """The noise around the intended input has std ``noise`` (in every axis) and the
    correlation of a first-order low-pass at ``noise_hz``: exp(-2 pi f lag)."""
    sigma = 0.05
    obs = transfer(rivets, n, seen=0)
    exact = drive(expert(rivets, reaction_delay=0.0, noise=0.0), obs[:1])  # held from t = 0
    noisy = drive(expert(rivets, reaction_delay=0.0, noise=sigma, noise_hz=noise_hz), obs)
    start = int(5.0 / (2.0 * math.pi * noise_hz * DT))  # five time constants from rest
    e = noisy[start:] - exact
    assert np.max(np.abs(noisy)) < 1.0  # not clipped
    # sampling tolerance: ~(n - start) * 2 pi f dt independent samples (~480 at 2 Hz,
    # ~960 at 20 Hz): <= 3.3 % on a std, <= 2 % for the three axes together
    assert np.std(e) == pytest.approx(sigma, rel=0.08)
    assert np.std(e, axis=0) == pytest.approx([sigma] * 3, rel=0.12)
    lag = int(round(1.0 / (2.0 * math.pi * noise_hz * DT)))  # one time constant
    rho = np.mean([np.corrcoef(e[:-lag, i], e[lag:, i])[0, 1] for i in range(3)])
    assert rho == pytest.approx(math.exp(-1.0), abs=0.05)


def test_same_seed_bit_identical_other_seed_differs(rivets):
    obs = transfer(rivets, 1500)
    a = drive(expert(rivets, seed=7, noise=0.03), obs)
    b = drive(expert(rivets, seed=7, noise=0.03), obs)
    c = drive(expert(rivets, seed=8, noise=0.03), obs)
    assert a.tobytes() == b.tobytes()
    acting = np.any(a != 0.0, axis=1)
    assert acting.any() and np.all(a[acting] != c[acting])


# -- (d) only what an Observation carries --------------------------------------------------


def csa_imports(module: str) -> set[str]:
    """The csa_cli modules a csa_cli module's source imports (also inside functions),
    relative imports resolved; ``from pkg import name`` counts pkg.name when it is a
    module."""
    path = ROOT / (module.replace(".", "/") + ".py")
    if not path.exists():
        path = ROOT / module.replace(".", "/") / "__init__.py"
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parent = ".".join(parts[: len(parts) - node.level + 1])
                base = f"{parent}.{base}" if base else parent
            found.add(base)
            found |= {f"{base}.{a.name}" for a in node.names}
    mods = set()
    for name in found:
        if name.split(".")[0] != "csa_cli":
            continue
        rel = name.replace(".", "/")
        if (ROOT / f"{rel}.py").exists() or (ROOT / rel / "__init__.py").exists():
            mods.add(name)
    return mods


def test_csa_imports_sees_relative_and_nested_imports():
    """The helper below must be able to see an import of the executor at all (the
    run context imports it as `from ..core import executor`)."""
    assert "csa_cli.core.executor" in csa_imports("csa_cli.loop.context")
    # expert.py imports core.surface inside a method (the polishing policy)
    assert "csa_cli.core.surface" in csa_imports("csa_cli.operators.expert")


def test_the_expert_does_not_import_the_executor():
    seen, todo = set(), ["csa_cli.operators.expert"]
    while todo:  # everything it imports, transitively
        mod = todo.pop()
        if mod not in seen:
            seen.add(mod)
            todo += sorted(csa_imports(mod))
    assert "csa_cli.core.executor" not in seen, sorted(seen)
    assert not any(m.startswith(("csa_cli.run", "csa_cli.sim")) for m in seen), sorted(seen)


def test_the_expert_reads_only_observation_fields():
    """Every ``obs.X`` the expert's source (and its surface watch's) reads is a field
    of Observation."""
    fields = {f.name for f in dataclasses.fields(Observation)}
    read = set()
    for name in ("expert", "surface_watch"):
        tree = ast.parse((ROOT / f"csa_cli/operators/{name}.py").read_text())
        read |= {n.attr for n in ast.walk(tree)
                 if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)
                 and n.value.id == "obs"}  # fmt: skip
    assert read and read <= fields, read - fields


def test_identical_observations_give_identical_input_whatever_else_happens(rivets):
    obs = transfer(rivets, 1200, hole=2) + [
        Observation(k * DT, "insert_3", "free", true_hole(rivets, 2), 5.0)
        for k in range(1200, 1500)
    ]
    calm = drive(expert(rivets, seed=4), obs)
    busy, other = expert(rivets, seed=4), expert(rivets, seed=4)
    out = []
    for k, o in enumerate(obs):
        np.random.seed(k)  # noqa: NPY002 (the global generator is none of its business)
        np.random.standard_normal(5)  # noqa: NPY002
        other.observe(Observation(o.t, "insert_1", "free", -o.tool_position, 30.0))
        other.read(o.t)  # another expert of the same seed, driven differently
        mine = dataclasses.replace(o, tool_position=o.tool_position.copy())
        busy.observe(mine)
        out.append(busy.read(o.t).axes)
        mine.tool_position[:] = np.nan  # what the caller does with its array afterwards
    assert calm.tobytes() == np.array(out).tobytes()
    assert np.any(calm != 0.0)


# -- its parameters in one documented place ------------------------------------------------


def test_every_expert_parameter_is_documented_in_its_config():
    doc = ExpertConfig.__doc__
    section = doc.split("Attributes\n    ----------\n", 1)[1]
    documented = re.findall(r"^    (\w+) : \w+", section, flags=re.MULTILINE)
    fields = [f.name for f in dataclasses.fields(ExpertConfig)]
    assert documented == fields  # each, once, in the field order
    assert "ExpertConfig" in (ROOT / "docs/run.md").read_text()  # where the docs point


def test_cli_defaults_are_the_config_defaults():
    """``csa run``'s expert options repeat the defaults: they must agree."""
    params = {p.name: p for p in cli.commands["run"].params}
    cfg = ExpertConfig()
    for name in ("reaction_delay", "noise", "gain", "seed"):
        assert params[name].default == getattr(cfg, name), name


# -- the progress line ---------------------------------------------------------------------


def test_progress_line_overwrites_itself_without_a_newline(capsys):
    _progress(12.34, 48.5, 4.0)
    _progress(13.4, 48.5, 0.0)  # no wall time yet: no division by zero
    err = capsys.readouterr().err
    assert "\n" not in err
    first, second = err.split("\r")[1:]
    assert err.startswith("\r") and err.count("\r") == 2
    assert re.fullmatch(r"\s+12\.3 / 48\.5 s nominal\s+\(\s*3\.1x real time\)\s+", first)
    assert re.fullmatch(r"\s+13\.4 / 48\.5 s nominal\s+\(\s*0\.0x real time\)\s+", second)
    assert len(first) == len(second)  # the same width: it overwrites the last one whole


@pytest.fixture(scope="module")
def rivets_model(tmp_path_factory):
    out = tmp_path_factory.mktemp("model") / "rivets.model"
    learn_task(ROOT / "tasks" / "rivets.yaml", out)
    return out


FAKE_SUMMARY = {"task": "rivets", "condition": "corrective", "total_time_s": 1.0,
                "input_time_s": 0.0, "real_time_factor": 1.0, "quality": None}  # fmt: skip


@pytest.mark.parametrize(
    "tty, json_flag, shown", [(True, False, True), (False, False, False), (True, True, False)]
)
def test_cli_shows_progress_on_a_terminal_unless_json(tmp_path, monkeypatch, capsys,
                                                      tty, json_flag, shown):  # fmt: skip
    from csa_cli import run as R

    seen = []

    def fake_run_task(model, output, opts, force=False):
        seen.append(opts)
        return FAKE_SUMMARY

    monkeypatch.setattr(R, "run_task", fake_run_task)
    monkeypatch.setattr(sys.stderr, "isatty", lambda: tty)
    model = tmp_path / "m.model"
    model.write_text("")
    args = ["run", str(model), "--operator", "expert", "-o", str(tmp_path / "r")]
    assert main(args + (["--json"] if json_flag else [])) == 0
    assert len(seen) == 1 and seen[0].progress is shown


@pytest.mark.slow
@pytest.mark.parametrize("tty", [True, False])
def test_cli_run_progress_on_stderr(rivets_model, tmp_path, monkeypatch, capsys, tty):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: tty)
    rc = main(["run", str(rivets_model), "--operator", "expert", "--until", "1.1",
               "--no-logs", "-o", str(tmp_path / "r")])  # fmt: skip
    out, err = capsys.readouterr()
    assert rc == 0 and out.startswith("ran rivets")  # stdout: the summary, as ever
    # (a first run on the machine also says that numba compiles, before the progress)
    err = "".join(ln for ln in err.splitlines(keepends=True) if not ln.startswith("note: "))
    if not tty:
        assert "\r" not in err and "nominal" not in err
        return
    total = sum(s.duration for s in load_task(ROOT / "tasks/rivets.yaml").segments)
    assert err.endswith("\n") and err.count("\n") == 1  # one newline, at the end
    lines = err[:-1].split("\r")
    # once a simulated second, t = 0, 1, and where the run ended (1100 ticks: 1.1 s)
    assert lines[0] == "" and len(lines) == 4
    for t, line in zip((0.0, 1.0, 1.1), lines[1:], strict=True):
        m = re.fullmatch(r"\s+([\d.]+) / ([\d.]+) s nominal\s+\(\s*([\d.]+)x real time\)\s+", line)
        assert m, line
        assert float(m[1]) == t and float(m[2]) == pytest.approx(total, abs=0.05)


def test_progress_finish_closes_the_line_once_and_only_if_shown(capsys):
    from csa_cli.run import Progress

    never = Progress(10.0)
    never.finish(3.0, 1.0)  # e.g. a run that failed before its loop: nothing at all
    assert capsys.readouterr().err == ""
    line = Progress(10.0)
    line.show(0.0, 0.0)
    assert line.next == 1.0 and capsys.readouterr().err.count("\n") == 0
    line.finish(2.5, 0.5)
    err = capsys.readouterr().err
    assert err.startswith("\r") and err.endswith("\n") and "2.5 / 10.0 s nominal" in err
    assert "5.0x real time" in err
    line.finish(2.5, 0.5)  # closed: a second finish writes nothing
    assert capsys.readouterr().err == ""


# -- the surface under the tool, compiled ---------------------------------------------------


@pytest.mark.parametrize("name", ["cowling", "wing"])
def test_surface_under_the_tool_is_the_cores_closest_point_and_frame_bit_for_bit(name):
    """The operator's one compiled call a tick (closest point from a seed, then the
    frame there) against the core's closest_point and point_frame, interpreted, and
    against its own interpreted call: the same floats, over points near and off the
    surface and seeds anywhere."""
    from csa_cli.core.surface import closest_point, point_frame
    from csa_cli.files.surface_file import load_surface
    from csa_cli.operators.surface_watch import compiled_surface_under, surface_under

    surf, _ = load_surface(ROOT / "surfaces" / f"{name}.surface.yaml")
    under = compiled_surface_under()
    rng = np.random.default_rng(8)
    pts = surf.control_points.reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    for _ in range(300):
        p = rng.uniform(lo - 0.05, hi + 0.05).tolist()
        seed = rng.uniform(-0.1, 1.1, 2).tolist()
        got = under(*surf.patches, *p, *seed)
        assert got == surface_under(*surf.patches, *p, *seed)
        u, v, _ = closest_point(surf, p, seed)
        r, ru, rv, n = point_frame(surf, u, v)
        assert got == (u, v, *(tuple(a.tolist()) for a in (r, ru, rv, n)))


def test_noise_drawn_in_blocks_is_the_generators_draws_tick_by_tick(rivets):
    """Over several blocks of draws, the noise on a held input is the low-pass filter
    of three fresh draws of ``default_rng(seed)`` a tick, in order."""
    from csa_cli.operators.expert import NOISE_BLOCK

    op = expert(rivets, seed=6, reaction_delay=0.0, noise=0.05)
    op.intent = (0.1, -0.2, 0.3)
    got = np.array([op.read(k * DT).axes for k in range(2 * NOISE_BLOCK + 5)])
    rng, n = np.random.default_rng(6), np.zeros(3)
    k, a = 0.05 * op.noise_gain, op.alpha
    want = []
    for _ in range(len(got)):
        n = n + a * (rng.standard_normal(3) * k - n)
        want.append(np.array([0.1, -0.2, 0.3]) + n)
    np.testing.assert_array_equal(got, np.array(want))
