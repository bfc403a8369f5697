"""The executor's tick compiled: :class:`CompiledExecutor`.

:func:`csa_cli.core.tick.tick` and :func:`~csa_cli.core.tick.pose` compiled as they
are, with every core helper they call registered for compiled callers; the
:class:`~csa_cli.core.executor.Executor` calling them is otherwise the core class
(transitions, events and the cold closest-point seed in Python, as there).
"""

from __future__ import annotations

from ..core import correction, dmp, frames, scalar, surface
from ..core import tick as core_tick
from ..core.executor import Executor
from . import compile_reference, njit, register_jitable

#: The core helpers the tick calls (directly or through each other), compiled into it.
HELPERS = (
    scalar.clip,
    scalar.bisect_right,
    correction.correction_target,
    correction.correction_step,
    correction.rate_from_correction,
    dmp.step_coeffs,
    dmp.advance_on,
    dmp.mirror_of,
    frames.quat_tuple_from_axes,
    frames.quat_blend,
    frames.quat_tool_on_surface,
    frames.pose_rate,
    surface._row,
    surface.patch_value,
    surface.patch_derivatives,
    surface.patch_span,
    surface.patch_point,
    surface.patch_second,
    surface.patch_frame,
    surface.patch_closest_point,
    core_tick._switch,
    core_tick._step_dmp,
    core_tick._keep_clear,
    core_tick.pose,
)
for _fn in HELPERS:
    register_jitable(_fn)

tick = compile_reference(core_tick.tick)
pose = compile_reference(core_tick.pose)


class CompiledExecutor(Executor):
    """:class:`~csa_cli.core.executor.Executor` whose tick runs compiled: the same
    functions, the same commands bit for bit. ``compiled`` is False without numba
    (then it is the core executor)."""

    compiled = njit is not None
    _tick = staticmethod(tick)
    _pose = staticmethod(pose)


def compiled_executor(plans, surface_, config) -> Executor:
    """The run's executor: a :class:`CompiledExecutor` (arguments as
    :class:`~csa_cli.core.executor.Executor`)."""
    return CompiledExecutor(plans, surface_, config)


__all__ = ["HELPERS", "CompiledExecutor", "compiled_executor", "pose", "tick"]
