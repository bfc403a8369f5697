"""The executor's tick compiled: :class:`CompiledExecutor`.

:func:`csa_cli.core.tick.tick` and :func:`~csa_cli.core.tick.pose` compiled as they
are, with every core helper they call registered for compiled callers; the
:class:`~csa_cli.core.executor.Executor` calling them is otherwise the core class
(transitions, events and the cold closest-point seed in Python, as there).
"""

from __future__ import annotations

from ..core import correction, dmp, frames, learned, scalar
from ..core import tick as core_tick
from ..core.executor import Executor
from . import JIT, compile_reference, register_jitable
from .spatial import SURFACE_HELPERS

#: The core helpers the tick calls (directly or through each other), compiled into it
#: (besides the surface's, SURFACE_HELPERS, registered by csa_cli.accel.spatial).
HELPERS = (
    scalar.clip,
    correction.correction_target,
    correction.correction_step,
    correction.rate_from_correction,
    learned.learned_target,
    dmp.step_coeffs,
    dmp.advance_on,
    dmp.mirror_of,
    frames.quat_tuple_from_axes,
    frames.quat_blend,
    frames.quat_tool_on_surface,
    frames.pose_rate,
    core_tick._switch,
    core_tick._step_dmp,
    core_tick._keep_clear,
    core_tick.pose,
)
for _fn in HELPERS:
    register_jitable(_fn)
#: Everything compiled into the tick.
ALL_HELPERS = (*SURFACE_HELPERS, *HELPERS)

tick = compile_reference(core_tick.tick)
pose = compile_reference(core_tick.pose)


class CompiledExecutor(Executor):
    """:class:`~csa_cli.core.executor.Executor` whose tick runs compiled: the same
    functions, the same commands bit for bit. ``compiled`` is False without numba or
    with ``NUMBA_DISABLE_JIT=1`` (then it is the core executor)."""

    compiled = JIT
    _tick = staticmethod(tick)
    _pose = staticmethod(pose)


__all__ = ["ALL_HELPERS", "HELPERS", "CompiledExecutor", "pose", "tick"]
