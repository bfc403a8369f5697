"""csa report: input time (Eq. 8-9), NASA-TLX scoring, tables, golden table, bad input."""

from __future__ import annotations

import csv
import importlib.util
import io
import os
import signal
import struct
import subprocess
import sys
import textwrap
from pathlib import Path

import click
import numpy as np
import pytest
from click.testing import CliRunner

from csa_cli.cli import main as csa_main
from csa_cli.errors import CsaError, FormatError
from csa_cli.files.atomic import current_umask
from csa_cli.logs.logger import write_logs
from csa_cli.logs.mcap_read import check_mcap
from csa_cli.logs.synthetic import Window, synthetic_run
from csa_cli.report import figures
from csa_cli.report.build import ReportOptions, make_report
from csa_cli.report.cli import report_cmd
from csa_cli.report.measures import (
    DEFAULT_THRESHOLD_D,
    MeasureOptions,
    filtered_speed,
    input_activity,
    input_time,
    input_time_displacement,
    input_time_speed,
    quality_values,
    total_time,
)
from csa_cli.report.runs import read_run
from csa_cli.report.tlx import PAIRS, SCALES, read_tlx, weights_from_pairs

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "golden"
HEADER = "participant,task,condition,mental,physical,temporal,performance,effort,frustration"


@click.group()
def group():
    """A click group like csa's, with the report command registered."""


group.add_command(report_cmd, "report")


def invoke(args):
    """Run through click, mapping CsaError to exit 2 as csa's main() does."""
    result = CliRunner().invoke(group, args)
    if isinstance(result.exception, CsaError):
        return 2, f"error: {result.exception.format()}"
    if result.exception and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result.exit_code, result.output


def csa(args, capsys):
    """Run csa's own entry point in this process: (exit code, stdout, stderr)."""
    code = csa_main([str(a) for a in args])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def assert_refused(code, err, source, needles, out_dir):
    """Exit 2, one stderr line ``error: SOURCE: ...`` holding every needle, and no
    report directory (nor a temporary one beside it) left behind."""
    assert code == 2, err
    lines = err.splitlines()
    assert len(lines) == 1, lines
    assert lines[0].startswith(f"error: {source}: "), lines[0]
    for needle in needles:
        assert needle in lines[0], lines[0]
    assert not out_dir.exists()
    assert not [p for p in out_dir.parent.iterdir() if p.name.startswith(f".{out_dir.name}.")]


