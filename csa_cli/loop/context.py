"""What a run is made of, shared by the loop and the conditions."""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..core import executor as E

#: What a model gives that no run changes (its plans with their direction tables, its
#: nominal reference), kept per process by the model's sha256 (which covers its
#: surface's): a study's worker runs the same few models many times, and making them
#: is most of a run's set-up. At most MEMO_MODELS models are kept.
_MEMO: collections.OrderedDict = collections.OrderedDict()
MEMO_MODELS = 8


def model_derived(model, what: str, make):
    """``make()`` for ``model`` (a :class:`csa_cli.files.model_file.Model`), made once
    per process (see :data:`_MEMO`); the value must never be changed by its users."""
    key = (model.sha256, what)
    if key in _MEMO:
        _MEMO.move_to_end(key)
        return _MEMO[key]
    value = _MEMO[key] = make()
    while len(_MEMO) > 2 * MEMO_MODELS:
        _MEMO.popitem(last=False)
    return value


def _read_only(ref):
    """A Reference whose arrays refuse writes (it is shared by the runs of a process)."""
    for v in vars(ref).values():
        if isinstance(v, np.ndarray):
            v.setflags(write=False)
    return ref


@dataclass
class RunContext:
    """A run's fixed inputs.

    Attributes
    ----------
    model : Model
        The learned model (:func:`csa_cli.files.model_file.load_model`).
    surface : Surface or None
        The work piece's surface in world coordinates.
    opts : RunOptions
        How the run is made (:class:`csa_cli.run.RunOptions`).
    out : Path
        The run directory.
    """

    model: object
    surface: object
    opts: object
    out: object
    _cache: dict = field(default_factory=dict, repr=False)

    @property
    def task(self):
        return self.model.task

    @property
    def dt(self) -> float:
        """The control period, s."""
        return 1.0 / self.model.task.control_rate

    def executor_config(self) -> E.ExecutorConfig:
        t = self.task
        return E.ExecutorConfig(
            dt=self.dt, input_rotation=t.input_rotation, edge_margin=t.edge_margin
        )

    @cached_property
    def world(self):
        """The run's drawn variability (:class:`csa_cli.core.variability.World`), from
        the task's ``variability`` with ``opts.variability_seed`` and ``opts.trial``."""
        from ..core.variability import world_of

        o = self.opts
        return world_of(self.task.variability, o.variability_seed, o.trial)

    @cached_property
    def real_surface(self):
        """The real part's surface in the world (the model's moved by the world's part
        pose and scale; :func:`csa_cli.core.part.real_surface`), or None."""
        if self.surface is None:
            return None
        from ..core.frames import matrix_from_quat
        from ..core.part import real_surface

        t = self.task
        rot = matrix_from_quat(t.workpiece_orientation)
        return real_surface(self.world, self.surface, t.workpiece_position, rot)

    @cached_property
    def plans(self) -> list:
        """The model's segment plans (:func:`csa_cli.core.executor.plans_from_model`),
        with their direction tables (:func:`csa_cli.core.plans.with_directions`)."""
        from ..core.plans import with_directions

        return model_derived(
            self.model, "plans",
            lambda: with_directions(E.plans_from_model(self.model), self.surface),
        )  # fmt: skip

    @property
    def nominal_duration(self) -> float:
        """The nominal task's duration, s (the sum of its forward DMPs')."""
        return sum(p.forward.duration for p in self.plans)

    @cached_property
    def nominal_uv(self) -> np.ndarray:
        """(u, v) of the nominal path on the surface, shape (n, 2), sampled every 10 ms
        (each surface segment's forward DMP from its own start)."""
        from ..core import dmp as D

        out = []
        for p in self.plans:
            if p.mode == "surface":
                n = int(math.ceil(p.forward.duration / 0.01)) + 1
                _, x, _ = D.rollout(p.forward, p.forward.duration / (n - 1), n_steps=n)
                out.append(x[:, :2])
        return np.concatenate(out) if out else np.zeros((0, 2))

    @cached_property
    def reference(self):
        """The nominal path sampled with zero input (:class:`csa_cli.core.reference.Reference`)."""
        from ..core.reference import nominal_reference

        return model_derived(
            self.model, "reference",
            lambda: _read_only(nominal_reference(self.model, self.surface, plans=self.plans)),
        )  # fmt: skip
