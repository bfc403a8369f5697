"""The NASA-TLX questionnaire as data: its scales, the pairwise order, the checks of a
submission and the study's TLX CSV it lands in (pure; the stdlib and csa's TLX reader).

A submission is the six ratings (0-100 in steps of 5) and, when the page asks for them,
the 15 pairwise choices. :func:`check_submission` is the authority on what is accepted
(the page's own checks are a convenience); it returns the answers or a message per
field. :class:`TlxStore` appends one row per (participant, task, condition) to the
study's TLX CSV, the columns ``csa report --tlx`` reads (docs/report.md), rewriting the
file atomically under a lock, so a reader never sees half a row.
"""

from __future__ import annotations

import csv
import fcntl
import io
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from ..errors import CsaError
from ..files.atomic import write_text
from ..report.tlx import PAIR_COLUMNS, PAIRS, SCALES, read_tlx

#: Each scale: its title, its question (NASA TLX, Hart and Staveland 1988; the paper and
#: pencil form's descriptions) and the words at its two ends.
SCALE_TEXT: dict[str, tuple[str, str, str, str]] = {
    "mental": ("Mental Demand",
               "How mentally demanding was the task? How much mental and perceptual "
               "activity was required (thinking, deciding, calculating, remembering, "
               "looking, searching)? Was the task easy or demanding, simple or complex?",
               "Very low", "Very high"),
    "physical": ("Physical Demand",
                 "How physically demanding was the task? How much physical activity was "
                 "required (pushing, pulling, turning, controlling, activating)? Was the "
                 "task easy or demanding, slow or brisk, slack or strenuous?",
                 "Very low", "Very high"),
    "temporal": ("Temporal Demand",
                 "How hurried or rushed was the pace of the task? How much time pressure "
                 "did you feel due to the rate or pace at which the task elements "
                 "occurred? Was the pace slow and leisurely or rapid and frantic?",
                 "Very low", "Very high"),
    "performance": ("Performance",
                    "How successful were you in accomplishing what you were asked to do? "
                    "How satisfied were you with your performance in accomplishing the "
                    "goals of the task?",
                    "Perfect", "Failure"),
    "effort": ("Effort",
               "How hard did you have to work (mentally and physically) to accomplish "
               "your level of performance?",
               "Very low", "Very high"),
    "frustration": ("Frustration",
                    "How insecure, discouraged, irritated, stressed and annoyed (versus "
                    "secure, gratified, content, relaxed and complacent) were you during "
                    "the task?",
                    "Very low", "Very high"),
}  # fmt: skip
#: The rating marks: 0, 5, ..., 100 (the form's 21 ticks).
MARKS = tuple(range(0, 101, 5))
#: When the 15 pairwise comparisons are asked (the study file's ``session.pairwise``).
PAIRWISE = ("per_participant", "per_condition", "none")
#: The study's TLX CSV: its columns, in the order written.
COLUMNS = ("participant", "task", "condition", *SCALES, *PAIR_COLUMNS)
CSV_NAME = "tlx.csv"


def pair_order(participant: str, task: str, condition: str) -> list[tuple[str, str]]:
    """The 15 pairs in the order (and left/right sides) the page shows them: a
    permutation drawn from a seed that is a hash of the names (the same page for the
    same names, another for another participant, task or condition)."""
    import numpy as np

    from ..study.design import seed_of

    rng = np.random.default_rng(seed_of("tlx", participant, task, condition))
    flips = rng.integers(0, 2, len(PAIRS))
    return [PAIRS[i][::-1] if flips[i] else PAIRS[i] for i in rng.permutation(len(PAIRS))]


@dataclass(frozen=True)
class Answers:
    """A whole submission: ``ratings`` {scale: int}, ``pairs`` {(a, b): chosen} or None."""

    ratings: dict
    pairs: dict | None