def _golden():
    spec = importlib.util.spec_from_file_location("make_golden", GOLDEN / "make_golden.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("golden")
    return root, _golden().golden_runs(root / "runs")


# --- input time --------------------------------------------------------------------


def test_default_threshold_is_5mm_of_75mm():
    assert DEFAULT_THRESHOLD_D == pytest.approx(0.005 / 0.075)


def test_displacement_held_counts_still_device_does_not():
    t = np.arange(3000) * 1e-3
    x = np.zeros((3000, 3))
    x[500:1500, 1] = 0.5  # held, stationary displacement: 1.0 s of input
    x[2000:2400, 0] = 0.05  # below d = 0.0667: not input
    assert input_time_displacement(t, x, DEFAULT_THRESHOLD_D) == pytest.approx(1.0)
    stale = np.zeros(3000, bool)
    stale[500:700] = True  # stale samples never count
    assert input_time_displacement(t, x, DEFAULT_THRESHOLD_D, ~stale) == pytest.approx(0.8)
    assert input_time_displacement(t, np.zeros((3000, 3)), DEFAULT_THRESHOLD_D) == 0.0


def test_speed_criterion_moving_counts_held_displacement_does_not():
    t = np.arange(4000) * 1e-3
    v = np.zeros((4000, 3))
    v[1000:2000, 0] = 0.05  # 1 s at 5 cm/s, then held still 5 cm away
    pos = np.cumsum(v, axis=0) * 1e-3
    # threshold at half the speed: a zero-phase filter's edges cross it at the true edges
    assert input_time_speed(t, pos, 0.025, 5.0) == pytest.approx(1.0, abs=0.004)
    # at the paper's 0.01 m/s the 5 Hz filter widens each edge by ~30 ms
    assert input_time_speed(t, pos, 0.01, 5.0) == pytest.approx(1.06, abs=0.02)
    assert input_time_speed(t, np.full((4000, 3), 0.05), 0.01, 5.0) == 0.0


def test_filter_is_zero_phase_and_can_be_disabled():
    t = np.arange(2000) * 1e-3
    pos = np.zeros((2000, 3))
    pos[:, 0] = np.where(t < 1.0, 0.0, 0.1 * (t - 1.0))
    speed = filtered_speed(t, pos, 5.0)
    assert speed[1000] == pytest.approx(0.05, abs=0.003)  # half-way at the kink: no lag
    raw = filtered_speed(t, pos, 0.0)
    assert raw[1500] == pytest.approx(0.1) and raw[500] == 0.0


def test_input_time_of_synthetic_runs_per_condition():
    w = [Window(0.5, 1.25, (0.4, 0.0, 0.0), (0.05, 0.0, 0.0))]
    opts = MeasureOptions()
    cor = synthetic_run(2.0, windows=w, condition="corrective")
    assert input_time(cor.ticks, cor.config, "corrective", opts)[0] == pytest.approx(0.75)
    man = synthetic_run(2.0, windows=w, condition="manual")
    opts_half = MeasureOptions(v_alpha=0.025)
    assert input_time(man.ticks, man.config, "manual", opts_half)[0] == pytest.approx(
        0.75, abs=0.005
    )
    # without a hand position, the device axes x 75 mm are used
    ticks = dict(man.ticks, hand_position=np.full((2000, 3), np.nan))
    t_in, note = input_time(ticks, man.config, "divisible", opts)
    assert "0.075" in note
    # the steps onto and off the displacement are movement; holding it (0.75 s) is not
    assert 0.1 < t_in < 0.65


def test_quality_values_flatten():
    q = quality_values(
        {
            "passed": False,
            "quality": {
                "inserted": [True, False, True],
                "lateral_mm": [1.0, 3.0],
                "peak": 12,
                "note": "x",
                "cov": {"a": 0.5},
            },
        }
    )
    assert q == {
        "passed": 0.0,
        "inserted": pytest.approx(2 / 3),
        "lateral_mm": 2.0,
        "peak": 12.0,
        "cov.a": 0.5,
    }


# --- NASA-TLX ------------------------------------------------------------------------


def test_tlx_raw_and_weighted_by_hand(tmp_path):
    w = "w_mental,w_physical,w_temporal,w_performance,w_effort,w_frustration"
    p = tmp_path / "tlx.csv"
    p.write_text(
        f"{HEADER},{w}\nP1,layup,corrective,50,40,30,20,10,5,5,4,3,2,1,0\n"
        f"P1,layup,manual,100,0,0,0,0,0,,,,,,\n"
    )
    r = read_tlx(p).responses
    assert r[0].raw == pytest.approx(155 / 6)
    # (5*50 + 4*40 + 3*30 + 2*20 + 1*10 + 0*5) / 15 = 550 / 15
    assert r[0].weighted == pytest.approx(550 / 15)
    assert r[1].raw == pytest.approx(100 / 6) and r[1].weighted is None


def test_tlx_pairwise_choices(tmp_path):
    # mental wins all its 5 pairs, physical 4, ..., frustration none
    choice = {pair: pair[0] for pair in PAIRS}
    assert weights_from_pairs(choice) == dict(zip(SCALES, [5, 4, 3, 2, 1, 0], strict=True))
    cols = ",".join(f"pair_{a}_{b}" for a, b in PAIRS)
    vals = ",".join(choice[pair] for pair in PAIRS)
    p = tmp_path / "tlx.csv"
    p.write_text(
        f"# example data, not study results\n{HEADER},{cols}\n"
        f"P1,layup,corrective,50,40,30,20,10,5,{vals}\n"
    )
    data = read_tlx(p)
    assert data.example
    assert data.responses[0].weighted == pytest.approx(550 / 15)


@pytest.mark.parametrize(
    "row, extra, match",
    [
        ("P1,layup,corrective,50,40,30,20,10", "", "missing column"),
        ("P1,layup,corrective,50,40,30,20,10,105", "", "0 to 100 in steps of 5"),
        ("P1,layup,corrective,50,40,30,20,10,42", "", "steps of 5"),
        ("P1,layup,shared,50,40,30,20,10,5", "", "unknown condition 'shared'"),
        ("P1,layp,corrective,50,40,30,20,10,5", "", "unknown task 'layp'"),
        ("P1,layup,corrective,50,40,30,20,10,5,5,5,5,0,0,1", "w", "sum to 15"),
    ],
)
def test_tlx_bad_input(tmp_path, row, extra, match):
    header = HEADER
    if match == "missing column":
        header = HEADER.rsplit(",", 1)[0]
    if extra == "w":
        header += ",w_mental,w_physical,w_temporal,w_performance,w_effort,w_frustration"
    p = tmp_path / "tlx.csv"
    p.write_text(f"{header}\n{row}\n")
    with pytest.raises(CsaError, match=match) as exc:
        read_tlx(p, tasks={"layup"})
    assert str(p) in exc.value.format()


GOOD_ROW = "P01,polishing,manual,50,40,30,20,10,5"
W_HEADER = ",w_mental,w_physical,w_temporal,w_performance,w_effort,w_frustration"


@pytest.mark.parametrize(
    "text, needles",
    [
        (
            f"{HEADER.rsplit(',', 1)[0]}\nP01,polishing,manual,50,40,30,20,10\n",
            ["header: missing column(s): frustration"],
        ),
        (
            "participant,task,mental,physical,temporal,performance,effort\n"
            "P01,polishing,50,40,30,20,10\n",
            ["header: missing column(s): condition, frustration"],
        ),
        (
            f"{HEADER},mental\n{GOOD_ROW},50\n",
            ["header: column(s) given twice: mental"],
        ),
        (
            f"{HEADER}\n{GOOD_ROW}\nP01,polishing,corrective,50,40,30,20,10,105\n",
            ["row 3.frustration: expected 0 to 100 in steps of 5, got 105"],
        ),
        (
            f"{HEADER}\n{GOOD_ROW}\nP01,polishing,corrective,-5,40,30,20,10,5\n",
            ["row 3.mental: expected 0 to 100 in steps of 5, got -5"],
        ),
        (
            f"{HEADER}\n{GOOD_ROW}\nP01,polishing,corrective,50,42,30,20,10,5\n",
            ["row 3.physical: expected 0 to 100 in steps of 5, got 42"],
        ),
        (
            f"{HEADER}\n{GOOD_ROW}\nP01,polishing,corrective,50,40,30,22.5,10,5\n",
            ["row 3.performance: expected 0 to 100 in steps of 5, got 22.5"],
        ),
        (
            f"{HEADER}\n{GOOD_ROW}\nP01,polishing,corrective,50,40,high,20,10,5\n",
            ["row 3.temporal: expected a number 0-100, got 'high'"],
        ),
        (
            f"{HEADER}\n{GOOD_ROW}\nP01,polishing,corrective,50,40,30,20,,5\n",
            ["row 3.effort: expected a number 0-100, got ''"],
        ),
        (  # float('1_0') is 10.0: a typo must not become a rating
            f"{HEADER}\n{GOOD_ROW}\nP01,polishing,corrective,50,40,30,20,1_0,5\n",
            ["row 3.effort: expected a number 0-100, got '1_0'"],
        ),
        (  # int('0_1') is 1
            f"{HEADER}{W_HEADER}\n{GOOD_ROW},5,4,3,2,0_1,0\n",
            ["row 2.w_effort: expected a whole number 0-5, got '0_1'"],
        ),
        (
            f"{HEADER}\n{GOOD_ROW}\nP01,polishing,shared,50,40,30,20,10,5\n",
            ["row 3.condition: unknown condition 'shared'", "manual, divisible, corrective"],
        ),
        (
            f"{HEADER}\n{GOOD_ROW}\n,polishing,corrective,50,40,30,20,10,5\n",
            ["row 3.participant: empty cell"],
        ),
        (
            f"{HEADER}\n{GOOD_ROW}\nP01,polishing,corrective,5,5,5,5,5,5\n{GOOD_ROW}\n",
            ["row 4: duplicate of row 2 (same participant, task, condition, trial)"],
        ),
        (
            f"{HEADER},trial\n{GOOD_ROW},1\n{GOOD_ROW},2\nP01,polishing,manual,5,5,5,5,5,5,2\n",
            ["row 4: duplicate of row 3"],
        ),
        (
            f"{HEADER}{W_HEADER}\n{GOOD_ROW},5,4,3,2,1,0\n"
            "P01,polishing,corrective,50,40,30,20,10,5,5,5,5,0,0,1\n",
            ["row 3.w_*: weights must sum to 15, got 16"],
        ),
        (
            f"{HEADER}\n{GOOD_ROW}\nP01,polishing,corrective,50,40,30,20,10,5,5\n",
            ["row 3: more cells than header columns"],
        ),
        (f"# example\n{HEADER}\n", ["no response rows"]),
        (  # rows are named by their line in the file, comments and blank lines counted
            f"# example responses\n{HEADER}\n\n{GOOD_ROW}\n# P01 again\n"
            "P01,polishing,corrective,50,42,30,20,10,5\n",
            ["row 6.physical: expected 0 to 100 in steps of 5, got 42"],
        ),
    ],
    ids=[
        "missing-column",
        "missing-columns",
        "column-twice",
        "above-100",
        "below-0",
        "not-steps-of-5",
        "fraction",
        "not-a-number",
        "empty-rating",
        "underscore-rating",
        "underscore-weight",
        "unknown-condition",
        "empty-participant",
        "duplicate-row",
        "duplicate-trial",
        "weights-sum",
        "extra-cell",
        "no-rows",
        "line-numbers",
    ],
)
def test_bad_tlx_through_csa_exits_2_and_writes_nothing(runs, tmp_path, capsys, text, needles):
    _root, dirs = runs
    polishing = [d for d in dirs if d.name.startswith("polishing-")][:3]
    tlx = tmp_path / "bad.csv"
    tlx.write_text(text)
    out = tmp_path / "r"
    args = ["report", *polishing, "--tlx", tlx, "-o", out, "--paired-tests", "--no-run-figures"]
    code, _out, err = csa(args, capsys)
    assert_refused(code, err, tlx, needles, out)


def test_tlx_rows_not_of_the_runs_are_left_out_with_one_note(runs, tmp_path, capsys):
    """A study's whole TLX file beside a few of its runs (the bundled example has
    every task): the other rows are left out, said once, and the rest is reported."""
    _root, dirs = runs
    polishing = [d for d in dirs if d.name.startswith("polishing-")][:3]
    tlx = tmp_path / "tlx.csv"
    tlx.write_text(
        f"{HEADER}\n{GOOD_ROW}\nP01,layup,corrective,50,40,30,20,10,5\n"
        "P99,polishing,manual,50,40,30,20,10,5\n"
    )
    out = tmp_path / "r"
    code, _out, err = csa(["report", *polishing, "--tlx", tlx, "-o", out, "--no-run-figures"],
                          capsys)  # fmt: skip
    assert code == 0, err
    notes = [ln for ln in err.splitlines() if "TLX row(s) left out" in ln]
    assert len(notes) == 1, err
    assert "2 TLX row(s)" in notes[0] and "task layup" in notes[0]
    assert "participant P99" in notes[0]
    rows = (out / "tlx.csv").read_text().splitlines()
    assert not any("layup" in r or "P99" in r for r in rows)
    assert any("polishing" in r for r in rows[1:])


# --- the report ------------------------------------------------------------------------


def test_golden_table(runs, tmp_path):
    _root, dirs = runs
    code, out = invoke(["report", *map(str, dirs), "-o", str(tmp_path / "r"), "--no-run-figures"])
    assert code == 0, out
    assert (tmp_path / "r" / "table.csv").read_text() == (GOLDEN / "table.csv").read_text()


def test_full_report_with_tlx_tests_and_figures(runs, tmp_path):
    _root, dirs = runs
    lines = ["# example responses (made up for the test)", HEADER + ",trial"]
    for i, p in enumerate(("P01", "P02")):
        for task in ("polishing", "layup"):
            for j, c in enumerate(("manual", "divisible", "corrective")):
                v = [5 * ((i + j + k) % 20) for k in range(6)]
                lines.append(f"{p},{task},{c},{','.join(map(str, v))},1")
    (tmp_path / "tlx.csv").write_text("\n".join(lines) + "\n")
    out_dir = tmp_path / "rep"
    code, out = invoke(
        [
            "report",
            *map(str, dirs[:6]),
            "--tlx",
            str(tmp_path / "tlx.csv"),
            "-o",
            str(out_dir),
            "--paired-tests",
            "--test",
            "wilcoxon",
        ]
    )
    assert code == 0, out
    names = {p.name for p in out_dir.iterdir()}
    assert {
        "report.md",
        "table.csv",
        "table.tex",
        "tlx.csv",
        "tests.csv",
        "tlx.png",
        "times.png",
        "runs",
    } <= names
    assert len(list((out_dir / "runs").glob("*.png"))) == 6
    md = (out_dir / "report.md").read_text()
    assert "EXAMPLE DATA" in md and "error bars are SD" in md
    # declared condition order, not alphabetical
    head = (out_dir / "table.csv").read_text().splitlines()[0]
    assert head == "task,measure,manual,divisible,corrective"
    tex = (out_dir / "table.tex").read_text()
    assert r"\begin{tabular}{llccc}" in tex and "Input time (s)" in tex
    tests = (out_dir / "tests.csv").read_text().splitlines()
    assert tests[0].startswith("task,measure,condition_a,condition_b,n,test")
    assert any(",RTLX," in ln for ln in tests)
    png = (out_dir / "tlx.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"


# P1 has two corrective trials (averaged before pairing: the first trial alone would
# change the signed ranks), P6 no manual run (left out). No ties among the differences.
PAIRED_RUNS = [
    # participant, condition, trial, duration (s), input window (s)
    ("P1", "manual", 1, 1.30, 0.50),
    ("P1", "corrective", 1, 1.25, 0.55),
    ("P1", "corrective", 2, 0.35, 0.05),
    ("P2", "manual", 1, 1.10, 0.60),
    ("P2", "corrective", 1, 1.00, 0.20),
    ("P3", "manual", 1, 0.80, 0.30),
    ("P3", "corrective", 1, 0.95, 0.40),
    ("P4", "manual", 1, 1.40, 0.70),
    ("P4", "corrective", 1, 0.60, 0.15),
    ("P5", "manual", 1, 1.20, 0.40),
    ("P5", "corrective", 1, 0.85, 0.25),
    ("P6", "corrective", 1, 0.75, 0.05),
]
PAIRED_TLX = [
    ("P1", "manual", 1, (50, 40, 30, 20, 10, 5)),
    ("P1", "corrective", 1, (40, 30, 30, 30, 25, 25)),
    ("P1", "corrective", 2, (5, 5, 0, 5, 0, 0)),
    ("P2", "manual", 1, (60, 55, 40, 35, 50, 45)),
    ("P2", "corrective", 1, (40, 45, 30, 35, 30, 25)),
    ("P3", "manual", 1, (20, 20, 25, 30, 25, 20)),
    ("P3", "corrective", 1, (25, 30, 25, 35, 30, 30)),
    ("P4", "manual", 1, (80, 75, 70, 60, 85, 70)),
    ("P4", "corrective", 1, (35, 30, 40, 25, 30, 20)),
    ("P5", "manual", 1, (45, 50, 40, 30, 35, 40)),
    ("P5", "corrective", 1, (40, 35, 30, 30, 30, 35)),
    ("P6", "corrective", 1, (10, 10, 10, 10, 10, 10)),
]


@pytest.fixture(scope="module")
def paired_runs(tmp_path_factory):
    """The runs' directories and TLX CSV, and each measure's values computed from the
    synthetic ticks (not the logs): {measure: {condition: {participant: [values]}}}."""
    root = tmp_path_factory.mktemp("paired")
    expected: dict = {}

    def add(measure, cond, participant, v):
        expected.setdefault(measure, {}).setdefault(cond, {}).setdefault(participant, [])
        expected[measure][cond][participant].append(v)

    dirs = []
    for k, (p, cond, trial, dur, win) in enumerate(PAIRED_RUNS):
        w = [Window(0.1, 0.1 + win, (0.4, 0.0, 0.0), (0.05, 0.0, 0.0))]
        run = synthetic_run(
            dur, windows=w, condition=cond, task="polishing", participant=p, trial=trial, seed=k
        )
        d = root / f"{p}-{cond}-{trial}"
        write_logs(d, run.config, run.scene, run.ticks, run.events, run.summary, formats=("mcap",))
        dirs.append(d)
        add("input time (s)", cond, p, input_time(run.ticks, run.config, cond, MeasureOptions())[0])
        add("total time (s)", cond, p, total_time(run.ticks["t"]))
    lines = [HEADER + ",trial"]
    for p, cond, trial, ratings in PAIRED_TLX:
        lines.append(f"{p},polishing,{cond},{','.join(map(str, ratings))},{trial}")
        add("RTLX", cond, p, sum(ratings) / 6)
    tlx = root / "tlx.csv"
    tlx.write_text("\n".join(lines) + "\n")
    return dirs, tlx, expected


@pytest.mark.parametrize("test, name", [("t", "paired t"), ("wilcoxon", "Wilcoxon signed-rank")])
def test_paired_tests_match_scipy(paired_runs, tmp_path, capsys, test, name):
    from scipy import stats

    dirs, tlx, expected = paired_runs
    out = tmp_path / "r"
    args = ["report", *dirs, "--tlx", tlx, "-o", out, "--no-run-figures"]
    code, _out, err = csa([*args, "--paired-tests", "--test", test], capsys)
    assert code == 0, err
    import csv

    with open(out / "tests.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [r["measure"] for r in rows] == ["input time (s)", "total time (s)", "RTLX", *SCALES]
    for row in rows[:3]:
        assert (row["task"], row["condition_a"], row["condition_b"]) == (
            "polishing",
            "manual",
            "corrective",
        )
        per = expected[row["measure"]]
        common = sorted(set(per["manual"]) & set(per["corrective"]))
        assert common == ["P1", "P2", "P3", "P4", "P5"]  # P6 has no manual run
        a = [np.mean(per["manual"][p]) for p in common]
        b = [np.mean(per["corrective"][p]) for p in common]  # P1's two trials averaged
        want = stats.ttest_rel(a, b) if test == "t" else stats.wilcoxon(a, b)
        assert row["test"] == name and row["note"] == ""
        assert int(row["n"]) == 5
        # tests.csv keeps 6 significant digits
        assert float(row["statistic"]) == pytest.approx(want.statistic, rel=1e-5)
        assert float(row["p"]) == pytest.approx(want.pvalue, rel=1e-5)


def test_truncated_run_is_reported_not_aggregated(runs, tmp_path):
    _root, dirs = runs
    cut = tmp_path / "cut"
    cut.mkdir()
    run = synthetic_run(4.0, condition="corrective", task="polishing")
    write_logs(
        tmp_path / "long",
        run.config,
        run.scene,
        run.ticks,
        run.events,
        run.summary,
        formats=("mcap",),
    )
    raw = (tmp_path / "long" / "log.mcap").read_bytes()
    (cut / "log.mcap").write_bytes(raw[: len(raw) * 2 // 3])
    result = CliRunner().invoke(
        group, ["report", str(dirs[0]), str(cut), "-o", str(tmp_path / "r"), "--no-run-figures"]
    )
    assert result.exit_code == 0, result.output
    md = (tmp_path / "r" / "report.md").read_text()
    assert "truncated" in md and "incomplete run(s) left out" in md
    assert "| cut | polishing | corrective |" in md and "| NO |" in md
    table = (tmp_path / "r" / "table.csv").read_text()
    assert table.splitlines()[:2] == ["task,measure,corrective", "polishing,runs (n),1"]
    runs_csv = (tmp_path / "r" / "runs.csv").read_text()
    assert [ln.split(",")[5] for ln in runs_csv.splitlines()[1:]] == ["yes", "no"]


@pytest.mark.parametrize("case", ["missing", "no_log", "corrupt", "not_mcap", "condition"])
def test_bad_runs_exit_2_without_output(runs, tmp_path, case):
    _root, dirs = runs
    bad = tmp_path / "bad"
    if case == "no_log":
        bad.mkdir()
    elif case in ("corrupt", "not_mcap"):
        bad.mkdir()
        data = b"\x89MCAP0\r\n" + b"\x00" * 40 if case == "corrupt" else b"hello"
        (bad / "log.mcap").write_bytes(data)
    elif case == "condition":
        run = synthetic_run(1.0, condition="shared")
        write_logs(bad, run.config, run.scene, run.ticks, formats=("mcap",))
    out = tmp_path / "r"
    code, msg = invoke(["report", str(dirs[0]), str(bad), "-o", str(out)])
    assert code == 2
    assert msg.startswith("error: ") and "\n" not in msg.strip()
    want = {
        "missing": "no such run directory",
        "no_log": "no log.mcap",
        "corrupt": "config",
        "not_mcap": "not an MCAP file",
        "condition": "unknown condition 'shared'",
    }[case]
    assert want in msg
    assert not out.exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".r.")]


def _write_run(path: Path, edit=None, **kw) -> Path:
    """A 0.5 s synthetic run's MCAP at ``path``, its config changed by ``edit``."""
    run = synthetic_run(0.5, **kw)
    if edit is not None:
        edit(run.config)
    write_logs(path, run.config, run.scene, run.ticks, run.events, run.summary, formats=("mcap",))
    return path


def _set_task(name):
    return lambda cfg: cfg["task"].update(name=name)


@pytest.mark.parametrize(
    "edit, needles",
    [
        (lambda cfg: cfg.pop("task"), ["config.task.name: missing"]),
        (lambda cfg: cfg["task"].pop("name"), ["config.task.name: missing"]),
        (_set_task(""), ["config.task.name: expected the task's name", "got ''"]),
        (_set_task("   "), ["config.task.name: expected the task's name", "got '   '"]),
        (_set_task(3), ["config.task.name: expected the task's name", "got 3"]),
        (_set_task("layup "), ["config.task.name: ", "white space", "got 'layup '"]),
        (_set_task("lay\nup"), ["config.task.name: ", "control characters", r"'lay\nup'"]),
        (lambda cfg: cfg.update(task=""), ["config.task: expected the task's name"]),
        (lambda cfg: cfg.pop("condition"), ["config.condition: missing", "corrective"]),
        (
            lambda cfg: cfg.update(condition="Corrective"),
            ["config.condition: unknown condition 'Corrective'", "manual, divisible, corrective"],
        ),
        (lambda cfg: cfg.update(condition=None), ["config.condition: missing"]),
    ],
    ids=[
        "no-task",
        "task-without-name",
        "empty-name",
        "blank-name",
        "name-not-a-string",
        "padded-name",
        "name-with-newline",
        "empty-task-string",
        "no-condition",
        "condition-case",
        "condition-null",
    ],
)
def test_run_without_a_usable_task_or_condition_name_exits_2(runs, tmp_path, capsys, edit, needles):
    _root, dirs = runs
    bad = _write_run(tmp_path / "bad", edit)
    out = tmp_path / "r"
    code, _out, err = csa(["report", dirs[0], bad, "-o", out, "--no-run-figures"], capsys)
    assert_refused(code, err, bad / "log.mcap", needles, out)


def test_run_of_a_task_that_is_not_bundled_is_reported(runs, tmp_path, capsys):
    """Any task name a conforming MCAP carries is reported (a real robot's run may name
    its own task); the TLX rows must then name the runs' tasks."""
    _root, dirs = runs
    bundled = {p.stem for p in (ROOT / "tasks").glob("*.yaml")}
    assert "deburring" not in bundled and "polishing" in bundled
    own = _write_run(tmp_path / "own", _set_task("deburring"), condition="manual")
    tlx = tmp_path / "tlx.csv"
    tlx.write_text(
        f"{HEADER}\nP01,deburring,manual,50,40,30,20,5,5\nP01,polishing,corrective,5,5,5,5,5,5\n"
    )
    out = tmp_path / "r"
    args = ["report", dirs[0], own, "--tlx", tlx, "-o", out, "--no-run-figures"]
    code, _out, err = csa(args, capsys)
    assert code == 0, err
    table = (out / "table.csv").read_text().splitlines()
    assert "polishing,runs (n),0,1" in table and "deburring,runs (n),1,0" in table
    assert "deburring,RTLX,manual,1,25,\n" in (out / "tlx.csv").read_text()


def _tree(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()
    }


def test_workers_and_one_process_write_the_same_report(runs, tmp_path, monkeypatch):
    _root, dirs = runs  # 12 runs: drawn by 2 forked workers when 2 CPUs are seen
    trees = []
    for cpus in (2, 1):
        monkeypatch.setattr("csa_cli.report.build.os.cpu_count", lambda n=cpus: n)
        out = tmp_path / f"r{cpus}"
        make_report(dirs, out, options=ReportOptions(paired_tests="t"))
        trees.append(_tree(out))
    assert len([f for f in trees[0] if f.startswith("runs/")]) == len(dirs)
    assert trees[0] == trees[1]


def test_workers_raise_the_first_bad_run_in_order(runs, tmp_path, monkeypatch):
    _root, dirs = runs
    monkeypatch.setattr("csa_cli.report.build.os.cpu_count", lambda: 2)
    (tmp_path / "empty").mkdir()
    (tmp_path / "hello").mkdir()
    (tmp_path / "hello" / "log.mcap").write_bytes(b"hello")
    bad = [*dirs[:3], tmp_path / "empty", *dirs[3:9], tmp_path / "hello", *dirs[9:]]
    with pytest.raises(FormatError, match="no log.mcap") as exc:
        make_report(bad, tmp_path / "r")
    assert str(tmp_path / "empty") in exc.value.format()
    assert not (tmp_path / "r").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".r.")]


def test_workers_end_when_the_caller_handles_sigterm(runs, tmp_path):
    """Pool.terminate ends the workers with SIGTERM; a handler the caller installed
    (SDL's, once pygame is initialised, only queues an event) must not keep them alive,
    on success or on a bad run. In a subprocess, so that a hang fails by the timeout."""
    _root, dirs = runs
    script = textwrap.dedent(f"""
        import os, signal
        signal.signal(signal.SIGTERM, lambda *a: None)
        os.cpu_count = lambda: 2
        from csa_cli.errors import CsaError
        from csa_cli.report.build import ReportOptions, make_report
        dirs = {list(map(str, dirs))!r}
        make_report(dirs, {str(tmp_path / "ok")!r}, options=ReportOptions(run_figures=False))
        try:
            make_report(dirs[:6] + [{str(tmp_path / "nope")!r}] + dirs[6:], {str(tmp_path / "r")!r})
        except CsaError as exc:
            print("error:", exc)
    """)
    proc = subprocess.Popen(
        [sys.executable, "-c", script],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
        start_new_session=True,  # its workers too can be killed if it hangs
    )
    try:
        stdout, stderr = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        pytest.fail("the report's workers did not end")
    assert proc.returncode == 0, stderr
    assert (tmp_path / "ok" / "report.md").exists()
    assert stdout.strip() == f"error: {tmp_path / 'nope'}: no such run directory"


def test_run_figure_redrawn_is_the_figure_drawn_new():
    """The per-run figure is kept and redrawn; nothing of the previous run may show."""
    a = synthetic_run(3.0, windows=[Window(0.5, 2.5, (0.6, 0.3, 0), (0.2, 0, 0))])
    b = synthetic_run(1.2, condition="manual", task="layup", seed=3)

    def png(fig, run, name):
        active, _ = input_activity(run.ticks, run.config, run.config["condition"], MeasureOptions())
        buf = io.BytesIO()
        fig.draw(buf, name, run.ticks, active, "note")
        return buf.getvalue()

    kept = figures.RunFigure(3)
    first = png(kept, a, "a")
    assert png(kept, b, "b") == png(figures.RunFigure(3), b, "b")
    assert png(kept, a, "a") == first


def test_damaged_message_index_is_reported_and_every_tick_kept(tmp_path):
    """Message indexes are skipped, not trusted: damage in one is caught by the data
    section CRC, and the ticks are still read from the chunks."""
    run = synthetic_run(3.0, condition="corrective")
    write_logs(
        tmp_path / "ok",
        run.config,
        run.scene,
        run.ticks,
        run.events,
        run.summary,
        formats=("mcap",),
    )
    raw = bytearray((tmp_path / "ok" / "log.mcap").read_bytes())
    pos = 8
    while raw[pos] != 0x07:  # the first message index record
        pos += 9 + struct.unpack_from("<Q", raw, pos + 1)[0]
    raw[pos + 9 + 6 + 3] ^= 0xFF  # inside its first entry's log time
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "log.mcap").write_bytes(bytes(raw))
    chk = check_mcap(tmp_path / "bad" / "log.mcap")
    assert not chk.ok and chk.truncated
    assert any("crc" in p.lower() for p in chk.problems), chk.problems
    good, bad = read_run(tmp_path / "ok"), read_run(tmp_path / "bad")
    assert good.complete and not good.warnings
    assert not bad.complete and any("truncated" in w for w in bad.warnings)
    for name in ("t", "input", "correction", "force_measured"):
        np.testing.assert_array_equal(bad.ticks[name], good.ticks[name])


