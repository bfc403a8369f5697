"""Paired tests across participants between conditions (scipy.stats)."""

from __future__ import annotations

import itertools
import math
import warnings
from collections import defaultdict

import numpy as np

from ..logs.schema import CONDITIONS

TESTS = ("t", "wilcoxon")


def paired_tests(values: list[tuple[str, str, str, str, float]], test: str) -> list[dict]:
    """values: (task, measure, condition, participant, value). Trials of one participant
    are averaged first; pairs are the participants that have both conditions.

    Returns one dict per task x measure x condition pair: n, test, statistic, p, note.
    """
    from scipy import stats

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
            row = {
                "task": task,
                "measure": measure,
                "a": a,
                "b": b,
                "n": len(common),
                "test": "paired t" if test == "t" else "Wilcoxon signed-rank",
                "statistic": math.nan,
                "p": math.nan,
                "note": "",
            }
            if len(common) < 2:
                row["note"] = "fewer than 2 participants with both conditions"
            elif np.allclose(xa, xb):
                row["note"] = "no differences"
            else:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)
                    res = stats.ttest_rel(xa, xb) if test == "t" else stats.wilcoxon(xa, xb)
                row["statistic"] = float(res.statistic)
                row["p"] = float(res.pvalue)
            out.append(row)
    return out
