"""csa study: the design, the population, the study file (fast tests; the runs on the
engines are in test_study_runs.py)."""

from __future__ import annotations

import collections
import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from csa_cli.cli import main
from csa_cli.core.variability import Distribution
from csa_cli.study.design import balanced_latin_square, condition_orders, design
from csa_cli.study.population import (
    FIELDS,
    MIN_LEARNED_REACTION_S,
    Human,
    check_human,
    draw_participant,
    faster,
    operator_configs,
    practised,
)

ROOT = Path(__file__).resolve().parents[1]
CONDS = ("manual", "divisible", "corrective")


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_latin_square_is_balanced(n):
    rows = balanced_latin_square(n)
    assert len(rows) == (2 * n if n % 2 else n)
    for row in rows:
        assert sorted(row) == list(range(n))
    # every condition in every position equally often
    for pos in range(n):
        counts = collections.Counter(r[pos] for r in rows)
        assert set(counts.values()) == {len(rows) // n}
    # first-order carry-over: every ordered pair adjacent equally often
    pairs = collections.Counter((r[i], r[i + 1]) for r in rows for i in range(n - 1))
    if n > 1:
        assert set(pairs) == {(a, b) for a, b in itertools.permutations(range(n), 2)}
        assert len(set(pairs.values())) == 1


def test_orders_cover_the_square_and_random_is_seeded():
    orders = condition_orders(CONDS, 6, "latin_square", 0)
    assert len(set(orders)) == 6  # the 6 rows of the 3-condition square: all orders
    assert condition_orders(CONDS, 2, "fixed", 0) == [CONDS, CONDS]
    r1 = condition_orders(CONDS, 8, "random", 1)
    assert r1 == condition_orders(CONDS, 8, "random", 1)
    assert r1 != condition_orders(CONDS, 8, "random", 2)
    assert all(sorted(o) == sorted(CONDS) for o in r1)


def test_design_rows_and_paired_draws():
    rows = design(("a", "b"), CONDS, 4, 2, "latin_square", "per_participant", 5)
    assert len(rows) == 4 * 2 * 3 * 2
    assert len({r.name for r in rows}) == len(rows)
    assert len({r.operator_seed for r in rows}) == len(rows)
    by = collections.defaultdict(set)
    for r in rows:
        by[(r.participant, r.task, r.trial)].add((r.variability_seed, r.trial))
    # the same draw in every condition (a paired comparison), each participant their own
    assert all(len(v) == 1 for v in by.values())
    assert len({r.variability_seed for r in rows}) == 4
    shared = design(("a",), CONDS, 3, 1, "fixed", "shared", 5)
    assert {r.variability_seed for r in shared} == {5}
    # sessions run 1..n per participant; practice counts runs within a condition block
    p1 = [r for r in rows if r.participant == "P01"]
    assert [r.session for r in p1] == list(range(1, 13))
    assert [r.practice for r in p1] == [1, 2, 3, 4] * 3
    # the blocks follow the participant's order of the square
    assert [p1[i].condition for i in (0, 4, 8)] == list(condition_orders(CONDS, 4,
                                                         "latin_square", 5)[0])  # fmt: skip


def test_seeds_depend_on_names_not_positions():
    a = {r.name: r for r in design(("x", "y"), CONDS, 2, 1, "fixed", "per_participant", 3)}
    b = {r.name: r for r in design(("w", "y"), CONDS, 3, 1, "fixed", "per_participant", 3)}
    for name in set(a) & set(b):
        assert a[name].operator_seed == b[name].operator_seed
        assert a[name].variability_seed == b[name].variability_seed


def test_population_draws_within_bounds_and_per_participant():
    people = [draw_participant({}, 11, f"P{i:02d}") for i in range(1, 41)]
    for h in people:
        check_human(h)
        for name, (_, default, _) in FIELDS.items():
            lo, hi = default.support()
            assert lo <= getattr(h, name) <= hi
    for name in FIELDS:
        assert len({getattr(h, name) for h in people}) == 40, name  # they differ
    assert draw_participant({}, 11, "P03") == people[2]
    assert draw_participant({}, 12, "P03") != people[2]
    fixed = draw_participant({"speed": 1.25}, 11, "P03")
    assert fixed.speed == 1.25 and fixed.reaction_time == people[2].reaction_time


def test_practice_follows_the_power_law():
    h = Human(0.3, 0.002, 0.04, 1.0, 1.0, 0.3)
    assert practised(h, 1) == h
    h4 = practised(h, 4)
    f = 4**-0.3
    assert h4.reaction_time == pytest.approx(0.3 * f)
    assert h4.motor_noise == pytest.approx(0.04 * f)
    assert h4.perception_noise == pytest.approx(0.002 * f)
    assert h4.speed == pytest.approx(1.0 / f)
    assert practised(h, 10_000).reaction_time == MIN_LEARNED_REACTION_S
    still = Human(0.3, 0.002, 0.04, 1.0, 1.0, 0.0)
    assert practised(still, 9) == still


def test_operator_configs_carry_the_participant():
    h = Human(0.31, 0.0015, 0.035, 0.93, 1.2, 0.2)
    expert, baseline = operator_configs(h, 77)
    got = (expert.reaction_delay, expert.gain, expert.noise, expert.seed)
    assert got == (0.31, 0.93, 0.035, 77)
    assert expert.perception_noise == 0.0015
    from csa_cli.operators.baseline import BaselineExpertConfig

    base = BaselineExpertConfig()
    m = base.manual_motor
    assert baseline.manual_motor == faster(m, 1.2)
    assert baseline.manual_motor.fitts_time(0.2, 0.01) == pytest.approx(
        m.fitts_time(0.2, 0.01) / 1.2
    )
    assert baseline.divisible_motor.max_speed == pytest.approx(base.divisible_motor.max_speed * 1.2)


# -- the study file ------------------------------------------------------------------------


def _study(tmp_path, **over) -> Path:
    doc = {
        "format": "csa.study/1",
        "seed": 1,
        "tasks": [str(ROOT / "tasks" / "polishing.yaml")],
        "conditions": ["manual", "corrective"],
        "participants": 2,
        "trials": 1,
    }
    doc.update(over)
    import yaml

    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(doc))
    return p