def test_failed_report_keeps_previous_report(runs, tmp_path):
    _root, dirs = runs
    out = tmp_path / "r"
    assert invoke(["report", str(dirs[0]), "-o", str(out), "--no-run-figures"])[0] == 0
    before = (out / "table.csv").read_text()
    (tmp_path / "tlx.csv").write_text(HEADER + "\nP1,polishing,manual,1,2,3,4,5,6\n")
    code, msg = invoke(["report", str(dirs[1]), "--tlx", str(tmp_path / "tlx.csv"), "-o", str(out)])
    assert code == 2 and "steps of 5" in msg
    assert (out / "table.csv").read_text() == before


def test_bad_options():
    code, msg = invoke(["report", "x", "-o", "y", "--v-alpha", "-1"])
    assert code == 2 and "--v-alpha" in msg


def test_real_subprocess(runs, tmp_path):
    _root, dirs = runs
    script = (
        "import sys; import csa_cli.cli as c; from csa_cli.report.cli import report_cmd;"
        "c.cli.add_command(report_cmd, 'report'); sys.exit(c.main(sys.argv[1:]))"
    )
    ok = subprocess.run(
        [
            sys.executable,
            "-c",
            script,
            "report",
            str(dirs[0]),
            str(dirs[1]),
            "-o",
            str(tmp_path / "r"),
            "--no-run-figures",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert ok.returncode == 0, ok.stderr
    assert (tmp_path / "r" / "report.md").exists()
    bad = subprocess.run(
        [
            sys.executable,
            "-c",
            script,
            "report",
            str(tmp_path / "nope"),
            "-o",
            str(tmp_path / "r2"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
    )
    assert bad.returncode == 2
    assert bad.stderr.strip() == f"error: {tmp_path / 'nope'}: no such run directory"


def test_heavy_modules_not_imported_at_help_time():
    code = (
        "import sys, csa_cli.cli, csa_cli.report.cli, csa_cli.logs.schema, "
        "csa_cli.logs.logger; heavy = [m for m in ('rerun', 'mcap', 'foxglove', "
        "'matplotlib', 'scipy.stats') if m in sys.modules]; print(heavy)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    assert out.stdout.strip() == "[]", out.stderr


# --- figure content ----------------------------------------------------------------------

DECLARED = ["manual", "divisible", "corrective"]
TLX_LABELS = ["RTLX", "mental", "physical", "temporal", "perform.*", "effort", "frustr."]
TLX_KEYS = ["RTLX", "mental", "physical", "temporal", "performance", "effort", "frustration"]


@pytest.fixture
def saved_figures(monkeypatch):
    """Every matplotlib Figure saved during the test, as (file name, Figure); the file
    name is None for a binary file. The figures stay inspectable after plt.close."""
    from matplotlib.figure import Figure

    saved = []
    save = Figure.savefig

    def record(self, fname, *args, **kwargs):
        name = Path(fname).name if isinstance(fname, (str, os.PathLike)) else None
        saved.append((name, self))
        return save(self, fname, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", record)
    return saved


def _tlx_csv(path: Path, marker: str | None) -> dict:
    """Write a TLX CSV (2 participants x layup, polishing x 3 conditions, rows not in
    the table's task or condition order, means and SDs differing between conditions),
    marked as example data by a comment, a true ``example`` cell or not at all (a
    false ``example`` column). Returns {(task, measure, condition): [values]}."""
    lines = ["# example responses" if marker == "comment" else "# made up for the test"]
    lines.append(HEADER + ",trial" + (",example" if marker != "comment" else ""))
    values: dict = {}
    for ti, task in enumerate(("layup", "polishing")):
        for j, cond in enumerate(("corrective", "manual", "divisible")):
            for i, p in enumerate(("P01", "P02")):
                shift = 3 * ti + 4 * j + i * (i + 1) * (j + 1 + ti)
                v = [5 * ((shift + 3 * k) % 21) for k in range(6)]
                for scale, x in zip(SCALES, v, strict=True):
                    values.setdefault((task, scale, cond), []).append(x)
                values.setdefault((task, "RTLX", cond), []).append(sum(v) / 6)
                ex = {None: ",no", "comment": "", "column": ",yes" if i == 1 else ","}[marker]
                lines.append(f"{p},{task},{cond},{','.join(map(str, v))},1{ex}")
    path.write_text("\n".join(lines) + "\n")
    return values


def _long_csv(path: Path) -> dict:
    """measures.csv / tlx.csv: {(task, measure, condition): (mean, sd)}."""
    import csv

    with open(path, newline="") as f:
        return {
            (r["task"], r["measure"], r["condition"]): (float(r["mean"]), float(r["sd"]))
            for r in csv.DictReader(f)
        }


def _bars(ax) -> dict:
    """A bar chart's axes: {legend label: (x centres, bottoms, heights, colours, error bar
    centres, error bar half-lengths)}, in the order the bar sets were drawn."""
    from matplotlib.container import BarContainer

    out = {}
    for bc in ax.containers:
        if not isinstance(bc, BarContainer):
            continue
        rects = bc.patches
        _data, _caps, barcols = bc.errorbar.lines
        assert len(barcols) == 1  # y error bars only
        seg = np.array(barcols[0].get_segments())  # (n bars, 2 ends, (x, y))
        np.testing.assert_allclose(seg[:, 0, 0], seg[:, 1, 0])  # vertical
        out[bc.get_label()] = (
            np.array([r.get_x() + r.get_width() / 2 for r in rects]),
            np.array([r.get_y() for r in rects]),
            np.array([r.get_height() for r in rects]),
            [r.get_facecolor() for r in rects],
            seg[:, :, 0].mean(axis=1),
            seg[:, :, 1].mean(axis=1),
            np.abs(seg[:, 1, 1] - seg[:, 0, 1]) / 2,
        )
    return out


def assert_bars_show_table(fig, tasks, labels, measures, expected):
    """One axes per task in ``tasks``' order, titled by it; x ticks ``labels`` at 0, 1,
    ...; per measure, one bar per condition in the declared order, left to right inside
    that measure's slot, as high as ``expected[(task, measure, condition)][0]`` with an
    error bar of half-length ``[1]`` centred on its top; a condition's bars keep one
    colour, and the legend names the conditions in order with those colours."""
    from matplotlib.colors import to_rgba

    axes = fig.axes
    assert [ax.get_title() for ax in axes] == tasks
    colours = {}
    for ax, task in zip(axes, tasks, strict=True):
        np.testing.assert_array_equal(ax.get_xticks(), np.arange(len(labels)))
        assert [t.get_text() for t in ax.get_xticklabels()] == labels
        bars = _bars(ax)
        assert list(bars) == DECLARED
        xs = np.array([bars[c][0] for c in DECLARED])  # (condition, measure)
        assert (np.diff(xs, axis=0) > 0).all(), xs
        assert (np.abs(xs - np.arange(len(labels))) < 0.5).all(), xs
        for c in DECLARED:
            x, bottom, height, faces, ex, ey, half = bars[c]
            want = np.array([expected[(task, m, c)] for m in measures])
            np.testing.assert_allclose(bottom, 0.0)
            np.testing.assert_allclose(height, want[:, 0], rtol=1e-5, err_msg=f"{task} {c}")
            np.testing.assert_allclose(half, want[:, 1], rtol=1e-5, err_msg=f"{task} {c} SD")
            np.testing.assert_allclose(ex, x)
            np.testing.assert_allclose(ey, height)
            assert len(set(faces)) == 1
            assert colours.setdefault(c, faces[0]) == faces[0]
    assert len(set(colours.values())) == len(DECLARED)
    [legend] = fig.legends  # one legend for the figure, outside the panels
    assert [t.get_text() for t in legend.get_texts()] == DECLARED
    handles = legend.legend_handles
    assert [to_rgba(h.get_facecolor()) for h in handles] == [colours[c] for c in DECLARED]


@pytest.mark.parametrize("marker", [None, "comment", "column"])
def test_tlx_figure_bars_are_the_tlx_table(runs, tmp_path, saved_figures, marker):
    """tlx.png: per task (table order), the six subscales and RTLX, each condition's bar
    its mean with SD error bars, y 0-100, 'EXAMPLE DATA' exactly on example data."""
    _root, dirs = runs
    values = _tlx_csv(tmp_path / "tlx.csv", marker)
    out = tmp_path / "r"
    opts = ReportOptions(run_figures=False)
    make_report(dirs, out, tmp_path / "tlx.csv", options=opts)  # polishing and layup
    figs = dict(saved_figures)
    assert set(figs) == {"times.png", "tlx.png"}
    fig = figs["tlx.png"]
    table = _long_csv(out / "tlx.csv")
    for key, v in values.items():  # the table is the responses' mean and sample SD
        assert table[key] == pytest.approx((np.mean(v), np.std(v, ddof=1)), rel=1e-5)
    assert_bars_show_table(fig, ["polishing", "layup"], TLX_LABELS, TLX_KEYS, table)
    for ax in fig.axes:
        assert ax.get_ylim() == (0.0, 100.0)  # no paired tests: no brackets above 100
    title = fig.get_suptitle()
    assert "error bars: SD" in title
    assert ("EXAMPLE DATA" in title) == (marker is not None)


def test_times_figure_bars_are_the_run_table(runs, tmp_path, saved_figures):
    """times.png: per task (table order), input and total time, each condition's bar the
    mean of its runs with SD error bars."""
    import csv

    _root, dirs = runs  # 2 participants x polishing, layup x 3 conditions
    out = tmp_path / "r"
    make_report(dirs, out, options=ReportOptions(run_figures=False))
    figs = dict(saved_figures)
    assert set(figs) == {"times.png"}
    fig = figs["times.png"]
    table = _long_csv(out / "measures.csv")
    with open(out / "runs.csv", newline="") as f:
        per_run = list(csv.DictReader(f))
    measures = ["input time (s)", "total time (s)"]
    for task in ("polishing", "layup"):  # the table is its runs' mean and sample SD
        for cond in DECLARED:
            mine = [r for r in per_run if (r["task"], r["condition"]) == (task, cond)]
            assert len(mine) == 2
            for m, col in zip(measures, ("input_time_s", "total_time_s"), strict=True):
                v = [float(r[col]) for r in mine]
                want = (np.mean(v), np.std(v, ddof=1))
                assert table[(task, m, cond)] == pytest.approx(want, abs=2e-4)
    tasks = ["polishing", "layup"]
    assert_bars_show_table(fig, tasks, ["input time", "total time"], measures, table)
    assert [ax.get_ylabel() for ax in fig.axes] == ["time (s)", "time (s)"]
    title = fig.get_suptitle()
    assert "error bars: SD" in title and "EXAMPLE" not in title


def _true_runs(mask) -> list[tuple[int, int]]:
    """[start, end) index pairs of each run of True in ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], np.asarray(mask, np.int8), [0]])))
    return list(zip(edges[::2].tolist(), edges[1::2].tolist(), strict=True))


@pytest.mark.parametrize("duration", [0.6, 3.0], ids=["every-tick", "downsampled"])
def test_run_figure_draws_the_run_and_shades_its_input(saved_figures, duration):
    """The per-run figure's lines are the run's input axes, correction and measured and
    set-point force, at the ticks' times (every tick, or every k-th of a long run), and
    each axes' grey spans are the runs of the given ``active`` mask, full height."""
    w = [Window(0.1, 0.45, (0.6, 0.3, -0.2), (0.2, 0, 0)), Window(0.5, 2.5, (-0.4, 0.1, 0.5))]
    run = synthetic_run(duration, windows=w, condition="corrective", seed=2)
    ticks = run.ticks
    t = ticks["t"]
    n = len(t)
    active = np.zeros(n, bool)  # from the first tick, an unaligned middle run, to the end
    active[:50] = True
    active[n // 4 + 1 : n // 2 + 2] = True
    active[n - n // 6 :] = True
    figures.run_figure(io.BytesIO(), "run", ticks, active, "note")
    [(name, fig)] = saved_figures
    assert name is None
    assert fig.get_suptitle() == "run: note (grey: providing input)"
    ax_in, ax_pos, ax_uv, ax_f = fig.axes
    # one unit per panel: a free segment's x, y, z correction (m), a surface segment's
    # u, v (parameter domain) and its force correction (N, with the forces)
    surface = np.asarray(ticks["mode"]) == "surface"
    assert surface.any() and (~surface).any()
    cor = np.asarray(ticks["correction"], float)
    free_cor = np.where(surface[:, None], np.nan, cor)
    surf_cor = np.where(surface[:, None], cor, np.nan)
    series = [(ax_in, ticks["input"][:, k]) for k in range(3)]
    series += [(ax_pos, free_cor[:, k]) for k in range(3)]
    series += [(ax_uv, surf_cor[:, k]) for k in range(2)]
    series += [(ax_f, ticks["force_measured"]), (ax_f, ticks["force_setpoint"])]
    series += [(ax_f, surf_cor[:, 2])]
    labels = [["axis 1", "axis 2", "axis 3"], ["x", "y", "z"], ["u", "v"],
              ["measured", "set-point", "force correction"]]  # fmt: skip
    for ax, want in zip(fig.axes, labels, strict=True):  # every panel has its legend
        assert [ln.get_label() for ln in ax.get_lines()] == want
        assert [x.get_text() for x in ax.get_legend().get_texts()] == want
    units = [ax.get_ylabel() for ax in fig.axes]
    assert "(m)" in units[1] and "(N)" in units[3] and "normalised" in units[0]
    assert not np.allclose(ticks["force_measured"], ticks["force_setpoint"])
    drawn = [ln for ax in fig.axes for ln in ax.get_lines()]
    assert len(drawn) == 11
    # the ticks drawn: every tick of a short run; of a long one a fixed stride from the
    # first, at least 800 and reaching the last stride
    ts = np.asarray(drawn[0].get_xdata())
    idx = np.searchsorted(t, ts)
    np.testing.assert_array_equal(t[idx], ts)
    stride = np.unique(np.diff(idx))
    assert len(stride) == 1 and idx[0] == 0 and idx[-1] >= n - stride[0]
    assert len(ts) >= min(n, 800)
    if n <= 800:
        assert stride[0] == 1
    else:
        assert stride[0] > 1  # this run is long enough to be downsampled
    for (ax, y), ln in zip(series, drawn, strict=True):
        assert ln.axes is ax
        np.testing.assert_array_equal(ln.get_xdata(), ts)
        np.testing.assert_array_equal(ln.get_ydata(), y[idx])
    cols = [y for _ax, y in series[:8]]
    for a in range(8):  # the columns differ: a swap would show
        for b in range(a):
            assert not np.array_equal(cols[a], cols[b], equal_nan=True)
    # shading: each drawn run of `active`, from its first drawn tick to the next drawn
    # tick (or one stride past the last); within a stride of the full-rate runs
    dt = t[1] - t[0]
    ends = np.append(ts[1:], ts[-1] + stride[0] * dt)
    want = [(ts[a], ends[b - 1]) for a, b in _true_runs(active[idx])]
    full = [(t[a], t[b] if b < n else t[-1] + dt) for a, b in _true_runs(active)]
    assert len(want) == len(full) == 3
    np.testing.assert_allclose(want, full, atol=stride[0] * dt * 1.001)
    for ax in fig.axes:
        [shade] = ax.collections
        assert shade.get_transform() == ax.transData
        assert shade.get_zorder() < min(ln.get_zorder() for ln in ax.get_lines())
        boxes = [p.vertices for p in shade.get_paths()]
        got = [(v[:, 0].min(), v[:, 0].max()) for v in boxes]
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
        lo, hi = ax.get_ylim()
        for v in boxes:
            assert (v[:, 1].min(), v[:, 1].max()) == pytest.approx((lo, hi))


# --- what a user's run list can hold: cut runs, a run twice, clashing names -------------


def _log(d: Path, status: str | None = "completed", **kw) -> Path:
    """A synthetic run's logs in ``d``; its summary's ``status`` as ``csa run`` writes it."""
    run = synthetic_run(0.5, **kw)
    summary = dict(run.summary)
    if status is not None:
        summary["status"] = status
    write_logs(d, run.config, run.scene, run.ticks, run.events, summary)
    return d


@pytest.mark.parametrize("status", ["cut", "interrupted", "stopped", "timeout", "crashed"])
def test_a_run_that_did_not_complete_is_left_out_with_a_warning(tmp_path, capsys, status):
    """A whole log of a run cut with --until, ended by Ctrl-C, stopped, timed out or
    crashed: its times are not the task's (they used to enter Table I as complete)."""
    done = _log(tmp_path / "done", participant="P1")
    part = _log(tmp_path / "part", status, participant="P2")
    out = tmp_path / "rep"
    code, _out, err = csa(["report", done, part, "-o", out], capsys)
    assert code == 0, err
    assert f"warning: {part / 'log.mcap'}: the run ended '{status}', not completed" in err
    assert "1 incomplete run(s) left out of the aggregates: part" in err
    rows = list(csv.DictReader(io.StringIO((out / "runs.csv").read_text())))
    assert [(r["run"], r["complete"]) for r in rows] == [("done", "yes"), ("part", "no")]
    alone = tmp_path / "alone"
    assert csa(["report", done, "-o", alone], capsys)[0] == 0
    assert (out / "table.csv").read_bytes() == (alone / "table.csv").read_bytes()


def test_a_log_without_a_status_counts_as_completed(tmp_path, capsys):
    """A converted log (any conforming MCAP) need not carry csa's status field."""
    d = _log(tmp_path / "conv", status=None)
    code, _out, err = csa(["report", d, "-o", tmp_path / "rep"], capsys)
    assert code == 0 and "warning" not in err, err


@pytest.mark.parametrize("second", ["same", "log", "slash", "dotted"])
def test_the_same_run_given_twice_is_refused(tmp_path, capsys, second):
    d = _log(tmp_path / "runs" / "r1")
    again = {
        "same": d,
        "log": d / "log.mcap",
        "slash": f"{d}/",
        "dotted": tmp_path / "runs" / "." / "r1",
    }[second]
    out = tmp_path / "rep"
    code, _out, err = csa(["report", d, again, "-o", out], capsys)
    assert_refused(code, err, str(again), [f"the same run log as '{d}', given twice"], out)


def test_run_names_are_unique_and_each_run_keeps_its_figure(tmp_path, capsys):
    """a/X, b/X and X-2: the second X used to be named X-2 too, and one figure was
    written over the other."""
    dirs = [
        _log(tmp_path / "a" / "X", condition="divisible", participant="P1"),
        _log(tmp_path / "b" / "X", condition="manual", participant="P2"),
        _log(tmp_path / "X-2", condition="corrective", participant="P3"),
    ]
    out = tmp_path / "rep"
    code, _out, err = csa(["report", *dirs, "-o", out], capsys)
    assert code == 0, err
    rows = list(csv.DictReader(io.StringIO((out / "runs.csv").read_text())))
    assert [(r["run"], r["condition"]) for r in rows] == [
        ("X", "divisible"), ("X-3", "manual"), ("X-2", "corrective")
    ]  # fmt: skip
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["X-2.png", "X-3.png", "X.png"]


def test_a_run_figure_does_not_depend_on_the_run_drawn_before(tmp_path):
    """A manual run has no forces (all NaN): its force axis took the limits of whichever
    run was drawn before it, so the same report made its PNG differently."""
    manual = read_run(_log(tmp_path / "m", condition="manual"))
    for key in ("force_measured", "force_setpoint"):  # as a manual csa run logs them
        manual.ticks[key] = np.full(len(manual.ticks["t"]), np.nan)
    other = read_run(_log(tmp_path / "c", condition="corrective", seed=3))
    f = figures.RunFigure(3)
    pngs = []
    for before in (None, other):
        if before is not None:
            f.draw(io.BytesIO(), "c", before.ticks, np.zeros(len(before.ticks["t"])), "x")
        buf = io.BytesIO()
        f.draw(buf, "m", manual.ticks, np.zeros(len(manual.ticks["t"])), "x")
        pngs.append(buf.getvalue())
    assert pngs[0] == pngs[1]


# --- where the report goes ----------------------------------------------------------------


def test_an_output_that_cannot_be_written_is_one_error_line(tmp_path, capsys):
    d = _log(tmp_path / "r")
    blocker = tmp_path / "file"
    blocker.write_text("x")
    out = blocker / "rep"  # under a file: no directory can be made there
    code, _out, err = csa(["report", d, "-o", out], capsys)
    assert code == 2 and len(err.splitlines()) == 1, err
    assert err.startswith(f"error: {out}: cannot write the report here: "), err
    assert "Traceback" not in err and blocker.read_text() == "x"


def test_the_current_directory_is_refused_as_the_report(tmp_path, capsys, monkeypatch):
    d = _log(tmp_path / "r")
    before = sorted(p.name for p in (tmp_path / "r").iterdir())
    assert {"log.mcap", "log.rrd"} <= set(before)
    monkeypatch.chdir(tmp_path / "r")
    for out in (".", ".."):
        code, _out, err = csa(["report", d, "-o", out], capsys)
        assert code == 2 and len(err.splitlines()) == 1, err
        assert "is the current directory or one of its parents" in err
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == before


def test_a_symlinked_output_replaces_its_target_and_leaves_nothing_beside(tmp_path, capsys):
    d = _log(tmp_path / "r")
    target = tmp_path / "target"
    assert csa(["report", d, "-o", target], capsys)[0] == 0
    (target / "report.md").write_text("stale\n")
    link = tmp_path / "link"
    link.symlink_to(target)
    code, _out, err = csa(["report", d, "-o", link], capsys)
    assert code == 0, err
    assert link.is_symlink() and (target / "report.md").read_text() != "stale\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["link", "r", "target"]
    assert oct(target.stat().st_mode & 0o777) == oct(0o777 & ~current_umask())


# --- the speed filter's cut-off ----------------------------------------------------------


def test_a_cut_off_at_or_above_nyquist_is_refused(tmp_path, capsys):
    d = _log(tmp_path / "man", condition="manual")
    for hz in ("500", "1000"):
        out = tmp_path / f"rep{hz}"
        code, _out, err = csa(["report", d, "--filter-hz", hz, "-o", out], capsys)
        assert_refused(code, err, "--filter-hz", ["at or above the Nyquist", "(500 Hz)"], out)


def test_a_cut_off_below_a_hundredth_of_a_hertz_is_refused(tmp_path, capsys):
    d = _log(tmp_path / "man", condition="manual")
    for hz in ("1e-8", "0.001", "-1"):  # (1e-8: scipy's Butterworth is singular there)
        out = tmp_path / f"rep{hz}"
        code, _out, err = csa(["report", d, "--filter-hz", hz, "-o", out], capsys)
        assert_refused(code, err, "--filter-hz", ["expected 0 (unfiltered) or a cut-off >= "
                                                  "0.01 Hz, got"], out)  # fmt: skip


def test_a_tlx_cell_beyond_the_csv_limit_is_one_error_line(runs, tmp_path, capsys):
    _root, dirs = runs
    tlx = tmp_path / "big.csv"
    tlx.write_text(f"{HEADER}\n{'P' * 200_000},polishing,manual,5,5,5,5,5,5\n")
    out = tmp_path / "r"
    code, _out, err = csa(["report", dirs[0], "--tlx", tlx, "-o", out], capsys)
    assert_refused(code, err, tlx, ["not a readable CSV file (field larger than field limit"], out)


def test_filter_hz_0_is_reported_as_unfiltered(tmp_path, capsys):
    d = _log(tmp_path / "man", condition="manual")
    out = tmp_path / "rep"
    assert csa(["report", d, "--filter-hz", "0", "-o", out], capsys)[0] == 0
    assert "unfiltered" in (out / "runs.csv").read_text()
    md = (out / "report.md").read_text()
    assert "(unfiltered: --filter-hz 0)" in md and "low-pass at 0 Hz" not in md


# --- click's own usage errors --------------------------------------------------------------


@pytest.mark.parametrize(
    "args, needle",
    [
        (["report", "x", "--test", "foo", "-o", "o"], "Invalid value for '--test'"),
        (["report", "x", "--threshold-d", "abc", "-o", "o"], "Invalid value for '--threshold-d'"),
        (["report", "--nonsense"], "No such option '--nonsense'"),
        (["bogus"], "No such command 'bogus'"),
    ],
)
def test_usage_errors_are_one_error_line(capsys, args, needle):
    code, out, err = csa(args, capsys)
    assert code == 2 and out == "", (out, err)
    assert len(err.splitlines()) == 1 and err.startswith("error: ") and needle in err, err


def test_a_log_truncated_before_its_ticks_and_a_ros2_log_say_so(tmp_path, capsys):
    run = synthetic_run(2.0)
    d = tmp_path / "r"
    write_logs(d, run.config, run.scene, run.ticks, run.events, run.summary,
               formats=("mcap", "ros2"))  # fmt: skip
    cut = tmp_path / "cut.mcap"
    cut.write_bytes((d / "log.mcap").read_bytes()[:50_000])  # the config, no tick chunk
    for log, needle in (
        (cut, "truncated before its first complete chunk of ticks"),
        (d / "log.ros2.mcap", "a ROS 2 log (log.ros2.mcap): csa reads a run's log.mcap"),
    ):
        out = tmp_path / f"rep-{log.stem}"
        code, _out, err = csa(["report", log, "-o", out], capsys)
        assert_refused(code, err, str(log), [needle], out)


def test_names_with_a_bar_or_a_line_break_keep_the_markdown_tables_whole(tmp_path, capsys):
    """A task named 'pol|ishing' (any clean name is accepted) and a participant 'P|1\\n'
    used to add columns to report.md's rows, and the line break split one."""
    run = synthetic_run(0.5, task="pol|ishing", participant="P|1\n")
    d = tmp_path / "r|1"
    write_logs(d, run.config, run.scene, run.ticks, run.events, run.summary)
    out = tmp_path / "rep"
    code, _out, err = csa(["report", d, "-o", out], capsys)
    assert code == 0, err
    md = (out / "report.md").read_text()
    runs_head = "| run | task | condition | participant | trial | complete | "
    runs = md[md.index(runs_head) :].splitlines()
    assert runs[2].replace("\\|", "").count("|") == runs[0].count("|"), runs[2]
    assert "pol\\|ishing" in runs[2] and "P\\|1 |" in runs[2]
    assert "(runs/r%7C1.png)" in runs[2]
    table = md.splitlines()
    body = [ln for ln in table if ln.startswith("| pol\\|ishing |")]
    assert body and body[0].replace("\\|", "").count("|") == table[table.index(body[0]) - 2].count(
        "|"
    )


def test_report_measures_are_the_core_metrics():
    """One source for Eq. 8-9: the report re-exports core.metrics' very objects."""
    import csa_cli.core.metrics as core_metrics
    import csa_cli.report.measures as report_measures

    assert "input_time_speed" in core_metrics.__all__
    for name in core_metrics.__all__:
        assert getattr(report_measures, name) is getattr(core_metrics, name), name
