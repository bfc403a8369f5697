"""The experimental conditions, each a strategy the run loop asks for the robot's
command (:class:`~csa_cli.conditions.base.Condition`).

The bundled ones are ``manual``, ``divisible`` and ``corrective`` (Sec. V-B); a new
condition is a :class:`~.base.Condition` subclass, made known with :func:`register`
(docs/conditions.md, "Writing a condition"). Names map to classes here and nowhere
else: nothing in the run loop knows which condition it runs.
"""

from __future__ import annotations

import importlib

#: The bundled conditions, in the order tables show them: name -> (module, class).
#: Their modules are imported when a condition is used, so ``csa --help`` stays light.
BUNDLED = {
    "manual": ("csa_cli.conditions.manual", "Manual"),
    "divisible": ("csa_cli.conditions.divisible", "Divisible"),
    "corrective": ("csa_cli.conditions.corrective", "Corrective"),
}
_registered: dict[str, type] = {}


def register(cls: type) -> type:
    """Make the condition class ``cls`` known by its ``name`` (usable as a decorator);
    a bundled condition's name cannot be taken."""
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise ValueError(f"{cls!r}: a condition needs a class attribute 'name'")
    if name in BUNDLED:
        raise ValueError(f"{name!r} is a bundled condition")
    _registered[name] = cls
    return cls


def unregister(name: str) -> None:
    """Forget a condition made known with :func:`register`."""
    _registered.pop(name, None)


def names() -> tuple[str, ...]:
    """Every known condition's name: the bundled ones, then the registered ones."""
    return (*BUNDLED, *_registered)


def condition_class(name: str) -> type:
    """The class of the condition called ``name`` (KeyError if there is none)."""
    if name in _registered:
        return _registered[name]
    module, cls = BUNDLED[name]
    return getattr(importlib.import_module(module), cls)


__all__ = ["BUNDLED", "condition_class", "names", "register", "unregister"]
