"""Frozen records built fast: the per-tick objects of the run loop.

Standard library only (this package imports nothing but numpy and scipy).
"""

from __future__ import annotations

import dataclasses


def fast_constructor(cls):
    """``cls(*values)`` for a frozen, slotted dataclass, built faster: returns
    ``(twin, make)``.

    A frozen dataclass's ``__init__`` assigns each field through
    ``object.__setattr__`` (~2 us for a Command's 19 fields, a tenth of a tick in a
    run; ~1 us for an input sample's 6): the plain ``__init__`` of a twin class with the
    same slots sets them, then the object becomes a ``cls`` (CPython allows
    ``__class__`` assignment between classes of identical slot layout). The result is an
    ordinary, frozen ``cls``; defaults are not applied (give every field, in order).
    """
    twin = dataclasses.make_dataclass(
        "_" + cls.__name__ + "Fields",
        [(f.name, f.type) for f in dataclasses.fields(cls)],
        slots=True,
        eq=False,
        repr=False,
    )

    def make(*values):
        obj = twin(*values)
        obj.__class__ = cls
        return obj

    make.__doc__ = f"``{cls.__name__}(*values)`` (positional, every field), built faster."
    return twin, make
