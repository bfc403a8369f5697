"""The report's statistics: paired tests with statistic, df, p, effect size, CI and a
multiple-comparison correction, checked against values worked out from scipy and by
hand; the tables and the command line that carry them."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest
from scipy import stats

from csa_cli.cli import main as csa_main
from csa_cli.logs.logger import write_logs
from csa_cli.logs.synthetic import Window, synthetic_run
from csa_cli.report.stats import (
    BOOTSTRAP_RESAMPLES,
    adjust,
    bootstrap_ci,
    compare_pairs,
    mark,
    paired_tests,
    rank_biserial,
)

A = np.array([12.1, 10.4, 14.8, 9.9, 11.7, 13.2])
B = np.array([10.0, 10.9, 12.1, 8.2, 10.1, 11.5])


def test_paired_t_names_its_statistic_df_p_effect_and_ci():
    r = compare_pairs(A, B, "t")
    d = A - B
    want = stats.ttest_rel(A, B)
    assert r["test"] == "paired t" and r["chosen"] == "--test t"
    assert r["statistic_name"] == "t" and r["df"] == 5.0
    assert r["statistic"] == pytest.approx(want.statistic, rel=1e-12)
    assert r["p"] == pytest.approx(want.pvalue, rel=1e-12)
    # by hand: t = mean / (sd / sqrt n); d_z = mean / sd; CI = mean +- t_.975(5) sd/sqrt n
    mean, sd = d.mean(), d.std(ddof=1)
    assert r["statistic"] == pytest.approx(mean / (sd / math.sqrt(6)), rel=1e-12)
    assert r["effect_name"] == "d_z" and r["effect"] == pytest.approx(mean / sd, rel=1e-12)
    half = 2.570581835636314 * sd / math.sqrt(6)  # t(0.975, 5), from a table
    assert r["mean_diff"] == pytest.approx(mean)
    assert (r["ci_low"], r["ci_high"]) == pytest.approx((mean - half, mean + half), rel=1e-9)
    assert r["ci_method"] == "t" and r["note"] == ""


def test_wilcoxon_names_w_the_rank_biserial_r_and_a_seeded_bootstrap_ci():
    r = compare_pairs(A, B, "wilcoxon")
    want = stats.wilcoxon(A, B)
    assert r["test"] == "Wilcoxon signed-rank" and r["statistic_name"] == "W"
    assert math.isnan(r["df"])
    assert r["statistic"] == want.statistic and r["p"] == pytest.approx(want.pvalue)
    # d = 2.1, -0.5, 2.7, 1.7, 1.6, 1.7: |d| ranks 5, 1, 6, 3.5, 2, 3.5; R- = 1, R+ = 20
    assert r["statistic"] == 1.0
    assert r["effect_name"] == "r_rb" and r["effect"] == pytest.approx((20 - 1) / 21)
    lo, hi = r["ci_low"], r["ci_high"]
    assert lo < (A - B).mean() < hi and r["ci_method"] == "bootstrap"
    assert (lo, hi) == bootstrap_ci(A - B)  # the seed is fixed: the same CI every time
    # the bootstrap is of the mean of the pairs: close to the t interval here
    t = compare_pairs(A, B, "t")
    assert lo == pytest.approx(t["ci_low"], abs=0.6) and hi == pytest.approx(t["ci_high"], abs=0.6)


def test_rank_biserial_by_hand():
    assert rank_biserial(np.array([1.0, 2.0, 3.0])) == 1.0
    assert rank_biserial(np.array([-1.0, -2.0])) == -1.0
    # ranks of |d| = 1, 2, 3 -> R+ = 1 + 3, R- = 2; zeros dropped
    assert rank_biserial(np.array([1.0, -2.0, 3.0, 0.0])) == pytest.approx((4 - 2) / 6)


def test_bootstrap_is_deterministic_and_uses_the_declared_resamples():
    d = np.array([0.3, -0.1, 0.5, 0.2])
    assert bootstrap_ci(d) == bootstrap_ci(d.copy())
    rng = np.random.default_rng(0)
    idx = rng.integers(0, 4, size=(BOOTSTRAP_RESAMPLES, 4))
    want = np.quantile(d[idx].mean(axis=1), [0.025, 0.975])
    np.testing.assert_allclose(bootstrap_ci(d), want)


def test_auto_chooses_by_shapiro_wilk_and_says_so():
    normal = compare_pairs(A, B, "auto")
    assert normal["test"] == "paired t" and normal["chosen"].startswith("auto: Shapiro-Wilk")
    assert f"{stats.shapiro(A - B).pvalue:.3g} >= 0.05" in normal["chosen"]
    skewed_a = np.array([1.0, 1.1, 1.2, 1.0, 1.1, 9.0, 1.05, 1.15])
    skewed_b = np.zeros(8)
    assert stats.shapiro(skewed_a).pvalue < 0.05
    r = compare_pairs(skewed_a, skewed_b, "auto")
    assert r["test"] == "Wilcoxon signed-rank" and "< 0.05" in r["chosen"]


@pytest.mark.parametrize("n", [0, 1, 2])
def test_below_three_pairs_no_test_is_run_and_the_note_says_why(n):
    r = compare_pairs(A[:n], B[:n], "t")
    assert r["test"] == "" and math.isnan(r["p"]) and math.isnan(r["statistic"])
    assert f"{n} participant(s)" in r["note"] and "at least 3" in r["note"]


def test_no_or_constant_differences_are_not_tested():
    assert "no differences" in compare_pairs(A, A, "t")["note"]
    r = compare_pairs(A + 1.0, A, "t")
    assert "SD 0" in r["note"] and math.isnan(r["p"])


def test_holm_on_a_known_p_vector():
    p = [0.01, 0.04, 0.03, 0.005, math.nan]
    # sorted: 0.005 x4 = 0.02, 0.01 x3 = 0.03, 0.03 x2 = 0.06, 0.04 x1 = 0.04 -> 0.06
    got = adjust(p, "holm")
    np.testing.assert_allclose(got[:4], [0.03, 0.06, 0.06, 0.02])
    assert math.isnan(got[4])
    np.testing.assert_allclose(adjust(p, "bonferroni")[:4], [0.04, 0.16, 0.12, 0.02])
    assert adjust(p, "none")[:4] == p[:4]
    assert adjust([0.5, 0.9], "holm") == [1.0, 1.0]  # capped at 1


def test_marks():
    assert [mark(p) for p in (0.0005, 0.001, 0.009, 0.04, 0.05, math.nan)] == [
        "***", "**", "**", "*", "", "",
    ]  # fmt: skip


def test_paired_tests_correct_across_every_comparison():
    vals = []
    for i, (a, b) in enumerate(zip(A, B, strict=True)):
        for task, shift in (("t1", 0.0), ("t2", 0.4)):
            vals += [
                (task, "m", "manual", f"P{i}", a + shift),
                (task, "m", "corrective", f"P{i}", b),
            ]
    vals.append(("t1", "m", "divisible", "P0", 1.0))  # one pair only: not tested
    rows = paired_tests(vals, "t", "holm")
    assert [(r["task"], r["a"], r["b"]) for r in rows] == [
        ("t1", "manual", "divisible"), ("t1", "manual", "corrective"),
        ("t1", "divisible", "corrective"), ("t2", "manual", "corrective"),
    ]  # fmt: skip
    tested = [r for r in rows if math.isfinite(r["p"])]
    assert len(tested) == 2
    np.testing.assert_allclose(
        [r["p_adjusted"] for r in tested], adjust([r["p"] for r in tested], "holm")
    )
    assert all(r["correction"] == "holm" for r in tested)
    assert rows[0]["correction"] == "" and math.isnan(rows[0]["p_adjusted"])
    assert all(r["mark"] == mark(r["p_adjusted"]) for r in rows)


# --- the report that carries them --------------------------------------------------------


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    """polishing: 4 participants x manual, corrective; one participant x divisible."""
    root = tmp_path_factory.mktemp("stats")
    dirs = []
    lines = ["participant,task,condition,mental,physical,temporal,performance,effort,frustration"]
    plan = [(f"P{p}", c) for p in range(4) for c in ("manual", "corrective")] + [
        ("P0", "divisible")
    ]
    for k, (p, cond) in enumerate(plan):
        i = int(p[1:])
        dur = {"manual": 1.2, "corrective": 0.7, "divisible": 1.0}[cond] + 0.07 * i + 0.003 * k * k
        w = [Window(0.1, 0.1 + dur / 3, (0.4, 0, 0), (0.05, 0, 0))]
        run = synthetic_run(dur, windows=w, condition=cond, task="polishing", participant=p,
                            trial=1, seed=k)  # fmt: skip
        d = root / f"{p}-{cond}"
        write_logs(d, run.config, run.scene, run.ticks, run.events, run.summary, formats=("mcap",))
        dirs.append(d)
        base = 60 if cond == "manual" else 30
        lines.append(
            f"{p},polishing,{cond}," + ",".join(str(base + 5 * ((i + s) % 3)) for s in range(6))
        )
    (root / "tlx.csv").write_text("\n".join(lines) + "\n")
    return dirs, root / "tlx.csv"


def _report(args, capsys):
    code = csa_main([str(a) for a in args])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_report_md_csv_json_and_tex_carry_the_statistics(small_study, tmp_path, capsys):
    dirs, tlx = small_study
    out = tmp_path / "r"
    code, stdout, err = _report(["report", *dirs, "--tlx", tlx, "-o", out, "--paired-tests",
                                 "--no-run-figures", "--json", "--correction", "bonferroni"],
                                capsys)  # fmt: skip
    assert code == 0, err
    doc = json.loads(stdout)
    rows = doc["tests"]
    by = {(r["measure"], r["a"], r["b"]): r for r in rows}
    mc = by[("input time (s)", "manual", "corrective")]
    assert mc["n"] == 4 and mc["test"] == "paired t" and mc["df"] == 3.0
    assert mc["correction"] == "bonferroni"
    for key in ("statistic", "p", "p_adjusted", "effect", "ci_low", "ci_high"):
        assert isinstance(mc[key], float), key
    md_ = by[("input time (s)", "manual", "divisible")]
    assert md_["n"] == 1 and md_["p"] is None and "at least 3" in md_["note"]  # NaN -> null
    with open(out / "tests.csv", newline="") as f:
        csv_rows = list(csv.DictReader(f))
    assert {"statistic", "df", "p", "p_adjusted", "effect_name", "effect", "ci_low", "ci_high",
            "test", "chosen", "mark"} <= set(csv_rows[0])  # fmt: skip
    assert float(csv_rows[1]["p"]) == pytest.approx(mc["p"], rel=1e-5)
    md = (out / "report.md").read_text()
    assert "Bonferroni" in md and "d_z" in md and f"t(3) = {mc['statistic']:.3g}" in md
    assert "not tested: 1 participant(s)" in md
    tex = (out / "table.tex").read_text()
    assert r"\label{tab:csa-tests}" in tex and r"\label{tab:csa-tlx}" in tex
    assert "$t(3) = " in tex


def test_bad_correction_exits_2(small_study, tmp_path, capsys):
    dirs, _tlx = small_study
    code, _out, err = _report(["report", *dirs, "-o", tmp_path / "r", "--paired-tests",
                               "--correction", "fdr"], capsys)  # fmt: skip
    assert code == 2 and err.startswith("error: ") and "--correction" in err
    assert len(err.splitlines()) == 1 and not (tmp_path / "r").exists()


# --- table.tex ---------------------------------------------------------------------------

ODD_TASK = "fast_ners & 50% #1 ~x^2 <a> {b} $c \\d|"


def _odd_tables():
    """Table I, TLX and tests rows with every LaTeX special character in a task name."""
    from csa_cli.report.tables import Cell, Table

    conds = ["manual", "divisible", "corrective"]
    rows = [(ODD_TASK, "runs (n)", {c: Cell(3, math.nan, math.nan) for c in conds})]
    rows += [
        (ODD_TASK, "input time (s)", {c: Cell(3, 13.94 + i, 0.04) for i, c in enumerate(conds)}),
        (ODD_TASK, "quality: rest_polished", {c: Cell(3, 0.957, 0.000579) for c in conds}),
        (ODD_TASK, "quality: peak_force_n", {c: Cell(3, 21.5, 1.25) for c in conds}),
        (ODD_TASK, "quality: largest_gap_mm", {c: Cell(1, 0.0, math.nan) for c in conds}),
    ]
    table = Table(conds, rows)
    tlx = Table(conds, [(ODD_TASK, "RTLX", {c: Cell(3, 41.25, 8.0) for c in conds})])
    tests = paired_tests(
        [(ODD_TASK, "input time (s)", c, f"P{i}", float(v))
         for i in range(4) for c, v in (("manual", 10 + i * i), ("corrective", 5 + i))],
        "t",
    )  # fmt: skip
    tests += paired_tests([(ODD_TASK, "RTLX", "manual", "P0", 50.0)], "wilcoxon")
    return table, tlx, tests


def _structure(tex: str) -> None:
    """A strict check of table.tex: braces and environments balanced, math shifts
    paired, no unescaped special character, every tabular row as many cells as its
    column specification has columns."""
    import re

    body = [ln for ln in tex.splitlines() if not ln.startswith("%")]
    text = "\n".join(body)
    plain = re.sub(r"\\[\\&%$#_{}]", "", text)  # drop escaped specials (and \\)
    depth = 0
    for ch in plain:
        depth += {"{": 1, "}": -1}.get(ch, 0)
        assert depth >= 0, "a } without its {"
    assert depth == 0, "a { without its }"
    for ln in body:
        clean = re.sub(r"\\[\\&%$#_{}]", "", ln)
        assert clean.count("$") % 2 == 0, ln
        assert not re.search(r"[#%_~^]", re.sub(r"\$[^$]*\$", "", clean)), ln
        assert "<" not in re.sub(r"\$[^$]*\$", "", clean) and ">" not in clean, ln
    stack, cols = [], None
    for ln in body:
        for kind, env in re.findall(r"\\(begin|end)\{(\w+)\}", ln):
            if kind == "begin":
                stack.append(env)
            else:
                assert stack and stack.pop() == env, f"\\end{{{env}}} out of order"
        spec = re.search(r"\\begin\{tabular\}\{([^}]*)\}", ln)
        if spec:
            cols = len(re.findall(r"[lcr]", spec.group(1)))
            continue
        if cols and ln.rstrip().endswith("\\\\"):
            cells = re.split(r"(?<!\\)&", ln.rstrip()[:-2])
            assert len(cells) == cols, f"{len(cells)} cells, {cols} columns: {ln}"
        if "\\end{tabular}" in ln:
            cols = None
    assert not stack, f"unclosed: {stack}"


def test_table_tex_holds_every_table_labelled_with_human_names_and_one_precision():
    from csa_cli.report.tables import human_name, table_tex

    table, tlx, tests = _odd_tables()
    tex = table_tex(table, "Table I.", tlx, "TLX.", tests, "Tests.")
    _structure(tex)
    for label in ("tab:csa-table1", "tab:csa-tlx", "tab:csa-tests"):
        assert f"\\label{{{label}}}" in tex
    assert "Peak force (N)" in tex and "Largest gap (mm)" in tex and "Rest polished" in tex
    assert "peak\\_force" not in tex and "Raw TLX" in tex
    # one precision per row: a row's means and SDs alike
    assert "0.957 (0.001)" in tex and "13.9 (0.0)" in tex and "21.5 (1.2)" in tex
    assert "0.00 (-)" in tex  # a zero mean, one run (no SD)
    assert "$t(3) = " in tex and "$d_z = " in tex
    assert human_name("quality: cov.gap_mm") == "Cov: gap (mm)"
    assert human_name("total time (s)") == "Total time (s)"


def test_table_tex_compiles_with_pdflatex(small_study, tmp_path, capsys):
    import shutil
    import subprocess

    from csa_cli.report.tables import table_tex

    if shutil.which("pdflatex") is None:
        pytest.skip("no pdflatex on PATH (the structural check runs without it)")
    dirs, tlx = small_study
    out = tmp_path / "r"
    code, _o, err = _report(["report", *dirs, "--tlx", tlx, "-o", out, "--paired-tests",
                             "--no-run-figures"], capsys)  # fmt: skip
    assert code == 0, err
    _structure((out / "table.tex").read_text())
    table, ttable, tests = _odd_tables()
    (tmp_path / "odd.tex").write_text(table_tex(table, "I", ttable, "TLX", tests, "Tests"))
    shutil.copy(out / "table.tex", tmp_path / "table.tex")
    doc = ("\\documentclass{article}\\usepackage{booktabs}\\begin{document}"
           "\\input{table.tex}\\input{odd.tex}\\end{document}\n")  # fmt: skip
    (tmp_path / "doc.tex").write_text(doc)
    proc = subprocess.run(
        ["pdflatex", "-interaction=nonstopmode", "-halt-on-error", "doc.tex"],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout[-2000:]
    assert (tmp_path / "doc.pdf").read_bytes()[:5] == b"%PDF-"
    assert "Undefined control sequence" not in proc.stdout