def _refused(tmp_path, capsys, args, *words):
    out = tmp_path / "out"
    rc = main(["study", "run", *map(str, args), "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    for w in words:
        assert w in err, err
    assert not out.exists()
    assert not any(p.name.startswith(".out") for p in tmp_path.iterdir())
    return err


@pytest.mark.parametrize(
    ("over", "words"),
    [
        ({"tasks": ["nope.yaml"]}, ("tasks[0].task", "no such task file")),
        ({"tasks": [{"model": "x.model"}]}, ("tasks[0].model", "no such model file")),
        ({"conditions": ["manual", "telepathy"]}, ("conditions[1]", "telepathy")),
        ({"conditions": ["manual", "manual"]}, ("conditions[1]", "twice")),
        ({"participants": 0}, ("participants", ">= 1")),
        ({"trials": 1.5}, ("trials", "integer")),
        ({"order": "alphabetical"}, ("order", "latin_square")),
        (
            {"population": {"reaction_time": -0.1}},
            ("population.reaction_time", "got -0.1", "[0, 10] s"),
        ),
        (
            {"population": {"reaction_time": {"uniform": {"low": -0.2, "high": 0.3}}}},
            ("population.reaction_time", "can draw"),
        ),
        (
            {"population": {"reaction_time": {"normal": {"mean": 0.3, "sd": 0.1}}}},
            ("population.reaction_time", "within"),
        ),
        ({"population": {"patience": 3}}, ("population.patience", "unknown field")),
        ({"logs": ["mcap", "png"]}, ("logs[1]",)),
        ({"until": 0}, ("until", "> 0")),
        ({"format": "csa.study/9"}, ("format", "unsupported version")),
        ({"report": {"paired_tests": "anova"}}, ("report.paired_tests", "anova")),
        ({"report": {"figure_formats": ["png", "gif"]}}, ("report.figure_formats[1]",)),
        ({"report": {"alpha": 0.05}}, ("report.alpha", "unknown field")),
    ],
)
def test_bad_study_files_are_refused_before_anything_is_written(tmp_path, capsys, over, words):
    _refused(tmp_path, capsys, [_study(tmp_path, **over)], "s.yaml", *words)


def test_a_bad_task_is_named(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("format: csa.task/2\nname: x\n")
    _refused(tmp_path, capsys, [_study(tmp_path, tasks=[str(bad)])], "tasks[0].task",
             "bad.yaml")  # fmt: skip


def test_a_ray_address_that_does_not_answer(tmp_path, capsys):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    err = _refused(tmp_path, capsys, [_study(tmp_path), "--engine", "ray", "--address",
                                      f"127.0.0.1:{port}"], "error: ray: ")  # fmt: skip
    assert str(port) in err


def test_workers_and_address_options(tmp_path, capsys):
    _refused(tmp_path, capsys, [_study(tmp_path), "--workers", "0"], "--workers")
    _refused(tmp_path, capsys, [_study(tmp_path), "--address", "127.0.0.1:1"],
             "--address", "--engine ray")  # fmt: skip


def test_a_foreign_directory_is_never_used(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "thesis.tex").write_text("mine")
    rc = main(["study", "run", str(_study(tmp_path)), "-o", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "not a study directory" in err
    assert [p.name for p in out.iterdir()] == ["thesis.tex"]


def test_status_of_a_non_study(tmp_path, capsys):
    rc = main(["study", "status", str(tmp_path)])
    assert rc == 2 and "not a study directory" in capsys.readouterr().err


def test_defaults_are_distributions_with_bounds():
    for name, (spec, default, what) in FIELDS.items():
        assert isinstance(default, Distribution) and what
        lo, hi = default.support()
        assert spec.lo <= lo <= hi <= spec.hi, name
        assert math.isfinite(lo) and math.isfinite(hi)
        rng = np.random.default_rng(0)
        assert all(lo <= default.sample(rng) <= hi for _ in range(50))


def test_the_report_section_is_read_and_leaves_the_study_what_it_is(tmp_path):
    from csa_cli.study.runner import study_digest
    from csa_cli.study.spec import REPORT_DEFAULTS, load_study

    plain = load_study(_study(tmp_path))
    assert plain.report == REPORT_DEFAULTS
    rep = {"paired_tests": "auto", "correction": "none", "figure_formats": ["pdf", "png"]}
    reported = load_study(_study(tmp_path, report=rep))
    assert reported.report == {**rep, "figure_formats": ("pdf", "png")}
    # how the runs are reported does not change what the study is (its directory resumes)
    assert study_digest(plain, {}) == study_digest(reported, {})