def check_submission(form: dict, with_pairs: bool) -> tuple[Answers | None, dict]:
    """Check a submitted form (field name -> value, as strings).

    Parameters
    ----------
    form : dict
        ``rating_<scale>`` for each scale, ``pair_<a>_<b>`` for each pair.
    with_pairs : bool
        Whether the pairwise comparisons were asked.

    Returns
    -------
    (Answers or None, dict)
        The answers (None when any field is wrong) and a message per wrong field
        (``rating_<scale>``, ``pair_<a>_<b>``).
    """
    errors: dict[str, str] = {}
    ratings = {}
    for s in SCALES:
        key = f"rating_{s}"
        text = str(form.get(key, "")).strip()
        if not text:
            errors[key] = "Please choose a mark on this scale."
            continue
        try:
            v = int(text)
        except ValueError:
            errors[key] = f"Expected a mark 0 to 100, got '{text[:20]}'."
            continue
        if not 0 <= v <= 100 or v % 5:
            errors[key] = f"Expected 0 to 100 in steps of 5, got {v}."
            continue
        ratings[s] = v
    pairs = None
    if with_pairs:
        pairs = {}
        for (a, b), col in zip(PAIRS, PAIR_COLUMNS, strict=True):
            v = str(form.get(col, "")).strip()
            if not v:
                errors[col] = "Please choose one of the two."
            elif v not in (a, b):
                errors[col] = f"Expected '{a}' or '{b}'."
            else:
                pairs[(a, b)] = v
    if errors:
        return None, errors
    return Answers(ratings, pairs), {}


class TlxStore:
    """The study's TLX CSV (``STUDY_DIR/tlx.csv``): one row per participant, task and
    condition, written by :meth:`add` (atomic rewrite under a lock: another process's
    ``add`` waits, a reader sees the file before or after, never between)."""

    _lock = threading.Lock()

    def __init__(self, path: str | Path):
        self.path = Path(path)

    @contextmanager
    def locked(self):
        with self._lock, open(self.path.parent / f".{self.path.name}.lock", "a") as f:
            fcntl.flock(f, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(f, fcntl.LOCK_UN)

    def rows(self) -> list[dict]:
        """The rows written so far (cells as strings); [] for no file."""
        if not self.path.is_file():
            return []
        read_tlx(self.path)  # (refuses a file that csa report would refuse)
        with open(self.path, encoding="utf-8", newline="") as f:
            reader = csv.DictReader(line for line in f if not line.startswith("#"))
            if tuple(reader.fieldnames or ()) != COLUMNS:
                raise CsaError(str(self.path), "not a TLX file written by csa tlx (its "
                               f"columns must be: {','.join(COLUMNS)})", "header")  # fmt: skip
            return list(reader)

    def find(self, participant: str, task: str, condition: str) -> dict | None:
        for r in self.rows():
            if (r["participant"], r["task"], r["condition"]) == (participant, task, condition):
                return r
        return None

    def participant_pairs(self, participant: str, condition: str | None) -> dict | None:
        """The pairwise choices already given by ``participant`` (in ``condition``, when
        given), as {(a, b): chosen}, or None."""
        for r in self.rows():
            if r["participant"] != participant or (condition and r["condition"] != condition):
                continue
            if all(r[c] for c in PAIR_COLUMNS):
                return {p: r[c] for p, c in zip(PAIRS, PAIR_COLUMNS, strict=True)}
        return None

    def add(self, participant: str, task: str, condition: str, answers: Answers,
            replace: bool = False) -> bool:  # fmt: skip
        """Append (or, with ``replace``, replace) the row of (participant, task,
        condition). Returns False, writing nothing, when the row exists and
        ``replace`` is not set."""
        with self.locked():
            rows = self.rows()
            key = (participant, task, condition)
            old = [r for r in rows if (r["participant"], r["task"], r["condition"]) == key]
            if old and not replace:
                return False
            rows = [r for r in rows if r not in old]
            pairs = answers.pairs or {}
            rows.append({
                "participant": participant, "task": task, "condition": condition,
                **{s: str(answers.ratings[s]) for s in SCALES},
                **{c: pairs.get(p, "") for p, c in zip(PAIRS, PAIR_COLUMNS, strict=True)},
            })  # fmt: skip
            buf = io.StringIO()
            w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
            w.writeheader()
            w.writerows(rows)
            write_text(self.path, buf.getvalue())
            return True
