"""Paired tests across participants between conditions, reported as a paper reports them.

For each task, measure and pair of conditions, the participants that have both
conditions form the pairs (a participant's trials are averaged first); d = a - b per
participant. Each comparison names its test and gives its statistic, degrees of
freedom, p, an effect size and the 95 % confidence interval of the mean difference;
the p values of all the comparisons of a report are then corrected together (Holm by
default). All from ``scipy.stats``; deterministic (the bootstrap has a fixed seed).

- paired t (``scipy.stats.ttest_rel``): t with df = n - 1; effect size Cohen's
  d_z = mean(d) / SD(d) (sample SD); CI: mean(d) +- t(0.975, n - 1) SD(d) / sqrt(n).
- Wilcoxon signed-rank (``scipy.stats.wilcoxon``, two-sided; zero differences
  dropped, exact p for small n without ties as scipy chooses): W = the smaller of the
  signed-rank sums, no df; effect size the matched-pairs rank-biserial
  r = (R+ - R-) / (R+ + R-); CI: percentile bootstrap of mean(d), BOOTSTRAP_RESAMPLES
  resamples of the pairs drawn with seed BOOTSTRAP_SEED.
- ``auto``: per comparison, the Shapiro-Wilk test of the differences
  (``scipy.stats.shapiro``); p < NORMALITY_ALPHA: Wilcoxon, else paired t. The row
  says which and why.

Below MIN_PAIRS pairs no test is run (a test on two pairs says nothing) and the row's
note says so; so it does when all the differences are zero, or all equal (SD 0, the t
statistic undefined).
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections import defaultdict

import numpy as np

from ..logs.schema import CONDITIONS

TESTS = ("t", "wilcoxon", "auto")
CORRECTIONS = ("holm", "bonferroni", "none")
#: Fewest pairs (participants with both conditions) a test is run on.
MIN_PAIRS = 3
BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0
NORMALITY_ALPHA = 0.05
CI_LEVEL = 0.95
#: Differences within this fraction of the values' magnitude are round-off.
ROUND_OFF = 1e-9
TEST_NAMES = {"t": "paired t", "wilcoxon": "Wilcoxon signed-rank"}
#: Significance marks: (threshold on the corrected p, mark), strictest first.
MARKS = ((0.001, "***"), (0.01, "**"), (0.05, "*"))


def paired_tests(
    values: list[tuple[str, str, str, str, float]], test: str, correction: str = "holm"
) -> list[dict]:
    """The paired comparisons of a report.

    Parameters
    ----------
    values : list of (task, measure, condition, participant, value)
        Values without a participant, or not finite, are left out.
    test : {"t", "wilcoxon", "auto"}
    correction : {"holm", "bonferroni", "none"}
        Applied across every comparison that was tested.

    Returns
    -------
    list of dict
        One per task x measure x condition pair (the measures in the order first
        seen, the pairs in the declared condition order), with keys ``task``,
        ``measure``, ``a``, ``b``, ``n`` (pairs), ``test`` (its name, "" if not run),
        ``chosen`` (how the test was chosen), ``statistic_name`` ("t" or "W"),
        ``statistic``, ``df`` (NaN for Wilcoxon), ``p``, ``p_adjusted``,
        ``correction``, ``effect_name`` ("d_z" or "r_rb"), ``effect``,
        ``mean_diff`` (mean of a - b), ``ci_low``, ``ci_high`` (its 95 % CI),
        ``ci_method``, ``mark`` ("", "*", "**", "***" from ``p_adjusted``) and
        ``note``. Numbers not computed are NaN.
    """
    if test not in TESTS:
        raise ValueError(f"test must be one of {TESTS}, got {test!r}")
    if correction not in CORRECTIONS:
        raise ValueError(f"correction must be one of {CORRECTIONS}, got {correction!r}")
    per: dict[tuple, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
    order: list[tuple[str, str]] = []
    for task, measure, cond, participant, v in values:
        if not participant or not math.isfinite(v):
            continue
        if (task, measure) not in order:
            order.append((task, measure))
        per[(task, measure, cond)][participant].append(v)
    out = []
    for task, measure in order:
        for a, b in itertools.combinations(CONDITIONS, 2):
            pa, pb = per.get((task, measure, a)), per.get((task, measure, b))
            if not pa or not pb:
                continue
            common = sorted(set(pa) & set(pb))
            xa = np.array([np.mean(pa[p]) for p in common])
            xb = np.array([np.mean(pb[p]) for p in common])
            row = {"task": task, "measure": measure, "a": a, "b": b}
            row.update(compare_pairs(xa, xb, test))
            out.append(row)
    adjusted = adjust([r["p"] for r in out], correction)
    for r, q in zip(out, adjusted, strict=True):
        r["p_adjusted"] = q
        r["correction"] = correction if math.isfinite(q) else ""
        r["mark"] = mark(q)
    return out


def compare_pairs(xa: np.ndarray, xb: np.ndarray, test: str) -> dict:
    """One paired comparison of ``xa`` with ``xb`` (arrays, shape (n,), one value per
    participant): the fields of a :func:`paired_tests` row but the task, measure,
    conditions and correction."""
    from scipy import stats

    d = np.asarray(xa, float) - np.asarray(xb, float)
    n = len(d)
    row = {
        "n": n, "test": "", "chosen": "", "statistic_name": "", "statistic": math.nan,
        "df": math.nan, "p": math.nan, "effect_name": "", "effect": math.nan,
        "mean_diff": float(d.mean()) if n else math.nan, "ci_low": math.nan,
        "ci_high": math.nan, "ci_method": "", "note": "",
    }  # fmt: skip
    if n < MIN_PAIRS:
        row["note"] = (
            f"not tested: {n} participant(s) with both conditions, a paired test needs "
            f"at least {MIN_PAIRS}"
        )
        return row
    # (to round-off: two conditions' means of the same values differ by ~1e-16)
    scale = max(float(np.max(np.abs(xa))), float(np.max(np.abs(xb))), 1e-300)
    if np.all(np.abs(d) <= ROUND_OFF * scale):
        row["note"] = "not tested: no differences (every participant's a - b is 0)"
        return row
    if np.ptp(d) <= ROUND_OFF * scale:
        row["note"] = "not tested: every difference is the same (SD 0), the test is undefined"
        return row
    kind, chosen = test, f"--test {test}"
    if test == "auto":
        sw = stats.shapiro(d)
        normal = not (sw.pvalue < NORMALITY_ALPHA)
        kind = "t" if normal else "wilcoxon"
        chosen = (
            f"auto: Shapiro-Wilk on the differences p = {sw.pvalue:.3g} "
            f"{'>=' if normal else '<'} {NORMALITY_ALPHA:g}"
        )
    row["test"], row["chosen"] = TEST_NAMES[kind], chosen
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        if kind == "t":
            res = stats.ttest_rel(xa, xb)
            sd = float(d.std(ddof=1))
            half = float(stats.t.ppf(0.5 + CI_LEVEL / 2, n - 1)) * sd / math.sqrt(n)
            row.update(
                statistic_name="t", df=float(n - 1), effect_name="d_z",
                effect=float(d.mean()) / sd, ci_low=row["mean_diff"] - half,
                ci_high=row["mean_diff"] + half, ci_method="t",
            )  # fmt: skip
        else:
            res = stats.wilcoxon(xa, xb)
            lo, hi = bootstrap_ci(d)
            row.update(
                statistic_name="W", effect_name="r_rb", effect=rank_biserial(d),
                ci_low=lo, ci_high=hi, ci_method="bootstrap",
            )  # fmt: skip
    row["statistic"] = float(res.statistic)
    row["p"] = float(res.pvalue)
    return row


def rank_biserial(d: np.ndarray) -> float:
    """Matched-pairs rank-biserial correlation of differences ``d`` (shape (n,)):
    (R+ - R-) / (R+ + R-), the signed-rank sums of the non-zero differences (average
    ranks for ties); +1 when every a > b, -1 when every a < b."""
    from scipy.stats import rankdata

    d = np.asarray(d, float)
    d = d[d != 0]
    if not len(d):
        return math.nan
    r = rankdata(np.abs(d))
    plus, minus = r[d > 0].sum(), r[d < 0].sum()
    return float((plus - minus) / (plus + minus))


def bootstrap_ci(d: np.ndarray) -> tuple[float, float]:
    """Percentile bootstrap CI (CI_LEVEL) of the mean of ``d`` (shape (n,)): the pairs
    resampled BOOTSTRAP_RESAMPLES times with seed BOOTSTRAP_SEED (deterministic)."""
    d = np.asarray(d, float)
    rng = np.random.default_rng(BOOTSTRAP_SEED)
    idx = rng.integers(0, len(d), size=(BOOTSTRAP_RESAMPLES, len(d)))
    means = d[idx].mean(axis=1)
    alpha = (1 - CI_LEVEL) / 2
    lo, hi = np.quantile(means, [alpha, 1 - alpha])
    return float(lo), float(hi)


def adjust(p: list[float], correction: str) -> list[float]:
    """p values corrected for multiple comparisons over the finite ones (NaN stay NaN).

    ``holm``: Holm's step-down, p_(i) x (m - i + 1) for the i-th smallest, made
    monotone and capped at 1; ``bonferroni``: p x m capped at 1; ``none``: p.
    """
    p = np.asarray(p, float)
    out = p.copy()
    ok = np.flatnonzero(np.isfinite(p))
    m = len(ok)
    if m == 0 or correction == "none":
        return out.tolist()
    if correction == "bonferroni":
        out[ok] = np.minimum(1.0, p[ok] * m)
        return out.tolist()
    order = ok[np.argsort(p[ok], kind="stable")]
    scaled = p[order] * (m - np.arange(m))
    out[order] = np.minimum(1.0, np.maximum.accumulate(scaled))
    return out.tolist()


def mark(p: float) -> str:
    """'***', '**', '*' for p < 0.001, 0.01, 0.05; '' otherwise (and for NaN)."""
    for limit, m in MARKS:
        if p < limit:
            return m
    return ""


def _p(p: float) -> str:
    if not math.isfinite(p):
        return ""
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def describe(r: dict) -> tuple[str, str, str]:
    """A row's statistic (``t(4) = 2.31``, ``W = 3``), effect size (``d_z = 1.03``) and
    mean difference with its CI (``0.12 [0.02, 0.26]``), as report.md prints them."""
    if not math.isfinite(r["statistic"]):
        diff = f"{r['mean_diff']:.3g}" if math.isfinite(r["mean_diff"]) else ""
        return "", "", diff
    df = f"({r['df']:.0f})" if math.isfinite(r["df"]) else ""
    stat = f"{r['statistic_name']}{df} = {r['statistic']:.3g}"
    effect = f"{r['effect_name']} = {r['effect']:.2f}"
    from .tables import same_decimals

    mean, lo, hi = same_decimals([r["mean_diff"], r["ci_low"], r["ci_high"]])
    return stat, effect, f"{mean} [{lo}, {hi}]"


def tests_markdown(rows: list[dict]) -> list[str]:
    """report.md's section on the paired tests: how they were run, then one table row
    per comparison."""
    from .tables import md_cell

    corr = next((r["correction"] for r in rows if r["correction"]), "none")
    chosen = sorted({r["chosen"].split(":")[0] for r in rows if r["chosen"]})
    how = {
        "holm": "Holm's step-down correction",
        "bonferroni": "the Bonferroni correction",
        "none": "no correction (--correction none)",
    }[corr]
    out = [
        "## Paired tests",
        "",
        "Across participants (a participant's trials averaged first), between each pair "
        "of conditions; the difference is the first condition minus the second. "
        "Test: " + (", ".join(chosen) or "none run") + " (paired t: scipy.stats.ttest_rel, "
        "t with df = n - 1, effect size Cohen's d_z = mean / SD of the differences, 95 % "
        "CI of the mean difference from the t distribution; Wilcoxon signed-rank: "
        "scipy.stats.wilcoxon, two-sided, W the smaller signed-rank sum, effect size the "
        "matched-pairs rank-biserial r_rb, 95 % CI of the mean difference by percentile "
        f"bootstrap, {BOOTSTRAP_RESAMPLES} resamples, seed {BOOTSTRAP_SEED}; auto: "
        f"Wilcoxon where a Shapiro-Wilk test of the differences gives p < "
        f"{NORMALITY_ALPHA:g}, else t). p_adj: {how} across all "
        f"{sum(math.isfinite(r['p']) for r in rows)} comparisons tested here; "
        f"* p_adj < 0.05, ** < 0.01, *** < 0.001. With fewer than {MIN_PAIRS} "
        "participants having both conditions a comparison is not tested.",
        "",
        "| task | measure | conditions | n | test | statistic | p | p_adj | effect size | "
        "mean difference [95 % CI] | note |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        stat, effect, diff = describe(r)
        test = r["test"] + (f" ({r['chosen']})" if r["chosen"].startswith("auto") else "")
        out.append(
            f"| {md_cell(r['task'])} | {md_cell(r['measure'])} | {r['a']} vs {r['b']} | "
            f"{r['n']} | {test} | {stat} | {_p(r['p'])} | {_p(r['p_adjusted'])} "
            f"{r['mark']} | {effect} | {diff} | {md_cell(r['note'])} |"
        )
    return out + [""]
