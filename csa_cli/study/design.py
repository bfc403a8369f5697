"""A study's design: who does what, in which order, with which draw (pure; numpy only).

A within-subjects design as in the paper (Sec. V): every participant does every task
under every condition, ``trials`` times each. A participant's session is a sequence of
condition blocks; inside a block the tasks come in the study's order, each trial after
trial. The blocks' order is counterbalanced across participants (:func:`condition_orders`).

Every seed a row carries is a hash of the study's seed and of names (the participant,
the task, the condition, the trial), never of positions in a list: adding a task or a
participant leaves every other row's seeds as they were.
"""

from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass

import numpy as np

#: How the condition blocks are ordered across participants.
ORDERS = ("latin_square", "fixed", "random")
#: Whose draw a trial's variability is: the same for everyone (``shared``) or each
#: participant's own (``per_participant``); in both, the same in every condition.
VARIABILITY_DRAWS = ("per_participant", "shared")


def seed_of(*parts) -> int:
    """A 32-bit seed from a tuple of names and numbers (sha256 of their text)."""
    text = "/".join(str(p) for p in parts).encode()
    return int.from_bytes(hashlib.sha256(text).digest()[:4], "little")


def balanced_latin_square(n: int) -> list[list[int]]:
    """Rows of a balanced Latin square over ``n`` conditions (Williams 1949).

    Every condition takes every position once in each ``n`` rows, and for even ``n``
    every condition follows every other exactly once; for odd ``n`` the square is
    followed by its mirror (``2 n`` rows), which balances first-order carry-over.

    Returns
    -------
    list of list of int
        ``n`` (even) or ``2 n`` (odd) rows, each a permutation of ``range(n)``.
    """
    if n < 1:
        raise ValueError("a Latin square needs at least one condition")
    first, lo, hi = [0], 1, n - 1
    while len(first) < n:
        first.append(lo)
        lo += 1
        if len(first) < n:
            first.append(hi)
            hi -= 1
    rows = [[(c + r) % n for c in first] for r in range(n)]
    if n % 2:
        rows += [row[::-1] for row in rows]
    return rows


def condition_orders(conditions: tuple, participants: int, order: str, seed: int) -> list:
    """Each participant's order of the condition blocks.

    Parameters
    ----------
    conditions : tuple of str
    participants : int
    order : {"latin_square", "fixed", "random"}
        ``latin_square``: participant ``p`` (0-based) takes row ``p`` mod the square's
        rows of :func:`balanced_latin_square` (complete counterbalancing needs a
        multiple of that many participants); ``fixed``: the study's order for all;
        ``random``: a permutation drawn per participant from the study's seed.
    seed : int

    Returns
    -------
    list of tuple of str
    """
    if order == "fixed":
        return [tuple(conditions)] * participants
    if order == "latin_square":
        rows = balanced_latin_square(len(conditions))
        return [tuple(conditions[i] for i in rows[p % len(rows)]) for p in range(participants)]
    if order == "random":
        out = []
        for p in range(participants):
            rng = np.random.default_rng(seed_of(seed, "order", participant_id(p)))
            out.append(tuple(conditions[i] for i in rng.permutation(len(conditions))))
        return out
    raise ValueError(f"unknown order {order!r} (expected one of {', '.join(ORDERS)})")


def participant_id(p: int) -> str:
    """``P01``, ``P02``, ... for the 0-based index ``p``."""
    return f"P{p + 1:02d}"


@dataclass(frozen=True)
class Row:
    """One run of the design.

    Attributes
    ----------
    participant : str
        ``P01``, ...
    participant_index : int
        0-based.
    task : str
        The task's name (its model's).
    condition : str
    trial : int
        1-based, per participant, task and condition.
    session : int
        1-based place of the run in the participant's session.
    practice : int
        1-based count of the participant's runs so far in this condition (this one
        included): what learning across trials follows.
    variability_seed : int
        With ``trial``, the seed of the task's variability draw (the same in every
        condition).
    operator_seed : int
        The seed of the simulated operator's noise for this run.
    """

    participant: str
    participant_index: int
    task: str
    condition: str
    trial: int
    session: int
    practice: int
    variability_seed: int
    operator_seed: int

    @property
    def name(self) -> str:
        """The run directory's name: ``P01-rivets-corrective-t1``."""
        return f"{self.participant}-{self.task}-{self.condition}-t{self.trial}"

    def as_dict(self) -> dict:
        return {**asdict(self), "name": self.name}


def design(tasks: tuple, conditions: tuple, participants: int, trials: int, order: str,
           variability: str, seed: int) -> list[Row]:  # fmt: skip
    """Every run of the study, participant by participant in session order.

    Parameters
    ----------
    tasks, conditions : tuple of str
        Task names (in the study's order) and condition names.
    participants, trials : int
        >= 1.
    order : str
        One of :data:`ORDERS` (:func:`condition_orders`).
    variability : str
        One of :data:`VARIABILITY_DRAWS`.
    seed : int
        The study's seed.
    """
    if variability not in VARIABILITY_DRAWS:
        raise ValueError(f"unknown variability draw {variability!r}")
    rows = []
    for p, blocks in enumerate(condition_orders(conditions, participants, order, seed)):
        pid = participant_id(p)
        vseed = seed if variability == "shared" else seed_of(seed, "variability", pid)
        session = 0
        for condition in blocks:
            practice = 0
            for task in tasks:
                for trial in range(1, trials + 1):
                    session += 1
                    practice += 1
                    rows.append(Row(
                        pid, p, task, condition, trial, session, practice, vseed,
                        seed_of(seed, "operator", pid, task, condition, trial),
                    ))  # fmt: skip
    return rows
