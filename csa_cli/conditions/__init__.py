"""The experimental conditions, each a strategy the run loop asks for the robot's
command (:class:`~csa_cli.conditions.base.Condition`).

:data:`CONDITIONS` maps each name (``csa run --condition NAME``) to its class; a new
condition is a new module with a :class:`~.base.Condition` subclass, added here.
"""

from __future__ import annotations

from .base import Action, Condition
from .corrective import Corrective
from .divisible import Divisible
from .manual import Manual

#: The conditions by name, in the order tables show them (Sec. V).
CONDITIONS: dict[str, type[Condition]] = {c.name: c for c in (Manual, Divisible, Corrective)}

__all__ = ["CONDITIONS", "Action", "Condition", "Corrective", "Divisible", "Manual"]
